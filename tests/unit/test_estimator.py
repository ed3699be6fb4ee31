"""PX4's attitude_estimator_q (sitl.vehicle.estimator) on known motions: the bounds its docstring
and docs/sitl.md state."""

import math

import numpy as np
import pytest

from ni_mav.control.angles import (euler_to_quaternion, quaternion_multiply, quaternion_to_euler,
                                   quaternion_to_rotation, wrap_pi)
from sitl.vehicle.estimator import (AttitudeEstimator, EstimatorConfig,
                                    quaternion_from_accel_mag)
from sitl.vehicle.imu import GRAVITY_NED, MAG_DECLINATION, MAG_FIELD_NED

DT = 0.004


def fly(rates, seconds, estimator, gyro_bias=(0.0, 0.0, 0.0), gyro_noise=0.0, accel_noise=0.0,
        gyro_dead_at=None, world_accel=None, thrust_only=False, seed=0):
    """Integrate a rigid body with body rates ``rates(t)`` and feed the estimator its sensors;
    returns the (roll, pitch, yaw) error [deg] at every step, shape (N, 3)."""
    rng = np.random.default_rng(seed)
    q = np.array([1.0, 0.0, 0.0, 0.0])
    errors = []
    for k in range(int(round(seconds / DT))):
        t = k * DT
        omega = np.asarray(rates(t), dtype=float)
        q = q + 0.5 * quaternion_multiply(q, np.append(0.0, omega)) * DT
        q /= np.linalg.norm(q)
        rotation = quaternion_to_rotation(q)
        acceleration = np.zeros(3) if world_accel is None else np.asarray(world_accel(t, rotation))
        specific_force = rotation.T @ (acceleration - GRAVITY_NED)
        if thrust_only:         # a multirotor without drag: the accelerometer reads the thrust
            specific_force = np.array([0.0, 0.0, -np.linalg.norm(specific_force)])
        gyro = omega + np.asarray(gyro_bias) + gyro_noise * rng.standard_normal(3)
        if gyro_dead_at is not None and t >= gyro_dead_at:
            gyro = np.zeros(3)
        accel = specific_force + accel_noise * rng.standard_normal(3)
        estimate = estimator.update(gyro, accel, rotation.T @ MAG_FIELD_NED, DT,
                                    kinematic_accel_ned=acceleration)
        errors.append(np.degrees(wrap_pi(quaternion_to_euler(estimate) - quaternion_to_euler(q))))
    return np.array(errors)


def still(t):
    return np.zeros(3)


def wobble(t):
    return np.array([0.5 * math.sin(2.0 * t), 0.4 * math.cos(1.3 * t), 0.2])


def at(errors, seconds):
    return errors[int(round(seconds / DT)) - 1]


def test_the_first_update_aligns_with_gravity_and_the_magnetic_field():
    truth = euler_to_quaternion(np.radians([12.0, -7.0, 140.0]))
    rotation = quaternion_to_rotation(truth)
    accel, mag = rotation.T @ -GRAVITY_NED, rotation.T @ MAG_FIELD_NED
    q = quaternion_from_accel_mag(accel, mag, MAG_DECLINATION)
    assert np.degrees(wrap_pi(quaternion_to_euler(q) - quaternion_to_euler(truth))) == \
        pytest.approx([0.0, 0.0, 0.0], abs=1e-6)
    estimator = AttitudeEstimator()
    assert not estimator.initialised
    assert estimator.update(np.zeros(3), accel, mag, DT) == pytest.approx(q)


def test_converges_from_a_wrong_initial_attitude():
    """20 / -15 / 30 deg off: roll and pitch within 0.5 deg and yaw within 5 deg after 60 s (the
    accelerometer loop is about 0.14 rad/s, the magnetometer's 0.1 rad/s, both PI with the bias)."""
    wrong = euler_to_quaternion(np.radians([20.0, -15.0, 30.0]))
    errors = fly(still, 60.0, AttitudeEstimator(quaternion=wrong))
    assert np.abs(at(errors, 5.0)[:2]).max() < 6.0          # well on its way after 5 s
    assert np.abs(errors[-1][:2]).max() < 0.5
    assert abs(errors[-1][2]) < 5.0


def test_tracks_a_known_motion_within_its_stated_error():
    """Rates up to 0.5 rad/s, gyro noise 0.07 rad/s and accelerometer noise 0.85 m/s^2 (SIH's
    armed levels averaged over the 4 ms step): roll/pitch RMS < 1 deg, worst < 2.5 deg."""
    errors = fly(wobble, 30.0, AttitudeEstimator(quaternion=[1, 0, 0, 0]), gyro_noise=0.07,
                 accel_noise=0.85)
    settled = errors[int(5.0 / DT):, :2]
    assert np.sqrt(np.mean(settled ** 2, axis=0)).max() < 1.0
    assert np.abs(errors[:, :2]).max() < 2.5


def test_learns_a_constant_gyro_bias_below_its_limit():
    bias = np.radians([2.0, -2.0, 1.0])
    estimator = AttitudeEstimator(quaternion=[1, 0, 0, 0])
    errors = fly(still, 60.0, estimator, gyro_bias=bias)
    assert -estimator.gyro_bias == pytest.approx(bias, abs=math.radians(0.05))
    assert np.abs(errors[-1][:2]).max() < 0.1


def test_a_bias_beyond_att_bias_max_leaves_a_tilt_of_the_unlearnt_rest_over_att_w_acc():
    """5 deg/s > ATT_BIAS_MAX 0.05 rad/s: the bias saturates and roll/pitch keep
    (0.0873 - 0.05) / 0.2 = 0.19 rad, about 11 deg, of error (within 4 deg: the axes couple)."""
    bias = np.radians([5.0, 5.0, 5.0])
    estimator = AttitudeEstimator(quaternion=[1, 0, 0, 0])
    errors = fly(still, 60.0, estimator, gyro_bias=bias)
    assert -estimator.gyro_bias == pytest.approx([0.05] * 3, abs=1e-9)
    expected = math.degrees((math.radians(5.0) - 0.05) / 0.2)
    assert np.abs(errors[-1][:2]) == pytest.approx([expected] * 2, abs=4.0)


def test_a_dead_gyro_leaves_only_the_slow_accelerometer_correction():
    """The gyro reads 0 from 1 s; the body rolls at 0.2 rad/s for 0.5 s (5.7 deg) and holds.
    Right after, the estimate has moved less than 1.5 deg; it closes the gap with the
    accelerometer loop's seconds (within 2 deg after 10 s)."""
    def roll_once(t):
        return np.array([0.2, 0.0, 0.0]) if 1.0 <= t < 1.5 else np.zeros(3)

    errors = fly(roll_once, 12.0, AttitudeEstimator(quaternion=[1, 0, 0, 0]), gyro_dead_at=1.0)
    assert at(errors, 1.5)[0] < -4.2                 # the estimate stayed behind the 5.7 deg
    assert abs(at(errors, 11.0)[0]) < 2.0


def test_without_velocity_compensation_a_multirotor_tilt_is_pulled_towards_level():
    """A multirotor's accelerometer reads its thrust: tilted 10 deg and accelerating sideways,
    it reads straight down. With ATT_ACC_COMP (the kinematic acceleration subtracted) the
    estimate stays on the truth; without, it drifts towards level."""
    tilt = math.radians(10.0)

    def tilt_then_hold(t):
        return np.array([tilt / 0.5, 0.0, 0.0]) if t < 0.5 else np.zeros(3)

    def sideways(t, rotation):
        thrust = GRAVITY_NED[2] / max(rotation[2, 2], 0.5)      # holds the height
        return rotation @ np.array([0.0, 0.0, -thrust]) + GRAVITY_NED

    compensated = fly(tilt_then_hold, 8.0, AttitudeEstimator(quaternion=[1, 0, 0, 0]),
                      world_accel=sideways, thrust_only=True)
    assert np.abs(compensated[-1][:2]).max() < 0.3
    uncompensated = AttitudeEstimator(EstimatorConfig(acc_comp=False), quaternion=[1, 0, 0, 0])
    drifted = fly(tilt_then_hold, 8.0, uncompensated, world_accel=sideways, thrust_only=True)
    assert drifted[-1][0] < -4.0                     # more than 4 of the 10 deg lost in 7.5 s


def test_a_non_finite_sample_keeps_the_last_good_state():
    estimator = AttitudeEstimator(quaternion=euler_to_quaternion([0.1, 0.0, 0.0]))
    before = estimator.quaternion.copy()
    after = estimator.update([math.nan, 0.0, 0.0], [0.0, 0.0, -9.8], MAG_FIELD_NED, DT)
    assert after == pytest.approx(before)
    assert np.all(estimator.gyro_bias == 0.0)


@pytest.mark.parametrize("field, value", [("w_acc", -0.1), ("bias_max", math.inf),
                                          ("rate_hz", 0.0), ("mag_declination", math.nan)])
def test_bad_gains_are_refused(field, value):
    with pytest.raises(ValueError, match=field):
        EstimatorConfig(**{field: value})

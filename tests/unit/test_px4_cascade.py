"""PX4-style cascade: the documented behaviour of AttitudeControl.cpp and RateControl.cpp."""

import numpy as np
import pytest

from ni_mav.control.angles import euler_to_quaternion, quaternion_conjugate, quaternion_multiply
from ni_mav.control.px4_cascade import (
    AttitudeControl,
    PX4_ATTITUDE_P,
    PX4_RATE_MAX_DPS,
    Px4Cascade,
    RateControl,
    shortest_rotation,
)

RATE_HZ = 250.0
DT = 1.0 / RATE_HZ
TORQUE_SCALE = np.array([5.194046, 5.194046, 0.6171])  # F450 Airframe.torque_scale [N m]
LEVEL = euler_to_quaternion((0.0, 0.0, 0.0))


def q_euler(roll_deg=0.0, pitch_deg=0.0, yaw_deg=0.0):
    return euler_to_quaternion(np.deg2rad([roll_deg, pitch_deg, yaw_deg]))


# ------------------------------------------------------------------ attitude stage
@pytest.mark.parametrize("axis, angle_deg, gain", [
    (0, 10.0, 6.5), (0, -25.0, 6.5), (1, 10.0, 6.5), (1, -30.0, 6.5),     # PX4 v1.13-v1.15 MC_ROLL_P
])
def test_tilt_rate_setpoint_is_2_sin_half_angle_times_p(axis, angle_deg, gain):
    setpoint = np.zeros(3)
    setpoint[axis] = angle_deg
    rate = AttitudeControl().update(LEVEL, q_euler(*setpoint))
    expected = 2.0 * np.sin(np.deg2rad(angle_deg) / 2.0) * gain
    assert rate[axis] == pytest.approx(expected, rel=1e-12)
    assert np.allclose(np.delete(rate, axis), 0.0, atol=1e-12)


@pytest.mark.parametrize("yaw_deg", [5.0, -20.0, 60.0])
def test_yaw_rate_setpoint_uses_the_weighted_yaw_error(yaw_deg):
    control = AttitudeControl(yaw_weight=0.4)
    rate = control.update(LEVEL, q_euler(yaw_deg=yaw_deg))
    expected = 2.0 * np.sin(0.4 * np.deg2rad(yaw_deg) / 2.0) * 2.8 / 0.4
    assert rate[2] == pytest.approx(expected, rel=1e-12)
    assert np.allclose(rate[:2], 0.0, atol=1e-12)


@pytest.mark.parametrize("setpoint_deg, axis", [
    ((90.0, 0.0, 0.0), 0), ((-90.0, 0.0, 0.0), 0), ((0.0, 80.0, 0.0), 1), ((0.0, 0.0, 150.0), 2),
])
def test_rate_setpoint_saturates_at_mc_rate_max(setpoint_deg, axis):
    rate = AttitudeControl().update(LEVEL, q_euler(*setpoint_deg))
    limit = np.deg2rad(PX4_RATE_MAX_DPS[axis])
    unclipped_gain = (PX4_ATTITUDE_P[0], PX4_ATTITUDE_P[1], PX4_ATTITUDE_P[2] / 0.4)[axis]
    weight = 0.4 if axis == 2 else 1.0
    unclipped = 2.0 * np.sin(weight * np.deg2rad(abs(setpoint_deg[axis])) / 2.0) * unclipped_gain
    assert unclipped > limit  # the case really is beyond the limit
    assert rate[axis] == pytest.approx(np.sign(setpoint_deg[axis]) * limit, rel=1e-15)


def test_tilt_error_produces_no_yaw_rate_even_at_a_heading():
    attitude = q_euler(0.0, 0.0, 45.0)
    for setpoint in [(30.0, 0.0, 45.0), (0.0, -20.0, 45.0)]:
        rate = AttitudeControl().update(attitude, q_euler(*setpoint))
        assert np.linalg.norm(rate[:2]) > 0.1
        assert abs(rate[2]) < 1e-12


def test_any_pure_tilt_of_the_thrust_axis_produces_no_yaw_rate():
    from ni_mav.control.angles import quaternion_to_rotation
    rng = np.random.default_rng(11)
    for _ in range(10):
        q = euler_to_quaternion(rng.uniform(-0.5, 0.5, 3))
        z_desired = rng.normal(size=3) * [0.4, 0.4, 0.0] + [0.0, 0.0, 1.0]
        z_desired /= np.linalg.norm(z_desired)
        tilt = shortest_rotation(quaternion_to_rotation(q)[:, 2], z_desired)
        rate = AttitudeControl().update(q, quaternion_multiply(tilt, q))
        assert abs(rate[2]) < 1e-12
        assert np.linalg.norm(rate[:2]) > 1e-3


def test_pure_yaw_error_produces_only_yaw_rate():
    rate = AttitudeControl().update(q_euler(0, 0, 10), q_euler(0, 0, 40))
    assert abs(rate[2]) > 0.5
    assert np.allclose(rate[:2], 0.0, atol=1e-12)


def test_yaw_weight_one_is_the_plain_quaternion_p_law():
    rng = np.random.default_rng(3)
    gain = np.array([4.0, 5.0, 2.8])
    control = AttitudeControl(gain, yaw_weight=1.0, rate_limit=100.0)
    for _ in range(20):
        q = euler_to_quaternion(rng.uniform(-1.2, 1.2, 3))
        qd = euler_to_quaternion(rng.uniform(-1.2, 1.2, 3))
        qe = quaternion_multiply(quaternion_conjugate(q), qd)
        expected = 2.0 * np.sign(qe[0]) * qe[1:] * gain
        assert np.allclose(control.update(q, qd), expected, atol=1e-12)


def test_shortest_rotation_maps_src_onto_dst():
    rng = np.random.default_rng(5)
    from ni_mav.control.angles import quaternion_to_rotation
    for _ in range(10):
        src, dst = rng.normal(size=3), rng.normal(size=3)
        src, dst = src / np.linalg.norm(src), dst / np.linalg.norm(dst)
        rotation = quaternion_to_rotation(shortest_rotation(src, dst))
        assert np.allclose(rotation @ src, dst, atol=1e-12)
    opposite = shortest_rotation(np.array([0, 0, 1.0]), np.array([0, 0, -1.0]))
    assert np.allclose(quaternion_to_rotation(opposite) @ [0, 0, 1.0], [0, 0, -1.0], atol=1e-12)


# ------------------------------------------------------------------ rate stage
def test_positive_measured_rate_with_zero_setpoint_gives_negative_torque():
    for axis in range(3):
        gyro = np.zeros(3)
        gyro[axis] = 0.5
        torque = RateControl(RATE_HZ).update(np.zeros(3), gyro)
        assert torque[axis] == pytest.approx(-(0.15, 0.15, 0.2)[axis] * 0.5, rel=1e-12)


def test_d_term_acts_on_the_measured_rate_not_the_error():
    control = RateControl(RATE_HZ, gain_p=0.0, gain_i=0.0, dgyro_cutoff_hz=None)
    control.update(np.zeros(3), np.zeros(3))
    # The set-point jumps but the measured rate does not: no derivative kick.
    assert np.allclose(control.update(np.full(3, 3.0), np.zeros(3)), 0.0)
    # The measured roll rate rises by 0.1 rad/s in one period: D opposes the acceleration.
    torque = control.update(np.full(3, 3.0), np.array([0.1, 0.0, 0.0]))
    assert torque[0] == pytest.approx(-0.003 * 0.1 / DT, rel=1e-12)


def test_d_term_low_pass_has_unit_dc_gain_and_attenuates():
    control = RateControl(RATE_HZ, gain_p=0.0, gain_i=0.0)
    for k in range(400):  # constant angular acceleration of 2 rad/s^2
        out = control.update(np.zeros(3), np.full(3, 2.0 * k * DT))
    assert out[0] == pytest.approx(-0.003 * 2.0, rel=1e-6)
    assert control.status()["angular_accel"][0] == pytest.approx(2.0, rel=1e-6)


@pytest.mark.parametrize("error_dps, factor",
                         [(0.0, 1.0), (200.0, 0.75), (400.0, 0.0), (600.0, 0.0)])
def test_integrator_gain_attenuates_with_large_rate_error(error_dps, factor):
    control = RateControl(RATE_HZ, gain_p=0.0, gain_d=0.0)
    error = np.deg2rad(max(error_dps, 1e-3))
    control.update(np.array([error, 0.0, 0.0]), np.zeros(3))
    expected = 0.2 * (factor if error_dps else 1.0) * error * DT
    assert control.integral[0] == pytest.approx(expected, rel=1e-9, abs=1e-15)


@pytest.mark.parametrize("sign", [1.0, -1.0])
def test_integrator_clamps_at_the_integrator_limit(sign):
    control = RateControl(RATE_HZ)
    rate_error = sign * 2.0  # P alone gives 0.3, P + I stays below saturation
    for _ in range(int(2.0 * RATE_HZ)):
        out = control.update(np.full(3, rate_error), np.zeros(3))
    assert np.allclose(control.integral, sign * 0.3, rtol=1e-15)
    assert np.all(np.abs(out) < 1.0)  # not saturated: it is the clamp that stopped it


def test_integrator_stops_growing_while_the_output_is_saturated():
    control = RateControl(RATE_HZ, gain_p=0.5)
    control.update(np.full(3, 3.0), np.zeros(3))  # P * e = 1.5 > 1: output saturates
    after_first = control.integral
    assert np.all(after_first > 0.0)
    for _ in range(100):
        out = control.update(np.full(3, 3.0), np.zeros(3))
    assert np.allclose(out, 1.0)
    assert np.array_equal(control.integral, after_first)
    # ... but it may still unwind: a (small) negative error moves it down at once.
    control.update(np.full(3, -0.5), np.zeros(3))
    assert np.all(control.integral < after_first)


def test_external_saturation_flags_block_integration_in_that_direction():
    control = RateControl(RATE_HZ)
    control.set_saturation_status([True, False, False], [False, True, False])
    control.update(np.array([1.0, -1.0, 1.0]), np.zeros(3))
    integral = control.integral
    assert integral[0] == 0.0 and integral[1] == 0.0 and integral[2] > 0.0
    control.update(np.array([-1.0, 1.0, 0.0]), np.zeros(3))
    assert control.integral[0] < 0.0 and control.integral[1] > 0.0


def test_landed_freezes_the_integrator():
    control = RateControl(RATE_HZ)
    control.update(np.ones(3), np.zeros(3), landed=True)
    assert np.array_equal(control.integral, np.zeros(3))


def test_reset_clears_the_integrator():
    control = RateControl(RATE_HZ)
    for _ in range(50):
        control.update(np.ones(3), np.zeros(3))
    control.reset()
    assert np.array_equal(control.integral, np.zeros(3))


# ------------------------------------------------------------------ cascade
def test_positive_roll_error_gives_negative_roll_torque():
    cascade = Px4Cascade(RATE_HZ, TORQUE_SCALE)
    torque = cascade.update(np.deg2rad([10.0, 0.0, 0.0]), np.zeros(3), np.zeros(3))
    assert torque[0] < 0.0
    assert np.allclose(torque[1:], 0.0, atol=1e-12)


def test_cascade_output_is_normalised_rate_loop_times_torque_scale():
    cascade = Px4Cascade(RATE_HZ, TORQUE_SCALE)
    reference = RateControl(RATE_HZ)
    for k in range(20):
        rate_sp = np.array([0.3, -0.2, 0.1]) * np.sin(0.3 * k)
        gyro = np.array([0.05, 0.02, -0.01]) * k
        assert np.allclose(cascade.update_rates(rate_sp, gyro), reference.update(rate_sp, gyro)
                           * TORQUE_SCALE, rtol=1e-15)


def test_torque_limit_clips_and_stops_windup():
    cascade = Px4Cascade(RATE_HZ, TORQUE_SCALE, torque_limit=0.5)
    for _ in range(200):
        torque = cascade.update(np.deg2rad([40.0, 0.0, 0.0]), np.zeros(3), np.zeros(3))
    assert torque[0] == pytest.approx(-0.5, rel=1e-12)
    assert abs(cascade.status()["integral"][0]) < 0.01  # frozen after the first period


def test_cascade_needs_the_gyro():
    with pytest.raises(ValueError, match="gyro"):
        Px4Cascade(RATE_HZ, TORQUE_SCALE).update(np.zeros(3), np.zeros(3))


def test_biquad_lowpass_has_the_butterworth_coefficients_of_scipy():
    """The closed form of PX4's / ArduPilot's LowPassFilter2p equals scipy's design."""
    import numpy as np
    from scipy.signal import butter

    from ni_mav.control.px4_cascade import Biquad

    for cutoff, rate in ((30.0, 1000.0), (20.0, 400.0), (80.0, 250.0), (124.0, 250.0)):
        filt = Biquad.lowpass(cutoff, rate)
        b, a = butter(2, cutoff, btype="low", fs=rate)
        np.testing.assert_allclose(filt.b, b, rtol=0, atol=1e-12)
        np.testing.assert_allclose(filt.a, a, rtol=0, atol=1e-12)
    assert Biquad.lowpass(None, 250.0).b is None and Biquad.lowpass(125.0, 250.0).b is None

"""ArduPilot-style cascade: sqrt-shaped angle P, rate limits, tilt priority and AC_PID rates."""

import numpy as np
import pytest

from ni_mav.control.angles import euler_to_quaternion
from ni_mav.control.ardupilot_cascade import (
    ArduPilotAngleControl,
    ArduPilotCascade,
    ArduPilotRateControl,
    inv_sqrt_controller,
    limit_angular_velocity,
    sqrt_controller,
    thrust_heading_errors,
)

RATE_HZ = 250.0
DT = 1.0 / RATE_HZ
TORQUE_SCALE = np.array([5.194046, 5.194046, 0.6171])
#: Roll/pitch angle-P acceleration limit: ATC_ACCEL_R_MAX 110000 cdeg/s^2, halved [rad/s^2].
ACCEL_RP = np.deg2rad(1100.0) / 2.0
LEVEL = euler_to_quaternion((0.0, 0.0, 0.0))


def q_euler(roll_deg=0.0, pitch_deg=0.0, yaw_deg=0.0):
    return euler_to_quaternion(np.deg2rad([roll_deg, pitch_deg, yaw_deg]))


# ------------------------------------------------------------------ sqrt controller
@pytest.mark.parametrize("error", [0.01, 0.05, 0.3, 1.0, 2.5, -0.4])
def test_sqrt_controller_is_linear_then_square_root(error):
    p, accel = 4.5, ACCEL_RP
    linear_dist = accel / p**2
    expected = (p * error if abs(error) <= linear_dist
                else np.sign(error) * np.sqrt(2 * accel * (abs(error) - linear_dist / 2)))
    assert sqrt_controller(error, p, accel, 0.0) == pytest.approx(expected, rel=1e-12)


def test_sqrt_controller_is_smooth_at_the_switch():
    p, accel = 4.5, ACCEL_RP
    edge = accel / p**2
    h = 1e-7
    below, above = sqrt_controller(edge - h, p, accel, 0), sqrt_controller(edge + h, p, accel, 0)
    assert above - below == pytest.approx(2 * h * p, rel=1e-4)  # slope p on both sides


def test_sqrt_controller_never_overshoots_in_one_step():
    assert sqrt_controller(1e-4, 4.5, ACCEL_RP, DT) == pytest.approx(4.5e-4)
    assert sqrt_controller(0.5, 1e6, 0.0, DT) == pytest.approx(0.5 / DT)


@pytest.mark.parametrize("output", [0.1, 0.5, 3.0, -2.0])
def test_inv_sqrt_controller_inverts_it(output):
    error = inv_sqrt_controller(output, 4.5, ACCEL_RP)
    assert sqrt_controller(error, 4.5, ACCEL_RP, 0.0) == pytest.approx(output, rel=1e-12)


def test_rate_target_grows_like_sqrt_of_large_errors():
    control = ArduPilotAngleControl(RATE_HZ)
    half_linear_dist = 0.5 * ACCEL_RP / 4.5**2  # the sqrt branch starts at 2x this = 27 deg
    rates = [control.update(LEVEL, q_euler(roll_deg=a), np.zeros(3))[0] for a in (35.0, 140.0)]
    # Four times the error, about twice the rate: rate = sqrt(2 a (e - linear_dist / 2)).
    assert rates[1] / rates[0] == pytest.approx(
        np.sqrt((np.deg2rad(140) - half_linear_dist) / (np.deg2rad(35) - half_linear_dist)),
        rel=1e-12)
    assert 2.0 < rates[1] / rates[0] < 2.5  # a linear P would give 4
    small = control.update(LEVEL, q_euler(roll_deg=1.0), np.zeros(3))[0]
    assert small == pytest.approx(4.5 * np.deg2rad(1.0), rel=1e-12)  # linear near zero


def test_plain_p_without_sqrt_controller():
    control = ArduPilotAngleControl(RATE_HZ, use_sqrt_controller=False)
    rate = control.update(LEVEL, q_euler(pitch_deg=60.0), np.zeros(3))
    assert rate[1] == pytest.approx(4.5 * np.deg2rad(60.0), rel=1e-12)


# ------------------------------------------------------------------ rate limits
def test_rate_limits_clip_and_roll_pitch_share_an_ellipse():
    control = ArduPilotAngleControl(RATE_HZ, rate_max_dps=(100.0, 50.0, 30.0))
    roll_only = control.update(LEVEL, q_euler(roll_deg=60.0), np.zeros(3))
    assert roll_only[0] == pytest.approx(np.deg2rad(100.0), rel=1e-12)
    both = control.update(LEVEL, q_euler(40.0, 40.0, 0.0), np.zeros(3))
    assert np.hypot(both[0] / np.deg2rad(100.0), both[1] / np.deg2rad(50.0)) == pytest.approx(1.0)
    yaw = control.update(LEVEL, q_euler(yaw_deg=40.0), np.zeros(3))
    assert yaw[2] == pytest.approx(np.deg2rad(30.0), rel=1e-12)


def test_default_has_no_rate_limit_like_ardupilot():
    rate = ArduPilotAngleControl(RATE_HZ).update(LEVEL, q_euler(roll_deg=90.0), np.zeros(3))
    assert rate[0] == pytest.approx(sqrt_controller(np.pi / 2, 4.5, ACCEL_RP, DT), rel=1e-12)
    assert rate[0] > np.deg2rad(250.0)


def test_limit_angular_velocity_zero_means_unlimited():
    unlimited = limit_angular_velocity([9.0, -9.0, 9.0], (0.0, 0.0, 0.0))
    assert np.array_equal(unlimited, [9.0, -9.0, 9.0])
    assert np.allclose(limit_angular_velocity([9.0, -9.0, 9.0], (1.0, 0.0, 2.0)), [1.0, -9.0, 2.0])


# ------------------------------------------------------------------ attitude error, tilt priority
@pytest.mark.parametrize("euler_deg, axis", [((20, 0, 0), 0), ((0, -15, 0), 1), ((0, 0, 30), 2)])
def test_single_axis_errors_are_the_rotation_angle(euler_deg, axis):
    error, _ = thrust_heading_errors(LEVEL, q_euler(*euler_deg))
    assert error[axis] == pytest.approx(np.deg2rad(euler_deg[axis]), rel=1e-12)
    assert np.allclose(np.delete(error, axis), 0.0, atol=1e-12)


def test_pure_yaw_error_gives_only_yaw_rate_and_tilt_gives_none():
    control = ArduPilotAngleControl(RATE_HZ)
    yaw = control.update(q_euler(0, 0, 10), q_euler(0, 0, 30), np.zeros(3))
    assert yaw[2] > 0.1 and np.allclose(yaw[:2], 0.0, atol=1e-12)
    tilt = control.update(q_euler(0, 0, 45), q_euler(25, 0, 45), np.zeros(3))
    assert tilt[0] > 0.1 and abs(tilt[2]) < 1e-12


def test_yaw_error_is_capped_at_45_degrees():
    control = ArduPilotAngleControl(RATE_HZ)
    capped = control.update(LEVEL, q_euler(yaw_deg=90.0), np.zeros(3))[2]
    at_cap = control.update(LEVEL, q_euler(yaw_deg=45.0), np.zeros(3))[2]
    assert capped == pytest.approx(at_cap, rel=1e-12)
    assert control.update(LEVEL, q_euler(yaw_deg=30.0), np.zeros(3))[2] < at_cap


def test_large_thrust_error_hands_yaw_to_the_measured_rate():
    control = ArduPilotAngleControl(RATE_HZ)
    gyro = np.array([0.0, 0.0, 0.7])
    rate = control.update(LEVEL, q_euler(70.0, 0.0, 40.0), gyro)
    assert control.thrust_error_angle > np.deg2rad(60.0)
    assert rate[2] == 0.7  # no yaw correction until the thrust vector is within 60 deg
    # Thrust error 45 deg: halfway between 30 and 60 deg, so yaw = 0.5 gyro + 0.5 target.
    blended = control.update(LEVEL, q_euler(45.0, 0.0, 40.0), gyro)[2]
    assert control.thrust_error_angle == pytest.approx(np.deg2rad(45.0), rel=1e-12)
    without_gyro = ArduPilotAngleControl(RATE_HZ).update(LEVEL, q_euler(45.0, 0.0, 40.0),
                                                         np.zeros(3))[2]
    assert blended - without_gyro == pytest.approx(0.5 * 0.7, rel=1e-12)
    assert without_gyro > 0.1


# ------------------------------------------------------------------ rate PID
def test_signs_positive_roll_error_and_positive_rate_give_negative_torque():
    cascade = ArduPilotCascade(RATE_HZ, TORQUE_SCALE)
    assert cascade.update(np.deg2rad([10.0, 0, 0]), np.zeros(3), np.zeros(3))[0] < 0.0
    pid = ArduPilotRateControl(RATE_HZ)
    out = pid.update(np.zeros(3), np.array([0.4, 0.4, 0.4]))
    # P on the error plus the integrator, which AC_PID updates before forming the output.
    expected = -np.array([0.135, 0.135, 0.18]) * 0.4 - np.array([0.135, 0.135, 0.018]) * 0.4 * DT
    assert np.allclose(out, expected, rtol=1e-12)


def test_d_term_acts_on_the_error_with_its_filter():
    pid = ArduPilotRateControl(RATE_HZ, gain_p=0.0, gain_i=0.0, filter_target_hz=0.0,
                               filter_derivative_hz=0.0)
    pid.update(np.zeros(3), np.zeros(3))
    out = pid.update(np.array([0.2, 0.0, 0.0]), np.zeros(3))
    assert out[0] == pytest.approx(0.0036 * 0.2 / DT, rel=1e-12)  # ArduPilot: D on the error


@pytest.mark.parametrize("sign", [1.0, -1.0])
def test_integrator_clamps_at_imax(sign):
    pid = ArduPilotRateControl(RATE_HZ, gain_p=0.0, gain_d=0.0)
    for _ in range(int(3.0 * RATE_HZ)):
        pid.update(np.full(3, sign * 1.5), np.zeros(3))
    assert np.allclose(pid.integrator[:2], sign * 0.5, rtol=1e-15)


def test_integrator_freezes_while_limited_unless_it_shrinks():
    pid = ArduPilotRateControl(RATE_HZ, gain_p=(1.0, 1.0, 1.0), filter_target_hz=0.0,
                               filter_error_hz=0.0)
    pid.update(np.full(3, 3.0), np.zeros(3))  # output 3 > 1: limited from now on
    pid.update(np.full(3, 3.0), np.zeros(3))
    frozen = pid.integrator
    for _ in range(50):
        pid.update(np.full(3, 3.0), np.zeros(3))
    assert np.array_equal(pid.integrator, frozen)
    pid.set_limit_flags([True, True, True])
    pid.update(np.full(3, -3.0), np.zeros(3))  # shrinking is allowed even when limited
    assert np.all(np.abs(pid.integrator) < np.abs(frozen))


def test_torque_limit_is_respected():
    cascade = ArduPilotCascade(RATE_HZ, TORQUE_SCALE, torque_limit=(0.4, 0.4, 0.05))
    # The input shaping walks the target towards the set-point: the limit is reached within
    # a few loops, and never exceeded.
    torques = np.array([cascade.update(np.deg2rad([20.0, -20.0, 90.0]), np.zeros(3), np.zeros(3))
                        for _ in range(100)])
    assert np.all(np.abs(torques) <= np.array([0.4, 0.4, 0.05]) * (1 + 1e-12))
    assert np.allclose(np.abs(torques[-1]), [0.4, 0.4, 0.05], rtol=1e-12)


def test_cascade_needs_the_gyro():
    with pytest.raises(ValueError, match="gyro"):
        ArduPilotCascade(RATE_HZ, TORQUE_SCALE).update(np.zeros(3), np.zeros(3))

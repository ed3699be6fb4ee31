"""ArduCopter's attitude-target shaping: 4.5's first-order ``input_shaping_angle`` and 4.7+'s
jerk-limited ``attitude_command_model``; body-rate inputs; the rate loop's gyro filter."""

import math

import numpy as np
import pytest

from ni_mav.bench.metrics import overshoot, rise_time
from ni_mav.control.angles import euler_to_quaternion, quaternion_to_euler
from ni_mav.control.ardupilot_cascade import ArduPilotCascade
from ni_mav.control.ardupilot_command_model import (attitude_command_model, shape_accel,
                                                    sqrt_controller_accel)
from ni_mav.control.ardupilot_input_shaping import InputShaper

RATE_HZ = 400.0
DT = 1.0 / RATE_HZ
ACCEL = math.radians(1100.0)          # ATC_ACCEL_R_MAX 110000 cdeg/s^2
ACCEL_CDSS = (110000.0, 110000.0, 27000.0)
STEP = math.radians(10.0)


def shaped_target_roll(shaper: str, seconds: float = 2.0):
    """The target's roll for a 10 deg step, the body following the target exactly."""
    shaping = InputShaper(RATE_HZ, ACCEL_CDSS, 0.15, shaper)
    desired = euler_to_quaternion([STEP, 0.0, 0.0])
    body = euler_to_quaternion([0.0, 0.0, 0.0])
    rolls, rates = [], []
    for _ in range(int(seconds * RATE_HZ)):
        body, _ = shaping.update(body, desired)
        rolls.append(quaternion_to_euler(body)[0])
        rates.append(shaping.ang_vel[0])
    t = np.arange(len(rolls)) * DT
    return t, np.array(rolls), np.array(rates)


def test_first_order_shaper_is_the_input_tc_exponential():
    t, roll, _ = shaped_target_roll("first_order")
    assert rise_time(t, roll, np.full_like(t, STEP)) == pytest.approx(2.197 * 0.15, rel=0.03)


def test_command_model_starts_gently_and_does_not_overshoot():
    t, roll, rate = shaped_target_roll("command_model")
    goal = np.full_like(t, STEP)
    first_order_rise = rise_time(*shaped_target_roll("first_order")[:2], goal)
    assert rise_time(t, roll, goal) > 1.1 * first_order_rise
    assert overshoot(t, roll, goal) < 1e-3
    accel = np.diff(rate) / DT
    assert np.max(np.abs(accel)) <= ACCEL * (1 + 1e-9)
    assert np.max(np.abs(np.diff(accel))) <= ACCEL / 0.15 * DT * (1 + 1e-6)    # jerk-limited
    assert roll[-1] == pytest.approx(STEP, abs=1e-4)


def test_command_model_accelerates_at_most_jerk_dt_per_loop():
    velocity, accel = attitude_command_model(STEP, 0.0, 0.0, 0.0, 0.0, ACCEL, 0.15, DT)
    assert accel == pytest.approx(ACCEL / 0.15 * DT)
    assert velocity == pytest.approx(accel * DT)


def test_command_model_follows_a_rate_input_with_ten_loop_time_constant():
    velocity = accel = 0.0
    for _ in range(200):
        velocity, accel = attitude_command_model(0.0, 1.0, velocity, accel, 0.0, ACCEL, 0.0, DT)
    assert velocity == pytest.approx(1.0, abs=1e-3)


def test_command_model_defaults_when_limits_are_unset():
    velocity, accel = attitude_command_model(STEP, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, DT)
    assert accel == pytest.approx(math.radians(1800.0) / (10 * DT) * DT)
    assert attitude_command_model(STEP, 0.0, 0.3, 0.1, 0.0, ACCEL, 0.15, 0.0) == (0.3, 0.1)


def test_sqrt_controller_accel_is_zero_moving_away_and_p_rate_when_closing():
    assert sqrt_controller_accel(0.1, 0.5, -0.2, 5.0, 20.0) == 0.0
    assert sqrt_controller_accel(0.1, 0.5, 0.2, 5.0, 20.0) == pytest.approx(-5.0 * 0.2)
    assert sqrt_controller_accel(2.0, 4.0, 1.0, 5.0, 20.0) == pytest.approx(-20.0 / 4.0)


def test_shape_accel_moves_by_at_most_jerk_dt():
    assert shape_accel(10.0, 0.0, 100.0, 0.01) == pytest.approx(1.0)
    assert shape_accel(0.5, 0.0, 100.0, 0.01) == pytest.approx(0.5)
    assert shape_accel(10.0, 2.0, 100.0, 0.0) == 2.0


@pytest.mark.parametrize("shaper", ["first_order", "command_model"])
def test_rate_inputs_move_the_target_at_the_shaped_rate(shaper):
    shaping = InputShaper(RATE_HZ, ACCEL_CDSS, 0.15, shaper)
    body = euler_to_quaternion([0.0, 0.0, 0.0])
    for _ in range(400):
        body, feed_forward = shaping.update_rates(body, (0.5, 0.0, 0.0))
    assert shaping.ang_vel[0] == pytest.approx(0.5, abs=1e-6)
    assert feed_forward[0] == pytest.approx(0.5, abs=1e-6)
    assert quaternion_to_euler(body)[0] == pytest.approx(0.5 * 1.0, abs=0.03)   # 1 s at 0.5 rad/s


def test_first_order_rate_input_is_acceleration_limited():
    shaping = InputShaper(RATE_HZ, ACCEL_CDSS, 0.15, "first_order")
    shaping.update_rates(euler_to_quaternion([0.0, 0.0, 0.0]), (5.0, 0.0, 0.0))
    assert shaping.ang_vel[0] == pytest.approx(ACCEL * DT)


def test_an_unknown_shaper_is_refused():
    with pytest.raises(ValueError, match="shaper"):
        InputShaper(RATE_HZ, ACCEL_CDSS, 0.15, "pid")


def test_the_rate_loop_reads_its_gyro_through_ins_gyro_filter():
    """A 100 Hz gyro ripple reaches the rate PID attenuated (20 Hz 2nd order: about 1/25)."""
    def torque_ripple(gyro_filter_hz):
        cascade = ArduPilotCascade(RATE_HZ, (5.0, 5.0, 0.6), gyro_filter_hz=gyro_filter_hz)
        torques = [cascade.update_rates(np.zeros(3),
                                        (0.1 * math.sin(2 * math.pi * 100.0 * k * DT), 0.0, 0.0))[0]
                   for k in range(800)]
        return np.ptp(torques[400:])
    assert torque_ripple(20.0) < 0.1 * torque_ripple(0.0)

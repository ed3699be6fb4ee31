"""ArduCopter 4.7+'s jerk-limited command model (``AC_AttitudeControl::attitude_command_model``).

From ArduCopter 4.7 (seen on 4.8.0-dev) ``input_quaternion`` and ``input_rate_bf_roll_pitch_yaw``
no longer move their attitude target with the first-order ``input_shaping_angle`` (module
:mod:`ni_mav.control.ardupilot_input_shaping`, 4.5 and earlier). Per axis, each 400 Hz loop:

``attitude_command_model(error, desired_ang_vel, ang_vel, ang_accel, max_ang_vel, accel_max,
input_tc, dt)`` calls ``shape_angle_vel_accel(error, desired_ang_vel, 0, 0, ang_vel, ang_accel,
-max_ang_vel, max_ang_vel, accel_max, accel_max / input_tc, dt, false)`` and then advances
``ang_vel += ang_accel dt``. That is ``shape_pos_vel_accel`` (``libraries/AP_Math/control.cpp``):

* velocity gain ``k_v = jerk / accel = 1 / input_tc``;
* velocity correction ``sqrt_controller(e, k_v, accel) + sqrt_controller_accel(...) / k_v`` (the
  rate of change the square-root law implies at the current closing rate, as a lead);
* acceleration demand ``(v_target - v) k_v`` clipped to +-accel, then jerk-limited
  (``shape_accel``: the acceleration moves by at most ``jerk dt`` per loop).

A 10 deg step with ``ATC_INPUT_TC`` 0.15 s and ``ATC_ACCEL_R_MAX`` 110000 cdeg/s^2 gives jerk
128 rad/s^3: the target starts more gently than the first-order shaper's, and the body rises in
about 0.45 s instead of 0.25 s (the real ArduCopter 4.8.0-dev SITL: 0.47-0.48 s). Written here
because no library implements ArduPilot's shaping; the maths is ArduPilot's, function for
function.
"""

from __future__ import annotations

import math

from ni_mav.control.angles import wrap_pi
from ni_mav.control.ardupilot_math import sqrt_controller

#: ``attitude_command_model``'s fallbacks: accel 1800 deg/s^2; input_tc 10 loops.
DEFAULT_ACCEL_MAX = math.radians(1800.0)
DEFAULT_TC_LOOPS = 10.0


def sqrt_controller_accel(error: float, rate_cmd: float, rate_state: float, p: float,
                          second_ord_lim: float) -> float:
    """``sqrt_controller_accel``: d(rate_cmd)/dt implied by ``sqrt_controller`` at the closing
    rate ``rate_state`` (0 when moving away from the target)."""
    if not rate_cmd * rate_state > 0.0:
        return 0.0
    if not second_ord_lim > 0.0:
        return -p * rate_state
    if not p > 0.0:
        return 0.0 if rate_cmd == 0.0 else -(second_ord_lim / abs(rate_cmd)) * rate_state
    if abs(error) <= second_ord_lim / p**2:
        return -p * rate_state
    return 0.0 if rate_cmd == 0.0 else -(second_ord_lim / abs(rate_cmd)) * rate_state


def shape_accel(accel_desired: float, accel: float, jerk_max: float, dt: float) -> float:
    """``shape_accel``: ``accel`` moved towards ``accel_desired`` by at most ``jerk_max dt``."""
    if dt <= 0.0:
        return accel
    step = jerk_max * dt
    return accel + min(max(accel_desired - accel, -step), step)


def shape_pos_vel_accel(pos_desired: float, vel_desired: float, accel_desired: float, pos: float,
                        vel: float, accel: float, vel_min: float, vel_max: float,
                        accel_min: float, accel_max: float, jerk_max: float, dt: float,
                        limit_total: bool) -> float:
    """``shape_pos_vel_accel`` (1-D): the new jerk-limited acceleration (module docstring).

    Limits of 0 (``vel_min``, ``vel_max``) mean none; ``accel_min < 0 < accel_max``,
    ``jerk_max > 0``.
    """
    error = pos_desired - pos
    accel_lim = -accel_min if error > 0.0 else accel_max
    k_v = jerk_max / accel_lim
    vel_corr = vel - vel_desired
    correction = sqrt_controller(error, k_v, accel_lim, dt)
    correction += sqrt_controller_accel(error, correction, vel_corr, k_v, accel_lim) / k_v
    correction = _limit(correction, vel_min, vel_max)
    vel_target = vel_desired + correction
    if limit_total:
        vel_target = _limit(vel_target, vel_min, vel_max)
    accel_target = min(max((vel_target - vel) * k_v, accel_min), accel_max) + accel_desired
    if limit_total:
        accel_target = min(max(accel_target, accel_min), accel_max)
    return shape_accel(accel_target, accel, jerk_max, dt)


def attitude_command_model(error: float, desired_ang_vel: float, ang_vel: float, ang_accel: float,
                           max_ang_vel: float, accel_max: float, input_tc: float,
                           dt: float) -> tuple[float, float]:
    """``AC_AttitudeControl::attitude_command_model`` for one axis.

    Parameters
    ----------
    error : float
        Angle still to go, target to desired [rad] (0 for a pure rate input).
    desired_ang_vel : float
        Rate input [rad/s] (the feed-forward velocity of ``shape_pos_vel_accel``).
    ang_vel, ang_accel : float
        The target's angular velocity [rad/s] and acceleration [rad/s^2] so far.
    max_ang_vel : float
        ``ATC_RATE_*_MAX`` [rad/s]; 0: no limit.
    accel_max : float
        ``ATC_ACCEL_*_MAX`` [rad/s^2]; <= 0: 1800 deg/s^2.
    input_tc : float
        Time constant [s] (``ATC_INPUT_TC``; for rate inputs ``ACRO_RP_RATE_TC`` /
        ``PILOT_Y_RATE_TC``); <= 0: ten loops.
    dt : float
        Loop period [s].

    Returns
    -------
    (float, float)
        The new angular velocity and acceleration of the target.
    """
    if dt <= 0.0:
        return ang_vel, ang_accel
    accel_max = accel_max if accel_max > 0.0 else DEFAULT_ACCEL_MAX
    input_tc = input_tc if input_tc > 0.0 else DEFAULT_TC_LOOPS * dt
    angle_desired = wrap_pi(error)                  # shape_angle_vel_accel's wrap, from angle 0
    ang_accel = shape_pos_vel_accel(angle_desired, desired_ang_vel, 0.0, 0.0, ang_vel, ang_accel,
                                    -max_ang_vel, max_ang_vel, -accel_max, accel_max,
                                    accel_max / input_tc, dt, False)
    return ang_vel + ang_accel * dt, ang_accel


def _limit(value: float, low: float, high: float) -> float:
    """Clip to ``[low, high]`` where the limits are set (``low < 0``, ``high > 0``)."""
    if low < 0.0:
        value = max(value, low)
    if high > 0.0:
        value = min(value, high)
    return value

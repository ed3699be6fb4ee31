"""An ArduPilot-style attitude cascade: AC_AttitudeControl (angle P, sqrt shaping) + AC_PID rates.

A re-implementation of the maths of ArduCopter's ``AC_AttitudeControl``,
``AC_AttitudeControl_Multi`` and ``AC_PID`` with the Copter defaults:

* Attitude error (``thrust_heading_rotation_angles``): first the rotation that tilts the body z axis
  onto the target's (roll/pitch error, body frame), then the remaining heading rotation (yaw
  error), the yaw error capped where it would saturate the yaw rate loop (at most 45 deg).
* Angle P (``update_ang_vel_target_from_att_error``): ``sqrt_controller`` per axis with
  ``ATC_ANG_*_P`` 4.5 and half of ``ATC_ACCEL_*_MAX`` (clamped to 40..720 deg/s^2 for roll/pitch,
  10..120 deg/s^2 for yaw) as its acceleration limit: linear near zero, ``sqrt(2 a |e|)`` beyond.
* Rate limits (``ang_vel_limit``): ``ATC_RATE_R/P/Y_MAX``; roll and pitch are limited together as
  an ellipse when both are set. ArduPilot's default is 0 (disabled), and so is ours.
* Tilt priority: with the thrust-vector error above 30 deg the yaw-rate target is blended towards
  the measured yaw rate, and above 60 deg it *is* the measured yaw rate (no yaw correction).
* Rate PID (``AC_PID::update_all``): target, error and derivative low-passes (``FLTT``, ``FLTE``,
  ``FLTD``), D on the (filtered) *error*, I clamped at ``IMAX`` and frozen while the output is
  saturated unless it shrinks the integrator.

* Input shaping with rate feed-forward (``ATC_INPUT_TC`` 0.15 s, ``ATC_RATE_FF_ENAB`` 1,
  :mod:`ni_mav.control.ardupilot_input_shaping`): the attitude target walks to the set-point
  acceleration-limited, and its angular velocity is fed forward to the rate loop.

Left out: PD/slew limiters (``SMAX``, default off), throttle-mix handling. This module uses the gyro: it is a baseline, never part of the NI path.
"""

from __future__ import annotations

import numpy as np

from ni_mav.airframe import as_control_effectiveness

from ni_mav.control.angles import (
    euler_to_quaternion,
    quaternion_conjugate,
    quaternion_multiply,
    quaternion_to_rotation,
    wrap_pi,
)
from ni_mav.control.ardupilot_input_shaping import ARDUPILOT_INPUT_TC, InputShaper
from ni_mav.control.ardupilot_math import (  # noqa: F401  (re-exported)
    axis_angle_to_quaternion, inv_sqrt_controller, quaternion_to_rotation_vector, sqrt_controller)
from ni_mav.control.px4_cascade import Biquad, as_vector3, require_gyro

#: ATC_ANG_RLL_P, ATC_ANG_PIT_P, ATC_ANG_YAW_P [1/s].
ARDUPILOT_ANGLE_P = (4.5, 4.5, 4.5)
#: ATC_ACCEL_R_MAX, ATC_ACCEL_P_MAX, ATC_ACCEL_Y_MAX [centi-deg/s^2].
ARDUPILOT_ACCEL_MAX_CDSS = (110000.0, 110000.0, 27000.0)
#: ATC_RATE_R_MAX, ATC_RATE_P_MAX, ATC_RATE_Y_MAX [deg/s]; 0 = no limit (ArduPilot default).
ARDUPILOT_RATE_MAX_DPS = (0.0, 0.0, 0.0)
#: ATC_RAT_RLL/PIT/YAW_P, _I, _D, _IMAX.
ARDUPILOT_RATE_P = (0.135, 0.135, 0.18)
ARDUPILOT_RATE_I = (0.135, 0.135, 0.018)
ARDUPILOT_RATE_D = (0.0036, 0.0036, 0.0)
ARDUPILOT_RATE_IMAX = (0.5, 0.5, 0.5)
#: ATC_RAT_*_FLTT, _FLTE, _FLTD [Hz]; 0 = no filter.
ARDUPILOT_FILTER_TARGET_HZ = (20.0, 20.0, 20.0)
ARDUPILOT_FILTER_ERROR_HZ = (0.0, 0.0, 2.5)
ARDUPILOT_FILTER_DERIVATIVE_HZ = (20.0, 20.0, 20.0)
#: INS_GYRO_FILTER [Hz]: ArduCopter's 2nd-order low-pass on the gyro the rate loop reads.
ARDUPILOT_GYRO_FILTER_HZ = 20.0
#: Clamp of half the configured acceleration limit that the angle P uses [rad/s^2]
#: (AC_AttitudeControl.h).
ACCEL_RP_CONTROLLER_RANGE = (np.deg2rad(40.0), np.deg2rad(720.0))
ACCEL_Y_CONTROLLER_RANGE = (np.deg2rad(10.0), np.deg2rad(120.0))
#: AC_ATTITUDE_THRUST_ERROR_ANGLE and AC_ATTITUDE_YAW_MAX_ERROR_ANGLE [rad].
THRUST_ERROR_ANGLE = np.deg2rad(30.0)
YAW_MAX_ERROR_ANGLE = np.deg2rad(45.0)


def limit_angular_velocity(rates, max_rates) -> np.ndarray:
    """ArduPilot ``ang_vel_limit``: roll/pitch as an ellipse when both limits are set, yaw alone.

    ``max_rates`` [rad/s] entries of 0 mean "no limit" on that axis.
    """
    rates = np.asarray(rates, dtype=float).copy()
    roll_max, pitch_max, yaw_max = max_rates
    if roll_max == 0.0 or pitch_max == 0.0:
        if roll_max != 0.0:
            rates[0] = np.clip(rates[0], -roll_max, roll_max)
        if pitch_max != 0.0:
            rates[1] = np.clip(rates[1], -pitch_max, pitch_max)
    else:
        scaled = np.array([rates[0] / roll_max, rates[1] / pitch_max])
        length = np.linalg.norm(scaled)
        if length > 1.0:
            rates[0] = scaled[0] * roll_max / length
            rates[1] = scaled[1] * pitch_max / length
    if yaw_max != 0.0:
        rates[2] = np.clip(rates[2], -yaw_max, yaw_max)
    return rates


def thrust_heading_errors(q_body, q_target) -> tuple[np.ndarray, float]:
    """ArduPilot ``thrust_vector_rotation_angles``: body-frame (roll, pitch, yaw) error [rad].

    Returns
    -------
    error : numpy.ndarray, shape (3,)
        x, y: the thrust-vector (tilt) correction as a rotation vector in the body frame;
        z: the heading rotation left once the thrust vector is corrected.
    thrust_error_angle : float
        Angle between the body and target z axes [rad].
    """
    q_body = np.asarray(q_body, float) / np.linalg.norm(q_body)
    q_target = np.asarray(q_target, float) / np.linalg.norm(q_target)
    body_rotation = quaternion_to_rotation(q_body)
    z_body = body_rotation[:, 2]
    z_target = quaternion_to_rotation(q_target)[:, 2]
    cross = np.cross(z_body, z_target)
    angle = float(np.arccos(np.clip(z_body @ z_target, -1.0, 1.0)))
    length = np.linalg.norm(cross)
    if length == 0.0 or angle == 0.0:
        cross, angle = np.array([0.0, 0.0, 1.0]), 0.0
    else:
        cross = cross / length
    thrust_correction = axis_angle_to_quaternion(body_rotation.T @ cross, angle)
    error = quaternion_to_rotation_vector(thrust_correction)
    heading = quaternion_multiply(quaternion_conjugate(thrust_correction),
                                  quaternion_multiply(quaternion_conjugate(q_body), q_target))
    error[2] = quaternion_to_rotation_vector(heading)[2]
    return error, angle


class ArduPilotAngleControl:
    """AC_AttitudeControl's angle stage: attitude error -> body-rate target [rad/s].

    Parameters
    ----------
    rate_hz : float
        Update rate [Hz] (the ``dt`` of ``sqrt_controller``).
    angle_p : array_like, shape (3,)
        ``ATC_ANG_RLL_P, ATC_ANG_PIT_P, ATC_ANG_YAW_P`` [1/s].
    accel_max_cdss : array_like, shape (3,)
        ``ATC_ACCEL_R/P/Y_MAX`` [centi-deg/s^2]; 0 turns the square-root section off on that axis.
    rate_max_dps : array_like, shape (3,)
        ``ATC_RATE_R/P/Y_MAX`` [deg/s]; 0 = no limit.
    rate_yaw_p : float
        ``ATC_RAT_YAW_P``: the yaw-error cap is the error whose rate target saturates the yaw
        rate loop, ``inv_sqrt_controller(1 / rate_yaw_p, ...)``, and at most 45 deg.
    use_sqrt_controller : bool
        ``False`` gives the plain P law ``rate = P e``.
    """

    def __init__(self, rate_hz: float, angle_p=ARDUPILOT_ANGLE_P,
                 accel_max_cdss=ARDUPILOT_ACCEL_MAX_CDSS, rate_max_dps=ARDUPILOT_RATE_MAX_DPS,
                 rate_yaw_p: float = ARDUPILOT_RATE_P[2], use_sqrt_controller: bool = True) -> None:
        if not (np.isfinite(rate_hz) and rate_hz > 0):
            raise ValueError(f"rate_hz must be positive, got {rate_hz}")
        self.period = 1.0 / float(rate_hz)
        self.angle_p = as_vector3(angle_p, "angle_p")
        accel_max = np.deg2rad(as_vector3(accel_max_cdss, "accel_max_cdss") / 100.0)
        self.accel_limit = self._controller_accel_limits(accel_max)
        self.rate_max = np.deg2rad(as_vector3(rate_max_dps, "rate_max_dps"))
        self.use_sqrt_controller = bool(use_sqrt_controller)
        self.yaw_error_max = self._yaw_error_max(float(rate_yaw_p))
        self.thrust_error_angle = 0.0
        self.attitude_error = np.zeros(3)

    @staticmethod
    def _controller_accel_limits(accel_max: np.ndarray) -> np.ndarray:
        """Half the configured limit, clamped as AC_AttitudeControl does; 0 stays 0 (disabled)."""
        limits = np.array([np.clip(accel_max[0] / 2.0, *ACCEL_RP_CONTROLLER_RANGE),
                           np.clip(accel_max[1] / 2.0, *ACCEL_RP_CONTROLLER_RANGE),
                           np.clip(accel_max[2] / 2.0, *ACCEL_Y_CONTROLLER_RANGE)])
        return np.where(accel_max > 0.0, limits, 0.0)

    def _yaw_error_max(self, rate_yaw_p: float) -> float:
        if rate_yaw_p <= 0.0:
            return np.inf
        heading_accel = np.clip(self.accel_limit[2] if self.accel_limit[2] > 0 else 0.0,
                                *ACCEL_Y_CONTROLLER_RANGE)
        return min(inv_sqrt_controller(1.0 / rate_yaw_p, self.angle_p[2], heading_accel),
                   YAW_MAX_ERROR_ANGLE)

    def update(self, q, q_target, gyro) -> np.ndarray:
        """Body-rate target [rad/s] from attitude ``q``, target ``q_target`` and gyro [rad/s]."""
        error, self.thrust_error_angle = thrust_heading_errors(q, q_target)
        if self.angle_p[2] != 0.0 and abs(error[2]) > self.yaw_error_max:
            error[2] = np.clip(wrap_pi(error[2]), -self.yaw_error_max, self.yaw_error_max)
        self.attitude_error = error
        rates = np.array([self._angle_p(error[i], i) for i in range(3)])
        rates = limit_angular_velocity(rates, self.rate_max)
        return self._tilt_priority(rates, np.asarray(gyro, dtype=float))

    def _angle_p(self, error: float, axis: int) -> float:
        if self.use_sqrt_controller and self.accel_limit[axis] > 0.0:
            return sqrt_controller(error, self.angle_p[axis], self.accel_limit[axis], self.period)
        return float(self.angle_p[axis] * error)

    def _tilt_priority(self, rates: np.ndarray, gyro: np.ndarray) -> np.ndarray:
        """Hand yaw back to the measured yaw rate while the thrust vector is far off."""
        angle = self.thrust_error_angle
        if angle > 2.0 * THRUST_ERROR_ANGLE:
            rates[2] = gyro[2]
        elif angle > THRUST_ERROR_ANGLE:
            scalar = 1.0 - (angle - THRUST_ERROR_ANGLE) / THRUST_ERROR_ANGLE
            rates[2] = gyro[2] * (1.0 - scalar) + rates[2] * scalar
        return rates


class ArduPilotRateControl:
    """Three ``AC_PID`` rate controllers (roll, pitch, yaw) on normalised torque.

    Per axis and period ``dt``: ``target += aT (target_in - target)``,
    ``error += aE ((target - rate) - error)``,
    ``derivative += aD ((error - error_last)/dt - derivative)``
    with ``a = dt / (dt + 1/(2 pi f))`` (1 when ``f`` = 0); ``output = P error + I + D derivative``.
    The integrator ``I += Ki error dt`` (clamped at ``IMAX``) only runs while the previous output
    was unsaturated, or when it would shrink ``|I|`` (``AC_PID::update_i``).

    Parameters
    ----------
    rate_hz : float
        Update rate [Hz].
    gain_p, gain_i, gain_d, integrator_max : array_like, shape (3,)
        ``ATC_RAT_*_P``, ``_I``, ``_D``, ``_IMAX``.
    filter_target_hz, filter_error_hz, filter_derivative_hz : array_like, shape (3,)
        ``ATC_RAT_*_FLTT``, ``_FLTE``, ``_FLTD`` [Hz]; 0 = unfiltered.
    output_limit : array_like, shape (3,)
        Normalised torque the mixer can deliver; reaching it sets the axis' limit flag.
    gain_ff : array_like, shape (3,)
        ``ATC_RAT_*_FF``: ``+ FF target`` on the filtered target (``AC_PID::get_ff``; default 0).
    """

    def __init__(self, rate_hz: float, gain_p=ARDUPILOT_RATE_P, gain_i=ARDUPILOT_RATE_I,
                 gain_d=ARDUPILOT_RATE_D, integrator_max=ARDUPILOT_RATE_IMAX,
                 filter_target_hz=ARDUPILOT_FILTER_TARGET_HZ,
                 filter_error_hz=ARDUPILOT_FILTER_ERROR_HZ,
                 filter_derivative_hz=ARDUPILOT_FILTER_DERIVATIVE_HZ, output_limit=1.0,
                 gain_ff=0.0) -> None:
        if not (np.isfinite(rate_hz) and rate_hz > 0):
            raise ValueError(f"rate_hz must be positive, got {rate_hz}")
        self.rate_hz = float(rate_hz)
        self.period = 1.0 / self.rate_hz
        self.gain_p = as_vector3(gain_p, "gain_p")
        self.gain_i = as_vector3(gain_i, "gain_i")
        self.gain_d = as_vector3(gain_d, "gain_d")
        self.gain_ff = as_vector3(gain_ff, "gain_ff")
        self.integrator_max = as_vector3(integrator_max, "integrator_max")
        self.alpha_target = _lowpass_alpha(self.period, filter_target_hz, "filter_target_hz")
        self.alpha_error = _lowpass_alpha(self.period, filter_error_hz, "filter_error_hz")
        self.alpha_derivative = _lowpass_alpha(self.period, filter_derivative_hz,
                                               "filter_derivative_hz")
        self.output_limit = as_vector3(output_limit, "output_limit", positive=True)
        self._external_limit = np.zeros(3, dtype=bool)
        self.reset()

    def reset(self) -> None:
        """Clear integrators and filters; the next update re-initialises them (``reset_filter``)."""
        self._integrator = np.zeros(3)
        self._target = np.zeros(3)
        self._error = np.zeros(3)
        self._derivative = np.zeros(3)
        self._limited = np.zeros(3, dtype=bool)
        self._last_output = np.zeros(3)
        self._fresh = True

    def set_limit_flags(self, limited) -> None:
        """Mixer saturation flags per axis (``AP_Motors::limit``), OR-ed with this stage's clip."""
        self._external_limit = np.asarray(limited, dtype=bool).reshape(3).copy()

    def update(self, rate_target, rate) -> np.ndarray:
        """One period: body-rate target and gyro [rad/s] -> normalised torque (clipped)."""
        rate_target = np.asarray(rate_target, dtype=float)
        rate = np.asarray(rate, dtype=float)
        self._filter_inputs(rate_target, rate)
        self._update_integrator(self._limited | self._external_limit)
        raw = (self.gain_p * self._error + self._integrator + self.gain_d * self._derivative
               + self.gain_ff * self._target)
        output = np.clip(raw, -self.output_limit, self.output_limit)
        self._limited = np.abs(raw) >= self.output_limit
        self._last_output = output
        return output.copy()

    def _filter_inputs(self, rate_target: np.ndarray, rate: np.ndarray) -> None:
        if self._fresh:
            self._target = rate_target.copy()
            self._error = self._target - rate
            self._derivative = np.zeros(3)
            self._fresh = False
            return
        error_last = self._error.copy()
        self._target += self.alpha_target * (rate_target - self._target)
        self._error += self.alpha_error * ((self._target - rate) - self._error)
        derivative = (self._error - error_last) / self.period
        self._derivative += self.alpha_derivative * (derivative - self._derivative)

    def _update_integrator(self, limited: np.ndarray) -> None:
        shrinking = self._integrator * self._error < 0.0
        allowed = ~limited | shrinking
        candidate = self._integrator + self._error * self.gain_i * self.period
        candidate = np.clip(candidate, -self.integrator_max, self.integrator_max)
        self._integrator = np.where(allowed, candidate, self._integrator)
        self._integrator[self.gain_i == 0.0] = 0.0

    @property
    def integrator(self) -> np.ndarray:
        """The integral terms (normalised torque), a copy."""
        return self._integrator.copy()

    def status(self) -> dict:
        """Integrators, filtered error [rad/s], derivative [rad/s^2], output and limit flags."""
        return {"integral": self._integrator.copy(), "rate_error": self._error.copy(),
                "derivative": self._derivative.copy(), "output": self._last_output.copy(),
                "limited": self._limited.copy()}


class ArduPilotCascade:
    """ArduCopter angle + rate cascade behind the baseline interface (body torque in N m).

    Parameters
    ----------
    rate_hz : float
        Rate of both loops [Hz] (ArduCopter runs them at 400 Hz).
    torque_scale : array_like, shape (3,) or (3, 3)
        Body torque [N m] per unit normalised torque (the mixer's roll/pitch/yaw input): per-axis
        scales or :attr:`ni_mav.airframe.Airframe.control_effectiveness`.
    torque_limit : float or array_like, shape (3,), optional
        Symmetric body-torque limit [N m]; normalised limit ``min(1, torque_limit/torque_scale)``.
    angle_p, accel_max_cdss, rate_max_dps, use_sqrt_controller
        See :class:`ArduPilotAngleControl`.
    rate_p, rate_i, rate_d, integrator_max, filter_target_hz, filter_error_hz, filter_derivative_hz
        See :class:`ArduPilotRateControl`.
    input_tc, shaper
        See :class:`ni_mav.control.ardupilot_input_shaping.InputShaper` (``shaper``:
        ``"first_order"`` for ArduCopter <= 4.5, ``"command_model"`` for 4.7+).
    gyro_filter_hz : float
        ``INS_GYRO_FILTER`` [Hz]: the 2nd-order Butterworth low-pass on the gyro the rate loop
        reads (``AP_InertialSensor``); 0 for none.
    """

    uses_gyro = True

    def __init__(self, rate_hz: float, torque_scale, torque_limit=None, angle_p=ARDUPILOT_ANGLE_P,
                 accel_max_cdss=ARDUPILOT_ACCEL_MAX_CDSS, rate_max_dps=ARDUPILOT_RATE_MAX_DPS,
                 use_sqrt_controller: bool = True, rate_p=ARDUPILOT_RATE_P, rate_i=ARDUPILOT_RATE_I,
                 rate_d=ARDUPILOT_RATE_D, integrator_max=ARDUPILOT_RATE_IMAX,
                 filter_target_hz=ARDUPILOT_FILTER_TARGET_HZ,
                 filter_error_hz=ARDUPILOT_FILTER_ERROR_HZ,
                 filter_derivative_hz=ARDUPILOT_FILTER_DERIVATIVE_HZ,
                 input_tc: float = ARDUPILOT_INPUT_TC, shaper: str = "first_order",
                 gyro_filter_hz: float = ARDUPILOT_GYRO_FILTER_HZ, rate_ff=0.0) -> None:
        self.effectiveness = as_control_effectiveness(torque_scale)
        self.gyro_filter = Biquad.lowpass(gyro_filter_hz, rate_hz)
        self.input_shaping = InputShaper(rate_hz, accel_max_cdss, input_tc, shaper)
        self.torque_scale = as_vector3(np.diag(self.effectiveness), "torque_scale", positive=True)
        self.torque_limit = (None if torque_limit is None
                             else as_vector3(torque_limit, "torque_limit", positive=True))
        output_limit = (np.ones(3) if self.torque_limit is None
                        else np.minimum(1.0, self.torque_limit / self.torque_scale))
        rate_p = as_vector3(rate_p, "rate_p")
        self.angle_control = ArduPilotAngleControl(rate_hz, angle_p, accel_max_cdss, rate_max_dps,
                                                   rate_p[2], use_sqrt_controller)
        self.rate_control = ArduPilotRateControl(rate_hz, rate_p, rate_i, rate_d, integrator_max,
                                                 filter_target_hz, filter_error_hz,
                                                 filter_derivative_hz, output_limit, gain_ff=rate_ff)
        self.rate_hz = self.rate_control.rate_hz
        self._rate_target = np.zeros(3)
        self._torque = np.zeros(3)
        self._updates = 0

    @classmethod
    def from_airframe(cls, airframe, rate_hz: float, torque_limit=None,
                      **gains) -> "ArduPilotCascade":
        """Build with ``airframe.control_effectiveness``."""
        return cls(rate_hz, airframe.control_effectiveness, torque_limit=torque_limit, **gains)

    def reset(self) -> None:
        """Clear the rate integrators and filters; relax the shaped target to the body attitude."""
        self.rate_control.reset()
        self.input_shaping.reset()
        self.gyro_filter.reset()
        self._rate_target = np.zeros(3)
        self._torque = np.zeros(3)
        self._updates = 0

    def update(self, attitude, reference, gyro=None) -> np.ndarray:
        """Angle + rate cascade from ZYX Euler angles [rad] and gyro rates [rad/s] -> N m."""
        return self.update_quaternion(euler_to_quaternion(attitude), euler_to_quaternion(reference),
                                      gyro)

    def update_quaternion(self, q, q_target, gyro) -> np.ndarray:
        """Angle + rate cascade from quaternions ``[w, x, y, z]`` -> body torque [N m]."""
        gyro = require_gyro(gyro)
        return self.update_rates(self.shaped_rate_target(q, q_target, gyro), gyro)

    def shaped_rate_target(self, q, q_desired, gyro) -> np.ndarray:
        """``input_quaternion`` + ``attitude_controller_run_quat``: the body-rate target [rad/s]
        for the shaped target on the way to ``q_desired``, feed-forward included."""
        q_target, feed_forward = self.input_shaping.update(q, q_desired)
        return self.angle_control.update(q, q_target, gyro) + feed_forward

    def shaped_rate_target_from_rates(self, q, rates, gyro) -> np.ndarray:
        """``input_rate_bf_roll_pitch_yaw`` + ``attitude_controller_run_quat``: the body-rate
        target [rad/s] for body-rate inputs ``rates`` [rad/s] (the shaped rate integrated into the
        attitude target, which the angle stage tracks)."""
        q_target, feed_forward = self.input_shaping.update_rates(q, rates)
        return self.angle_control.update(q, q_target, gyro) + feed_forward

    def update_rates(self, rate_target, gyro) -> np.ndarray:
        """The rate loop alone (body-rate targets [rad/s]) -> body torque [N m]; ``gyro`` is the
        raw gyro, low-passed here at ``INS_GYRO_FILTER`` once per call."""
        gyro = self.gyro_filter.step(require_gyro(gyro))
        self._rate_target = np.asarray(rate_target, dtype=float).copy()
        self._torque = self.effectiveness @ self.rate_control.update(self._rate_target, gyro)
        self._updates += 1
        return self._torque.copy()

    def status(self) -> dict:
        """Rate target [rad/s], torque [N m], thrust error angle [rad] and the rate PIDs' state."""
        return {"rate_setpoint": self._rate_target.copy(), "torque": self._torque.copy(),
                "thrust_error_angle": self.angle_control.thrust_error_angle,
                "updates": self._updates, **self.rate_control.status()}


def _lowpass_alpha(dt: float, cutoff_hz, name: str) -> np.ndarray:
    """ArduPilot ``calc_lowpass_alpha_dt``: ``dt / (dt + 1/(2 pi f))``, 1 where ``f`` is 0."""
    cutoff_hz = as_vector3(cutoff_hz, name)
    alpha = np.ones(3)
    active = cutoff_hz > 0.0
    alpha[active] = dt / (dt + 1.0 / (2.0 * np.pi * cutoff_hz[active]))
    return alpha

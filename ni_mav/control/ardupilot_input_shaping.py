"""ArduCopter's input shaping of attitude targets (``AC_AttitudeControl::input_quaternion``).

With rate feed-forward on (``ATC_RATE_FF_ENAB`` = 1, the default) ArduCopter does not jump its
attitude target to a new set-point. Each loop, per body axis of the error between its current
target and the desired attitude:

* ``input_shaping_angle``: the angular velocity the target should move at is
  ``sqrt_controller(error, 1 / ATC_INPUT_TC, accel_max)`` (``ATC_INPUT_TC`` 0.15 s: a first-order
  approach near zero, acceleration-limited far away), and the target's angular velocity may change
  by at most ``accel_max * dt`` per loop (``input_shaping_ang_vel``);
* the target is advanced by that angular velocity (``update_attitude_target``), and the angle
  controller tracks the moving target with the velocity as a feed-forward, rotated into the body
  frame.

``accel_max`` is the full ``ATC_ACCEL_R/P/Y_MAX`` (110000, 110000, 27000 centi-deg/s^2). The
angle P stage itself (:class:`ni_mav.control.ardupilot_cascade.ArduPilotAngleControl`) runs on
the shaped target. Written here because no library implements ArduPilot's shaping; the maths is
ArduCopter's (``libraries/AC_AttitudeControl/AC_AttitudeControl.cpp``).

That is ArduCopter 4.5 and earlier (``shaper = "first_order"``). ArduCopter 4.7+ moves the same
target with the jerk-limited ``attitude_command_model`` instead (``shaper = "command_model"``,
:mod:`ni_mav.control.ardupilot_command_model`); its yaw uses ``PILOT_Y_RATE_TC`` (default 0: ten
loops) rather than ``ATC_INPUT_TC``.

Body-rate inputs (``input_rate_bf_roll_pitch_yaw``, a SET_ATTITUDE_TARGET that ignores the
attitude) shape the *rate* instead: 4.5 limits its change to ``accel_max dt`` per loop
(``input_shaping_ang_vel`` with ``ACRO_RP_RATE_TC`` 0), 4.7+ runs ``attitude_command_model`` on it
with ``ACRO_RP_RATE_TC`` / ``PILOT_Y_RATE_TC`` (0: ten loops); the target attitude integrates the
shaped rate and the angle controller tracks it with that rate as feed-forward.
"""

from __future__ import annotations

import numpy as np

from ni_mav.control.angles import (quaternion_conjugate, quaternion_multiply,
                                   quaternion_to_rotation, wrap_pi)
from ni_mav.control.ardupilot_command_model import attitude_command_model
from ni_mav.control.ardupilot_math import (quaternion_to_rotation_vector, rotate_by_body_rates,
                                           sqrt_controller)

#: ATC_INPUT_TC default [s].
ARDUPILOT_INPUT_TC = 0.15
#: The two shapers: ArduCopter <= 4.5 and >= 4.7.
SHAPERS = ("first_order", "command_model")
#: ACRO_RP_RATE_TC and PILOT_Y_RATE_TC defaults [s] (0: ``attitude_command_model`` uses ten loops).
ARDUPILOT_RATE_TC = (0.0, 0.0, 0.0)


def input_shaping_angle(error: float, input_tc: float, accel_max: float, target_ang_vel: float,
                        dt: float) -> float:
    """``AC_AttitudeControl::input_shaping_angle`` (no rate limit): the target's new angular
    velocity [rad/s] for an ``error`` [rad] still to go."""
    desired = sqrt_controller(error, 1.0 / max(input_tc, 0.01), accel_max, dt)
    if accel_max > 0.0:
        step = accel_max * dt
        return float(np.clip(desired, target_ang_vel - step, target_ang_vel + step))
    return float(desired)


class InputShaper:
    """The moving attitude target of ArduCopter's ``input_quaternion`` (module docstring).

    Parameters
    ----------
    rate_hz : float
        Loop rate [Hz].
    accel_max_cdss : array_like, shape (3,)
        ``ATC_ACCEL_R/P/Y_MAX`` [centi-deg/s^2]; 0 on an axis: no acceleration limit there
        (``command_model``: 1800 deg/s^2, as ArduCopter).
    input_tc : float
        ``ATC_INPUT_TC`` [s].
    shaper : {"first_order", "command_model"}
        ArduCopter <= 4.5's ``input_shaping_angle`` or 4.7+'s ``attitude_command_model``.
    rate_tc : array_like, shape (3,)
        ``ACRO_RP_RATE_TC`` (roll, pitch) and ``PILOT_Y_RATE_TC`` (yaw) [s], used by the
        command model for rate inputs and (yaw) for attitude inputs.
    """

    def __init__(self, rate_hz: float, accel_max_cdss, input_tc: float = ARDUPILOT_INPUT_TC,
                 shaper: str = "first_order", rate_tc=ARDUPILOT_RATE_TC) -> None:
        if shaper not in SHAPERS:
            raise ValueError(f"shaper must be one of {SHAPERS}, got {shaper!r}")
        self.period = 1.0 / float(rate_hz)
        self.accel_max = np.deg2rad(np.asarray(accel_max_cdss, dtype=float) / 100.0)
        self.input_tc = float(input_tc)
        self.shaper = shaper
        self.rate_tc = np.asarray(rate_tc, dtype=float)
        self.reset()

    def reset(self) -> None:
        """Relax: the next update starts the target at the body attitude, at rest."""
        self.target: np.ndarray | None = None
        self.ang_vel = np.zeros(3)
        self.ang_accel = np.zeros(3)

    def update(self, q_body, q_desired) -> tuple[np.ndarray, np.ndarray]:
        """Advance the target one loop towards ``q_desired``.

        Returns
        -------
        q_target : numpy.ndarray, shape (4,)
            The shaped attitude target ``[w, x, y, z]``.
        feed_forward : numpy.ndarray, shape (3,)
            The target's angular velocity rotated into the body frame [rad/s].
        """
        q_body = self._advance(q_body)
        error = quaternion_to_rotation_vector(
            quaternion_multiply(quaternion_conjugate(self.target), np.asarray(q_desired, float)))
        if self.shaper == "command_model":
            time_constants = (self.input_tc, self.input_tc, self.rate_tc[2])
            for i in range(3):
                self.ang_vel[i], self.ang_accel[i] = attitude_command_model(
                    wrap_pi(error[i]), 0.0, self.ang_vel[i], self.ang_accel[i], 0.0,
                    self.accel_max[i], time_constants[i], self.period)
        else:
            self.ang_vel = np.array([
                input_shaping_angle(wrap_pi(error[i]), self.input_tc, self.accel_max[i],
                                    self.ang_vel[i], self.period)
                for i in range(3)])
        return self.target.copy(), self._feed_forward(q_body)

    def update_rates(self, q_body, rates) -> tuple[np.ndarray, np.ndarray]:
        """Advance the target one loop on body-rate inputs [rad/s] (module docstring); returns
        the target and its angular velocity in the body frame, as :meth:`update`."""
        q_body = self._advance(q_body)
        rates = np.asarray(rates, dtype=float)
        for i in range(3):
            if self.shaper == "command_model":
                self.ang_vel[i], self.ang_accel[i] = attitude_command_model(
                    0.0, rates[i], self.ang_vel[i], self.ang_accel[i], 0.0, self.accel_max[i],
                    self.rate_tc[i], self.period)
            elif self.accel_max[i] > 0.0:
                step = self.accel_max[i] * self.period
                self.ang_vel[i] = float(np.clip(rates[i], self.ang_vel[i] - step,
                                                self.ang_vel[i] + step))
            else:
                self.ang_vel[i] = rates[i]
        return self.target.copy(), self._feed_forward(q_body)

    def _advance(self, q_body) -> np.ndarray:
        """``update_attitude_target``: the target moves on at its angular velocity."""
        q_body = np.asarray(q_body, dtype=float)
        if self.target is None:
            self.target = q_body.copy()
        self.target = rotate_by_body_rates(self.target, self.ang_vel, self.period)
        return q_body

    def _feed_forward(self, q_body) -> np.ndarray:
        target_to_body = quaternion_multiply(quaternion_conjugate(q_body), self.target)
        return quaternion_to_rotation(target_to_body) @ self.ang_vel

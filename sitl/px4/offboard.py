"""OFFBOARD set-points and the stream monitor that decides when PX4 lets a companion fly.

PX4's rules, emulated here (PX4 user guide, "Offboard Mode"; commander ``COM_OF_LOSS_T``):

* the switch to OFFBOARD is accepted as soon as a set-point younger than ``loss_timeout``
  exists (measured on real PX4 v1.13.3 and v1.15.4: no warm-up); ``warmup`` [s] can demand a
  stream of more than ``min_rate_hz`` for that long first (0 by default, as PX4);
* in OFFBOARD, no set-point for ``loss_timeout`` (``COM_OF_LOSS_T``, 1.0 s) is a lost stream,
  and the autopilot fails over (:mod:`sitl.px4.failsafe`).

"Streaming at more than ``min_rate_hz``" is checked exactly: every gap between consecutive
set-points must be shorter than ``1 / min_rate_hz``. A longer gap restarts the warm-up.

The set-point kinds mirror what the two MAVLink messages can ask for:
``SET_ACTUATOR_CONTROL_TARGET`` (normalised torques and thrust straight to the mixer) and
``SET_ATTITUDE_TARGET`` (an attitude, or body rates, plus collective thrust).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class ActuatorSetpoint:
    """``SET_ACTUATOR_CONTROL_TARGET`` group 0.

    Attributes
    ----------
    controls : numpy.ndarray, shape (4,)
        Roll, pitch, yaw torque (normalised, -1..1; see ``Airframe.torque_scale``) and
        collective thrust (0..1).
    """

    controls: np.ndarray


@dataclass(frozen=True)
class AttitudeSetpoint:
    """``SET_ATTITUDE_TARGET`` with the attitude in use.

    Attributes
    ----------
    euler : numpy.ndarray, shape (3,)
        Reference (roll, pitch, yaw) [rad], from the message's quaternion.
    thrust : float
        Normalised collective thrust, 0..1.
    """

    euler: np.ndarray
    thrust: float


@dataclass(frozen=True)
class RateSetpoint:
    """``SET_ATTITUDE_TARGET`` with the attitude ignored and body rates in use.

    Attributes
    ----------
    rates : numpy.ndarray, shape (3,)
        Body-rate reference (p, q, r) [rad/s]; ignored axes are 0.
    thrust : float
        Normalised collective thrust, 0..1.
    """

    rates: np.ndarray
    thrust: float


Setpoint = ActuatorSetpoint | AttitudeSetpoint | RateSetpoint


class OffboardStream:
    """Watches the arrival times of OFFBOARD set-points.

    Parameters
    ----------
    min_rate_hz : float
        The stream counts as alive only while consecutive set-points are closer than
        ``1 / min_rate_hz`` [s] (PX4: "more than 2 Hz").
    warmup : float
        How long [s] the stream must have been alive before OFFBOARD is accepted.
    loss_timeout : float
        ``COM_OF_LOSS_T`` [s]: silence this long in OFFBOARD is a lost stream.
    """

    def __init__(self, min_rate_hz: float, warmup: float, loss_timeout: float) -> None:
        if min_rate_hz <= 0 or warmup < 0 or loss_timeout < 0:
            raise ValueError("min_rate_hz must be > 0, warmup and loss_timeout >= 0")
        self.max_gap = 1.0 / float(min_rate_hz)
        self.warmup = float(warmup)
        self.loss_timeout = float(loss_timeout)
        self.clear()

    def clear(self) -> None:
        """Forget every set-point seen (after a reboot)."""
        self._first: float | None = None
        self._last: float | None = None
        self.count = 0

    def record(self, now: float) -> None:
        """A set-point arrived at ``now`` [s]."""
        if self._last is None or now - self._last >= self.max_gap:
            self._first = now
        self._last = now
        self.count += 1

    def silence(self, now: float) -> float:
        """Time [s] since the last set-point (``inf`` if none ever came)."""
        return float("inf") if self._last is None else now - self._last

    def is_warm(self, now: float) -> bool:
        """True if OFFBOARD may be entered at ``now``: a set-point younger than ``loss_timeout``,
        and (with a ``warmup``) a stream alive for at least that long."""
        if self._first is None or self.silence(now) >= self.loss_timeout:
            return False
        if self.warmup == 0.0:
            return True
        return self.silence(now) < self.max_gap and now - self._first >= self.warmup

    def is_lost(self, now: float) -> bool:
        """True if the stream has been silent for ``loss_timeout`` or longer."""
        return self.silence(now) >= self.loss_timeout

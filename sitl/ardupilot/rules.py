"""ArduCopter's rules for ``SET_ATTITUDE_TARGET``, as pure functions (no state, no clock).

Emulated from ArduCopter's ``GCS_MAVLINK_Copter::handle_message_set_attitude_target``
(``ArduCopter/GCS_MAVLink_Copter.cpp``) and ``ModeGuided::set_angle`` (``mode_guided.cpp``):

1. Only in a guided mode (GUIDED, GUIDED_NOGPS): otherwise the message is silently ignored.
2. The throttle may not be ignored: ``type_mask`` bit 64 set makes the message ill-formed.
3. Unless the attitude is ignored (bit 128), ``q`` must be unit length:
   ``| |q|^2 - 1 | < 1e-3`` (``Quaternion::is_unit_length``); otherwise ill-formed.
4. Body rates: all three (bits 1, 2, 4 clear) or none (all set); a partial mask is ill-formed.
5. ``thrust``: with ``GUID_OPTIONS`` bit 3 (``SetAttitudeTarget_ThrustAsThrust``, value 8) it is
   a normalised thrust, clipped to [-1, 1]; otherwise a climb rate: clipped to [0, 1], 0.5 is
   0 m/s, above 0.5 it climbs at up to ``WPNAV_SPEED_UP`` (``(t - 0.5) * 2 * v_up``), below it
   descends at up to ``WPNAV_SPEED_DN`` (``(0.5 - t) * 2 * v_dn``).

An ill-formed message is not just dropped: ArduCopter calls ``mode_guided.init(true)``, which
puts GUIDED into its velocity controller with zero velocity (the vehicle stops and holds); in
GUIDED_NOGPS, whose ``run()`` always runs the angle controller, that leaves the last accepted
target in force until ``GUID_TIMEOUT``. The autopilot (:mod:`sitl.ardupilot.autopilot`) applies this.

SITL choice beyond ArduPilot: non-finite rates or thrust are ill-formed too (ArduPilot's
``constrain_float`` would turn a NaN thrust into the middle of its range and pass NaN rates on).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from enum import Enum

import numpy as np

#: SET_ATTITUDE_TARGET type_mask bits (ATTITUDE_TARGET_TYPEMASK_*).
IGNORE_ROLL_RATE = 1
IGNORE_PITCH_RATE = 2
IGNORE_YAW_RATE = 4
IGNORE_THRUST = 64
IGNORE_ATTITUDE = 128
RATE_BITS = (IGNORE_ROLL_RATE, IGNORE_PITCH_RATE, IGNORE_YAW_RATE)
#: GUID_OPTIONS bit: SET_ATTITUDE_TARGET's thrust is thrust, not a climb rate.
THRUST_AS_THRUST = 8
#: Tolerance of ``Quaternion::is_unit_length`` on the squared norm.
UNIT_LENGTH_TOLERANCE = 1e-3


class Rejection(Enum):
    """Why a SET_ATTITUDE_TARGET was ill-formed (ArduCopter "stops" on each)."""

    THROTTLE_IGNORED = "throttle ignored (type_mask bit 64)"
    NOT_UNIT_QUATERNION = "quaternion not unit length"
    PARTIAL_RATES = "some but not all body rates ignored"
    NON_FINITE = "non-finite rate or thrust"


@dataclass(frozen=True)
class AngleTarget:
    """What an accepted SET_ATTITUDE_TARGET asks for (``guided_angle_state``).

    Attributes
    ----------
    quaternion : numpy.ndarray or None
        Desired attitude ``[w, x, y, z]``; None when the attitude is ignored (rates only).
    rates : numpy.ndarray, shape (3,)
        Body rates [rad/s]: a feed-forward with the attitude, the command without it
        (zeros when all three are ignored).
    use_thrust : bool
        True: :attr:`thrust` is the collective; False: :attr:`climb_rate` is the demand.
    thrust : float
        Normalised thrust in [-1, 1] (0 when ``use_thrust`` is False).
    climb_rate : float
        Climb-rate demand [m/s], positive up (0 when ``use_thrust`` is True).
    """

    quaternion: np.ndarray | None
    rates: np.ndarray
    use_thrust: bool
    thrust: float
    climb_rate: float


def is_unit_length(q) -> bool:
    """ArduPilot ``Quaternion::is_unit_length``: ``| |q|^2 - 1 | < 1e-3``."""
    return abs(float(np.dot(q, q)) - 1.0) < UNIT_LENGTH_TOLERANCE


def thrust_to_climb_rate(thrust: float, speed_up: float, speed_down: float) -> float:
    """SET_ATTITUDE_TARGET ``thrust`` (0..1) -> climb rate [m/s, up], 0.5 meaning hover.

    Parameters
    ----------
    thrust : float
        Clipped to [0, 1].
    speed_up, speed_down : float
        ``WPNAV_SPEED_UP`` / ``WPNAV_SPEED_DN`` [m/s] (positive).
    """
    thrust = min(max(float(thrust), 0.0), 1.0)
    if thrust == 0.5:
        return 0.0
    if thrust > 0.5:
        return (thrust - 0.5) * 2.0 * speed_up
    return -(0.5 - thrust) * 2.0 * speed_down


def interpret_attitude_target(type_mask: int, q, body_rates, thrust: float, guided_options: int,
                              speed_up: float, speed_down: float) -> AngleTarget | Rejection:
    """Apply ArduCopter's rules 2-5 (the caller checks the mode, rule 1).

    Parameters
    ----------
    type_mask : int
        ``SET_ATTITUDE_TARGET.type_mask``.
    q : array_like, shape (4,)
        ``[w, x, y, z]``.
    body_rates : array_like, shape (3,)
        Roll, pitch, yaw rates [rad/s].
    thrust : float
        The message's ``thrust`` field.
    guided_options : int
        ``GUID_OPTIONS``.
    speed_up, speed_down : float
        ``WPNAV_SPEED_UP`` / ``_DN`` [m/s].

    Returns
    -------
    AngleTarget or Rejection
    """
    if type_mask & IGNORE_THRUST:
        return Rejection.THROTTLE_IGNORED
    quaternion = None
    if not type_mask & IGNORE_ATTITUDE:
        quaternion = np.asarray(q, dtype=float)
        if quaternion.shape != (4,) or not np.all(np.isfinite(quaternion)) \
                or not is_unit_length(quaternion):
            return Rejection.NOT_UNIT_QUATERNION
    ignored = [bool(type_mask & bit) for bit in RATE_BITS]
    if any(ignored) and not all(ignored):
        return Rejection.PARTIAL_RATES
    rates = np.zeros(3) if all(ignored) else np.asarray(body_rates, dtype=float).reshape(3)
    if not (np.all(np.isfinite(rates)) and math.isfinite(thrust)):
        return Rejection.NON_FINITE
    if guided_options & THRUST_AS_THRUST:
        return AngleTarget(quaternion, rates, True, min(max(float(thrust), -1.0), 1.0), 0.0)
    return AngleTarget(quaternion, rates, False, 0.0,
                       thrust_to_climb_rate(thrust, speed_up, speed_down))

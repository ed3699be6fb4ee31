"""``SET_ATTITUDE_TARGET`` as ArduCopter accepts it: a pure encoder and validator.

ArduCopter (``GCS_MAVLINK_Copter::handle_message_set_attitude_target``) treats a message as
ill-formed - and, in GUIDED, stops the vehicle - when

1. the throttle is ignored (``type_mask`` bit 64);
2. the attitude is used (bit 128 clear) and ``q`` is not unit length, ``| |q|^2 - 1 | >= 1e-3``
   (``Quaternion::is_unit_length``);
3. some but not all body rates are ignored (bits 1, 2, 4: all three or none).

:func:`attitude_target_fields` builds the fields so none of these can happen: the rates are given
as all three or none, bit 64 is never set, and a used quaternion is normalised (a zero or
non-finite one is refused). :func:`attitude_target_problems` checks any message against the rules
(the service's last guard; the tests use it on the wire).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

IGNORE_ROLL_RATE = 1
IGNORE_PITCH_RATE = 2
IGNORE_YAW_RATE = 4
IGNORE_BODY_RATES = IGNORE_ROLL_RATE | IGNORE_PITCH_RATE | IGNORE_YAW_RATE  # 7
IGNORE_THRUST = 64
IGNORE_ATTITUDE = 128
#: ``Quaternion::is_unit_length`` tolerance on the squared norm.
UNIT_TOLERANCE = 1e-3
IDENTITY = (1.0, 0.0, 0.0, 0.0)


@dataclass(frozen=True)
class AttitudeTargetFields:
    """The fields of one ArduPilot-valid SET_ATTITUDE_TARGET.

    Attributes
    ----------
    type_mask : int
        7 (attitude, no rates), 0 (attitude + rate feed-forward) or 128 (rates only).
    q : tuple of 4 float
        ``[w, x, y, z]``, unit length (identity when the attitude is ignored).
    rates : tuple of 3 float
        Body rates [rad/s] (zeros when ignored).
    thrust : float
        0..1 (climb rate or thrust, per ``GUID_OPTIONS``).
    """

    type_mask: int
    q: tuple[float, float, float, float]
    rates: tuple[float, float, float]
    thrust: float


def is_unit_length(q) -> bool:
    """``| |q|^2 - 1 | < 1e-3``, as ArduPilot tests it."""
    q = np.asarray(q, dtype=float)
    return q.shape == (4,) and bool(np.all(np.isfinite(q))) and abs(float(q @ q) - 1.0) < UNIT_TOLERANCE


def attitude_target_fields(quaternion=None, rates=None, thrust: float = 0.5) -> AttitudeTargetFields:
    """Fields for an attitude and/or body rates, never violating ArduCopter's rules.

    Parameters
    ----------
    quaternion : array_like of 4, optional
        Desired attitude ``[w, x, y, z]`` (normalised here); None ignores the attitude.
    rates : array_like of 3, optional
        Body rates [rad/s], all three; None ignores them (all three).
    thrust : float
        Clipped to [0, 1]; the throttle is never ignored.

    Raises
    ------
    ValueError
        Neither attitude nor rates given (ArduPilot would fly nothing useful), a zero or non-finite
        quaternion, rates that are not three finite numbers, or a non-finite thrust.
    """
    if quaternion is None and rates is None:
        raise ValueError("a SET_ATTITUDE_TARGET needs an attitude, body rates or both")
    if not math.isfinite(thrust):
        raise ValueError(f"non-finite thrust {thrust}")
    mask = 0
    q = np.asarray(IDENTITY)
    if quaternion is None:
        mask |= IGNORE_ATTITUDE
    else:
        q = np.asarray(quaternion, dtype=float).reshape(4)
        norm = float(np.linalg.norm(q))
        if not (math.isfinite(norm) and norm > 1e-6):
            raise ValueError(f"quaternion {list(q)} cannot be normalised")
        q = q / norm
    omega = np.zeros(3)
    if rates is None:
        mask |= IGNORE_BODY_RATES
    else:
        omega = np.asarray(rates, dtype=float).reshape(3)
        if not np.all(np.isfinite(omega)):
            raise ValueError(f"non-finite body rates {list(omega)}")
    return AttitudeTargetFields(mask, tuple(float(v) for v in q), tuple(float(v) for v in omega),
                                float(min(max(thrust, 0.0), 1.0)))


def attitude_target_problems(type_mask: int, q, rates, thrust: float) -> list[str]:
    """Why ArduCopter would reject (or the service must not send) these fields; empty if none."""
    problems = []
    if type_mask & IGNORE_THRUST:
        problems.append("throttle ignored (type_mask bit 64)")
    ignored = [bool(type_mask & bit) for bit in (IGNORE_ROLL_RATE, IGNORE_PITCH_RATE, IGNORE_YAW_RATE)]
    if any(ignored) and not all(ignored):
        problems.append(f"partial body-rate mask (type_mask {type_mask}: all three rates or none)")
    if not type_mask & IGNORE_ATTITUDE and not is_unit_length(q):
        problems.append("quaternion not unit length within 1e-3")
    if not all(ignored) and not np.all(np.isfinite(np.asarray(rates, dtype=float))):
        problems.append("non-finite body rates")
    if not math.isfinite(thrust) or not 0.0 <= thrust <= 1.0:
        problems.append(f"thrust {thrust} outside 0..1")
    return problems


def message_problems(message) -> list[str]:
    """:func:`attitude_target_problems` of a pymavlink SET_ATTITUDE_TARGET message."""
    rates = (message.body_roll_rate, message.body_pitch_rate, message.body_yaw_rate)
    return attitude_target_problems(int(message.type_mask), list(message.q), rates, float(message.thrust))

"""Output encoders: the NI torque (or a safe set-point) as the MAVLink message of ``[output] mode``.

* ``actuator`` - ``SET_ACTUATOR_CONTROL_TARGET`` group 0: ``controls[0..2]`` = body torque in
  the autopilot's normalised units (:attr:`ni_mav.airframe.Airframe.control_effectiveness`, from
  the airframe's ``mixer``) clipped to [-1, 1], ``controls[3]`` = thrust in
  [0, 1], ``controls[4..7]`` = 0. The NI law closes the whole attitude loop.
* ``rates``    - ``SET_ATTITUDE_TARGET`` body rates (``type_mask`` 128, attitude ignored):
  ``(normalised torque) / rate_loop_p`` clipped to +-``max_rate``. The autopilot's rate loop
  turns them back into torque *with its own gyro*: the NI law stays velocity-free, but the
  vehicle's loop as a whole is not.
* ``attitude`` - ``SET_ATTITUDE_TARGET`` with the reference quaternion and thrust (``type_mask`` 7,
  rates ignored): the autopilot's own attitude controller flies; the NI law is not in the loop.

On ArduPilot (:meth:`OutputEncoder.use_autopilot_rules`) the safe thrust is the semantics' hold
value, the rate-loop P is ``ATC_RAT_*_P`` and every SET_ATTITUDE_TARGET is checked against
ArduCopter's rules (:mod:`ni_mav.service.ardupilot.target`) before it is sent.

The encoder is the last guard before the wire: a set-point with any non-finite value is never
packed. It is replaced by the mode's safe set-point (counted in ``substituted``), and if even that
is not finite (an unknown yaw), by a constant one (zero rates, hover thrust).
"""

from __future__ import annotations

import math
from typing import Callable

import numpy as np

from ni_mav.airframe import as_control_effectiveness
from ni_mav.control.angles import euler_to_quaternion

ACTUATOR_GROUP = 0
#: SET_ATTITUDE_TARGET type_mask bits (MAVLink ATTITUDE_TARGET_TYPEMASK).
IGNORE_BODY_RATES = 1 | 2 | 4
IGNORE_ATTITUDE = 128
IDENTITY_QUATERNION = (1.0, 0.0, 0.0, 0.0)


def normalised_torque(torque, effectiveness) -> np.ndarray:
    """Body torque [N m] -> the autopilot's normalised torque, ``C^-1 tau`` (unclipped).

    ``effectiveness`` is :attr:`ni_mav.airframe.Airframe.control_effectiveness` (3x3) or its
    diagonal (3,).
    """
    return np.linalg.solve(as_control_effectiveness(effectiveness), np.asarray(torque, dtype=float))


def actuator_controls(torque, thrust: float, effectiveness) -> np.ndarray:
    """``controls[0..7]`` of SET_ACTUATOR_CONTROL_TARGET from body torque [N m] and thrust [0..1]."""
    return controls_from_normalised(normalised_torque(torque, effectiveness), thrust)


def controls_from_normalised(normalised, thrust: float) -> np.ndarray:
    """``controls[0..7]`` from normalised torque (clipped to [-1, 1]) and thrust [0..1]."""
    x, y, z = (min(max(float(u), -1.0), 1.0) for u in normalised)   # floats: per-sample path
    return np.array([x, y, z, min(max(float(thrust), 0.0), 1.0), 0.0, 0.0, 0.0, 0.0])


def body_rates(torque, effectiveness, rate_p, max_rate) -> np.ndarray:
    """Body-rate set-points [rad/s]: ``(C^-1 torque) / rate_p`` clipped to ``max_rate``.

    ``rate_p`` is the autopilot's rate-loop P gain [normalised torque per rad/s]; a rate loop
    ``u = P (rate_sp - rate)`` then starts out with the normalised torque the NI law asked for.
    """
    return rates_from_normalised(normalised_torque(torque, effectiveness), rate_p, max_rate)


def rates_from_normalised(normalised, rate_p, max_rate) -> np.ndarray:
    """Body-rate set-points [rad/s] from normalised torque: ``normalised / rate_p``, clipped.

    The torque is clipped first (to ``max_rate * rate_p``, the same result for ``rate_p > 0``),
    so that no finite input overflows on the way (found by tests/unit/test_outputs_properties.py).
    """
    rate_p = np.asarray(rate_p, dtype=float)
    ceiling = np.asarray(max_rate, dtype=float) * rate_p
    return np.clip(np.asarray(normalised, dtype=float), -ceiling, ceiling) / rate_p


def all_finite(*values) -> bool:
    """True when every number in every value is finite (a loop over floats: this runs on every
    sample, and numpy's reductions cost more than the few numbers here)."""
    for value in values:
        numbers = np.asarray(value, dtype=float).ravel().tolist()
        if not all(math.isfinite(x) for x in numbers):
            return False
    return True


class OutputEncoder:
    """Builds the messages of one output mode, addressed to the autopilot.

    Parameters
    ----------
    mode : {"actuator", "rates", "attitude"}
    airframe : ni_mav.airframe.Airframe
    output : ni_mav.config.OutputConfig
        ``rate_loop_p`` and ``max_rate`` (rates mode).
    mav : pymavlink MAVLink
        Only its ``*_encode`` constructors are used.
    target_system, target_component : int
        The autopilot.
    clock : callable
        Seconds since service start, for ``time_usec`` / ``time_boot_ms``.
    """

    def __init__(self, mode: str, airframe, output, mav, target_system: int,
                 target_component: int, clock: Callable[[], float]) -> None:
        if mode not in ("actuator", "rates", "attitude"):
            raise ValueError(f"unknown output mode {mode!r}")
        self.mode = mode
        self.use_airframe(airframe)
        self.rate_p = np.asarray(output.rate_loop_p, dtype=float)
        self.max_rate = np.asarray(output.max_rate, dtype=float)
        self.mav = mav
        self.target = (target_system, target_component)
        self.clock = clock
        self.substituted = 0
        self.check: Callable | None = None

    def use_airframe(self, airframe) -> None:
        """Encode for the airframe as the vehicle flies it (its mixer's units, its hover).

        Torque is normalised with the airframe's cached inverse effectiveness
        (:meth:`ni_mav.airframe.Airframe.normalise_torque`): no matrix is solved per tick.
        """
        self._normalise = airframe.normalise_torque
        self.hover = float(airframe.hover_throttle)

    def use_autopilot_rules(self, hover: float, rate_p, check: Callable | None = None) -> None:
        """Adapt to the autopilot (ArduPilot): safe thrust field, rate-loop P, a message check.

        Parameters
        ----------
        hover : float
            ``thrust`` of the safe set-points (0.5 under ArduPilot's climb-rate semantics).
        rate_p : array_like of 3
            The autopilot's rate-loop P [normalised torque per rad/s].
        check : callable, optional
            ``check(message) -> list of problems``; a SET_ATTITUDE_TARGET with any is not sent
            (the mode's safe set-point replaces it, counted in ``substituted``).
        """
        self.hover = float(hover)
        self.rate_p = np.asarray(rate_p, dtype=float)
        self.check = check

    # -------------------------------------------------------------- set-points
    def command(self, torque, thrust: float, reference, yaw: float):
        """The NI output while ACTIVE (non-finite -> the safe set-point at ``yaw``, counted).

        Inputs are checked before clipping: an infinite torque is a fault to replace, not a
        full-scale command to clip to.
        """
        needed = (torque, thrust, reference) if self.mode == "attitude" else (torque, thrust)
        if not all_finite(*needed):
            self.substituted += 1
            return self.safe(yaw)
        if self.mode == "actuator":
            controls = controls_from_normalised(self._normalise(torque), thrust)
            message = self._actuator(controls)
        elif self.mode == "rates":
            rates = rates_from_normalised(self._normalise(torque), self.rate_p, self.max_rate)
            message = self._attitude_target(IDENTITY_QUATERNION, rates, thrust, IGNORE_ATTITUDE)
        else:
            message = self._attitude_target(euler_to_quaternion(reference), (0.0, 0.0, 0.0), thrust,
                                            IGNORE_BODY_RATES)
        if message is None:
            self.substituted += 1
            return self.safe(yaw)
        return message

    def safe(self, yaw: float):
        """The mode's safe set-point: zero torque / zero rates / level at ``yaw``; hover thrust."""
        if self.mode == "actuator":
            return self._actuator(controls_from_normalised((0.0, 0.0, 0.0), self.hover))
        if self.mode == "rates":
            return self._attitude_target(IDENTITY_QUATERNION, (0.0, 0.0, 0.0), self.hover,
                                         IGNORE_ATTITUDE)
        return self.level(yaw)

    def level(self, yaw: float, thrust: float | None = None):
        """SET_ATTITUDE_TARGET level at ``yaw`` [rad] (any output mode; the "level" hand-back)."""
        thrust = self.hover if thrust is None else thrust
        quaternion = euler_to_quaternion((0.0, 0.0, yaw)) if all_finite(yaw) else [math.nan] * 4
        message = self._attitude_target(quaternion, (0.0, 0.0, 0.0), thrust, IGNORE_BODY_RATES)
        return message if message is not None else self.last_resort()

    def last_resort(self):
        """A constant finite set-point: zero body rates (attitude ignored), hover thrust."""
        return self._attitude_target(IDENTITY_QUATERNION, (0.0, 0.0, 0.0), self.hover, IGNORE_ATTITUDE)

    # -------------------------------------------------------------- packing
    def _actuator(self, controls):
        if not all_finite(controls):
            return None
        time_usec = int(self.clock() * 1e6)
        return self.mav.set_actuator_control_target_encode(
            time_usec, ACTUATOR_GROUP, self.target[0], self.target[1], [float(c) for c in controls])

    def _attitude_target(self, quaternion, rates, thrust, type_mask: int):
        if not all_finite(quaternion, rates, thrust):
            return None
        q = np.asarray(quaternion, dtype=float)
        q = q / np.linalg.norm(q)
        time_boot_ms = int(self.clock() * 1000.0) % (1 << 32)
        message = self.mav.set_attitude_target_encode(
            time_boot_ms, self.target[0], self.target[1], type_mask, [float(v) for v in q],
            float(rates[0]), float(rates[1]), float(rates[2]), float(np.clip(thrust, 0.0, 1.0)))
        if self.check is not None and self.check(message):
            return None
        return message

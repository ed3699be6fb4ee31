"""ArduPilot's two meanings of ``SET_ATTITUDE_TARGET.thrust``, and the service's thrust for each.

``GUID_OPTIONS`` bit 3 (value 8, ``SetAttitudeTarget_ThrustAsThrust``) decides:

* **climb rate** (bit clear, ArduCopter's default): ``thrust`` in 0..1 is a climb-rate demand,
  0.5 = hold altitude, 1 = climb at ``WPNAV_SPEED_UP`` (250 cm/s), 0 = descend at
  ``WPNAV_SPEED_DN`` (150 cm/s), linear in between (``mode_guided.cpp``); the autopilot's own
  altitude controller (``AC_PosControl`` U axis) flies it. The service's ``[thrust] mode`` maps to:

  - ``hover``    -> 0.5 (hold altitude);
  - ``fixed``    -> the configured value, sent as is (so 0.5 holds, 0.6 climbs at 0.5 m/s);
  - ``altitude`` -> a velocity-free climb-rate demand from the altitude error only,
    ``w_d = clip(k_h (h_ref - h), -w_max_dn, w_max_up)`` with ``h = -z`` from LOCAL_POSITION_NED,
    ``k_h = [thrust] ardupilot_climb_gain`` [1/s] and the limits ``min(WPNAV_SPEED_*,
    [thrust] ardupilot_max_climb_rate)``, mapped back to 0..1 with ArduPilot's map
    (:func:`climb_rate_to_thrust`). ArduPilot integrates ``w_d`` into its altitude target and
    holds it, so the outer loop is ``h' ~= k_h (h_ref - h)``: one real pole at ``-k_h``. (The
    autopilot's altitude loop uses its own climb-rate estimate; the service uses none.)

* **thrust** (bit set): normalised collective, as for PX4, but *not* tilt-compensated by the
  service: ArduPilot's angle boost (``ATC_ANGLE_BOOST``, ``1/cos(tilt)``) already divides by the
  tilt, and doing it twice would climb in every bank. The PX4 thrust sources are fed a level
  attitude (:class:`LevelAttitudeThrust`), which removes exactly their tilt factor.

If ``GUID_OPTIONS`` cannot be read the service assumes 0 (climb rate) and warns: 0.5 is the safe
value under that reading, while a hover thrust of ~0.2 read as a climb rate is a 0.9 m/s descent.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from enum import Enum

#: GUID_OPTIONS bit: SET_ATTITUDE_TARGET thrust is thrust, not a climb rate.
THRUST_AS_THRUST = 8
#: The climb-rate semantic's "hold altitude".
HOLD_ALTITUDE = 0.5
#: ArduCopter's WPNAV_SPEED_UP / WPNAV_SPEED_DN defaults [m/s] (parameters are in cm/s).
DEFAULT_SPEED_UP = 2.5
DEFAULT_SPEED_DOWN = 1.5
#: Defaults of ``[thrust] ardupilot_climb_gain`` [1/s] and ``ardupilot_max_climb_rate`` [m/s].
DEFAULT_CLIMB_GAIN = 1.0
DEFAULT_MAX_CLIMB_RATE = 1.0


class ThrustSemantics(Enum):
    """What ArduPilot makes of ``SET_ATTITUDE_TARGET.thrust``."""

    CLIMB_RATE = "climb rate (GUID_OPTIONS bit 3 clear; 0.5 = hold altitude)"
    THRUST = "normalised thrust (GUID_OPTIONS bit 3 set; angle boost by ArduPilot)"


@dataclass(frozen=True)
class ClimbRateLimits:
    """``WPNAV_SPEED_UP`` / ``WPNAV_SPEED_DN`` [m/s], both > 0."""

    speed_up: float = DEFAULT_SPEED_UP
    speed_down: float = DEFAULT_SPEED_DOWN

    @classmethod
    def from_speeds(cls, speed_up: float | None, speed_down: float | None) -> "ClimbRateLimits":
        """From speeds in m/s (None or non-positive -> ArduCopter's default)."""
        def checked(value, default):
            return float(value) if value is not None and math.isfinite(value) and value > 0 \
                else default
        return cls(checked(speed_up, DEFAULT_SPEED_UP), checked(speed_down, DEFAULT_SPEED_DOWN))

    @classmethod
    def from_params_cm(cls, speed_up_cm: float | None, speed_down_cm: float | None) -> "ClimbRateLimits":
        """From the parameters in cm/s (None or non-positive -> ArduCopter's default)."""
        return cls.from_speeds(*(None if v is None else float(v) / 100.0
                                 for v in (speed_up_cm, speed_down_cm)))


def semantics_from_guid_options(value: float | None) -> ThrustSemantics:
    """The thrust semantics of a ``GUID_OPTIONS`` value (None, unread -> climb rate)."""
    if value is None or not math.isfinite(value):
        return ThrustSemantics.CLIMB_RATE
    return ThrustSemantics.THRUST if int(round(value)) & THRUST_AS_THRUST else ThrustSemantics.CLIMB_RATE


def climb_rate_to_thrust(climb_rate: float, limits: ClimbRateLimits) -> float:
    """Climb rate [m/s, up] -> ``thrust`` 0..1: the inverse of ArduCopter's map (clipped)."""
    if climb_rate >= 0.0:
        thrust = HOLD_ALTITUDE + climb_rate / (2.0 * limits.speed_up)
    else:
        thrust = HOLD_ALTITUDE + climb_rate / (2.0 * limits.speed_down)
    return min(max(thrust, 0.0), 1.0)


def thrust_to_climb_rate(thrust: float, limits: ClimbRateLimits) -> float:
    """``thrust`` 0..1 -> climb rate [m/s, up], as ArduCopter reads it (for tests and logs)."""
    thrust = min(max(float(thrust), 0.0), 1.0)
    if thrust >= HOLD_ALTITUDE:
        return (thrust - HOLD_ALTITUDE) * 2.0 * limits.speed_up
    return (thrust - HOLD_ALTITUDE) * 2.0 * limits.speed_down


def altitude_climb_rate(height_error: float, gain: float, limits: ClimbRateLimits,
                        max_rate: float = DEFAULT_MAX_CLIMB_RATE) -> float:
    """Velocity-free climb-rate demand [m/s, up] from ``h - h_ref`` [m] alone.

    ``w_d = -gain * (h - h_ref)``, clipped to ``[-min(v_dn, max_rate), min(v_up, max_rate)]``.
    """
    demand = -float(gain) * float(height_error)
    return min(max(demand, -min(limits.speed_down, max_rate)), min(limits.speed_up, max_rate))


class ConstantThrustField:
    """A constant ``thrust`` field (hover -> 0.5, fixed -> its value, under climb-rate semantics)."""

    def __init__(self, value: float) -> None:
        self.thrust = float(value)

    def engage(self, position_z: float | None) -> None:
        """Nothing to remember."""

    def value(self, attitude, position_z: float | None) -> float:
        """The constant."""
        return self.thrust


class ClimbRateAltitudeHold:
    """``[thrust] mode = "altitude"`` under climb-rate semantics (module docstring).

    Parameters
    ----------
    gain : float
        ``k_h`` [1/s], > 0.
    limits : ClimbRateLimits
    max_rate : float
        Largest demanded climb or descent rate [m/s].
    """

    def __init__(self, gain: float, limits: ClimbRateLimits,
                 max_rate: float = DEFAULT_MAX_CLIMB_RATE) -> None:
        if not gain > 0.0:
            raise ValueError(f"climb gain must be > 0, got {gain}")
        self.gain = float(gain)
        self.limits = limits
        self.max_rate = float(max_rate)
        self.target: float | None = None

    def engage(self, position_z: float | None) -> None:
        """Hold the height at engagement, ``h_ref = -z``."""
        self.target = None if position_z is None or not math.isfinite(position_z) else -float(position_z)

    def value(self, attitude, position_z: float | None) -> float:
        """``thrust`` field for NED ``z`` [m] (0.5, hold, while the height is unknown)."""
        if self.target is None and position_z is not None and math.isfinite(position_z):
            self.engage(position_z)
        if self.target is None or position_z is None or not math.isfinite(position_z):
            return HOLD_ALTITUDE
        rate = altitude_climb_rate(-float(position_z) - self.target, self.gain, self.limits, self.max_rate)
        return climb_rate_to_thrust(rate, self.limits)


class LevelAttitudeThrust:
    """A PX4 thrust source without its tilt compensation (ArduPilot's angle boost does it).

    It forwards a level attitude (roll = pitch = 0, same yaw), so ``1/cos(tilt)`` is 1.
    """

    def __init__(self, inner) -> None:
        self.inner = inner

    def engage(self, position_z: float | None) -> None:
        """Forwarded."""
        self.inner.engage(position_z)

    def value(self, attitude, position_z: float | None) -> float:
        """The inner source's thrust at a level attitude."""
        return self.inner.value((0.0, 0.0, attitude[2]), position_z)


def safe_thrust_field(semantics: ThrustSemantics, hover_throttle: float) -> float:
    """The ``thrust`` of a safe set-point: 0.5 (hold) or the hover throttle."""
    return HOLD_ALTITUDE if semantics is ThrustSemantics.CLIMB_RATE else float(hover_throttle)


def ardupilot_thrust(config, semantics: ThrustSemantics, limits: ClimbRateLimits = ClimbRateLimits(),
                     airframe=None):
    """The thrust source for ``config`` (a :class:`ni_mav.config.Config`) under ``semantics``
    (``airframe``: as the vehicle flies it; default the config's)."""
    from ni_mav.service.thrust import make_thrust

    thrust = config.thrust
    if semantics is ThrustSemantics.THRUST:
        return LevelAttitudeThrust(make_thrust(config, airframe))
    if thrust.mode == "hover":
        return ConstantThrustField(HOLD_ALTITUDE)
    if thrust.mode == "fixed":
        return ConstantThrustField(thrust.fixed)
    return ClimbRateAltitudeHold(getattr(thrust, "ardupilot_climb_gain", DEFAULT_CLIMB_GAIN), limits,
                                 getattr(thrust, "ardupilot_max_climb_rate", DEFAULT_MAX_CLIMB_RATE))

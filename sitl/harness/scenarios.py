"""Named closed-loop scenarios for the offline harness (:mod:`sitl.harness.harness`) and ``ni-mav sim``.

A :class:`Scenario` says *what is flown*: the attitude reference as a function of time, the initial
attitude, how long, which faults happen when, and optional overrides of the sensor model, the plant
and the loop rate. It says nothing about the controller or the plant kind, so the same scenario
flies the NI law, the PX4 cascade and the other baselines on any plant.

Scenarios are frozen and picklable (references are small dataclasses, not lambdas), so batches can
be spread over processes. Variants compose::

    noisy = get_scenario("roll-step").with_(sensors={"attitude_noise": math.radians(0.5)})
    slow = noisy.with_(rate_hz=100.0, plant={"inertia_scale": 2.0})

Angles are radians, times seconds, torques N m.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from typing import Callable, Mapping

import numpy as np

from sitl.vehicle.faults import FaultEvent

AXES = ("roll", "pitch", "yaw")

#: What a scenario's metrics look at: a reference ``step``, ``tracking`` of a moving reference, or
#: the ``disturbance`` rejection of a level hold.
KINDS = ("step", "tracking", "disturbance")

#: Keyword arguments of :func:`sitl.vehicle.plants.make_plant` a scenario may override.
PLANT_OVERRIDES = ("rig", "inertia_scale", "mass_scale", "motor_lag_scale")

_ZERO = (0.0, 0.0, 0.0)


# ----------------------------------------------------------------------------------- references
@dataclass(frozen=True)
class Step:
    """Hold ``initial`` until ``at``, then ``final`` (roll, pitch, yaw) [rad]."""

    at: float
    final: tuple[float, float, float]
    initial: tuple[float, float, float] = _ZERO

    def __call__(self, t: float) -> np.ndarray:
        return np.array(self.final if t >= self.at else self.initial, dtype=float)


@dataclass(frozen=True)
class Sine:
    """``offset + amplitude sin(2 pi f (t - start))`` from ``start`` on, ``offset`` before [rad]."""

    amplitude: tuple[float, float, float]
    frequency: float
    start: float = 0.0
    offset: tuple[float, float, float] = _ZERO

    def __call__(self, t: float) -> np.ndarray:
        phase = 2.0 * math.pi * self.frequency * max(0.0, t - self.start)
        return np.asarray(self.offset, dtype=float) + np.asarray(self.amplitude) * math.sin(phase)


@dataclass(frozen=True)
class Hold:
    """A constant reference [rad]."""

    attitude: tuple[float, float, float] = _ZERO

    def __call__(self, t: float) -> np.ndarray:
        return np.array(self.attitude, dtype=float)


# ------------------------------------------------------------------------------------ scenarios
@dataclass(frozen=True)
class Scenario:
    """One named closed-loop experiment.

    Attributes
    ----------
    name : str
        Registry name, e.g. ``"roll-step"``.
    description : str
        One line for ``ni-mav sim --list`` and reports.
    duration : float
        Simulated time [s].
    reference : callable
        ``t [s] -> (roll, pitch, yaw) [rad]``.
    axis : int
        The axis the metrics look at (0 roll, 1 pitch, 2 yaw).
    kind : str
        One of :data:`KINDS`: which metrics apply.
    event_time : float
        When the step or the disturbance starts [s]; metrics are timed from here.
    initial_euler : tuple of float
        Attitude the plant starts in, at rest [rad].
    faults : tuple of sitl.vehicle.faults.FaultEvent
        Fault events of the scenario (torque disturbances, stalls, gyro faults...).
    sensor_overrides : tuple of (str, object)
        Fields of :class:`sitl.vehicle.sensors.SensorConfig` replaced for this scenario (SI units).
    plant_overrides : tuple of (str, object)
        Keyword arguments of :func:`sitl.vehicle.plants.make_plant` (see :data:`PLANT_OVERRIDES`).
    rate_hz : float or None
        Controller rate for this scenario [Hz]; ``None`` keeps the service config's rate.
    torque_scale : float
        The torque the vehicle produces per unit of normalised command, relative to the
        airframe's model (1: the model is right; 1.4: 40 % more, e.g. a mixer normalisation or
        propeller the model does not know), applied before the allocation.
    """

    name: str
    description: str
    duration: float
    reference: Callable[[float], np.ndarray]
    axis: int
    kind: str = "step"
    event_time: float = 0.0
    initial_euler: tuple[float, float, float] = _ZERO
    faults: tuple[FaultEvent, ...] = ()
    sensor_overrides: tuple[tuple[str, object], ...] = field(default=())
    plant_overrides: tuple[tuple[str, object], ...] = field(default=())
    rate_hz: float | None = None
    torque_scale: float = 1.0

    def __post_init__(self) -> None:
        if self.kind not in KINDS:
            raise ValueError(f"scenario {self.name!r}: kind must be one of {KINDS}, "
                             f"got {self.kind!r}")
        if self.axis not in (0, 1, 2):
            raise ValueError(f"scenario {self.name!r}: axis must be 0, 1 or 2, got {self.axis!r}")
        if not (self.duration > self.event_time >= 0.0):
            raise ValueError(f"scenario {self.name!r}: need duration > event_time >= 0 "
                             f"(got {self.duration}, {self.event_time})")
        if not (math.isfinite(self.torque_scale) and self.torque_scale > 0):
            raise ValueError(f"scenario {self.name!r}: torque_scale must be positive, "
                             f"got {self.torque_scale}")
        if self.rate_hz is not None and not self.rate_hz > 0:
            raise ValueError(f"scenario {self.name!r}: rate_hz must be positive, "
                             f"got {self.rate_hz}")
        unknown = sorted(set(self.plant) - set(PLANT_OVERRIDES))
        if unknown:
            raise ValueError(f"scenario {self.name!r}: unknown plant override {unknown[0]!r}; "
                             f"allowed: {', '.join(PLANT_OVERRIDES)}")

    @property
    def axis_name(self) -> str:
        """``"roll"``, ``"pitch"`` or ``"yaw"``."""
        return AXES[self.axis]

    @property
    def sensors(self) -> dict:
        """Sensor-model overrides as a dict (SI units)."""
        return dict(self.sensor_overrides)

    @property
    def plant(self) -> dict:
        """Plant overrides as a dict (keyword arguments of ``make_plant``)."""
        return dict(self.plant_overrides)

    def with_(self, name: str | None = None, sensors: Mapping | None = None,
              plant: Mapping | None = None, faults=(), **changes) -> "Scenario":
        """A variant: overrides merge, faults add up, other fields are replaced.

        Parameters
        ----------
        name : str, optional
            Name of the variant; by default the base name with the changes appended,
            e.g. ``roll-step[attitude_latency=0.02]``.
        sensors : mapping, optional
            Sensor-config fields to override, merged over this scenario's (SI units).
        plant : mapping, optional
            Plant overrides, merged over this scenario's.
        faults : iterable of FaultEvent
            Events added to this scenario's.
        **changes
            Any other field (``duration``, ``rate_hz``, ``reference``, ``description``...).
        """
        sensors = dict(sensors or {})
        plant = dict(plant or {})
        faults = tuple(faults)
        merged_sensors = {**self.sensors, **sensors}
        merged_plant = {**self.plant, **plant}
        if name is None:
            name = _variant_name(self.name, {**sensors, **plant, **changes}, faults)
        return replace(self, name=name, faults=self.faults + faults,
                       sensor_overrides=tuple(sorted(merged_sensors.items())),
                       plant_overrides=tuple(sorted(merged_plant.items())), **changes)

    def apply_sensors(self, base):
        """``base`` (a :class:`sitl.vehicle.sensors.SensorConfig`) with this scenario's overrides."""
        fields = set(getattr(base, "__dataclass_fields__", {}))
        unknown = sorted(set(self.sensors) - fields)
        if unknown:
            raise ValueError(f"scenario {self.name!r}: unknown sensor override {unknown[0]!r}; "
                             f"allowed: {', '.join(sorted(fields))}")
        return replace(base, **self.sensors) if self.sensors else base


def _variant_name(base: str, changes: dict, faults: tuple) -> str:
    parts = [f"{key}={_short(value)}" for key, value in sorted(changes.items())
             if key not in ("description", "reference")]
    parts += [f"{event.kind}@{event.at:g}" for event in faults]
    return f"{base}[{','.join(parts)}]" if parts else base


def _short(value) -> str:
    return f"{value:.4g}" if isinstance(value, float) else str(value)


# ------------------------------------------------------------------------------------- registry
def _deg(*angles: float) -> tuple[float, float, float]:
    return tuple(math.radians(a) for a in angles)


STEP_AT = 0.2                 # [s] a short level hold first, so plots show the start
DISTURBANCE_AT = 0.5          # [s]


def _builtin_scenarios() -> tuple[Scenario, ...]:
    return (
        Scenario("roll-step", "20 deg roll step from level hover", 3.0,
                 Step(STEP_AT, _deg(20, 0, 0)), axis=0, event_time=STEP_AT),
        Scenario("pitch-step", "20 deg pitch step from level hover", 3.0,
                 Step(STEP_AT, _deg(0, 20, 0)), axis=1, event_time=STEP_AT),
        Scenario("yaw-step", "90 deg yaw step from level hover", 4.0,
                 Step(STEP_AT, _deg(0, 0, 90)), axis=2, event_time=STEP_AT),
        Scenario("yaw-wrap", "yaw 170 deg -> -170 deg across +-180: must turn 20 deg the short way",
                 4.0, Step(STEP_AT, _deg(0, 0, -170), initial=_deg(0, 0, 170)), axis=2,
                 event_time=STEP_AT, initial_euler=_deg(0, 0, 170)),
        Scenario("sine", "0.5 Hz, 15 deg roll sine tracking", 6.0,
                 Sine(_deg(15, 0, 0), 0.5, start=STEP_AT), axis=0, kind="tracking",
                 event_time=STEP_AT),
        Scenario("disturbance-step", "hold level; 0.2 N m roll torque step at 0.5 s", 4.0,
                 Hold(), axis=0, kind="disturbance", event_time=DISTURBANCE_AT,
                 faults=(FaultEvent(at=DISTURBANCE_AT, kind="torque_step", duration=0.0,
                                    value=(0.2, 0.0, 0.0)),)),
        Scenario("disturbance-impulse", "hold level; 1 N m roll torque for 20 ms at 0.5 s "
                 "(0.02 N m s)", 3.0, Hold(), axis=0, kind="disturbance",
                 event_time=DISTURBANCE_AT,
                 faults=(FaultEvent(at=DISTURBANCE_AT, kind="torque_impulse", duration=0.02,
                                    value=(1.0, 0.0, 0.0)),)),
    )


#: Every named scenario, by name.
SCENARIOS: dict[str, Scenario] = {s.name: s for s in _builtin_scenarios()}


class UnknownScenarioError(KeyError):
    """A scenario name that is not in :data:`SCENARIOS`; the message lists the known names."""

    def __str__(self) -> str:
        return str(self.args[0])


def get_scenario(name: str) -> Scenario:
    """The scenario called ``name``.

    Raises
    ------
    UnknownScenarioError
        A :class:`KeyError` naming the unknown scenario and listing the known ones.
    """
    try:
        return SCENARIOS[name]
    except KeyError:
        raise UnknownScenarioError(f"unknown scenario {name!r}; known scenarios: "
                                   f"{', '.join(SCENARIOS)}") from None

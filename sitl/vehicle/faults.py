"""Fault injection for the SITL: timed events, the fault state at a time, and their parsers.

Kinds (``value`` units in brackets; ``duration = 0`` means "from ``at`` on, for ever" unless noted)
--------------------------------------------------------------------------------------------------
``packet_loss``     probability 0..1 that a message is dropped, on ``link`` (or every link). A
                    burst is ``value = 1`` for the burst's ``duration``.
``latency``         extra delay [s]: without ``link``, of the attitude estimate (a slow estimator);
                    with ``link``, of the messages on that link (``"*"``: every link).
``jitter``          a further delay drawn uniformly in ``[0, value]`` [s] per message on ``link``
                    (or every link), order kept: a message never overtakes the one before it, as
                    on a serial radio or a queueing router.
``duplicate``       probability 0..1 that a message on ``link`` (or every link) arrives twice.
``reorder``         probability 0..1 that a message on ``link`` (or every link) is held back by
                    :data:`REORDER_HOLD_S`, so that the messages after it overtake it.
``unplug``          the cable pulled for ``duration`` (> 0) seconds: a pty link's device goes
                    away (the companion's reads fail) and a new one comes back under the link's
                    stable name (``pty:PATH``); a UDP link carries nothing either way meanwhile.
``attitude_stall``  no ``ATTITUDE`` messages for ``duration`` (> 0) seconds.
``reboot``          one-shot autopilot reboot at ``at`` (``duration`` > 0: the down time, else the
                    autopilot's default); delivered once by :meth:`FaultSchedule.pop_oneshots`.
``gyro_stuck``      the gyro holds its last value; ``gyro_dead``: the gyro reports zeros.
``torque_step``     body torque [N m, 3 values] for ``duration`` (or for ever).
``torque_impulse``  body torque [N m, 3 values] for a short ``duration`` (0 means 0.01 s).
``mass_scale``, ``inertia_scale``, ``motor_lag_scale``
                    model mismatch: the plant's factor [-] from ``at`` on (at 0: from the start).

The link kinds take a ``direction``: ``"down"`` (what the autopilot sends: telemetry, replies),
``"up"`` (what it receives: the companion's set-points and commands) or ``"both"`` (default).

Overlapping events combine: probabilities as independent draws (``1 - prod(1 - p)``),
latencies, jitters and torques add, scale factors multiply, and a dead gyro wins over a stuck one.

Compact strings (``ni-mav-sitl --fault``): ``KIND@AT[+DURATION][=VALUE][:LINK][/DIRECTION]``, e.g.
``reboot@5``, ``attitude_stall@3+0.5``, ``torque_step@2=0,0.2,0``, ``packet_loss@1+2=0.3:gcs``,
``latency@0=0.04:companion/up``, ``packet_loss@4+0.2=1/down`` (a 200 ms burst on every link).
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass, field, fields

import numpy as np

from ni_mav.errors import ConfigError

KINDS = ("packet_loss", "latency", "jitter", "duplicate", "reorder", "unplug", "attitude_stall",
         "reboot", "gyro_stuck", "gyro_dead", "torque_step", "torque_impulse", "mass_scale",
         "inertia_scale", "motor_lag_scale")
ONESHOT_KINDS = ("reboot",)
SCALE_KINDS = ("mass_scale", "inertia_scale", "motor_lag_scale")
TORQUE_KINDS = ("torque_step", "torque_impulse")
LINK_KINDS = ("packet_loss", "latency", "jitter", "duplicate", "reorder", "unplug")
PROBABILITY_KINDS = ("packet_loss", "duplicate", "reorder")
DIRECTIONS = ("both", "down", "up")
ALL_LINKS = "*"
#: How long ``reorder`` holds a message back [s]: longer than the 4 ms between the messages of
#: a 250 Hz stream, so that the next ones overtake it.
REORDER_HOLD_S = 0.010
DEFAULT_IMPULSE_DURATION = 0.01   #: s


@dataclass(frozen=True)
class FaultEvent:
    """One scheduled fault.

    Attributes
    ----------
    at : float
        Onset [s] of simulated time.
    kind : str
        One of :data:`KINDS`.
    duration : float
        How long it lasts [s]; 0 = for ever (see the module notes for the exceptions).
    value : float, tuple of float or None
        Kind-specific value (module notes).
    link : str or None
        Link name for the link kinds (``None``: every link; for ``latency``, the estimator).
    direction : str
        Link kinds: ``"down"``, ``"up"`` or ``"both"`` (module notes).
    """

    at: float
    kind: str
    duration: float = 0.0
    value: object = None
    link: str | None = None
    direction: str = "both"

    def __post_init__(self) -> None:
        error = _event_problem(self)
        if error:
            raise ValueError(f"fault {self.kind!r} at {self.at!r}: expected {error}")
        if self.kind in TORQUE_KINDS:
            object.__setattr__(self, "value", tuple(float(v) for v in self.value))
        elif self.value is not None:
            object.__setattr__(self, "value", float(self.value))
        if self.kind == "torque_impulse" and self.duration == 0.0:
            object.__setattr__(self, "duration", DEFAULT_IMPULSE_DURATION)

    @property
    def on_links(self) -> bool:
        """Whether the event acts on the links (not on the vehicle or its estimator)."""
        return self.kind in LINK_KINDS and (self.kind != "latency" or self.link is not None)

    def acts_on(self, link: str, direction: str) -> bool:
        """Whether this link event acts on ``link`` in ``direction`` (``"down"`` / ``"up"``)."""
        return (self.on_links and self.link in (None, ALL_LINKS, link)
                and self.direction in ("both", direction))

    @property
    def end(self) -> float:
        """End of the active interval [s] (``inf`` for ever; ``at`` for one-shots)."""
        if self.kind in ONESHOT_KINDS:
            return self.at
        return self.at + self.duration if self.duration > 0 else math.inf

    def active(self, t: float) -> bool:
        """Whether the event acts at time ``t`` [s] (interval ``[at, end)``)."""
        return self.kind not in ONESHOT_KINDS and self.at <= t < self.end


def _is_number(value) -> bool:
    return isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value)


def _is_vector3(value) -> bool:
    if not isinstance(value, (list, tuple, np.ndarray)) or len(value) != 3:
        return False
    return all(_is_number(v) or (isinstance(v, np.floating) and math.isfinite(v)) for v in value)


def _event_problem(event: FaultEvent) -> str | None:
    """What is wrong with an event (``None`` if nothing)."""
    if event.kind not in KINDS:
        return "a kind out of " + ", ".join(KINDS)
    if not (_is_number(event.at) and event.at >= 0):
        return "an onset time at >= 0 s"
    if not (_is_number(event.duration) and event.duration >= 0):
        return "a duration >= 0 s"
    if event.link is not None and event.kind not in LINK_KINDS:
        return "no link (only " + ", ".join(LINK_KINDS) + " take one)"
    if event.direction not in DIRECTIONS:
        return "a direction out of " + ", ".join(DIRECTIONS)
    if event.direction != "both" and not event.on_links:
        return "no direction (only link faults have one; latency needs a link, e.g. :*)"
    value, kind = event.value, event.kind
    if kind in PROBABILITY_KINDS and not (_is_number(value) and 0.0 <= value <= 1.0):
        return "a value in [0, 1] (the probability)"
    if kind in ("latency", "jitter") and not (_is_number(value) and value >= 0):
        return "a value >= 0 (the extra delay, s)"
    if kind in SCALE_KINDS and not (_is_number(value) and value > 0):
        return "a value > 0 (the scale factor)"
    if kind in TORQUE_KINDS and not _is_vector3(value):
        return "a value of 3 numbers (the body torque, N m)"
    if kind in ("attitude_stall", "reboot", "gyro_stuck", "gyro_dead", "unplug") \
            and value is not None:
        return "no value"
    if kind in ("attitude_stall", "unplug") and event.duration <= 0:
        return "a duration > 0 s"
    if kind == "unplug" and event.direction != "both":
        return "no direction (a pulled cable cuts both)"
    return None


@dataclass(frozen=True, eq=False)
class FaultState:
    """Everything the schedule makes true at one instant.

    Attributes
    ----------
    link_events : tuple of FaultEvent
        The link faults in force (:meth:`loss_probability` and the others read them).
    extra_latency : float
        Extra attitude-estimate delay [s].
    attitude_stalled : bool
        No ``ATTITUDE`` messages now.
    gyro_fault : str
        ``"none"``, ``"stuck"`` or ``"dead"``.
    torque_disturbance : numpy.ndarray, shape (3,)
        External body torque [N m].
    mass_scale, inertia_scale, motor_lag_scale : float
        Model-mismatch factors.
    """

    link_events: tuple = ()
    extra_latency: float = 0.0
    attitude_stalled: bool = False
    gyro_fault: str = "none"
    torque_disturbance: np.ndarray = field(default_factory=lambda: np.zeros(3))
    mass_scale: float = 1.0
    inertia_scale: float = 1.0
    motor_lag_scale: float = 1.0

    def __eq__(self, other) -> bool:
        if not isinstance(other, FaultState):
            return NotImplemented
        for f in fields(self):
            mine, theirs = getattr(self, f.name), getattr(other, f.name)
            if not (np.array_equal(mine, theirs) if isinstance(mine, np.ndarray) else mine == theirs):
                return False
        return True

    __hash__ = None

    def _link_values(self, kind: str, link: str, direction: str) -> list[float]:
        return [e.value for e in self.link_events if e.kind == kind and e.acts_on(link, direction)]

    def _probability(self, kind: str, link: str, direction: str) -> float:
        return 1.0 - math.prod(1.0 - p for p in self._link_values(kind, link, direction))

    def loss_probability(self, link: str, direction: str = "down") -> float:
        """Drop probability on ``link`` in ``direction``, faults on every link included."""
        return self._probability("packet_loss", link, direction)

    def duplicate_probability(self, link: str, direction: str = "down") -> float:
        """Probability that a message on ``link`` in ``direction`` arrives twice."""
        return self._probability("duplicate", link, direction)

    def reorder_probability(self, link: str, direction: str = "down") -> float:
        """Probability that a message on ``link`` in ``direction`` is held back."""
        return self._probability("reorder", link, direction)

    def latency_for(self, link: str, direction: str = "down") -> float:
        """Extra delay [s] of messages on ``link`` in ``direction``."""
        return sum(self._link_values("latency", link, direction))

    def unplugged(self, link: str) -> bool:
        """Whether ``link``'s cable is pulled now."""
        return any(e.kind == "unplug" and e.acts_on(link, "down") for e in self.link_events)

    def jitter_for(self, link: str, direction: str = "down") -> float:
        """Largest random extra delay [s] of messages on ``link`` in ``direction``."""
        return sum(self._link_values("jitter", link, direction))

    @property
    def model_scales(self) -> dict[str, float]:
        """``{"mass_scale": .., "inertia_scale": .., "motor_lag_scale": ..}``."""
        return {"mass_scale": self.mass_scale, "inertia_scale": self.inertia_scale,
                "motor_lag_scale": self.motor_lag_scale}


class FaultSchedule:
    """A time-ordered set of :class:`FaultEvent` (pure: the caller supplies the time).

    Parameters
    ----------
    events : iterable of FaultEvent
    """

    def __init__(self, events=()) -> None:
        self.events: tuple[FaultEvent, ...] = tuple(sorted(events, key=lambda e: e.at))
        self._timed = tuple(e for e in self.events if e.kind not in ONESHOT_KINDS)
        self._oneshots = [e for e in self.events if e.kind in ONESHOT_KINDS]
        self._popped = 0
        self._last_pop = -math.inf

    def __len__(self) -> int:
        return len(self.events)

    def __repr__(self) -> str:
        return f"FaultSchedule({list(self.events)!r})"

    def merged(self, other: "FaultSchedule") -> "FaultSchedule":
        """A schedule with the events of both (e.g. config file plus ``--fault`` options)."""
        return FaultSchedule(self.events + other.events)

    def with_events(self, events) -> "FaultSchedule":
        """A schedule with ``events`` (FaultEvent objects) added."""
        return FaultSchedule(self.events + tuple(events))

    def fresh(self) -> "FaultSchedule":
        """The same events with no one-shot delivered yet (one schedule per simulation run)."""
        return FaultSchedule(self.events)

    def state(self, t: float) -> FaultState:
        """The combined fault state at time ``t`` [s]."""
        active = [e for e in self._timed if e.at <= t < e.end]
        if not active:
            return FaultState()
        extra_latency, torque = 0.0, np.zeros(3)
        scales = {kind: 1.0 for kind in SCALE_KINDS}
        stalled, stuck, dead = False, False, False
        for event in active:
            kind = event.kind
            if kind == "latency" and not event.on_links:
                extra_latency += event.value
            elif kind == "attitude_stall":
                stalled = True
            elif kind in TORQUE_KINDS:
                torque += np.asarray(event.value)
            elif kind in SCALE_KINDS:
                scales[kind] *= event.value
            stuck |= kind == "gyro_stuck"
            dead |= kind == "gyro_dead"
        gyro = "dead" if dead else ("stuck" if stuck else "none")
        return FaultState(link_events=tuple(e for e in active if e.on_links),
                          extra_latency=extra_latency, attitude_stalled=stalled, gyro_fault=gyro,
                          torque_disturbance=torque, **scales)

    def initial_scales(self) -> dict[str, float]:
        """Model-mismatch factors in force at t = 0 (for building the plant)."""
        return self.state(0.0).model_scales

    def pop_oneshots(self, t: float) -> list[FaultEvent]:
        """One-shot events (reboots) that became due at or before ``t`` since the last call.

        Stateful: each one-shot is returned once. A time earlier than the previous call's starts
        a new run (everything is pending again), so a schedule can be reused run after run; use
        :meth:`fresh` for simulations running side by side.
        """
        if t < self._last_pop:
            self._popped = 0
        self._last_pop = t
        due = []
        while self._popped < len(self._oneshots) and self._oneshots[self._popped].at <= t:
            due.append(self._oneshots[self._popped])
            self._popped += 1
        return due

    def reset(self) -> None:
        """Forget which one-shots were delivered (to replay the schedule)."""
        self._popped = 0
        self._last_pop = -math.inf

    # ------------------------------------------------------------------ parsers
    @classmethod
    def from_tables(cls, tables, source="<config>") -> "FaultSchedule":
        """From parsed ``[[faults]]`` tables.

        Keys: ``at_s``, ``kind``, ``duration_s`` (default 0), ``value``, ``link`` (default ""),
        ``direction`` (default "both").
        """
        from ni_mav.tomlreader import Table

        if not isinstance(tables, list):
            raise ConfigError(source, "faults", tables, "an array of tables [[faults]]")
        events = []
        for index, data in enumerate(tables):
            table = Table(source, f"faults[{index}]", data)
            kind = table.choice("kind", KINDS)
            raw_value = table.raw("value", None)
            at = table.number("at_s", low=0.0, unit="s")
            duration = table.number("duration_s", 0.0, 0.0, unit="s")
            link = table.string("link", "") or None
            direction = table.choice("direction", DIRECTIONS, "both")
            if direction != "both" and kind not in LINK_KINDS:
                raise table.error("direction", direction, "no direction: only the link faults ("
                                  + ", ".join(LINK_KINDS) + ") have one")
            table.finish()
            value = list(raw_value) if isinstance(raw_value, list) else raw_value
            events.append(_make_event(table.source, table.key("value"), at, kind, duration, value,
                                      link, direction))
        return cls(events)

    @classmethod
    def from_strings(cls, texts) -> "FaultSchedule":
        """From compact strings (see :func:`parse_fault`)."""
        return cls(parse_fault(text) for text in texts)


_NUMBER = r"[0-9]*\.?[0-9]+(?:[eE]-?[0-9]+)?"
_FAULT_PATTERN = re.compile(
    rf"^(?P<kind>[a-z_]+)@(?P<at>{_NUMBER})(?:\+(?P<duration>{_NUMBER}))?"
    r"(?:=(?P<value>[^:/]+))?(?::(?P<link>[A-Za-z0-9_.*-]+))?(?:/(?P<direction>[a-z]+))?$")


def parse_fault(text: str) -> FaultEvent:
    """Parse ``KIND@AT[+DURATION][=VALUE][:LINK][/DIRECTION]`` (``ni-mav-sitl --fault``).

    Raises
    ------
    ConfigError
        With source ``--fault``, naming the string and what is allowed.
    """
    allowed = ("KIND@AT[+DURATION][=VALUE][:LINK][/DIRECTION] with KIND one of " + ", ".join(KINDS)
               + ", times in s, VALUE a number or x,y,z (e.g. torque_step@2=0,0.2,0), DIRECTION "
               + " | ".join(DIRECTIONS) + " (e.g. latency@0=0.04:*/up)")
    match = _FAULT_PATTERN.match(text.strip())
    if not match:
        raise ConfigError("--fault", "fault", text, allowed)
    try:
        at = float(match["at"])
        duration = float(match["duration"]) if match["duration"] else 0.0
        value = None
        if match["value"] is not None:
            parts = [float(v) for v in match["value"].split(",")]
            value = parts if len(parts) > 1 else parts[0]
    except ValueError:
        raise ConfigError("--fault", "fault", text, allowed) from None
    if match["kind"] in TORQUE_KINDS and isinstance(value, float):
        value = [value]
    return _make_event("--fault", "fault", at, match["kind"], duration, value, match["link"],
                       match["direction"] or "both", text)


# The name sitl.cli uses.
def parse_fault_spec(text: str) -> FaultEvent:
    """Same as :func:`parse_fault`."""
    return parse_fault(text)


def _make_event(source, key, at, kind, duration, value, link, direction="both",
                shown=None) -> FaultEvent:
    try:
        return FaultEvent(at=at, kind=kind, duration=duration, value=value, link=link,
                          direction=direction)
    except ValueError as exc:
        problem = str(exc).split(": expected ", 1)[-1]
        raise ConfigError(source, key, shown if shown is not None else value, problem) from None

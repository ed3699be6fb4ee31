"""Sample checks and failsafe decisions: small pure functions of values and times.

Nothing here reads a clock or a socket; the service passes ``now`` (monotonic seconds, the same
base as the arrival stamps of :mod:`ni_mav.link`) and acts on the answers. Together they implement
DESIGN.md section 3: "sample check (finite? fresh? in range?)" and "watchdog: stale or invalid
attitude, lost heartbeat, tilt limit --> failsafe --> hand control back".
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from enum import Enum

#: float32 rounding: ATTITUDE carries angles as float32, and float32(pi) > math.pi.
ANGLE_TOLERANCE = 1e-6
#: ATTITUDE.time_boot_ms jumping back by more than this means the autopilot rebooted [ms].
REBOOT_JUMP_MS = 1000


class Fault(Enum):
    """Why the service must not (or no longer) fly."""

    NO_ATTITUDE = "no valid ATTITUDE received yet"
    STALE_ATTITUDE = "ATTITUDE stale"
    TILT = "tilt beyond max_tilt"
    HEARTBEAT_LOST = "autopilot HEARTBEAT lost"
    REBOOT = "autopilot rebooted"
    STALE_POSITION = "LOCAL_POSITION_NED stale (altitude thrust mode)"
    LOOP_STALL = "control loop stalled"
    RATE_LOOP_CHANGED = "the autopilot's rate loop changed: the gains must be certified again"
    DEVICE_LOST = "serial device lost (unplugged?)"
    TWIN = "another node sends HEARTBEAT with this service's ids (a second companion?)"


#: Faults after which the autopilot must be configured again (message intervals are lost, or in
#: rates mode the rate loop the gains were certified through is not the vehicle's any more; a
#: device plugged in again may be a USB link the autopilot restarted with its default streams).
RECONFIGURE_FAULTS = frozenset({Fault.REBOOT, Fault.HEARTBEAT_LOST, Fault.RATE_LOOP_CHANGED,
                                Fault.DEVICE_LOST})


# ------------------------------------------------------------------------ sample predicates
def angles_valid(roll: float, pitch: float, yaw: float) -> bool:
    """Finite and in range: roll, yaw in [-pi, pi], pitch in [-pi/2, pi/2] [rad] (float32 slack)."""
    values = (roll, pitch, yaw)
    if not all(isinstance(v, (int, float)) and math.isfinite(v) for v in values):
        return False
    return (abs(roll) <= math.pi + ANGLE_TOLERANCE and abs(pitch) <= math.pi / 2 + ANGLE_TOLERANCE
            and abs(yaw) <= math.pi + ANGLE_TOLERANCE)


def is_fresh(arrival: float | None, now: float, timeout: float) -> bool:
    """True when something arrived (``arrival`` [s]) no longer than ``timeout`` [s] before ``now``."""
    return arrival is not None and now - arrival <= timeout


def tilt_within(roll: float, pitch: float, max_tilt: float) -> bool:
    """Angle between body z and world z, ``acos(cos roll cos pitch)``, at most ``max_tilt`` [rad]."""
    return math.cos(roll) * math.cos(pitch) >= math.cos(max_tilt)


def rebooted(previous_boot_ms: int | None, boot_ms: int, jump_ms: int = REBOOT_JUMP_MS) -> bool:
    """True when the autopilot's boot time went back by more than ``jump_ms`` [ms]."""
    return previous_boot_ms is not None and boot_ms < previous_boot_ms - jump_ms


@dataclass(frozen=True)
class SafetyInputs:
    """What the checks look at, all times on the monotonic clock [s].

    Attributes
    ----------
    now : float
    attitude : tuple of 3 float or None
        Latest valid (roll, pitch, yaw) [rad], or None before the first one.
    attitude_arrival : float or None
    heartbeat_arrival : float or None
    reboot_seen : bool
        An autopilot reboot was detected since the previous check.
    rate_loop_changed : bool
        Rates mode: the autopilot announced a new value of a rate-loop parameter since the
        previous check (an event fault, like a reboot).
    position_arrival : float or None
        Latest LOCAL_POSITION_NED (only checked when ``need_position``).
    need_position : bool
    device_lost : bool
        The serial device went away and is being opened again.
    twin_arrival : float or None
        Latest HEARTBEAT from another node with this service's own ids: the autopilot cannot
        tell two companions with the same ids apart, so neither may fly while both talk (a
        fault for ``heartbeat_timeout`` after the last one).
    """

    now: float
    attitude: tuple[float, float, float] | None
    attitude_arrival: float | None
    heartbeat_arrival: float | None
    reboot_seen: bool = False
    rate_loop_changed: bool = False
    position_arrival: float | None = None
    need_position: bool = False
    device_lost: bool = False
    twin_arrival: float | None = None


def faults(inputs: SafetyInputs, limits) -> frozenset[Fault]:
    """Every fault present now.

    Parameters
    ----------
    inputs : SafetyInputs
    limits : ni_mav.config.SafetyConfig
        ``attitude_timeout``, ``max_tilt``, ``heartbeat_timeout``, ``position_timeout`` [s, rad].
    """
    found = set()
    if inputs.attitude is None:
        found.add(Fault.NO_ATTITUDE)
    elif not is_fresh(inputs.attitude_arrival, inputs.now, limits.attitude_timeout):
        found.add(Fault.STALE_ATTITUDE)
    elif not tilt_within(inputs.attitude[0], inputs.attitude[1], limits.max_tilt):
        found.add(Fault.TILT)
    if not is_fresh(inputs.heartbeat_arrival, inputs.now, limits.heartbeat_timeout):
        found.add(Fault.HEARTBEAT_LOST)
    if inputs.reboot_seen:
        found.add(Fault.REBOOT)
    if inputs.rate_loop_changed:
        found.add(Fault.RATE_LOOP_CHANGED)
    if inputs.device_lost:
        found.add(Fault.DEVICE_LOST)
    if is_fresh(inputs.twin_arrival, inputs.now, limits.heartbeat_timeout):
        found.add(Fault.TWIN)
    if inputs.need_position and not is_fresh(inputs.position_arrival, inputs.now,
                                             limits.position_timeout):
        found.add(Fault.STALE_POSITION)
    return frozenset(found)


# ------------------------------------------------------------------------ fault history
class FaultMonitor:
    """Which faults are present and how long everything has been clear.

    Event faults (a reboot) are present for the one check that reports them; the re-engagement
    delay then runs from that moment, like for any fault that cleared.
    """

    def __init__(self) -> None:
        self.active: frozenset[Fault] = frozenset()
        self.last_fault_time: float | None = None
        self.since_failsafe: set[Fault] = set()

    def update(self, now: float, present: frozenset[Fault]) -> frozenset[Fault]:
        """Record this check's faults; returns them."""
        self.active = present
        if present:
            self.last_fault_time = now
            self.since_failsafe |= present
        return present

    def clear_for(self, now: float) -> float:
        """Seconds without any fault (infinite if there never was one, 0 while one is present)."""
        if self.active:
            return 0.0
        return math.inf if self.last_fault_time is None else now - self.last_fault_time


# ------------------------------------------------------------------------ hand-back decisions
class Stream(Enum):
    """What to stream while handing back."""

    SAFE = "safe"    # the output mode's safe set-point (zero torque / zero rates / level)
    LEVEL = "level"  # SET_ATTITUDE_TARGET level at the current yaw, hover thrust
    NONE = "none"    # nothing: the autopilot's offboard-loss failsafe acts


@dataclass(frozen=True)
class HandoffPlan:
    """How to hand control back: what to stream, and when to request the HOLD mode.

    Attributes
    ----------
    stream_before_hold : Stream
        Streamed from the start of the hand-back until the HOLD request.
    hold_after : float or None
        Seconds after the start to request HOLD (None: never request, just stop streaming).
    """

    stream_before_hold: Stream
    hold_after: float | None


def failsafe_plan(handoff: str, level_duration: float) -> HandoffPlan:
    """Hand-back after a fault, per ``[safety] handoff`` ("hold", "level", "stop").

    "hold" streams the level attitude set-point while it requests HOLD, in every output mode: the
    switch can take seconds (a request lost on the link is sent again after
    ``[engage] request_timeout_s``, and PX4 v1.13 returns to OFFBOARD from its own offboard-loss
    failsafe as soon as set-points flow again), and what is streamed meanwhile is flown for as
    long. A level attitude is the one set-point the autopilot closes on its own attitude loop;
    zero torque is open loop (``ni-mav bench link``, 200 ms bursts on both directions: it let a
    vehicle roll to 127 deg in 0.6 s) and zero rates keep whatever tilt the vehicle had.
    """
    if handoff == "hold":
        return HandoffPlan(Stream.LEVEL, 0.0)
    if handoff == "level":
        return HandoffPlan(Stream.LEVEL, level_duration)
    if handoff == "stop":
        return HandoffPlan(Stream.NONE, None)
    raise ValueError(f"unknown handoff {handoff!r}")


def shutdown_plan(handoff: str) -> HandoffPlan:
    """Hand-back on SIGTERM/SIGINT or end of run: "hold" and "level" request HOLD at once.

    Unlike after a fault, the data are good, so the NI law keeps flying until the autopilot
    reports it left OFFBOARD; only then are the safe set-points streamed. "stop" just stops.
    """
    return HandoffPlan(Stream.NONE, None) if handoff == "stop" else HandoffPlan(Stream.SAFE, 0.0)


def may_leave_failsafe(clear_for: float, reengage_delay: float, autopilot_offboard: bool) -> bool:
    """Leave FAILSAFE once the faults stayed clear ``reengage_delay`` [s] and control is back."""
    return clear_for >= reengage_delay and not autopilot_offboard

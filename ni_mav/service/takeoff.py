"""Take-off: the height reference climbs off the ground after the service armed the vehicle.

With ``[engage] arm = true``, ``[thrust] mode = "altitude"`` and ``[thrust] takeoff_height_m > 0``,
the engagement that follows the service's own accepted ARM (a disarmed multicopter is on the
ground: neither PX4 nor ArduCopter disarms in flight on a companion's request without force) is a
take-off:

* the altitude hold's reference ``h_ref`` starts at the height at engagement and rises at
  ``takeoff_climb_rate_mps`` until it is ``takeoff_height_m`` above it: a ramp, so the
  velocity-free law never sees a height-error step (a 2 m step on the default altitude gains is a
  12 N thrust jump);
* the attitude reference holds level at the heading of engagement while the ramp runs; the
  configured reference (fixed, script or upstream) engages when it ends, so a script's clock
  starts in the air.

Any other engagement (the vehicle was armed already, a re-engagement after a failsafe or a pilot's
switch) holds the height at engagement, as without this option. The climb is open to the same
faults as any flight: a failsafe mid-climb hands back to the autopilot, and the re-engagement is
not a take-off.
"""

from __future__ import annotations

import logging

log = logging.getLogger(__name__)


def height_hold(source):
    """The object holding the height reference (attribute ``target``, ``-z`` [m]) in a thrust
    source, looking through wrappers that keep theirs in ``inner``; None if it has none."""
    while source is not None and not hasattr(source, "target"):
        source = getattr(source, "inner", None)
    return source


class TakeoffClimb:
    """A thrust source that can ramp its height reference up once (module docstring).

    Parameters
    ----------
    source
        The thrust source (``engage(position_z)``, ``value(attitude, position_z)``).
    height : float
        Climb above the height at engagement [m]; 0 disables the take-off.
    climb_rate : float
        Ramp rate of the height reference [m/s], > 0. The ramp runs on the times given to
        :meth:`advance`, so it is exact whatever the tick spacing.
    """

    def __init__(self, source, height: float, climb_rate: float) -> None:
        self.source = source
        self.height = float(height)
        self.climb_rate = float(climb_rate)
        self.pending = False
        self.climbing = False
        self.start: float | None = None
        self.goal: float | None = None
        self._started_at: float | None = None

    def expect(self) -> None:
        """The service's ARM was accepted: the next engagement is a take-off."""
        self.pending = self.height > 0.0

    def engage(self, position_z: float | None) -> None:
        """Engage the source; start the climb if a take-off is pending and the height is known."""
        self.source.engage(position_z)
        takeoff, self.pending = self.pending, False
        hold = height_hold(self.source)
        self.climbing = False
        if not takeoff:
            return
        if hold is None or hold.target is None:
            log.warning("take-off skipped: no height estimate (LOCAL_POSITION_NED) at engagement; "
                        "holding whatever height the vehicle has")
            return
        self.start, self.goal = hold.target, hold.target + self.height
        self._started_at = None
        self.climbing = True
        log.info("take-off: climbing %.2f m from %.2f m at %.2f m/s; the reference starts at the top",
                 self.height, hold.target, self.climb_rate)

    def advance(self, now: float) -> None:
        """Move the height reference to where the ramp is at ``now`` [s, monotonic]; the clock
        starts at the first call after engaging."""
        if not self.climbing:
            return
        if self._started_at is None:
            self._started_at = now
        hold = height_hold(self.source)
        hold.target = min(self.start + self.climb_rate * (now - self._started_at), self.goal)
        if hold.target >= self.goal:
            self.climbing = False
            log.info("take-off: height reference at %.2f m; engaging the reference", self.goal)

    def value(self, attitude, position_z: float | None) -> float:
        """The source's thrust."""
        return self.source.value(attitude, position_z)

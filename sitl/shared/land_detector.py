"""The emulated autopilots' land detector: landed, and for how long (PX4 and ArduCopter alike).

Both autopilots disarm a vehicle that has been on the ground for a while in their landing mode
(PX4 ``COM_DISARM_LAND`` 2 s in AUTO.LAND, ArduCopter 1 s in LAND). The plant's ``landed`` flag
stands in for their land detectors.
"""

from __future__ import annotations


class LandDetector:
    """Mixed into an autopilot: keeps ``_landed`` and the moment it last touched down."""

    _landed: bool = True
    _landed_since: float | None = None

    def _update_land_detector(self, now: float, landed: bool) -> None:
        if landed and self._landed_since is None:
            self._landed_since = now
        elif not landed:
            self._landed_since = None
        self._landed = landed

    def _landed_for(self, now: float) -> float:
        """Seconds on the ground without a break (0 while airborne)."""
        return 0.0 if self._landed_since is None else now - self._landed_since

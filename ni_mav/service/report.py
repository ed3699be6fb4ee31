"""What a service run did: loop counters and the exit report."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from ni_mav.service.states import Transition


@dataclass
class LoopCounters:
    """Running totals of the control loop.

    Attributes
    ----------
    ticks : int
        Loop periods served.
    overruns, skipped : int
        Overruns (late by a whole period or more) and the deadlines they skipped.
    substituted : int
        Commands with a non-finite value replaced by the safe set-point at the encoder.
    engagements, failsafes, requests, reboots : int
        ACTIVE entries, FAILSAFE entries, mode/arm requests sent, autopilot reboots seen.
    loop_stalls : int
        Times the watchdog saw the loop stop ticking.
    refusals : int
        Mode requests the autopilot refused, by its ACK or by staying in another mode.
    missing_samples, held : int
        Sample clock: deadline ticks without a new ATTITUDE, and those on which the last command
        was sent again (the first of a run of them).
    """

    ticks: int = 0
    overruns: int = 0
    skipped: int = 0
    substituted: int = 0
    engagements: int = 0
    failsafes: int = 0
    requests: int = 0
    loop_stalls: int = 0
    reboots: int = 0
    refusals: int = 0
    missing_samples: int = 0
    held: int = 0


@dataclass
class ServiceReport:
    """Counters, transitions, record files and the measured ATTITUDE rate of a run."""

    link: dict
    loop: dict
    transitions: list[Transition]
    records: list[Path]
    attitude_rate_hz: float | None
    stop_reason: str
    #: What the records could not write (:meth:`ni_mav.records.Records.lost`).
    records_lost: dict | None = None

    def lines(self) -> list[str]:
        """Human-readable summary lines (printed at exit)."""
        rate = "n/a" if self.attitude_rate_hz is None else f"{self.attitude_rate_hz:.0f} Hz"
        lines = [f"stopped: {self.stop_reason}",
                 "link: " + " ".join(f"{k}={v}" for k, v in self.link.items()),
                 "loop: " + " ".join(f"{k}={v}" for k, v in self.loop.items()),
                 f"ATTITUDE rate measured: {rate}"]
        lines += [f"record: {path}" for path in self.records]
        lost = self.records_lost or {}
        if any(lost.values()):
            lines.append(f"records not written (write error): {lost.get('tlog_packets', 0)} tlog "
                         f"packets, {lost.get('csv_rows', 0)} CSV rows")
        return lines

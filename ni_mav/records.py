"""Flight records: a MAVLink ``.tlog`` of all traffic and a CSV with one row per loop period.

* ``.tlog`` - each packet prefixed by its UNIX time in microseconds as an 8-byte big-endian
  integer, exactly what ``mavutil``'s log writer produces and ``mavlogdump.py``, MAVExplorer and
  QGroundControl read.
* ``.csv``  - :data:`CSV_COLUMNS`, SI units (rad, N m, s); ``t`` is seconds since service start on
  the monotonic clock; ``latency`` is from the arrival of the ATTITUDE used to the send of the
  command; ``boot_ms`` is that ATTITUDE's ``time_boot_ms`` (to line the CSV up with autopilot or
  SITL logs).

Both are flushed to the operating system on the first loop tick at or after each
:data:`FLUSH_INTERVAL_S` (the control loop calls :meth:`Records.flush_due` every period: every
12 ms at 250 Hz), so a service killed with SIGKILL loses at most that much of its records: the
part a user needs after an incident.

A record that cannot be written (a full disk, an SD card gone read-only) never stops the flight:
the writer says so once in the log, stops writing, and counts what it could not write
(:attr:`TlogWriter.lost`, :attr:`LoopCsvWriter.lost`: the packets or rows since its last good
flush, and every one after). :meth:`Records.lost` sums them for the service's report.
"""

from __future__ import annotations

import csv
import logging
import math
import struct
import time
from dataclasses import dataclass, field
from pathlib import Path

log = logging.getLogger(__name__)

#: Longest span of records a SIGKILL can lose [s] (the flush cost: ``ni-mav bench timing``).
FLUSH_INTERVAL_S = 0.01

CSV_COLUMNS = (
    "t", "state",
    "roll", "pitch", "yaw",
    "ref_roll", "ref_pitch", "ref_yaw",
    "torque_x", "torque_y", "torque_z",
    "v_x", "v_y", "v_z",
    "thrust", "period", "latency", "overrun", "boot_ms",
    "i_x", "i_y", "i_z",
)


class TlogWriter:
    """Append MAVLink packets with their timestamps to a ``.tlog`` file.

    Parameters
    ----------
    path : Path
    clock : callable
        UNIX time [s]; ``time.time`` by default.
    """

    def __init__(self, path: str | Path, clock=time.time) -> None:
        self.path = Path(path)
        self._file = self.path.open("wb")
        self._clock = clock
        self.packets = 0
        #: Packets not written after a write error (the first one is logged, once).
        self.lost = 0
        self.failure: OSError | None = None
        self._unflushed = 0

    def write(self, packet: bytes) -> None:
        """Record one packet (as received or as sent)."""
        if self.failure is not None:
            self.lost += 1
            return
        if self._file.closed:
            return
        try:
            self._file.write(struct.pack(">Q", int(self._clock() * 1e6)) + packet)
        except OSError as exc:
            self._fail(exc, unwritten=1)
            return
        self.packets += 1
        self._unflushed += 1

    def flush(self) -> None:
        """Hand what was written to the operating system."""
        if self.failure is not None or self._file.closed:
            return
        try:
            self._file.flush()
        except OSError as exc:
            self._fail(exc)
            return
        self._unflushed = 0

    def size(self) -> int:
        """Bytes written so far (buffered ones included; 0 once closed)."""
        return 0 if self._file.closed else self._file.tell()

    def close(self) -> None:
        """Flush and close."""
        if self.failure is None and not self._file.closed:
            self.flush()
        _close_quietly(self._file)

    def _fail(self, exc: OSError, unwritten: int = 0) -> None:
        """Stop writing: the packets since the last good flush may not have reached the disk."""
        self.failure = exc
        self.lost += self._unflushed + unwritten
        self.packets -= self._unflushed
        self._unflushed = 0
        _say_write_failure(self.path, exc, "packets")
        _close_quietly(self._file)


@dataclass(frozen=True)
class LoopRow:
    """One loop period, as written to the CSV (SI units; NaN where not applicable)."""

    t: float
    state: str
    attitude: tuple[float, float, float]
    reference: tuple[float, float, float]
    torque: tuple[float, float, float]
    filter_state: tuple[float, float, float]
    thrust: float
    period: float
    latency: float
    overrun: bool
    boot_ms: float = float("nan")
    #: The integral term [N m] (0 without one; NaN when the law did not run).
    integral: tuple[float, float, float] = (float("nan"),) * 3

    def values(self) -> list:
        """The row in :data:`CSV_COLUMNS` order."""
        return [f"{self.t:.6f}", self.state, *map(_num, self.attitude), *map(_num, self.reference),
                *map(_num, self.torque), *map(_num, self.filter_state), _num(self.thrust),
                _num(self.period), _num(self.latency), int(self.overrun),
                "nan" if not math.isfinite(self.boot_ms) else str(int(self.boot_ms)),
                *map(_num, self.integral)]


def _say_write_failure(path: Path, exc: OSError, what: str) -> None:
    log.error("records: cannot write %s (%s): flying on without it; %s not written are counted "
              "(the exit report's records line)", path, exc.strerror or exc, what)


def _close_quietly(handle) -> None:
    """Close a file whose last flush may fail again (its descriptor is released either way)."""
    try:
        handle.close()
    except OSError:
        pass


def _num(value: float) -> str:
    return "nan" if value is None or not math.isfinite(value) else f"{value:.7g}"


class LoopCsvWriter:
    """The loop CSV (header :data:`CSV_COLUMNS`, one :class:`LoopRow` per period).

    Rows are kept as they come and formatted in a batch at each :meth:`flush` (the service
    flushes every :data:`FLUSH_INTERVAL_S`, after the tick's command has left), so a sample costs
    an append, not a text conversion. What a SIGKILL can lose is the same as with a buffered file:
    the rows since the last flush; :meth:`close` (SIGTERM, the end of a run) writes them all.
    """

    def __init__(self, path: str | Path) -> None:
        self.path = Path(path)
        self._file = self.path.open("w", newline="")
        self._writer = csv.writer(self._file)
        self._writer.writerow(CSV_COLUMNS)
        self._pending: list[LoopRow] = []
        self.rows = 0
        #: Rows not written after a write error (the first one is logged, once).
        self.lost = 0
        self.failure: OSError | None = None

    def write(self, row: LoopRow) -> None:
        """Append one row (formatted at the next flush)."""
        if self.failure is not None:
            self.lost += 1
            return
        if self._file.closed:
            return
        self._pending.append(row)
        self.rows += 1

    def flush(self) -> None:
        """Format the pending rows and hand them to the operating system."""
        if self.failure is not None or self._file.closed:
            return
        pending, self._pending = self._pending, []
        try:
            self._writer.writerows(row.values() for row in pending)
            self._file.flush()
        except OSError as exc:
            # The rows of this flush, and any still in the file's buffer, may not have reached
            # the disk: count this flush's as lost (what was buffered before is not known).
            self.failure, self.lost = exc, self.lost + len(pending)
            self.rows -= len(pending)
            _say_write_failure(self.path, exc, "rows")
            _close_quietly(self._file)

    def size(self) -> int:
        """Bytes written so far (rows pending a flush not included; 0 once closed)."""
        return 0 if self._file.closed else self._file.tell()

    def close(self) -> None:
        """Write what is pending and close."""
        self.flush()
        _close_quietly(self._file)


def read_loop_csv(path: str | Path) -> dict[str, list]:
    """Read a loop CSV back: column name -> list (floats, ``state`` as strings)."""
    with Path(path).open(newline="") as handle:
        reader = csv.DictReader(handle)
        columns: dict[str, list] = {name: [] for name in reader.fieldnames or ()}
        for row in reader:
            for name, value in row.items():
                columns[name].append(value if name == "state" else float(value))
    return columns


@dataclass
class Records:
    """The open record files of one run (either may be None).

    With ``max_file_bytes`` a file that grows past it is closed at the next flush and the run
    goes on in a new part, ``STEM-001.tlog``, ``STEM-002.tlog``... (each CSV part with its own
    header, each tlog part readable on its own). With ``keep_files`` the directory keeps at most
    that many ``ni-mav-*`` record files of each kind, the oldest deleted first (never the ones
    being written): a long flight, or a service restarted for days, cannot fill the disk.
    """

    tlog: TlogWriter | None = None
    csv: LoopCsvWriter | None = None
    _last_flush: float = -math.inf
    directory: Path | None = None
    stem: str = ""
    max_file_bytes: int = 0
    keep_files: int = 0
    _parts: dict = field(default_factory=lambda: {".tlog": 0, ".csv": 0})
    _written: list = field(default_factory=list)

    @classmethod
    def open(cls, directory: str | Path | None, tlog: bool = True, loop_csv: bool = True,
             stem: str | None = None, max_file_bytes: int = 0, keep_files: int = 0) -> "Records":
        """Open ``DIR/STEM.tlog`` and ``DIR/STEM.csv`` (``STEM`` = ``ni-mav-YYYYmmdd-HHMMSS``)."""
        if directory is None:
            return cls()
        directory = Path(directory)
        directory.mkdir(parents=True, exist_ok=True)
        stem = stem or time.strftime("ni-mav-%Y%m%d-%H%M%S")
        records = cls(tlog=TlogWriter(directory / f"{stem}.tlog") if tlog else None,
                      csv=LoopCsvWriter(directory / f"{stem}.csv") if loop_csv else None,
                      directory=directory, stem=stem, max_file_bytes=int(max_file_bytes),
                      keep_files=int(keep_files))
        records._written = records.paths()
        records._prune()
        return records

    def record_packet(self, packet: bytes) -> None:
        """Tlog hook for :class:`ni_mav.link.MavlinkConnection`."""
        if self.tlog is not None:
            self.tlog.write(packet)

    def record_row(self, row: LoopRow) -> None:
        """CSV hook for the control loop."""
        if self.csv is not None:
            self.csv.write(row)

    def flush_due(self, now: float, interval: float = FLUSH_INTERVAL_S) -> bool:
        """Flush both files to the OS if ``interval`` [s] passed since the last flush (``now`` on
        any monotonic clock); True if it flushed."""
        if now - self._last_flush < interval - 1e-6:        # 1 us: float slack on a tick grid
            return False
        self._last_flush = now
        for writer in (self.tlog, self.csv):
            if writer is not None:
                writer.flush()
        if self.max_file_bytes > 0:
            self._rotate_full_files()
        return True

    def _rotate_full_files(self) -> None:
        """Start the next part of every file that grew past :attr:`max_file_bytes`."""
        full = [w for w in (self.tlog, self.csv)
                if w is not None and w.failure is None and w.size() >= self.max_file_bytes]
        if not full:
            return
        for writer in full:
            suffix = writer.path.suffix
            self._parts[suffix] += 1
            path = self.directory / f"{self.stem}-{self._parts[suffix]:03d}{suffix}"
            writer.close()
            try:
                successor = type(writer)(path)
            except OSError as exc:       # the disk is full: fly on, count what is not written
                writer.failure = exc
                _say_write_failure(path, exc, "packets" if suffix == ".tlog" else "rows")
                continue
            successor.lost = writer.lost
            if suffix == ".tlog":
                successor.packets, self.tlog = writer.packets, successor
            else:
                successor.rows, self.csv = writer.rows, successor
            self._written.append(path)
            log.info("records: %s reached %.1f MB; continuing in %s", writer.path.name,
                     self.max_file_bytes / 1e6, path.name)
        self._prune()

    def _prune(self) -> None:
        """Delete the oldest ``ni-mav-*`` records beyond :attr:`keep_files` per kind."""
        if self.keep_files <= 0 or self.directory is None:
            return
        current = set(self.paths())
        for suffix in (".tlog", ".csv"):
            files = sorted(self.directory.glob(f"ni-mav-*{suffix}"), key=lambda p: p.stat().st_mtime)
            for old in files[:max(0, len(files) - self.keep_files)]:
                if old not in current:
                    old.unlink(missing_ok=True)
                    log.info("records: deleted %s (keeping the newest %d)", old.name,
                             self.keep_files)

    def written(self) -> list[Path]:
        """Every record file this run wrote, parts included, in order (some may be pruned)."""
        return list(self._written)

    def lost(self) -> dict:
        """What could not be written: ``{"tlog_packets": n, "csv_rows": n}`` (0 when fine)."""
        return {"tlog_packets": 0 if self.tlog is None else self.tlog.lost,
                "csv_rows": 0 if self.csv is None else self.csv.lost}

    def paths(self) -> list[Path]:
        """Paths of the open files."""
        return [w.path for w in (self.tlog, self.csv) if w is not None]

    def close(self) -> None:
        """Close both files."""
        for writer in (self.tlog, self.csv):
            if writer is not None:
                writer.close()

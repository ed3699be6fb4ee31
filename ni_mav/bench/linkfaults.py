"""``ni-mav bench link``: link faults in flight, one after another, against the real SITL.

``ni-mav-sitl`` and ``ni-mav run`` run as separate processes over loopback UDP; the service holds
a fixed reference, roll :data:`ROLL_DEG` (a set-point that needs torque, so that a fault shows in
the error; a script's steps would restart at every re-engagement), and its height. The SITL's link
faults (:mod:`sitl.vehicle.faults`, applied by :mod:`sitl.server.impairment`) act on the
companion link, in windows of :data:`FAULT_S` seconds of simulated time, each followed by
:data:`RECOVER_S` clean seconds; the first window is clean, the baseline. Per window, from the
service's loop CSV and its printed transitions:

* the outcome: kept flying (ACTIVE throughout), or the failsafe's delay and reason: after the
  onset (on the SITL's clock, which the attitude's 10 ms latency blurs), or for a stale attitude
  after the last sample (on the service's clock: what the timeout measures); and whether, and
  how soon after the fault ended, the service re-engaged;
* the roll/pitch tracking error while ACTIVE: RMS and max [deg]; the vehicle's largest tilt over
  the window and its recovery, in any state (what a failsafe let it do);
* the loop's ticks (rows) and the distinct attitude samples they carried (a tick without a new
  sample holds the last command).

Over the whole run: the records hold everything the service received and sent (the ``.tlog``'s
packets against the link counters, the CSV's rows against the loop's ticks), so that nothing is
lost from the records but what the link lost; and the service exits 0.

The windows are placed on the SITL's clock, which the CSV carries (``boot_ms`` of each sample);
the service must be ACTIVE before the first (:data:`FIRST_ONSET_S`).
"""

from __future__ import annotations

import math
import os
import re
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

#: Simulated time of the first window's onset [s]: the service is started, configured and
#: engaged before it.
FIRST_ONSET_S = 12.0
#: Seconds of each fault, and of clean flight after it [s]: the re-engagement waits 2 s of clean
#: link, then the autopilot's OFFBOARD switch, then the step back to the reference settles.
FAULT_S = 4.0
RECOVER_S = 6.0
#: The reference held [deg].
ROLL_DEG = 10.0
#: The link the faults act on (:func:`sitl.testing.running_sitl` names it).
LINK = "companion"
DIRECTIONS = ("down", "up", "both")
#: Each fault as ``--fault`` specs of one window (``at``, ``duration`` in s; ``where`` is
#: ``LINK/DIRECTION``).
FAULTS = {
    "loss-20%": lambda at, duration, where: [f"packet_loss@{at:g}+{duration:g}=0.2:{where}"],
    "burst-200ms": lambda at, duration, where: [f"packet_loss@{at + k:g}+0.2=1:{where}"
                                                for k in range(int(duration))],
    "latency-40ms": lambda at, duration, where: [f"latency@{at:g}+{duration:g}=0.04:{where}"],
    "jitter-10ms": lambda at, duration, where: [f"jitter@{at:g}+{duration:g}=0.01:{where}"],
    "duplicate-20%": lambda at, duration, where: [f"duplicate@{at:g}+{duration:g}=0.2:{where}"],
    "reorder-20%": lambda at, duration, where: [f"reorder@{at:g}+{duration:g}=0.2:{where}"],
}
DESCRIPTIONS = {
    "loss-20%": "20 % of the messages lost at random",
    "burst-200ms": "everything lost for 200 ms, once a second",
    "latency-40ms": "40 ms added to every message",
    "jitter-10ms": "0..10 ms added at random, order kept",
    "duplicate-20%": "20 % of the messages delivered twice",
    "reorder-20%": "20 % held back 10 ms, overtaken by the next",
}
_ACTIVE = re.compile(r"-> ACTIVE")


@dataclass(frozen=True)
class Window:
    """One fault window on the SITL's clock: ``fault`` on ``direction`` from ``onset`` [s]."""

    fault: str
    direction: str
    onset: float

    @property
    def name(self) -> str:
        return "clean" if self.fault == "clean" else f"{self.fault} {self.direction}"

    def specs(self) -> list[str]:
        """Its ``--fault`` specs (none for the baseline)."""
        if self.fault == "clean":
            return []
        return FAULTS[self.fault](self.onset, FAULT_S, f"{LINK}/{self.direction}")


def plan(faults, directions) -> list[Window]:
    """The baseline, then every fault on every direction, one window each."""
    cases = [("clean", "-")] + [(f, d) for f in faults for d in directions]
    return [Window(f, d, FIRST_ONSET_S + k * (FAULT_S + RECOVER_S)) for k, (f, d) in enumerate(cases)]


def run_link_faults(config_path: Path, windows: list[Window], workdir: Path, seed: int = 0,
                    progress=None) -> dict:
    """Fly through every window (module docstring); the results."""
    from ni_mav.bench.timing import _Lines, stop_process
    from sitl.testing import running_sitl

    end = windows[-1].onset + FAULT_S + RECOVER_S
    config = link_config(config_path, workdir / "ni-mav-link.toml")
    log_dir = workdir / "logs"
    specs = [spec for window in windows for spec in window.specs()]
    with running_sitl(truth_log=False, faults=specs, seed=seed) as vehicle:
        command = [sys.executable, "-m", "ni_mav", "run", str(config), "--connect",
                   vehicle.companion_url, "--log-dir", str(log_dir), "--duration", f"{end + 60:g}"]
        service = subprocess.Popen(command, stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                                   text=True, bufsize=1, env={**os.environ, "PYTHONUNBUFFERED": "1"})
        output = _Lines(service)
        started = time.monotonic()
        try:
            active = output.wait_for(_ACTIVE, 60.0, service)
            # The SITL's clock runs from its start, a little before ours: wait for it to pass
            # the last window (its simulated time is paced to the wall clock).
            while time.monotonic() - started < end and service.poll() is None:
                time.sleep(0.2)
                if progress is not None:
                    progress(min(time.monotonic() - started, end), end)
            alive = service.poll() is None
        finally:
            stop_process(service, timeout=20.0)
            output.thread.join(5.0)
    rows = _read_rows(log_dir)
    failsafe_reasons = [line.split(": ", 1)[-1] for line in output.transitions()
                        if "-> FAILSAFE" in line]
    results = window_results(rows, windows, failsafe_reasons)
    return {"fault_s": FAULT_S, "recover_s": RECOVER_S, "link": LINK, "seed": seed,
            "reached_active": active, "alive_at_end": alive, "exit_code": service.returncode,
            "engaged_before_first": bool(results and results[0]["active_fraction"] > 0.99),
            "windows": results, "records": records_check(log_dir, output.lines, rows),
            "transitions": output.transitions(), "output_tail": output.lines[-12:]}


def link_config(source: Path, target: Path) -> Path:
    """A copy of ``source`` at 250 Hz holding roll :data:`ROLL_DEG` (fixed reference) and its
    height (``[thrust] mode = "altitude"``: with hover thrust the vehicle sinks a few cm/s, which
    over the whole bench's 3 minutes would put it on the ground)."""
    from ni_mav.bench.timing import rate_config

    rate_config(source, 250.0, target)
    text = target.read_text()
    text, found = re.subn(r'(?m)^(\s*mode\s*=\s*)"(hover|fixed|altitude)"', r'\1"altitude"', text,
                          count=1)
    if not found:
        raise ValueError(f"{source}: no [thrust] mode to set")
    start = text.find("[reference]")
    end = text.find("\n[", start + 1)
    section = text[start:end if end > 0 else len(text)]
    fixed = re.sub(r'(?m)^(\s*mode\s*=\s*)"[a-z]+"', r'\1"fixed"', section, count=1)
    fixed, found = re.subn(r"(?m)^(\s*roll_deg\s*=\s*)[-+0-9.eE]+", rf"\g<1>{ROLL_DEG:g}", fixed,
                           count=1)
    if start < 0 or not found:
        raise ValueError(f"{source}: no [reference] roll_deg to set")
    target.write_text(text.replace(section, fixed, 1))
    return target


def _read_rows(log_dir: Path) -> dict:
    """Every CSV part's rows, in order, as arrays (``state`` as strings)."""
    from ni_mav.records import read_loop_csv

    parts = [read_loop_csv(p) for p in sorted(log_dir.glob("*.csv"), key=_part_order)]
    if not parts:
        return {"t": np.array([]), "state": np.array([], dtype=str)}
    return {key: np.concatenate([np.asarray(p[key]) for p in parts]) for key in parts[0]}


def _part_order(path: Path) -> tuple[str, int]:
    """``STEM.csv`` before ``STEM-001.csv`` before ``STEM-002.csv`` (name order puts the parts
    first: ``-`` sorts before ``.``)."""
    stem, _, part = path.stem.rpartition("-")
    if len(part) == 3 and part.isdigit():
        return stem, int(part)
    return path.stem, 0


def sitl_time(rows: dict) -> np.ndarray:
    """Each row's time on the SITL's clock [s]: the service's ``t`` shifted by the median offset
    of the rows that carry the sample's ``boot_ms``."""
    t = np.asarray(rows["t"], dtype=float)
    boot = np.asarray(rows.get("boot_ms", np.full(t.shape, np.nan)), dtype=float) / 1000.0
    known = np.isfinite(boot)
    offset = float(np.median(boot[known] - t[known])) if known.any() else 0.0
    return t + offset


def window_results(rows: dict, windows: list[Window], failsafe_reasons: list[str]) -> list[dict]:
    """Per window: outcome, re-engagement, tracking and samples (module docstring)."""
    if not len(rows["t"]):
        return []
    t, state = sitl_time(rows), np.asarray(rows["state"])
    boot = np.asarray(rows.get("boot_ms", np.full(t.shape, np.nan)), dtype=float)
    active = state == "ACTIVE"
    entered = np.flatnonzero((state[1:] == "FAILSAFE") & (state[:-1] != "FAILSAFE")) + 1
    errors = np.degrees(np.column_stack([np.asarray(rows[a], float) - np.asarray(rows["ref_" + a], float)
                                         for a in ("roll", "pitch")]))
    out = []
    for window in windows:
        during = (t >= window.onset) & (t < window.onset + FAULT_S)
        after = (t >= window.onset + FAULT_S) & (t < window.onset + FAULT_S + RECOVER_S)
        failsafes = [int(i) for i in entered if window.onset <= t[i] < window.onset + FAULT_S + RECOVER_S]
        tracked = errors[during & active]
        tracked = tracked[np.all(np.isfinite(tracked), axis=1)]
        result = {"name": window.name, "fault": window.fault, "direction": window.direction,
                  "onset_s": window.onset, "rows": int(during.sum()),
                  "samples": int(np.unique(boot[during & np.isfinite(boot)]).size),
                  "active_fraction": float(active[during].mean()) if during.any() else 0.0,
                  "failsafes": len(failsafes),
                  "failsafe_after_ms": 1e3 * (t[failsafes[0]] - window.onset) if failsafes else None,
                  "failsafe_after_last_sample_ms": (_since_last_sample_ms(rows, boot, failsafes[0])
                                                    if failsafes else None),
                  "failsafe_reason": (failsafe_reasons[list(entered).index(failsafes[0])]
                                      if failsafes and len(failsafe_reasons) == len(entered) else None),
                  "max_tilt_deg": _max_tilt_deg(rows, during | after),
                  "rms_deg": float(np.sqrt(np.mean(tracked ** 2))) if tracked.size else math.nan,
                  "max_deg": float(np.max(np.abs(tracked))) if tracked.size else math.nan,
                  "reengaged_after_s": _reengaged_after(t, active, window, after)}
        out.append(result)
    return out


def _since_last_sample_ms(rows: dict, boot, index: int) -> float:
    """On the service's clock: from the tick of the last new attitude sample before row ``index``
    to that row [ms] (what the stale-attitude timeout measures)."""
    t = np.asarray(rows["t"], dtype=float)
    new = np.flatnonzero(np.isfinite(boot[:index]) & (np.diff(boot[:index], prepend=-1.0) != 0.0))
    return 1e3 * float(t[index] - t[new[-1]]) if new.size else math.nan


def _max_tilt_deg(rows: dict, span) -> float:
    """The largest tilt of the vehicle [deg] (the angle of its thrust axis from the vertical,
    ``acos(cos roll cos pitch)``) over ``span``, in any state: what a failsafe let it do too."""
    roll, pitch = (np.asarray(rows[a], dtype=float)[span] for a in ("roll", "pitch"))
    cosine = np.cos(roll) * np.cos(pitch)
    cosine = cosine[np.isfinite(cosine)]
    return float(np.degrees(np.arccos(np.clip(cosine.min(), -1.0, 1.0)))) if cosine.size else math.nan


def _reengaged_after(t, active, window: Window, after) -> float | None:
    """Seconds after the fault ended at which the service was ACTIVE again for good (0 when it
    never left; None when it was not ACTIVE at the end of the recovery)."""
    span = (t >= window.onset) & (t < window.onset + FAULT_S + RECOVER_S)
    if not span.any() or not active[span][-1]:
        return None
    if active[span].all():
        return 0.0
    last_inactive = np.flatnonzero(span & ~active)[-1]
    return max(0.0, float(t[last_inactive + 1] - (window.onset + FAULT_S)))


def records_check(log_dir: Path, lines: list[str], rows: dict) -> dict:
    """The records against the service's own counters (its exit report)."""
    from ni_mav.bench.fuzz import _counters

    counters = _counters(lines)
    link, loop = counters.get("link", {}), counters.get("loop", {})
    tlog = sum(_tlog_packets(p) for p in sorted(log_dir.glob("*.tlog")))
    expected = link.get("received", 0) + link.get("sent", 0)
    not_written = any("records not written" in line for line in lines)
    return {"tlog_packets": tlog, "received_plus_sent": expected, "csv_rows": int(len(rows["t"])),
            "loop_ticks": loop.get("ticks"), "write_errors": not_written,
            "complete": (not not_written and tlog == expected and loop.get("ticks") == len(rows["t"]))}


def _tlog_packets(path: Path) -> int:
    """Packets in a ``.tlog``, read with pymavlink as ``mavlogdump.py`` does."""
    from pymavlink import mavutil

    log = mavutil.mavlink_connection(str(path), dialect="all", robust_parsing=True)
    count = 0
    while log.recv_match(blocking=False) is not None:
        count += 1
    log.close()
    return count


def outcome(result: dict) -> str:
    """One window's outcome in words."""
    if result["failsafes"] == 0 and result["active_fraction"] > 0.99:
        return "kept flying"
    if result["failsafes"] == 0:
        return f"ACTIVE {100 * result['active_fraction']:.0f} % of the window"
    text = f"failsafe after {result['failsafe_after_ms']:.0f} ms"
    since = result.get("failsafe_after_last_sample_ms")
    if since is not None and "stale" in (result["failsafe_reason"] or ""):
        text = f"failsafe {since:.0f} ms after the last sample"
    if result["failsafe_reason"]:
        text += f" ({result['failsafe_reason']})"
    if result["failsafes"] > 1:
        text += f", {result['failsafes']} failsafes"
    return text


def link_table(result: dict) -> str:
    """The windows as Markdown, then the records check."""
    lines = ["| fault | direction | outcome | re-engaged after the fault | RMS / max error "
             "while ACTIVE [deg] | largest tilt [deg] | ticks / samples |",
             "|---|---|---|---|---:|---:|---:|"]
    for w in result["windows"]:
        back = w["reengaged_after_s"]
        back = "never left" if back == 0.0 else ("NO" if back is None else f"{back:.1f} s")
        fault = w["fault"] if w["fault"] == "clean" else f"{w['fault']} ({DESCRIPTIONS[w['fault']]})"
        lines.append(f"| {fault} | {w['direction']} | {outcome(w)} | {back} | "
                     f"{w['rms_deg']:.2f} / {w['max_deg']:.2f} | {w['max_tilt_deg']:.1f} | "
                     f"{w['rows']} / {w['samples']} |")
    r = result["records"]
    lines += ["", f"records: {r['tlog_packets']} tlog packets for {r['received_plus_sent']} "
                  f"received + sent, {r['csv_rows']} CSV rows for {r['loop_ticks']} loop ticks, "
                  f"write errors: {'yes' if r['write_errors'] else 'none'} -> "
                  f"{'complete' if r['complete'] else 'INCOMPLETE'}"]
    return "\n".join(lines)


def passed(result: dict) -> bool:
    """Exit 0: the service flew to the end and exited 0, engaged before the first window, came
    back after every fault, and its records are complete."""
    return bool(result["reached_active"] and result["alive_at_end"] and result["exit_code"] == 0
                and result["engaged_before_first"] and result["records"]["complete"]
                and all(w["reengaged_after_s"] is not None for w in result["windows"]))


def main(config_path: str, faults, directions, seed: int, json_path) -> int:
    """``ni-mav bench link``: run, print the table, write JSON; exit 1 unless :func:`passed`."""
    from ni_mav.bench.table import ProgressBar, write_json

    windows = plan(faults, directions)
    end = windows[-1].onset + FAULT_S + RECOVER_S
    bar = ProgressBar(int(math.ceil(end)), "bench link")
    last = [0]

    def progress(elapsed: float, total: float) -> None:
        k = int(elapsed)
        if k > last[0]:
            index = min(len(windows) - 1, max(0, int((elapsed - FIRST_ONSET_S) // (FAULT_S + RECOVER_S))))
            bar.advance(k - last[0], note=windows[index].name if elapsed >= FIRST_ONSET_S else "engaging")
            last[0] = k

    with tempfile.TemporaryDirectory(prefix="ni-mav-bench-link-") as tmp:
        result = run_link_faults(Path(config_path), windows, Path(tmp), seed, progress)
    bar.close()
    print(f"# ni-mav bench link ({len(windows) - 1} faults on the {LINK} link, {FAULT_S:g} s each, "
          f"{RECOVER_S:g} s clean after; seed {seed})\n")
    print(link_table(result))
    if not result["reached_active"]:
        print("\nthe service never reached ACTIVE; its output:\n  " + "\n  ".join(result["output_tail"]))
    if json_path:
        print(f"json: {write_json(json_path, result)}", file=sys.stderr)
    return 0 if passed(result) else 1


__all__ = ["DIRECTIONS", "FAULTS", "FAULT_S", "RECOVER_S", "Window", "link_table", "main", "outcome",
           "passed", "plan", "records_check", "run_link_faults", "sitl_time", "window_results"]

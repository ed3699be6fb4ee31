"""``ni-mav bench soak``: the service flying for minutes against the SITL, watched for leaks and drift.

``ni-mav-sitl --realtime`` and ``ni-mav run`` run as separate processes over loopback UDP, the
SITL under SCHED_FIFO above the service (an autopilot has a processor of its own; on a shared
2-core machine the service's real-time loop otherwise stalled it). The service flies a
repeating step script (roll and pitch +-10 deg, a step every 2 s, written into a copy of the
config) with its velocity-free altitude hold (``[thrust] mode = "altitude"``: in ``"hover"`` the
open-loop collective lets the height wander by a few cm/s, and from 10 m a long flight reaches
the ground), and with a size cap on its records (``[log] max_file_mb``) so that the run also
exercises the rotation. Every ``window_s`` the bench samples the service process from ``/proc``: resident
memory (``VmRSS``), open file descriptors, threads; its asyncio task count from the ``tasks=``
field of its sd_notify STATUS line (the bench listens on ``$NOTIFY_SOCKET``); and the size of its
log directory. At the end it reads the loop CSV parts and gives, per window, the period error and
the ATTITUDE-to-command latency (p50 / p99).

It fails (exit 1) when a resource leaks or the service dies:

* resident memory grows faster than :data:`MAX_RSS_SLOPE_KB_PER_MIN` (least-squares slope over
  the windows after the first, which holds the start-up),
* the file descriptors or asyncio tasks at the end exceed those after the first window, or
* the service stopped before the end or exited non-zero, or
* the flight was lost: the service is not ACTIVE at the end, or was ACTIVE for less than
  :data:`MIN_ACTIVE_FRACTION` of the time from its first engagement on (from the loop CSVs).

It exits 3 when only the timing drifted: the median period error of the last window exceeds the
first's by more than :data:`MAX_PERIOD_DRIFT_S`. That is wall-clock timing, so on a shared machine
it also measures the neighbours' load; on a dedicated companion it is a finding (a growing heap
slowing the loop, a log device filling up). Exit 3 keeps the two apart.

Failsafes are reported with their reasons. One that hands back and re-engages does not fail the
soak by itself (on a shared machine a stale attitude under load is the safety net working, not a
leak); one after which the flight does not resume does.
"""

from __future__ import annotations

import math
import os
import re
import socket
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

#: Largest growth of resident memory accepted [kB per minute].
MAX_RSS_SLOPE_KB_PER_MIN = 200.0
#: Largest rise of the median period error from the first window to the last [s].
MAX_PERIOD_DRIFT_S = 0.0002
#: Least share of the time from the first engagement on that the service must be ACTIVE.
MIN_ACTIVE_FRACTION = 0.9
#: Steps of the repeating script: one every this many seconds [s].
STEP_EVERY_S = 2.0
#: The one wall-clock check: it alone gives exit 3 rather than 1.
TIMING_CHECK = "period p50 drift [s]"
_TASKS = re.compile(r"tasks=(\d+)")
_TRANSITION = re.compile(r"[A-Z]+ -> ([A-Z]+)\b")


def soak_config(source: Path, minutes: float, target: Path, max_file_mb: float) -> Path:
    """A copy of ``source`` flying the repeating step script for ``minutes``, records capped."""
    from ni_mav.bench.timing import rate_config

    rate_config(source, _rate_of(source), target)
    text = target.read_text()
    text = re.sub(r'(?m)^(\s*mode\s*=\s*)"fixed"', r'\1"script"', text, count=1)
    text = re.sub(r'(?m)^(\s*mode\s*=\s*)"hover"', r'\1"altitude"', text, count=1)
    text = re.sub(r"(?m)^(\s*max_file_mb\s*=\s*)[0-9.]+", rf"\g<1>{max_file_mb:g}", text, count=1)
    steps = []
    angles = ((10.0, 0.0), (0.0, 10.0), (-10.0, 0.0), (0.0, -10.0))
    for k in range(int(minutes * 60.0 / STEP_EVERY_S) + 1):
        roll, pitch = angles[k % len(angles)]
        steps.append(f"[[reference.script]]\nat_s = {1.0 + k * STEP_EVERY_S:g}\n"
                     f"roll_deg = {roll:g}\npitch_deg = {pitch:g}\nyaw_deg = 0.0\n")
    target.write_text(text + "\n" + "\n".join(steps))
    return target


def _rate_of(source: Path) -> float:
    match = re.search(r"(?m)^\s*rate_hz\s*=\s*([0-9.]+)", source.read_text())
    return float(match.group(1)) if match else 250.0


def proc_sample(pid: int) -> dict | None:
    """Resident memory [kB], open descriptors and threads of a process (None when gone)."""
    try:
        status = Path(f"/proc/{pid}/status").read_text()
        fds = len(os.listdir(f"/proc/{pid}/fd"))
    except OSError:
        return None
    fields = dict(line.split(":", 1) for line in status.splitlines() if ":" in line)
    return {"rss_kb": int(fields["VmRSS"].split()[0]), "fds": fds,
            "threads": int(fields["Threads"].strip())}


def directory_bytes(directory: Path) -> int:
    return sum(p.stat().st_size for p in directory.glob("*") if p.is_file())


class StatusListener:
    """Receives the service's sd_notify datagrams; keeps the latest ``tasks=`` it reported."""

    def __init__(self, path: Path) -> None:
        self.path = str(path)
        self.sock = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
        self.sock.bind(self.path)
        self.sock.setblocking(False)
        self.tasks: int | None = None
        self.ready = False

    def poll(self) -> None:
        while True:
            try:
                data = self.sock.recv(65536).decode(errors="replace")
            except BlockingIOError:
                return
            self.ready = self.ready or "READY=1" in data
            match = _TASKS.search(data)
            if match:
                self.tasks = int(match.group(1))

    def close(self) -> None:
        self.sock.close()


def run_soak(config_path: Path, minutes: float, window_s: float, workdir: Path,
             max_file_mb: float = 1.0, progress=None) -> dict:
    """Fly for ``minutes`` and sample every ``window_s`` (module docstring); the results."""
    from ni_mav.bench.timing import _Lines, stop_process
    from sitl.testing import running_sitl

    config = soak_config(config_path, minutes, workdir / "ni-mav-soak.toml", max_file_mb)
    log_dir = workdir / "logs"
    listener = StatusListener(workdir / "notify.sock")
    samples, started, before_stop = [], None, []
    # The SITL stands in for an autopilot on its own processor: above the service's SCHED_FIFO
    # priority, so that the companion under test cannot stall the vehicle (ni-mav-sitl
    # --realtime; where it is not permitted the SITL says so and runs as before).
    with running_sitl(truth_log=False, extra_args=["--realtime"]) as vehicle:
        command = [sys.executable, "-m", "ni_mav", "run", str(config), "--connect",
                   vehicle.companion_url, "--log-dir", str(log_dir),
                   "--duration", f"{minutes * 60 + 120:g}"]
        env = {**os.environ, "PYTHONUNBUFFERED": "1", "NOTIFY_SOCKET": listener.path}
        service = subprocess.Popen(command, stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                                   text=True, bufsize=1, env=env)
        output = _Lines(service)
        try:
            active = output.wait_for(re.compile(r"-> ACTIVE"), 60.0, service)
            started = time.monotonic()
            windows = max(1, int(round(minutes * 60.0 / window_s)))
            for k in range(1, windows + 1):
                while time.monotonic() < started + k * window_s and service.poll() is None:
                    listener.poll()
                    time.sleep(0.2)
                listener.poll()
                sample = proc_sample(service.pid)
                if sample is None:
                    break
                samples.append({"t_s": time.monotonic() - started, **sample,
                                "tasks": listener.tasks, "records_bytes": directory_bytes(log_dir)})
                if progress is not None:
                    progress(k, windows, samples[-1])
            alive = service.poll() is None
            before_stop = list(output.lines)
        finally:
            stop_process(service, timeout=30.0)
            output.thread.join(5.0)
            listener.close()
    loop = window_statistics(log_dir, window_s, _rate_of(config))
    active_s, flown_s = flight_time(log_dir, _rate_of(config))
    last_state = state_before_stop(before_stop)
    result = {"minutes": minutes, "window_s": window_s, "reached_active": active,
              "alive_at_end": alive, "exit_code": service.returncode, "samples": samples,
              "windows": loop, "active_s": active_s, "flown_s": flown_s,
              "last_state": last_state, "record_files": len(list(log_dir.glob("*"))),
              "failsafes": sum("-> FAILSAFE" in line for line in output.lines),
              "transitions": output.transitions(),
              # what the service said of the autopilot (requests, refusals, its STATUSTEXTs):
              # why it did or did not re-engage after a failsafe
              "autopilot_lines": [line for line in output.lines if any(
                  word in line for word in ("requesting", "refused", "autopilot:", "arming"))][-60:],
              "output_tail": output.lines[-10:]}
    result["verdict"] = verdict(result)
    return result


def _loop_rows(log_dir: Path):
    from ni_mav.records import read_loop_csv

    t, states, period, latency = [], [], [], []
    for part in sorted(log_dir.glob("*.csv"), key=lambda p: p.stat().st_mtime):
        columns = read_loop_csv(part)
        t += list(columns["t"])
        states += list(columns["state"])
        period += list(columns["period"])
        latency += list(columns["latency"])
    order = np.argsort(np.asarray(t, dtype=float), kind="stable")
    return (np.asarray(t, dtype=float)[order], np.asarray(states, dtype=object)[order],
            np.asarray(period, dtype=float)[order], np.asarray(latency, dtype=float)[order])


def state_before_stop(lines: list[str]) -> str | None:
    """The service's state in its last transition line (``... OLD -> NEW: why``)."""
    for line in reversed(lines):
        match = _TRANSITION.search(line)
        if match:
            return match.group(1)
    return None


def flight_time(log_dir: Path, rate_hz: float) -> tuple[float, float]:
    """``(ACTIVE time, time from the first ACTIVE tick to the last tick)`` [s] from every loop
    CSV part (``STOPPED`` rows, after the bench's own shutdown, are not counted)."""
    t, states, period, _ = _loop_rows(log_dir)
    running = states != "STOPPED"
    t, states, period = t[running], states[running], period[running]
    active = states == "ACTIVE"
    if not np.any(active):
        return 0.0, 0.0
    first = int(np.argmax(active))
    # each tick's measured period is the time it stood for (a tick count would assume the rate)
    period = np.where(np.isfinite(period), period, 1.0 / rate_hz)
    return float(np.sum(period[active][1:])), float(t[-1] - t[first])


def window_statistics(log_dir: Path, window_s: float, rate_hz: float) -> list[dict]:
    """Per window of ACTIVE time: period error and latency p50 / p99 [s], from every CSV part."""
    t, states, period, latency = _loop_rows(log_dir)
    active = states == "ACTIVE"
    t, period, latency = t[active], period[active], latency[active]
    if not t.size:
        return []
    error = np.abs(period - 1.0 / rate_hz)
    out = []
    for start in np.arange(t[0], t[-1], window_s):
        rows = (t >= start) & (t < start + window_s)
        if np.count_nonzero(rows) < 10:
            continue
        lat = latency[rows][np.isfinite(latency[rows])]
        out.append({"from_s": float(start - t[0]), "ticks": int(np.count_nonzero(rows)),
                    "period_error_p50": float(np.percentile(error[rows], 50)),
                    "period_error_p99": float(np.percentile(error[rows], 99)),
                    "latency_p50": float(np.percentile(lat, 50)) if lat.size else math.nan,
                    "latency_p99": float(np.percentile(lat, 99)) if lat.size else math.nan})
    return out


def verdict(result: dict) -> dict:
    """The pass/fail checks of the module docstring, each with its measured value."""
    samples, windows = result["samples"], result["windows"]
    checks = {"service ran to the end": bool(result["reached_active"] and result["alive_at_end"]
                                             and result["exit_code"] == 0),
              "ACTIVE at the end": (result.get("last_state") or "-",
                                    result.get("last_state") == "ACTIVE")}
    flown = result.get("flown_s") or 0.0
    fraction = result.get("active_s", 0.0) / flown if flown > 0 else math.nan
    checks["time ACTIVE [%]"] = (100.0 * fraction, bool(fraction >= MIN_ACTIVE_FRACTION))
    later = samples[1:] if len(samples) > 2 else samples
    slope = math.nan
    if len(later) >= 2:
        minutes = np.array([s["t_s"] for s in later]) / 60.0
        slope = float(np.polyfit(minutes, [s["rss_kb"] for s in later], 1)[0])
    checks["rss slope [kB/min]"] = (slope, not slope > MAX_RSS_SLOPE_KB_PER_MIN)
    drift = windows[-1]["period_error_p50"] - windows[0]["period_error_p50"] if windows else math.nan
    timing_ok = not drift > MAX_PERIOD_DRIFT_S
    checks[TIMING_CHECK] = (drift, timing_ok)
    if samples:
        first, last = samples[0], samples[-1]
        checks["fds first -> last"] = (f"{first['fds']} -> {last['fds']}", last["fds"] <= first["fds"])
        tasks_ok = first["tasks"] is None or last["tasks"] is None or last["tasks"] <= first["tasks"]
        checks["asyncio tasks first -> last"] = (f"{first['tasks']} -> {last['tasks']}", tasks_ok)
    resources_ok = all(v if isinstance(v, bool) else v[1]
                       for name, v in checks.items() if name != TIMING_CHECK)
    return {"passed": resources_ok and timing_ok, "resources_passed": resources_ok,
            "timing_passed": timing_ok,
            "checks": {k: (v if isinstance(v, bool) else list(v)) for k, v in checks.items()}}


def soak_table(result: dict) -> str:
    """Per-window samples and loop statistics as Markdown, then the checks."""
    lines = ["| window end [s] | RSS [MB] | fds | threads | asyncio tasks | records [MB] | "
             "period err p50 / p99 [µs] | latency p50 / p99 [ms] |",
             "| ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: |"]
    for k, sample in enumerate(result["samples"]):
        loop = result["windows"][k] if k < len(result["windows"]) else None
        period = "-" if loop is None else \
            f"{1e6 * loop['period_error_p50']:.0f} / {1e6 * loop['period_error_p99']:.0f}"
        latency = "-" if loop is None else \
            f"{1e3 * loop['latency_p50']:.2f} / {1e3 * loop['latency_p99']:.2f}"
        lines.append(f"| {sample['t_s']:.0f} | {sample['rss_kb'] / 1024:.1f} | {sample['fds']} | "
                     f"{sample['threads']} | {sample['tasks'] if sample['tasks'] is not None else '?'} | "
                     f"{sample['records_bytes'] / 1e6:.2f} | {period} | {latency} |")
    lines += ["", "| check | measured | pass |", "| --- | --- | --- |"]
    for name, value in result["verdict"]["checks"].items():
        measured, ok = ("-", value) if isinstance(value, bool) else value
        if isinstance(measured, float):
            measured = f"{measured:.3g}"
        lines.append(f"| {name} | {measured} | {'yes' if ok else 'NO'} |")
    return "\n".join(lines)


def main(config_path: str, minutes: float, window_s: float, json_path, max_file_mb: float) -> int:
    """``ni-mav bench soak``: run, print the tables, write JSON.

    Returns 0 when every check passed, 1 when a resource leaked or the service died, 3 when only
    the timing drifted.
    """
    from ni_mav.bench.table import ProgressBar, write_json

    windows = max(1, int(round(minutes * 60.0 / window_s)))
    bar = ProgressBar(windows, "bench soak")

    def progress(k, total, sample):
        bar.advance(1, note=f"{k}/{total}: RSS {sample['rss_kb'] / 1024:.1f} MB, "
                            f"{sample['fds']} fds")

    with tempfile.TemporaryDirectory(prefix="ni-mav-bench-soak-") as tmp:
        result = run_soak(Path(config_path), minutes, window_s, Path(tmp), max_file_mb, progress)
    bar.close()
    print(f"# ni-mav bench soak ({minutes:g} min, a sample every {window_s:g} s, records capped at "
          f"{max_file_mb:g} MB per file: {result['record_files']} files)\n")
    print(soak_table(result))
    print(f"\nfailsafes: {result['failsafes']}" + "".join(
        f"\n  {line}" for line in result["transitions"] if "FAILSAFE" in line))
    if not result["reached_active"]:
        print("\nthe service never reached ACTIVE; its output:\n  " + "\n  ".join(result["output_tail"]))
    if json_path:
        print(f"json: {write_json(json_path, result)}", file=sys.stderr)
    verdict_ = result["verdict"]
    if not verdict_["resources_passed"]:
        return 1
    if not verdict_["timing_passed"]:
        print("\nonly the timing drifted (exit 3): on a shared machine that is also the neighbours' "
              "load; rerun on an idle or dedicated machine before reading it as a finding")
        return 3
    return 0


__all__ = ["MAX_PERIOD_DRIFT_S", "MAX_RSS_SLOPE_KB_PER_MIN", "MIN_ACTIVE_FRACTION", "TIMING_CHECK",
           "directory_bytes", "flight_time", "main", "state_before_stop",
           "proc_sample", "run_soak", "soak_config", "soak_table", "verdict", "window_statistics"]

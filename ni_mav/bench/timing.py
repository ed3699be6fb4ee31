"""``ni-mav bench timing``: the service's real-time behaviour against the SITL over loopback UDP.

For each loop rate: start ``ni-mav-sitl`` (:func:`sitl.testing.running_sitl`, free ports), start
``ni-mav run`` as a separate process with a temporary copy of the config at that rate and a log
directory, wait for it to reach ACTIVE (the SITL accepted OFFBOARD and the NI law flies), measure
for ``seconds``, stop it with SIGTERM (an orderly hand-back) and read its per-loop CSV
(:data:`ni_mav.records.CSV_COLUMNS`):

* period error ``|period - 1/rate|`` of the ACTIVE ticks: p50 / p99 / max [s], and overruns;
* latency ``command sent - ATTITUDE arrival`` (the ``latency`` column) p50 / p99 [s]: the age of
  the newest attitude sample when the command goes out, so it includes the wait for the tick;
* CPU time of the service (and of the SITL) as a share of one core over the measured window,
  from ``/proc/<pid>/stat`` (utime + stime);
* the ATTITUDE rate the service measured while configuring, and the rate of fresh samples the
  loop consumed while ACTIVE (ticks whose attitude differs from the previous tick's);
* the samples the loop did not run on: ``sample_gaps`` (consecutive ACTIVE ticks whose
  ``time_boot_ms`` differ by more than 1.5 periods: a sample was never used, or never sent) and
  ``deadline_ticks`` (ticks on a sample already used: the stream paused);
* the cost of flushing the records every :data:`ni_mav.records.FLUSH_INTERVAL_S` (what bounds
  the records a SIGKILL loses), measured on its own (:func:`records_flush_cost`): a flush per
  flush interval of 250 Hz rows and packets, p50 / p99 / max [s] and the share of one core.

The SITL stands in for the flight controller, which has a CPU of its own. With
``sitl_pacing="precise"`` (the default here) it steps on time to a few microseconds
(``ni-mav-sitl --pacing precise``), so that the period measured is the service's, not asyncio's
millisecond timer in the SITL. With ``load`` > 0 that many busy processes run on the machine
during the measured window, and the SITL is given SCHED_FIFO (when permitted) so that the load
falls on the companion's side only; whether it was, and the scheduling policy the service got,
are in the results.
"""

from __future__ import annotations

import os
import re
import signal
import subprocess
import sys
import tempfile
import threading
import time
from contextlib import contextmanager
from pathlib import Path

import numpy as np

#: Longest wait for the service to reach ACTIVE [s] (imports, HEARTBEAT, 1 s rate measurement,
#: 1 s of set-points before OFFBOARD; generous for a loaded machine).
ACTIVE_TIMEOUT_S = 60.0
_ACTIVE_LINE = re.compile(r"-> ACTIVE")
_RATE_LINE = re.compile(r"ATTITUDE rate measured: ([0-9.]+) Hz")
#: SCHED_FIFO priority given to the SITL under ``--load`` (above the service's default 50: the
#: flight controller is another CPU, which the companion's load cannot delay).
SITL_PRIORITY = 60


def process_cpu_seconds(pid: int) -> float | None:
    """User + system CPU time of a process so far [s] (``/proc/<pid>/stat``; None elsewhere)."""
    try:
        with open(f"/proc/{pid}/stat") as handle:
            fields = handle.read().rsplit(")", 1)[1].split()
    except OSError:
        return None
    # Fields after the command name: state is index 0, utime 11, stime 12 (man 5 proc: 14, 15).
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def rate_config(source: Path, rate_hz: float, target: Path, realtime: str | None = None) -> Path:
    """Copy of the service config ``source`` at ``rate_hz`` (and ``[loop] realtime``, when
    given), with absolute airframe path and no [log] dir (the command line gives one)."""
    text = source.read_text()
    text = re.sub(r"(?m)^(\s*rate_hz\s*=\s*)[0-9.eE+-]+", rf"\g<1>{rate_hz:g}", text, count=1)
    if realtime is not None:
        line = f'realtime = "{realtime}"'
        text, found = re.subn(r'(?m)^\s*realtime\s*=\s*"[^"]*"', line, text, count=1)
        if not found:
            text = re.sub(r"(?m)^(\s*rate_hz\s*=.*)$", rf"\g<1>\n{line}", text, count=1)
    text = re.sub(r'(?m)^(\s*dir\s*=\s*)"[^"]*"', r'\1""', text)

    def absolute(match: re.Match) -> str:
        path = Path(match.group(2))
        resolved = path if path.is_absolute() else (source.parent / path).resolve()
        return f'{match.group(1)}"{resolved}"' if resolved.exists() else match.group(0)

    text = re.sub(r'(?m)^(\s*file\s*=\s*)"([^"]+)"', absolute, text, count=1)
    target.write_text(text)
    return target


class _Lines:
    """Collect a child's stdout lines in a thread; :meth:`wait_for` a pattern."""

    def __init__(self, process: subprocess.Popen) -> None:
        self.lines: list[str] = []
        self.thread = threading.Thread(target=self._read, args=(process,), daemon=True)
        self.thread.start()

    def _read(self, process) -> None:
        for line in process.stdout:
            self.lines.append(line.rstrip("\n"))

    def transitions(self) -> list[str]:
        """The state transitions ``ni-mav run`` printed (``HH:MM:SS OLD -> NEW: reason``)."""
        return [line for line in self.lines if " -> " in line and line[:2].isdigit()]

    def wait_for(self, pattern: re.Pattern, timeout: float, process) -> bool:
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            if any(pattern.search(line) for line in self.lines):
                return True
            if process.poll() is not None:
                return any(pattern.search(line) for line in self.lines)
            time.sleep(0.02)
        return False


@contextmanager
def cpu_hogs(count: int):
    """``count`` processes that spin on the CPU (nice 0) until the block ends."""
    hogs = [subprocess.Popen([sys.executable, "-c", "while True: pass"]) for _ in range(count)]
    try:
        yield hogs
    finally:
        for hog in hogs:
            hog.kill()
        for hog in hogs:
            hog.wait(5.0)


def make_realtime(pid: int, priority: int) -> bool:
    """Give process ``pid`` SCHED_FIFO at ``priority``; False when not permitted."""
    try:
        os.sched_setscheduler(pid, os.SCHED_FIFO, os.sched_param(priority))
    except (OSError, AttributeError):
        return False
    return True


def scheduling_policy(pid: int) -> str | None:
    """``"SCHED_FIFO"``, ``"SCHED_OTHER"``, ... of a process (None when it is gone)."""
    try:
        policy = os.sched_getscheduler(pid)
    except OSError:
        return None
    names = {getattr(os, name): name for name in ("SCHED_OTHER", "SCHED_FIFO", "SCHED_RR",
                                                  "SCHED_BATCH", "SCHED_IDLE") if hasattr(os, name)}
    return names.get(policy & ~getattr(os, "SCHED_RESET_ON_FORK", 0), str(policy))


def measure_rate(config_path: Path, rate_hz: float, seconds: float, workdir: Path,
                 sitl_pacing: str = "precise", load: int = 0, realtime: str | None = None) -> dict:
    """Run SITL + service at one rate and return the measurements (see the module docstring)."""
    from sitl.testing import running_sitl

    config = rate_config(config_path, rate_hz, workdir / f"ni-mav-{rate_hz:g}hz.toml", realtime)
    load_before = os.getloadavg()[0]
    log_dir = workdir / f"logs-{rate_hz:g}hz-load{load}"
    with running_sitl(truth_log=False, extra_args=("--pacing", sitl_pacing)) as vehicle:
        sitl_realtime = make_realtime(vehicle.process.pid, SITL_PRIORITY) if load else False
        command = [sys.executable, "-m", "ni_mav", "run", str(config), "--connect",
                   vehicle.companion_url, "--log-dir", str(log_dir),
                   "--duration", f"{seconds + ACTIVE_TIMEOUT_S:g}"]
        service = subprocess.Popen(command, stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                                   text=True, bufsize=1, env={**os.environ, "PYTHONUNBUFFERED": "1"})
        output = _Lines(service)
        try:
            active = output.wait_for(_ACTIVE_LINE, ACTIVE_TIMEOUT_S, service)
            policy = scheduling_policy(service.pid)
            with cpu_hogs(load):
                window = _cpu_window(service.pid, vehicle.process.pid, seconds)
        finally:
            stop_process(service)
            output.thread.join(5.0)
    csv_path = next(iter(sorted(log_dir.glob("*.csv"))), None)
    result = {"rate_hz": rate_hz, "seconds": seconds, "reached_active": active,
              "sitl_pacing": sitl_pacing, "load_processes": load, "sitl_realtime": sitl_realtime,
              "service_policy": policy,
              "load_average_1min": [load_before, os.getloadavg()[0]],
              "exit_code": service.returncode, **window,
              "service_attitude_rate_hz": _reported_rate(output.lines),
              "csv": str(csv_path) if csv_path else None, "output_tail": output.lines[-12:]}
    if csv_path is not None:
        result.update(loop_statistics(csv_path, rate_hz))
    return result


def _cpu_window(service_pid: int, sitl_pid: int, seconds: float) -> dict:
    started = time.monotonic()
    service0, sitl0 = process_cpu_seconds(service_pid), process_cpu_seconds(sitl_pid)
    time.sleep(seconds)
    wall = time.monotonic() - started
    service1, sitl1 = process_cpu_seconds(service_pid), process_cpu_seconds(sitl_pid)

    def share(a, b):
        return None if a is None or b is None else (b - a) / wall

    return {"window_s": wall, "service_cpu_share": share(service0, service1),
            "sitl_cpu_share": share(sitl0, sitl1)}


def stop_process(process: subprocess.Popen, timeout: float = 15.0) -> None:
    """SIGTERM (the service's orderly hand-back), then SIGKILL after ``timeout`` [s]."""
    if process.poll() is None:
        process.send_signal(signal.SIGTERM)
        try:
            process.wait(timeout)
        except subprocess.TimeoutExpired:
            process.kill()
            process.wait(5.0)


def _reported_rate(lines: list[str]) -> float | None:
    for line in reversed(lines):
        match = _RATE_LINE.search(line)
        if match:
            return float(match.group(1))
    return None


def loop_statistics(csv_path: Path, rate_hz: float, state: str = "ACTIVE") -> dict:
    """Period error, overruns, latency and fresh-sample rate of the ``state`` ticks of a loop CSV."""
    from ni_mav.records import read_loop_csv

    columns = read_loop_csv(csv_path)
    rows = np.array([s == state for s in columns.get("state", [])], dtype=bool)
    count = int(np.count_nonzero(rows))
    stats = {"state_measured": state, "ticks": count}
    if count < 2:
        return stats
    t = np.asarray(columns["t"])[rows]
    boot_step = np.diff(np.asarray(columns["boot_ms"])[rows]) / 1000.0
    period_error = np.abs(np.asarray(columns["period"])[rows] - 1.0 / rate_hz)
    latency = np.asarray(columns["latency"])[rows]
    latency = latency[np.isfinite(latency)]
    attitude = np.column_stack([np.asarray(columns[k])[rows] for k in ("roll", "pitch", "yaw")])
    fresh = int(np.count_nonzero(np.any(np.diff(attitude, axis=0) != 0.0, axis=1)))
    duration = float(t[-1] - t[0])
    stats.update({
        "duration_s": duration,
        "tick_rate_hz": (count - 1) / duration if duration > 0 else None,
        "period_error_p50": float(np.percentile(period_error, 50)),
        "period_error_p99": float(np.percentile(period_error, 99)),
        "period_error_max": float(np.max(period_error)),
        "overruns": int(np.sum(np.asarray(columns["overrun"])[rows])),
        "latency_p50": float(np.percentile(latency, 50)) if latency.size else None,
        "latency_p99": float(np.percentile(latency, 99)) if latency.size else None,
        "fresh_attitude_rate_hz": fresh / duration if duration > 0 else None,
        "sample_gaps": int(np.count_nonzero(boot_step > 1.5 / rate_hz)),
        "deadline_ticks": int(np.count_nonzero(boot_step == 0.0)),
    })
    return stats


# ------------------------------------------------------------------------------------ report
def records_flush_cost(directory: Path, rate_hz: float = 250.0, seconds: float = 10.0) -> dict:
    """Time :meth:`ni_mav.records.Records.flush_due` as the service calls it: one CSV row and two
    packets (ATTITUDE in, a set-point out) per tick, ``seconds`` of ticks at ``rate_hz``."""
    from ni_mav.records import FLUSH_INTERVAL_S, LoopRow, Records

    records = Records.open(directory, stem="flush-cost")
    row = LoopRow(t=0.0, state="ACTIVE", attitude=(0.01, -0.02, 0.3), reference=(0.0, 0.0, 0.3),
                  torque=(0.1, -0.1, 0.0), filter_state=(0.2, 0.1, 0.0), thrust=0.44,
                  period=1.0 / rate_hz, latency=0.001, overrun=False, boot_ms=123456.0)
    packet = bytes(range(40))
    costs = []
    for tick in range(int(rate_hz * seconds)):
        records.record_row(row)
        records.record_packet(packet)
        records.record_packet(packet)
        start = time.perf_counter()
        if records.flush_due(tick / rate_hz):
            costs.append(time.perf_counter() - start)
    records.close()
    costs = np.asarray(costs)
    return {"flush_interval_s": FLUSH_INTERVAL_S, "flushes": int(costs.size),
            "flush_p50_s": float(np.percentile(costs, 50)),
            "flush_p99_s": float(np.percentile(costs, 99)), "flush_max_s": float(costs.max()),
            "core_share": float(costs.sum() / seconds)}


def timing_table(results: list[dict]) -> str:
    """Markdown table of :func:`measure_rate` results (times in us / ms, CPU in %)."""
    from ni_mav.bench.table import Column, records_table

    us, ms, pct = 1e6, 1e3, 100.0
    columns = (Column("rate [Hz]", "rate_hz", 1.0, "{:g}"),
               Column("ACTIVE", "reached_active"),
               Column("ticks", "ticks", 1.0, "{:.0f}"),
               Column("tick rate [Hz]", "tick_rate_hz", 1.0, "{:.1f}"),
               Column("period err p50 [us]", "period_error_p50", us, "{:.0f}"),
               Column("p99 [us]", "period_error_p99", us, "{:.0f}"),
               Column("max [us]", "period_error_max", us, "{:.0f}"),
               Column("overruns", "overruns", 1.0, "{:.0f}"),
               Column("latency p50 [ms]", "latency_p50", ms, "{:.2f}"),
               Column("latency p99 [ms]", "latency_p99", ms, "{:.2f}"),
               Column("service CPU [% core]", "service_cpu_share", pct, "{:.1f}"),
               Column("SITL CPU [% core]", "sitl_cpu_share", pct, "{:.1f}"),
               Column("ATTITUDE rx [Hz]", "service_attitude_rate_hz", 1.0, "{:.0f}"),
               Column("fresh samples [Hz]", "fresh_attitude_rate_hz", 1.0, "{:.0f}"),
               Column("sample gaps", "sample_gaps", 1.0, "{:.0f}"),
               Column("deadline ticks", "deadline_ticks", 1.0, "{:.0f}"),
               Column("load", "load_processes", 1.0, "{:.0f}"),
               Column("service sched", lambda r: (r.get("service_policy") or "?").replace(
                   "SCHED_", "").lower()),
               Column("load avg", lambda r: max(r["load_average_1min"]), 1.0, "{:.1f}"))
    return records_table(results, columns)


def main(config_path: str, rates, seconds: float, json_path, keep_logs, machine: dict,
         profile: dict | None = None, sitl_pacing: str = "precise", loads=(0,),
         realtime: str | None = None) -> int:
    """``ni-mav bench timing``: measure every rate at every load, print the table, write JSON."""
    import shutil

    from ni_mav.bench.table import ProgressBar, write_json

    bar = ProgressBar(len(rates) * len(loads), "bench timing")
    results = []
    with tempfile.TemporaryDirectory(prefix="ni-mav-bench-timing-") as tmp:
        for load in loads:
            for rate in rates:
                bar.advance(0, note=f"{rate:g} Hz, load {load}: starting SITL and service")
                results.append(measure_rate(Path(config_path), rate, seconds, Path(tmp),
                                            sitl_pacing, load, realtime))
                bar.advance(1, note=f"{rate:g} Hz, load {load} done")
            if keep_logs:
                shutil.copytree(Path(tmp), Path(keep_logs), dirs_exist_ok=True)
        flush = records_flush_cost(Path(tmp))
    bar.close()
    print(f"# ni-mav bench timing ({seconds:g} s ACTIVE per rate; SITL pacing {sitl_pacing}; "
          f"{machine['nproc']} x {machine['cpu']}, Python {machine['python']})\n")
    print(timing_table(results))
    print(f"\nrecords flushed every {1000 * flush['flush_interval_s']:.0f} ms (bounds what a SIGKILL "
          f"loses): flush p50 {1e6 * flush['flush_p50_s']:.0f} us, p99 {1e6 * flush['flush_p99_s']:.0f} us, "
          f"max {1e6 * flush['flush_max_s']:.0f} us, {100 * flush['core_share']:.2f} % of a core")
    for result in results:
        if not result["reached_active"]:
            print(f"\n{result['rate_hz']:g} Hz: the service never reached ACTIVE; its output:\n  "
                  + "\n  ".join(result["output_tail"]))
    if json_path:
        path = write_json(json_path, {"machine": machine, "config": config_path,
                                      "seconds": seconds, "sitl_pacing": sitl_pacing,
                                      "loads": list(loads), "results": results,
                                      "records_flush": flush, "profile": profile})
        print(f"json: {path}", file=sys.stderr)
    return 0 if all(r["reached_active"] and r.get("ticks", 0) > 1 for r in results) else 1


__all__ = ["cpu_hogs", "loop_statistics", "main", "make_realtime", "measure_rate",
           "process_cpu_seconds", "rate_config", "records_flush_cost", "scheduling_policy",
           "stop_process", "timing_table"]

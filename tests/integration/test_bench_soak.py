"""``ni-mav bench soak``, short version: 21 s of flight against the real SITL, sampled every 7 s,
records capped at 0.25 MB per file so that they rotate (the README's figure is the long run; 21 s
keeps the whole test run within its 15-minute budget).

Only the resource checks are asserted. The period-error drift is wall-clock timing, which on a
shared test machine measures the neighbours too: the bench gives it exit 3, which this test
accepts and prints (the verdict's split is unit-tested in test_bench_soak_verdict.py)."""

from __future__ import annotations

import json
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from ni_mav.bench.soak import TIMING_CHECK

pytestmark = pytest.mark.integration


def test_twenty_seconds_of_flight_leak_nothing_and_the_records_rotate(tmp_path):
    out = tmp_path / "soak.json"
    run = subprocess.run([sys.executable, "-m", "ni_mav", "bench", "soak", "--minutes", "0.35",
                          "--window", "7", "--max-file-mb", "0.25", "--json", str(out)],
                         capture_output=True, text=True, timeout=300)
    result = json.loads(out.read_text())
    verdict = result["verdict"]
    assert run.returncode in (0, 3), run.stdout + run.stderr
    assert run.returncode == (0 if verdict["timing_passed"] else 3)
    assert verdict["resources_passed"], verdict
    assert result["reached_active"] and result["alive_at_end"] and result["exit_code"] == 0
    assert len(result["samples"]) == 3 and len(result["windows"]) >= 2
    assert result["record_files"] >= 4                      # rotated into parts
    first, last = result["samples"][0], result["samples"][-1]
    assert first["tasks"] is not None and last["tasks"] == first["tasks"]
    assert last["fds"] <= first["fds"]
    assert verdict["checks"]["rss slope [kB/min]"][1]
    assert verdict["checks"]["ACTIVE at the end"][1] and verdict["checks"]["time ACTIVE [%]"][1]
    print(f"measured: 21 s soak: RSS {first['rss_kb'] / 1024:.1f} -> {last['rss_kb'] / 1024:.1f} MB, "
          f"fds {first['fds']} -> {last['fds']}, tasks {first['tasks']} -> {last['tasks']}, "
          f"{result['record_files']} record files, failsafes {result['failsafes']}, "
          f"ACTIVE {verdict['checks']['time ACTIVE [%]'][0]:.1f} % of the flight, "
          f"period p50 drift {1e6 * verdict['checks'][TIMING_CHECK][0]:.0f} us (not asserted)")


def _children(pid: int) -> list[int]:
    found = []
    for stat in Path("/proc").glob("[0-9]*/stat"):
        try:
            fields = stat.read_text().rsplit(")", 1)[1].split()
        except OSError:
            continue
        if int(fields[1]) == pid:
            found.append(int(stat.parent.name))
    return found


def _alive(pid: int) -> bool:
    try:
        state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except OSError:
        return False
    return state != "Z"


def test_sigterm_stops_the_bench_and_the_processes_it_started(tmp_path):
    """`kill` on a running bench (systemd, a CI timeout): the SITL and the service go with it."""
    bench = subprocess.Popen([sys.executable, "-m", "ni_mav", "bench", "soak", "--minutes", "5",
                              "--window", "2"], stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                             text=True)
    try:
        deadline = time.monotonic() + 60.0
        children = []
        while time.monotonic() < deadline and len(children) < 2:     # the SITL and the service
            time.sleep(0.5)
            children = _children(bench.pid)
        assert len(children) >= 2, children
        time.sleep(3.0)
        bench.send_signal(signal.SIGTERM)
        assert bench.wait(timeout=60) == 128 + signal.SIGTERM
        deadline = time.monotonic() + 10.0
        while time.monotonic() < deadline and any(_alive(pid) for pid in children):
            time.sleep(0.2)
        assert not [pid for pid in children if _alive(pid)]
    finally:
        if bench.poll() is None:
            bench.kill()
        bench.communicate(timeout=10)

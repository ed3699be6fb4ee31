"""``ni-mav bench soak``, short version: one minute of flight against the real SITL, sampled every
15 s, records capped at 0.5 MB per file so that they rotate (the README's figure is 60 minutes;
one minute keeps the whole test run within its 15-minute budget)."""

from __future__ import annotations

import json
import subprocess
import sys

import pytest

pytestmark = pytest.mark.integration


def test_a_minute_of_flight_shows_no_leak_or_drift_and_the_records_rotate(tmp_path):
    out = tmp_path / "soak.json"
    run = subprocess.run([sys.executable, "-m", "ni_mav", "bench", "soak", "--minutes", "1",
                          "--window", "15", "--max-file-mb", "0.5", "--json", str(out)],
                         capture_output=True, text=True, timeout=300)
    result = json.loads(out.read_text())
    assert run.returncode == 0, run.stdout + run.stderr
    assert result["verdict"]["passed"], result["verdict"]
    assert result["reached_active"] and result["alive_at_end"] and result["exit_code"] == 0
    assert len(result["samples"]) == 4 and len(result["windows"]) >= 3
    assert result["record_files"] >= 6                      # rotated into parts
    first, last = result["samples"][0], result["samples"][-1]
    assert first["tasks"] is not None and last["tasks"] == first["tasks"]
    assert last["fds"] <= first["fds"]
    for check in ("rss slope [kB/min]", "period p50 drift [s]"):
        assert result["verdict"]["checks"][check][1], check
    print(f"measured: 1 min soak: RSS {first['rss_kb'] / 1024:.1f} -> {last['rss_kb'] / 1024:.1f} MB, "
          f"fds {first['fds']} -> {last['fds']}, tasks {first['tasks']} -> {last['tasks']}, "
          f"{result['record_files']} record files, failsafes {result['failsafes']}")

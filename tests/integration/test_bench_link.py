"""``ni-mav bench link``, short version, as a real process: the SITL and the service over loopback
UDP with 200 ms bursts on both directions of the companion link (the README's table is the full
bench: six faults on each direction; the faults' draws are unit-tested in test_impairment.py).

A 200 ms burst starves the loop of ATTITUDE past the 50 ms timeout: the service must fail safe
within a tick or two of the timeout, hand back, hold the vehicle up while the HOLD request may be
lost in the next burst, and re-engage once the link is clean. Nothing may be lost from the
records."""

from __future__ import annotations

import json
import subprocess
import sys

import pytest

pytestmark = pytest.mark.integration


def test_bursts_on_both_directions_fail_safe_hold_the_vehicle_up_and_re_engage(tmp_path):
    out = tmp_path / "link.json"
    run = subprocess.run([sys.executable, "-m", "ni_mav", "bench", "link", "--faults",
                          "burst-200ms", "--directions", "both", "--json", str(out)],
                         capture_output=True, text=True, timeout=240)
    assert run.returncode == 0, run.stdout + run.stderr
    result = json.loads(out.read_text())
    clean, burst = result["windows"]
    assert (clean["name"], burst["name"]) == ("clean", "burst-200ms both")
    assert clean["failsafes"] == 0 and clean["active_fraction"] > 0.99
    assert burst["failsafes"] >= 1 and "stale" in burst["failsafe_reason"]
    assert 50.0 <= burst["failsafe_after_last_sample_ms"] <= 80.0   # the 50 ms timeout, plus a tick
    assert burst["reengaged_after_s"] is not None and burst["reengaged_after_s"] <= 4.0
    # What the hand-back streams while the HOLD request may be lost in a burst is flown: it must
    # hold the vehicle up (zero torque, streamed before, let it roll to 127 deg here).
    assert burst["max_tilt_deg"] < 20.0
    assert burst["samples"] < 0.9 * clean["samples"]          # it did lose samples
    records = result["records"]
    assert records["complete"] and records["tlog_packets"] == records["received_plus_sent"]
    assert "| burst-200ms" in run.stdout and "bench link [" in run.stderr
    print("measured:", run.stdout)

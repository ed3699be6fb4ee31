"""``ni-mav bench link``, short version, as a real process: the SITL and the service over loopback
UDP with two link faults on both directions of the companion link (the README's table is the
full bench: six faults on each direction).

A 200 ms burst starves the loop of ATTITUDE past the 50 ms timeout: the service must fail safe
within a tick or two of the timeout, hand back, and re-engage once the link is clean. 20 % loss
leaves it 80 % of its samples: it must keep flying. Nothing may be lost from the records."""

from __future__ import annotations

import json
import subprocess
import sys

import pytest

pytestmark = pytest.mark.integration


def test_bursts_fail_safe_and_re_engage_and_random_loss_keeps_flying(tmp_path):
    out = tmp_path / "link.json"
    run = subprocess.run([sys.executable, "-m", "ni_mav", "bench", "link", "--faults",
                          "burst-200ms,loss-20%", "--directions", "both", "--json", str(out)],
                         capture_output=True, text=True, timeout=240)
    assert run.returncode == 0, run.stdout + run.stderr
    result = json.loads(out.read_text())
    clean, burst, loss = result["windows"]
    assert (clean["name"], burst["name"], loss["name"]) == ("clean", "burst-200ms both", "loss-20% both")
    assert clean["failsafes"] == 0 and clean["active_fraction"] > 0.99
    assert burst["failsafes"] >= 1 and "stale" in burst["failsafe_reason"]
    assert 50.0 <= burst["failsafe_after_ms"] <= 80.0          # the 50 ms timeout, plus a tick
    assert burst["reengaged_after_s"] is not None and burst["reengaged_after_s"] <= 4.0
    # What the hand-back streams while the HOLD request may be lost in a burst is flown: it must
    # hold the vehicle up (zero torque, streamed before, let it roll to 127 deg here).
    assert burst["max_tilt_deg"] < 20.0
    assert loss["failsafes"] == 0 and loss["active_fraction"] > 0.99
    assert loss["samples"] < 0.9 * clean["samples"]           # it did lose samples
    assert loss["max_deg"] < 3.0 * clean["max_deg"] + 1.0 and loss["max_tilt_deg"] < 15.0
    records = result["records"]
    assert records["complete"] and records["tlog_packets"] == records["received_plus_sent"]
    assert "| burst-200ms" in run.stdout and "bench link [" in run.stderr
    print("measured:", run.stdout)

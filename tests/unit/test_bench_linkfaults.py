"""``ni-mav bench link`` (ni_mav.bench.linkfaults): the plan, the windows' verdicts, the table."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from ni_mav.bench.linkfaults import (FAULT_S, FIRST_ONSET_S, RECOVER_S, FAULTS, _part_order,
                                     link_table, outcome, passed, plan, sitl_time, window_results)
from sitl.vehicle.faults import FaultSchedule


def test_the_plan_starts_clean_and_gives_every_fault_its_window():
    windows = plan(["loss-20%", "burst-200ms"], ["down", "up"])
    assert [w.name for w in windows] == ["clean", "loss-20% down", "loss-20% up",
                                         "burst-200ms down", "burst-200ms up"]
    assert windows[0].specs() == [] and windows[0].onset == FIRST_ONSET_S
    assert np.allclose(np.diff([w.onset for w in windows]), FAULT_S + RECOVER_S)
    burst = FaultSchedule.from_strings(windows[3].specs())
    t0 = windows[3].onset
    assert burst.state(t0 + 0.1).loss_probability("companion", "down") == 1.0
    assert burst.state(t0 + 0.5).loss_probability("companion", "down") == 0.0
    assert burst.state(t0 + 1.1).loss_probability("companion", "up") == 0.0


@pytest.mark.parametrize("fault", list(FAULTS))
def test_every_fault_parses_and_acts_only_in_its_window(fault):
    window = plan([fault], ["up"])[1]
    schedule = FaultSchedule.from_strings(window.specs())
    assert schedule.state(window.onset - 0.01).link_events == ()
    assert schedule.state(window.onset + FAULT_S + 0.01).link_events == ()
    inside = schedule.state(window.onset + 0.05)
    assert inside.link_events and all(e.direction == "up" for e in inside.link_events)


def _rows(windows, states):
    """250 Hz rows on the SITL's clock 10 s ahead of the service's, with the given state per row."""
    t_sitl = np.arange(FIRST_ONSET_S - 2.0, windows[-1].onset + FAULT_S + RECOVER_S, 0.004)
    n = len(t_sitl)
    state = np.array([states(t) for t in t_sitl])
    error = np.where(t_sitl > windows[1].onset, 0.02, 0.01)
    return {"t": t_sitl - 10.0, "boot_ms": np.round(t_sitl * 1000.0), "state": state,
            "roll": error, "ref_roll": np.zeros(n), "pitch": np.zeros(n), "ref_pitch": np.zeros(n)}


def test_a_failsafe_and_its_reengagement_are_found_in_their_window():
    windows = plan(["latency-40ms"], ["both"])
    onset = windows[1].onset

    def state(t):
        return "FAILSAFE" if onset + 0.5 <= t < onset + FAULT_S + 1.0 else "ACTIVE"

    rows = _rows(windows, state)
    assert np.allclose(sitl_time(rows), rows["boot_ms"] / 1000.0)
    clean, latency = window_results(rows, windows, ["tilt beyond max_tilt"])
    assert outcome(clean) == "kept flying" and clean["reengaged_after_s"] == 0.0
    assert clean["rms_deg"] == pytest.approx(np.degrees(0.01) / np.sqrt(2))   # over roll and pitch
    assert latency["failsafes"] == 1 and latency["failsafe_after_ms"] == pytest.approx(500, abs=5)
    assert outcome(latency) == f"failsafe after {latency['failsafe_after_ms']:.0f} ms (tilt beyond max_tilt)"
    assert latency["failsafe_after_last_sample_ms"] == pytest.approx(4.0, abs=0.5)   # a sample a row
    stale = dict(latency, failsafe_reason="ATTITUDE stale", failsafe_after_last_sample_ms=51.7)
    assert outcome(stale) == "failsafe 52 ms after the last sample (ATTITUDE stale)"
    assert latency["reengaged_after_s"] == pytest.approx(1.0, abs=0.01)
    assert latency["max_deg"] == pytest.approx(np.degrees(0.02))


def test_a_service_that_never_came_back_fails_the_bench():
    windows = plan(["loss-20%"], ["down"])
    rows = _rows(windows, lambda t: "FAILSAFE" if t >= windows[1].onset + 1.0 else "ACTIVE")
    results = window_results(rows, windows, ["x"])
    assert results[1]["reengaged_after_s"] is None
    result = {"reached_active": True, "alive_at_end": True, "exit_code": 0,
              "engaged_before_first": True, "windows": results,
              "records": {"complete": True, "tlog_packets": 10, "received_plus_sent": 10,
                          "csv_rows": 5, "loop_ticks": 5, "write_errors": False}}
    assert not passed(result) and "| NO |" in link_table(result)
    results[1]["reengaged_after_s"] = 1.0
    assert passed(result)
    result["records"]["complete"] = False
    assert not passed(result) and "INCOMPLETE" in link_table(result)


def test_record_parts_are_read_in_the_order_they_were_written():
    names = ["ni-mav-20261222-101500-002.csv", "ni-mav-20261222-101500.csv",
             "ni-mav-20261222-101500-001.csv"]
    assert sorted(names, key=lambda n: _part_order(Path(n))) == [
        "ni-mav-20261222-101500.csv", "ni-mav-20261222-101500-001.csv",
        "ni-mav-20261222-101500-002.csv"]

"""Smoke runs of ``ni-mav bench control|sim|timing`` as real processes.

``bench timing`` starts the real SITL and the real service over loopback UDP; nothing here
asserts on timing numbers (the machine may be loaded), only that the benchmarks ran and reported
every field.
"""

from __future__ import annotations

import json
import subprocess
import sys

import pytest

pytestmark = pytest.mark.integration


def _bench(*args, timeout=240) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "ni_mav", "bench", *args], capture_output=True,
                          text=True, timeout=timeout)


def test_bench_control_quick_writes_table_json_and_plots(tmp_path):
    out, plots = tmp_path / "control.json", tmp_path / "plots"
    run = _bench("control", "--quick", "--controllers", "ni,px4", "--scenarios",
                 "roll-step,yaw-wrap", "--json", str(out), "--plots", str(plots))
    assert run.returncode == 0, run.stderr
    assert "| case " in run.stdout and "| roll-step " in run.stdout and "| yaw-wrap " in run.stdout
    assert "## Targets" in run.stdout
    assert "bench control [" in run.stderr                      # the progress bar
    data = json.loads(out.read_text())
    assert data["controllers"] == ["ni", "px4"]
    assert {c["name"] for c in data["cases"]} == {"roll-step", "yaw-wrap"}
    assert len(data["results"]) == 4
    for record in data["results"]:
        metrics = record["metrics"]
        for key in ("rise_time", "settling_time", "overshoot", "steady_state_error", "rms_error",
                    "peak_torque", "time_in_saturation", "control_effort", "settling_ratio"):
            assert key in metrics
        assert record["diverged"] is False
        assert metrics["peak_torque"] > 0 and record["simulated_s"] > 2.0
    wrap = [r for r in data["results"] if r["scenario"] == "yaw-wrap"]
    assert all(r["metrics"]["peak_error"] < 0.5 for r in wrap)  # turned 20 deg, not 340 deg
    assert sorted(p.name for p in plots.iterdir()) == ["roll-step.png", "yaw-wrap.png"]
    assert all(p.stat().st_size > 10_000 for p in plots.iterdir())


def test_bench_sim_reports_every_plant(tmp_path):
    out = tmp_path / "sim.json"
    run = _bench("sim", "--seconds", "0.5", "--no-rotorpy", "--json", str(out))
    assert run.returncode == 0, run.stderr
    data = json.loads(out.read_text())
    names = [row["name"] for row in data["rows"]]
    assert names == ["builtin", "jsbsim", "paper", "closed loop", "batched plant",
                     "batched closed loop", "compiled plant", "compiled closed loop",
                     "compiled closed loop, px4", "compiled closed loop, 1 vehicle"]
    batched = [row for row in data["rows"] if row["name"].startswith(("batched", "compiled"))
               and row["vehicles"] > 1]
    assert len(batched) == 5
    assert all(row["vehicles"] == 1000 and row["steps"] == 1000 * 500 for row in batched)
    single = data["rows"][-1]
    assert single["vehicles"] == 1 and single["steps"] == 10_000
    for row in data["rows"]:
        assert row["steps"] >= 500 and row["steps_per_s"] > 0 and row["real_time_factor"] > 0
        assert f"| {row['name']} " in run.stdout
    assert all(row["drift_m"] < 0.05 for row in data["rows"] if "drift_m" in row)   # held hover


def test_bench_timing_runs_the_sitl_and_the_service(tmp_path):
    out = tmp_path / "timing.json"
    run = _bench("timing", "--rates", "250", "--seconds", "3", "--load", "1", "--profile",
                 "--profile-samples", "50", "--json", str(out))
    assert run.returncode == 0, run.stdout + run.stderr
    for title in ("period err p50 [us]", "latency p99 [ms]", "service CPU [% core]",
                  "ATTITUDE rx [Hz]", "overruns", "sample gaps", "service sched",
                  "SITL pacing precise", "| paced at 250 Hz p50 [µs] |", "| **total** |"):
        assert title in run.stdout
    data = json.loads(out.read_text())
    for kind in ("back_to_back", "paced"):
        stages = data["profile"][kind]["stages"]
        assert set(stages) >= {"decode", "law", "encode", "send"}
        assert all(cost["p50_us"] > 0 for cost in stages.values())
    assert data["profile"]["paced"]["pace_s"] == 1 / 250
    result = data["results"][0]
    assert result["sitl_pacing"] == "precise" and result["load_processes"] == 1
    assert result["service_policy"] in ("SCHED_FIFO", "SCHED_OTHER")
    assert result["sample_gaps"] >= 0 and result["deadline_ticks"] >= 0
    assert result["reached_active"] is True and result["exit_code"] == 0
    assert result["ticks"] > 100
    assert result["service_attitude_rate_hz"] > 0 and result["fresh_attitude_rate_hz"] > 0
    for key in ("period_error_p50", "period_error_p99", "period_error_max", "overruns",
                "latency_p50", "latency_p99", "service_cpu_share", "sitl_cpu_share"):
        assert result[key] is not None
    assert result["service_cpu_share"] > 0

"""The soak's verdict: a leak or a death fails it (exit 1), a timing drift alone gives exit 3."""

from __future__ import annotations

from ni_mav.bench import soak


def _result(rss_kb=(120_000, 120_100, 120_100, 120_100), drift_s=0.0, fds=(10, 10), alive=True,
            active_s=59.0, last_state="ACTIVE"):
    samples = [{"t_s": 15.0 * (k + 1), "rss_kb": rss, "fds": fds[0], "tasks": 8, "threads": 3,
                "records_bytes": 0} for k, rss in enumerate(rss_kb)]
    samples[-1]["fds"] = fds[1]
    windows = [{"period_error_p50": 1e-4}, {"period_error_p50": 1e-4 + drift_s}]
    return {"samples": samples, "windows": windows, "reached_active": True, "alive_at_end": alive,
            "exit_code": 0, "active_s": active_s, "flown_s": 60.0, "last_state": last_state}


def test_a_clean_run_passes_every_check():
    verdict = soak.verdict(_result())
    assert verdict["passed"] and verdict["resources_passed"] and verdict["timing_passed"]


def test_a_timing_drift_alone_fails_only_the_timing():
    verdict = soak.verdict(_result(drift_s=2.0 * soak.MAX_PERIOD_DRIFT_S))
    assert not verdict["passed"] and verdict["resources_passed"] and not verdict["timing_passed"]
    assert verdict["checks"][soak.TIMING_CHECK][1] is False


def test_a_memory_leak_fails_the_resources():
    leaking = (120_000, 121_000, 122_000, 123_000)          # 4 MB/min over 15 s windows
    verdict = soak.verdict(_result(rss_kb=leaking))
    assert not verdict["resources_passed"] and verdict["timing_passed"]


def test_a_descriptor_leak_or_a_death_fails_the_resources():
    assert not soak.verdict(_result(fds=(10, 11)))["resources_passed"]
    assert not soak.verdict(_result(alive=False))["resources_passed"]


def test_a_lost_flight_fails_even_when_nothing_leaked():
    """The 60-minute soak of stop 21: the tilt failsafe at 35.5 min, then STANDBY to the end."""
    lost = soak.verdict(_result(active_s=35.5, last_state="STANDBY"))
    assert not lost["passed"] and not lost["resources_passed"]
    assert lost["checks"]["ACTIVE at the end"] == ["STANDBY", False]
    assert lost["checks"]["time ACTIVE [%]"][1] is False


def test_a_failsafe_that_re_engages_passes():
    verdict = soak.verdict(_result(active_s=57.0))
    assert verdict["passed"]
    assert abs(verdict["checks"]["time ACTIVE [%]"][0] - 95.0) < 1e-9


def _write_csv(path, rows):
    path.write_text("t,state,period,latency\n" + "".join(
        f"{t},{state},0.004,0.001\n" for t, state in rows))


def test_flight_time_reads_every_part_and_ignores_the_final_shutdown(tmp_path):
    _write_csv(tmp_path / "a.csv", [(0.0, "STANDBY"), (1.0, "ACTIVE"), (1.004, "ACTIVE")])
    _write_csv(tmp_path / "b.csv", [(1.008, "FAILSAFE"), (1.012, "STANDBY"), (1.016, "STOPPED")])
    active_s, flown_s = soak.flight_time(tmp_path, 250.0)
    assert abs(active_s - 0.004) < 1e-12 and abs(flown_s - 0.012) < 1e-12


def test_the_state_before_the_bench_stops_the_service_is_its_last_transition():
    lines = ["12:00:00 STANDBY -> ACTIVE: autopilot in OFFBOARD; NI law engaged",
             "INFO ni_mav.service.service: tick", "12:35:23 ACTIVE -> FAILSAFE: tilt beyond max_tilt",
             "12:35:26 FAILSAFE -> STANDBY: faults clear for 2 s, AUTO.LOITER"]
    assert soak.state_before_stop(lines) == "STANDBY"
    assert soak.state_before_stop(lines[:2]) == "ACTIVE" and soak.state_before_stop([]) is None

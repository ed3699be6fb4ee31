"""The soak's verdict: a leak or a death fails it (exit 1), a timing drift alone gives exit 3."""

from __future__ import annotations

from ni_mav.bench import soak


def _result(rss_kb=(120_000, 120_100, 120_100, 120_100), drift_s=0.0, fds=(10, 10), alive=True):
    samples = [{"t_s": 15.0 * (k + 1), "rss_kb": rss, "fds": fds[0], "tasks": 8, "threads": 3,
                "records_bytes": 0} for k, rss in enumerate(rss_kb)]
    samples[-1]["fds"] = fds[1]
    windows = [{"period_error_p50": 1e-4}, {"period_error_p50": 1e-4 + drift_s}]
    return {"samples": samples, "windows": windows, "reached_active": True, "alive_at_end": alive,
            "exit_code": 0}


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

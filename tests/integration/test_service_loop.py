"""The fixed-rate loop: drift-free deadlines, overruns skipped (not bunched), on a simulated clock
and, loosely, on the real one."""

from __future__ import annotations

import asyncio
import time

import pytest

from ni_mav.service.loop import FixedRateTicker


class SimulatedClock:
    """A clock that sleeping advances, with a programmable oversleep per call."""

    def __init__(self) -> None:
        self.now = 100.0
        self.oversleep = []

    def __call__(self) -> float:
        return self.now

    async def sleep(self, seconds: float) -> None:
        self.now += seconds + (self.oversleep.pop(0) if self.oversleep else 0.0)

    def stall(self, seconds: float) -> None:
        self.now += seconds


def ticks(ticker, count, between=None):
    async def run():
        out = []
        for k in range(count):
            out.append(await ticker.next_tick())
            if between:
                between(k)
        return out
    return asyncio.run(run())


def test_deadlines_do_not_drift_with_late_wakeups():
    clock = SimulatedClock()
    clock.oversleep = [0.0009] * 1000  # every wake-up ~1 ms late, as asyncio on Linux
    ticker = FixedRateTicker(250.0, clock=clock, sleep=clock.sleep)
    result = ticks(ticker, 1000)
    assert [t.index for t in result] == list(range(1, 1001))
    assert result[-1].deadline == pytest.approx(100.0 + 1000 * 0.004)
    assert all(t.lateness == pytest.approx(0.0009) for t in result)
    assert ticker.overruns == 0


def test_a_stall_skips_missed_deadlines_instead_of_bunching():
    clock = SimulatedClock()
    ticker = FixedRateTicker(250.0, clock=clock, sleep=clock.sleep)
    result = ticks(ticker, 20, between=lambda k: clock.stall(0.0205) if k == 9 else None)
    after = result[10]
    assert after.overrun and after.skipped == 5 and after.index == 16
    assert after.deadline == pytest.approx(100.0 + 16 * 0.004)
    assert [t.index for t in result[11:]] == list(range(17, 26))
    assert min(t.period for t in result[11:]) == pytest.approx(0.004)  # no burst of catch-up ticks
    assert ticker.overruns == 1 and ticker.skipped == 5


def test_rate_limits():
    for rate in (49.0, 1001.0):
        with pytest.raises(ValueError):
            FixedRateTicker(rate)
    assert FixedRateTicker(1000.0).period == pytest.approx(0.001)


def test_real_event_loop_keeps_the_rate():
    """On the real clock: over 1 s at 250 Hz the tick count is right and deadlines stay aligned."""
    async def run():
        ticker = FixedRateTicker(250.0)
        start = time.monotonic()
        served = []
        while time.monotonic() - start < 1.0:
            served.append(await ticker.next_tick())
        return ticker, served

    ticker, served = asyncio.run(run())
    last = served[-1]
    assert 240 <= last.index <= 260
    assert len(served) + ticker.skipped == last.index
    assert all(0.0 <= t.lateness < 0.004 for t in served)


# ------------------------------------------------------------------ the sample clock, over UDP
def test_sample_clock_runs_the_law_on_each_sample_and_holds_through_a_short_gap(tmp_path):
    """`[loop] clock = "sample"` against ni-mav-sitl: every ACTIVE tick that is not a deadline
    tick used a new ATTITUDE, and a 30 ms stall (below the 50 ms stale-attitude timeout) is met
    by deadline ticks, the first of which sends the last command again, without a failsafe."""
    from ni_mav.config import default_config_path, load_config
    from ni_mav.records import read_loop_csv
    from ni_mav.service.testing import engaged_for, fly
    from sitl.testing import running_sitl

    config = load_config(default_config_path())
    assert config.loop.clock == "sample"
    # The stall at 4 s of the SITL's boot clock falls inside ACTIVE (from about 1.7 s to 5.7 s).
    with running_sitl(faults=["attitude_stall@4+0.03"], truth_log=False) as vehicle:
        flight = fly(config, vehicle.companion_url, log_dir=tmp_path, timeout=30,
                     until=lambda s: engaged_for(s) > 4.0)
    assert flight.reason == "condition met", flight.service.machine.history
    counters = flight.service.counters
    assert counters.failsafes == 0
    assert counters.held >= 1 and counters.missing_samples >= 3      # 30 ms at 6 ms deadlines
    columns = read_loop_csv(next(tmp_path.glob("ni-mav-*.csv")))
    active = [k for k, s in enumerate(columns["state"]) if s == "ACTIVE"]
    boot = [columns["boot_ms"][k] for k in active]
    repeated = sum(1 for a, b in zip(boot, boot[1:]) if b == a)
    # A tick that reused a sample was a deadline tick: the records and the clock agree, and the
    # 30 ms gap met several (every 6 ms).
    assert 3 <= repeated <= counters.missing_samples
    print(f"measured: sample clock, 30 ms ATTITUDE stall: {counters.missing_samples} deadline "
          f"ticks, {counters.held} held, {repeated} ACTIVE rows on a reused sample of {len(active)}")

"""The sample clock (ni_mav.service.loop.SampleClockedTicker): a tick on each new sample, inside
the call that reports it, and a deadline tick when none comes. Logic only: no assertion depends on how fast this machine is."""

from __future__ import annotations

import asyncio

import pytest

from ni_mav.config import LoopConfig
from ni_mav.service.loop import FixedRateTicker, SampleClockedTicker, make_ticker


def _collect(ticker, body):
    """Run ``body(ticker, ticks)`` (a coroutine function) with the ticker started on a list."""
    async def run():
        ticks = []
        ticker.start(ticks.append)
        try:
            await body(ticker, ticks)
        finally:
            ticker.stop()
        return ticks
    return asyncio.run(run())


def test_a_sample_ticks_at_once_inside_the_call_that_reports_it():
    async def body(ticker, ticks):
        ticker.notify()
        assert len(ticks) == 1              # synchronously: no task, no queue in between
    ticks = _collect(SampleClockedTicker(250.0), body)
    assert ticks[0].on_sample and ticks[0].index == 1 and ticks[0].deadline == ticks[0].woke


def test_every_sample_is_a_tick():
    async def body(ticker, ticks):
        for _ in range(5):
            ticker.notify()
    ticks = _collect(SampleClockedTicker(1000.0, grace=1000.0), body)
    assert [t.index for t in ticks] == [1, 2, 3, 4, 5] and all(t.on_sample for t in ticks)


def test_no_sample_gives_deadline_ticks_one_and_a_half_periods_apart():
    ticker = SampleClockedTicker(1000.0)

    async def body(ticker, ticks):
        while len(ticks) < 3:
            await asyncio.sleep(0.001)
    ticks = _collect(ticker, body)[:3]
    assert not any(t.on_sample for t in ticks)
    assert ticker.deadline_ticks >= 3
    assert [t.index for t in ticks] == [1, 2, 3]
    assert all(t.woke >= t.deadline - 1e-6 for t in ticks)
    assert all(t.deadline == pytest.approx(prev.woke + 1.5e-3)
               for prev, t in zip(ticks, ticks[1:]))


def test_a_sample_moves_the_deadline_to_one_and_a_half_periods_after_it():
    async def body(ticker, ticks):
        await asyncio.sleep(0.010)          # the first deadline is 0.5 s away
        ticker.notify()
        while len(ticks) < 2:
            await asyncio.sleep(0.005)
    ticks = _collect(SampleClockedTicker(50.0, grace=24.0), body)
    sample, deadline = ticks[0], ticks[1]
    assert sample.on_sample and not deadline.on_sample
    assert deadline.deadline == pytest.approx(sample.woke + 25.0 / 50.0)


def test_nothing_ticks_before_start_or_after_stop():
    async def run():
        ticks = []
        ticker = SampleClockedTicker(1000.0)
        ticker.notify()                     # not started: ignored
        ticker.start(ticks.append)
        ticker.notify()
        ticker.stop()
        ticker.notify()
        await asyncio.sleep(0.01)           # no deadline tick either
        return ticks
    ticks = asyncio.run(run())
    assert len(ticks) == 1 and ticks[0].on_sample


def test_a_tick_that_raises_leaves_the_deadline_armed():
    calls = []

    def failing(tick):
        calls.append(tick)
        if len(calls) == 1:
            raise RuntimeError("law failed")

    async def run():
        ticker = SampleClockedTicker(1000.0)
        ticker.start(failing)
        with pytest.raises(RuntimeError):
            ticker.notify()
        while len(calls) < 2:
            await asyncio.sleep(0.001)
        ticker.stop()
    asyncio.run(run())
    assert calls[0].on_sample and not calls[1].on_sample


def test_the_config_picks_the_clock():
    assert isinstance(make_ticker(LoopConfig(250.0, clock="sample")), SampleClockedTicker)
    timer = make_ticker(LoopConfig(250.0, clock="timer"))
    assert isinstance(timer, FixedRateTicker)
    timer.notify()                                            # harmless on the timer
    timer.stop()
    with pytest.raises(ValueError):
        SampleClockedTicker(10.0)

"""The sample clock (ni_mav.service.loop.SampleClockedTicker): a tick on each new sample, a
deadline tick when none comes. Logic only: no assertion depends on how fast this machine is."""

from __future__ import annotations

import asyncio

import pytest

from ni_mav.config import LoopConfig
from ni_mav.service.loop import FixedRateTicker, SampleClockedTicker, make_ticker


def test_a_sample_that_came_while_the_loop_was_busy_ticks_at_once():
    async def run():
        ticker = SampleClockedTicker(250.0)
        ticker.notify()
        return await asyncio.wait_for(ticker.next_tick(), timeout=5.0)
    tick = asyncio.run(run())
    assert tick.on_sample and tick.index == 1 and tick.deadline == tick.woke


def test_a_sample_during_the_wait_wakes_the_loop_before_the_deadline():
    async def run():
        ticker = SampleClockedTicker(50.0, grace=1000.0)    # deadline 20 s away
        asyncio.get_running_loop().call_soon(ticker.notify)
        return await asyncio.wait_for(ticker.next_tick(), timeout=5.0), ticker
    tick, ticker = asyncio.run(run())
    assert tick.on_sample and ticker.deadline_ticks == 0


def test_no_sample_gives_a_deadline_tick_and_counts_it():
    async def run():
        ticker = SampleClockedTicker(1000.0)
        ticks = [await asyncio.wait_for(ticker.next_tick(), timeout=5.0) for _ in range(3)]
        return ticks, ticker
    ticks, ticker = asyncio.run(run())
    assert not any(t.on_sample for t in ticks)
    assert ticker.deadline_ticks == 3
    assert [t.index for t in ticks] == [1, 2, 3]
    assert all(t.woke >= t.deadline for t in ticks)
    assert all(t.deadline == pytest.approx(prev.woke + 1.5e-3)
               for prev, t in zip(ticks, ticks[1:]))


def test_several_samples_between_ticks_make_one_tick():
    async def run():
        ticker = SampleClockedTicker(1000.0)
        for _ in range(5):
            ticker.notify()
        first = await ticker.next_tick()
        second = await asyncio.wait_for(ticker.next_tick(), timeout=5.0)
        return first, second
    first, second = asyncio.run(run())
    assert first.on_sample and not second.on_sample


def test_the_config_picks_the_clock():
    assert isinstance(make_ticker(LoopConfig(250.0, clock="sample")), SampleClockedTicker)
    timer = make_ticker(LoopConfig(250.0, clock="timer"))
    assert isinstance(timer, FixedRateTicker)
    timer.notify()                                            # harmless on the timer
    with pytest.raises(ValueError):
        SampleClockedTicker(10.0)


def test_samples_after_the_wake_up_but_before_the_tick_ran_make_no_extra_tick():
    async def run():
        ticker = SampleClockedTicker(1000.0)
        loop = asyncio.get_running_loop()
        loop.call_soon(lambda: (ticker.notify(), ticker.notify(), ticker.notify()))
        first = await ticker.next_tick()
        second = await asyncio.wait_for(ticker.next_tick(), timeout=5.0)
        return first, second
    first, second = asyncio.run(run())
    assert first.on_sample and not second.on_sample

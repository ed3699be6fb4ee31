"""sitl.server.precise_wait: the wake-up is never early, and the sockets are served before the
blocking part. Logic only: how late it is depends on the machine and is a benchmark's figure
(``ni-mav bench timing --sitl-pacing precise``)."""

from __future__ import annotations

import asyncio
import time

import pytest

from sitl.server.mavlink_server import PACINGS, MavlinkServer, _Timing
from sitl.server.precise_wait import COARSE_MARGIN_S, wait_until


@pytest.mark.parametrize("ahead", [0.0005, 0.003, 0.02, -0.001])
def test_wait_until_never_returns_early(ahead):
    async def run():
        wake = time.monotonic() + ahead
        await wait_until(wake)
        return time.monotonic() - wake
    assert asyncio.run(run()) >= 0.0


def test_callbacks_due_are_served_before_the_blocking_part():
    async def run():
        served = []
        loop = asyncio.get_running_loop()
        wake = time.monotonic() + COARSE_MARGIN_S / 2      # inside the blocking margin at once
        loop.call_soon(lambda: served.append(time.monotonic()))
        await wait_until(wake)
        return served, wake
    served, wake = asyncio.run(run())
    assert served and served[0] < wake


def test_precise_pacing_wakes_for_every_physics_step():
    timing = _Timing()
    timing.start(0, 0.001, wake_period=0.001)
    assert timing.wake_steps == 1
    timing.start(0, 0.001)
    assert timing.wake_steps == 2                           # batched: about every 2 ms


def test_unknown_pacing_is_refused():
    assert PACINGS == ("batched", "precise")
    with pytest.raises(ValueError, match="pacing must be one of"):
        MavlinkServer(None, [], pacing="fast")

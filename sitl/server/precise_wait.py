"""Wake-ups on time to a few microseconds, for ``--pacing precise``.

asyncio's timers wake in whole milliseconds on Linux (the epoll timeout is rounded up), late by up
to 1 ms, and ``time.sleep`` is late by the kernel's timer slack (50 µs for a normal task, measured
74 µs p50 on the project's test machine). A real autopilot's scheduler runs its loop on a
hardware timer, so its ATTITUDE leaves on a clean grid; the service's sample clock follows that
grid, and to measure the service alone (``ni-mav bench timing --sitl-pacing precise``) the SITL
must keep it too.

So the pacing loop sleeps in asyncio until :data:`COARSE_MARGIN_S` before the step, serves the
sockets once, then sleeps outside the event loop until :data:`SPIN_S` before it and spins the
rest. The spin costs at most :data:`SPIN_S` of CPU per physics step (10 % of a core at 1 kHz); the
blocking sleep delays the handling of incoming datagrams by at most one step, as an autopilot
that polls its inputs once per loop does. Small enough to write here; nothing in asyncio or the
standard library does it.
"""

from __future__ import annotations

import asyncio
import time

#: Hand the wait over from asyncio to the precise wait this long before the wake-up [s]: more
#: than asyncio's whole-millisecond rounding.
COARSE_MARGIN_S = 0.0015
#: Spin (instead of sleeping) for the last this much [s]: more than the timer slack's lateness.
SPIN_S = 0.0001


async def wait_until(wake: float, clock=time.monotonic) -> None:
    """Return at ``wake`` [s, ``clock``], within microseconds unless the machine preempts us."""
    delay = wake - clock()
    if delay > COARSE_MARGIN_S:
        await asyncio.sleep(delay - COARSE_MARGIN_S)
    await asyncio.sleep(0)                 # serve the sockets once before blocking
    remaining = wake - clock()
    if remaining > SPIN_S:
        time.sleep(remaining - SPIN_S)
    while clock() < wake:
        pass

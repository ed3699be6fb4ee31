"""Wake-ups on time to a few microseconds, for ``--pacing precise``.

asyncio's timers wake in whole milliseconds on Linux (the epoll timeout is rounded up), late by up
to 1 ms, and ``time.sleep`` is late by the kernel's timer slack (50 µs for a normal task, measured
74 µs p50 on the project's test machine). A real autopilot's scheduler runs its loop on a
hardware timer, so its ATTITUDE leaves on a clean grid; the service's sample clock follows that
grid, and to measure the service alone (``ni-mav bench timing --sitl-pacing precise``) the SITL
must keep it too.

So the pacing loop sleeps in asyncio until :data:`COARSE_MARGIN_S` before the step, then waits
in ``select.select`` on the links' descriptors (its timeout has microsecond resolution, unlike
epoll's) until :data:`SPIN_S` before it, handing every datagram that arrives meanwhile to the
event loop at once, and spins the rest. A set-point is therefore handled as it arrives, as by a
real autopilot's receive thread, not one step late. The spin costs at most :data:`SPIN_S` of CPU
per physics step (10 % of a core at 1 kHz). Small enough to write here; nothing in asyncio or the
standard library does it.
"""

from __future__ import annotations

import asyncio
import select
import time

#: Hand the wait over from asyncio to the precise wait this long before the wake-up [s]: more
#: than asyncio's whole-millisecond rounding.
COARSE_MARGIN_S = 0.0015
#: Spin (instead of sleeping) for the last this much [s]: more than the timer slack's lateness.
SPIN_S = 0.0001


async def wait_until(wake: float, descriptors=(), clock=time.monotonic) -> None:
    """Return at ``wake`` [s, ``clock``], within microseconds unless the machine preempts us,
    serving the event loop whenever one of ``descriptors`` (file numbers) becomes readable."""
    delay = wake - clock()
    if delay > COARSE_MARGIN_S:
        await asyncio.sleep(delay - COARSE_MARGIN_S)
    while True:
        # Yielding lets the loop run the read callbacks of what has arrived: the loop queues them
        # behind this task's step, so they run once this task yields.
        await asyncio.sleep(0)
        remaining = wake - clock() - SPIN_S
        if remaining <= 0.0:
            break
        readable, _, _ = select.select(descriptors, [], [], remaining)
        if not readable:
            break
    while clock() < wake:
        pass

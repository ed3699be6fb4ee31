"""Run the service in-process for a test or a script, with a stop condition.

::

    from sitl.testing import running_sitl
    from ni_mav.service.testing import fly, engaged_for

    with running_sitl() as vehicle:
        flight = fly(config, vehicle.companion_url, until=lambda s: engaged_for(s) > 5.0)
    assert flight.report.loop["failsafes"] == 0

The service runs in a fresh event loop in the calling thread; ``until(service)`` and
``on_poll(service)`` are called every :data:`POLL_S` seconds from inside that loop, so they can
look at the service's state and counters (and send things) without locks.
"""

from __future__ import annotations

import asyncio
from dataclasses import dataclass
from typing import Callable

from ni_mav.service.report import ServiceReport
from ni_mav.service.service import NiMavService

POLL_S = 0.02


@dataclass
class Flight:
    """The outcome of :func:`fly`: the service object (for its state and history) and its report."""

    service: NiMavService
    report: ServiceReport
    reason: str


def engaged_for(service: NiMavService) -> float:
    """Seconds since the last engagement (0 before the first)."""
    engaged_at = service.timers.engaged_at
    return 0.0 if engaged_at is None else service.clock() - engaged_at


def fly(config, connect: str, until: Callable[[NiMavService], bool] | None = None,
        timeout: float = 30.0, on_poll: Callable[[NiMavService], None] | None = None,
        log_dir=None, service: NiMavService | None = None) -> Flight:
    """Run a service against ``connect`` until ``until(service)`` holds or ``timeout`` [s] passes.

    The service then hands back and stops, exactly as on SIGTERM; a service that stops by itself
    (a refusal, a failed task) ends the flight at once. Returns a :class:`Flight`.
    """
    service = service or NiMavService(config, connect=connect, log_dir=log_dir)

    async def supervise(run: asyncio.Task) -> str:
        loop = asyncio.get_running_loop()
        deadline = loop.time() + timeout
        while loop.time() < deadline:
            await asyncio.sleep(POLL_S)
            if on_poll is not None:
                on_poll(service)
            if until is not None and until(service):
                return "condition met"
            if run.done():
                return "the service stopped by itself"
        return f"timeout {timeout:g} s"

    async def main() -> tuple[ServiceReport, str]:
        run = asyncio.create_task(service.run())
        reason = await supervise(run)
        service.request_stop(reason)
        return await run, reason

    report, reason = asyncio.run(main())
    return Flight(service=service, report=report, reason=reason)

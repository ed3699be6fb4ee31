"""Fixed-rate, drift-free deadlines on the monotonic clock.

Tick ``k`` is due at ``t_k = t_0 + k T``: deadlines never accumulate the lateness of earlier
ticks. A wake-up later than one whole period past its deadline is an *overrun*: the missed
deadlines are skipped and the loop waits for the next future deadline, so a stalled loop resumes at
its normal rate instead of firing a burst of catch-up ticks.

asyncio timers wake up to about 1 ms late on Linux (the epoll timeout is rounded up to whole
milliseconds); that jitter is reported as ``lateness``, not as an overrun.

:class:`SampleClockedTicker` is the other clock (``[loop] clock = "sample"``): a tick as soon as
a new ATTITUDE sample is in, run inside the datagram callback that decoded it (the law computes
on the sample, so the command leaves a fraction of a millisecond after it arrived instead of
waiting up to a period for a free-running timer), and a *deadline* tick when none has come for
``(1 + grace)`` periods, so the safety checks and the stale-attitude failsafe keep their
fixed-rate watch.
"""

from __future__ import annotations

import asyncio
import math
import time
from dataclasses import dataclass
from typing import Awaitable, Callable

MIN_RATE_HZ = 50.0
MAX_RATE_HZ = 1000.0


@dataclass(frozen=True)
class Tick:
    """One loop iteration.

    Attributes
    ----------
    index : int
        ``k`` of the deadline served.
    deadline : float
        ``t_0 + k T`` [s, monotonic].
    woke : float
        When the loop actually woke [s, monotonic].
    period : float
        ``woke`` minus the previous tick's ``woke`` [s] (``T`` for the first tick).
    skipped : int
        Deadlines skipped just before this tick (0 unless it follows an overrun).
    on_sample : bool
        Woken by a new attitude sample (:class:`SampleClockedTicker`), not by a deadline.
    """

    index: int
    deadline: float
    woke: float
    period: float
    skipped: int
    on_sample: bool = False

    @property
    def lateness(self) -> float:
        """``woke - deadline`` [s]."""
        return self.woke - self.deadline

    @property
    def overrun(self) -> bool:
        """True when this tick follows skipped deadlines."""
        return self.skipped > 0


class FixedRateTicker:
    """Wait for successive deadlines ``t_0 + k T``.

    Parameters
    ----------
    rate_hz : float
        Loop rate, 50..1000 Hz.
    clock : callable
        Monotonic clock [s]; injectable for tests.
    sleep : callable
        ``await sleep(seconds)``; injectable for tests.
    """

    def __init__(self, rate_hz: float, clock: Callable[[], float] = time.monotonic,
                 sleep: Callable[[float], Awaitable] = asyncio.sleep) -> None:
        if not MIN_RATE_HZ <= rate_hz <= MAX_RATE_HZ:
            raise ValueError(f"loop rate {rate_hz} Hz outside [{MIN_RATE_HZ}, {MAX_RATE_HZ}] Hz")
        self.period = 1.0 / rate_hz
        self._clock = clock
        self._sleep = sleep
        self.start = clock()
        self._next_index = 1
        self._last_woke = self.start
        self.overruns = 0
        self.skipped = 0

    def notify(self) -> None:
        """A new sample is in: nothing to do, the timer does not follow the samples."""

    def stop(self) -> None:
        """Nothing to stop: the control-loop task owns the waits."""

    def deadline(self, index: int) -> float:
        """``t_0 + index T`` [s]."""
        return self.start + index * self.period

    async def next_tick(self) -> Tick:
        """Sleep until the next deadline (skipping missed ones) and describe the tick."""
        index, skipped = self._next_index, 0
        while True:
            deadline = self.deadline(index)
            now = self._clock()
            if now < deadline:
                await self._sleep(deadline - now)
                now = self._clock()
            if now - deadline < self.period:
                break
            following = math.floor((now - self.start) / self.period) + 1
            skipped += following - index
            index = following
        if skipped:
            self.overruns += 1
            self.skipped += skipped
        tick = Tick(index=index, deadline=deadline, woke=now, period=now - self._last_woke,
                    skipped=skipped)
        self._next_index = index + 1
        self._last_woke = now
        return tick


class SampleClockedTicker:
    """Tick on each new attitude sample, from the receive path itself; tick on a deadline when
    samples stop.

    Parameters
    ----------
    rate_hz : float
        The rate the samples were asked for, 50..1000 Hz: ``T = 1 / rate_hz``.
    clock : callable
        Monotonic clock [s]; injectable for tests.
    grace : float
        A deadline tick comes ``(1 + grace) T`` after the previous tick when no sample arrived.

    Notes
    -----
    :meth:`start` hands the ticks to a plain callback. The receive path calls :meth:`notify` for
    every accepted sample, inside the datagram callback, and the tick runs there and then: no
    queue, no task to wake, so the command leaves in the same event-loop iteration the datagram
    arrived in. Each tick re-arms one timer (``loop.call_later``) for the deadline tick.
    """

    def __init__(self, rate_hz: float, clock: Callable[[], float] = time.monotonic,
                 grace: float = 0.5) -> None:
        if not MIN_RATE_HZ <= rate_hz <= MAX_RATE_HZ:
            raise ValueError(f"loop rate {rate_hz} Hz outside [{MIN_RATE_HZ}, {MAX_RATE_HZ}] Hz")
        self.period = 1.0 / rate_hz
        self.grace = float(grace)
        self._clock = clock
        self._last_woke = clock()
        self._index = 0
        self._on_tick: Callable[[Tick], None] | None = None
        self._loop: asyncio.AbstractEventLoop | None = None
        self._deadline_handle: asyncio.TimerHandle | None = None
        self.deadline_ticks = 0

    def start(self, on_tick: Callable[[Tick], None]) -> None:
        """Deliver the ticks to ``on_tick(tick)`` from now on (call inside the running loop)."""
        self._loop = asyncio.get_running_loop()
        self._on_tick = on_tick
        self._last_woke = self._clock()
        self._arm_deadline()

    def stop(self) -> None:
        """No more ticks (idempotent)."""
        self._on_tick = None
        if self._deadline_handle is not None:
            self._deadline_handle.cancel()
            self._deadline_handle = None

    def notify(self) -> None:
        """A new sample is in: tick now (nothing before :meth:`start`)."""
        if self._on_tick is not None:
            self._fire(on_sample=True)

    def _deadline_expired(self) -> None:
        self._deadline_handle = None
        if self._on_tick is not None:
            self.deadline_ticks += 1
            self._fire(on_sample=False)

    def _fire(self, on_sample: bool) -> None:
        now = self._clock()
        deadline = now if on_sample else self._last_woke + (1.0 + self.grace) * self.period
        self._index += 1
        tick = Tick(index=self._index, deadline=deadline, woke=now, period=now - self._last_woke,
                    skipped=0, on_sample=on_sample)
        self._last_woke = now
        self._arm_deadline()        # before the tick runs: a tick that raises still has a watch
        self._on_tick(tick)

    def _arm_deadline(self) -> None:
        if self._deadline_handle is not None:
            self._deadline_handle.cancel()
        delay = self._last_woke + (1.0 + self.grace) * self.period - self._clock()
        self._deadline_handle = self._loop.call_later(max(delay, 0.0), self._deadline_expired)


def make_ticker(loop_config, clock: Callable[[], float] = time.monotonic):
    """The ticker of a :class:`ni_mav.config.LoopConfig` (``clock``: "sample" or "timer")."""
    if loop_config.clock == "sample":
        return SampleClockedTicker(loop_config.rate_hz, clock=clock)
    return FixedRateTicker(loop_config.rate_hz, clock=clock)

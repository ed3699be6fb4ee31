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


def test_a_datagram_that_arrives_during_the_wait_is_handled_before_the_wake_up(monkeypatch):
    """The set-point a companion sends while the SITL waits for its next step is handled as it
    arrives, not after that step (as a real autopilot's receive thread would)."""
    import socket

    import sitl.server.precise_wait as precise_wait
    monkeypatch.setattr(precise_wait, "COARSE_MARGIN_S", 1.0)   # the whole wait outside asyncio

    async def run():
        loop = asyncio.get_running_loop()
        handled = []

        class Receiver(asyncio.DatagramProtocol):
            def datagram_received(self, data, addr):
                handled.append(time.monotonic())

        transport, _ = await loop.create_datagram_endpoint(Receiver, local_addr=("127.0.0.1", 0))
        address = transport.get_extra_info("sockname")
        fd = transport.get_extra_info("socket").fileno()
        sender = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        wake = time.monotonic() + 0.2
        threading_send = loop.run_in_executor(None, _send_later, sender, address, 0.1)
        await wait_until(wake, [fd])
        await threading_send
        sender.close()
        transport.close()
        return handled, wake
    handled, wake = asyncio.run(run())
    assert handled and handled[0] < wake


def _send_later(sock, address, delay):
    time.sleep(delay)
    sock.sendto(b"x", address)

"""Link specs as the SITL command line spells them."""

from __future__ import annotations

import pytest

from sitl.server.transport import LinkSpec, parse_link_spec


@pytest.mark.parametrize("text, index, expected", [
    ("udpout:127.0.0.1:14540", 0, LinkSpec("link0", "udpout", "127.0.0.1", 14540)),
    ("udpin:0.0.0.0:14550", 3, LinkSpec("link3", "udpin", "0.0.0.0", 14550)),
    ("gcs=udpout:10.0.0.2:14550", 1, LinkSpec("gcs", "udpout", "10.0.0.2", 14550)),
    ("udp:0.0.0.0:14550", 0, LinkSpec("link0", "udpin", "0.0.0.0", 14550)),
    ("pty", 2, LinkSpec("link2", "pty")),
    ("serial=pty:/tmp/ttyNIMAV", 1, LinkSpec("serial", "pty", path="/tmp/ttyNIMAV")),
    ("serial=pty", 0, LinkSpec("serial", "pty")),
])
def test_parse_link_spec(text, index, expected):
    spec = parse_link_spec(text, index)
    assert spec == expected
    assert parse_link_spec(spec.url, index).kind == expected.kind


@pytest.mark.parametrize("text", ["udpout:127.0.0.1", "udpin:host:99999", "/dev/ttyUSB0:57600",
                                  "bad name=udpout:127.0.0.1:1", "tcp:127.0.0.1:5760", "pty:"])
def test_bad_link_specs_are_refused(text):
    with pytest.raises(ValueError):
        parse_link_spec(text, 0)


def test_a_udp_link_hands_on_everything_queued_in_one_pass_of_the_loop():
    """PX4's receive thread handles each datagram as it arrives; asyncio's datagram transport
    reads one per event-loop pass, so behind a busy physics batch the companion's set-points
    queued up (the soak's 60-230 ms actuator lag). The SITL's link drains its socket."""
    import asyncio
    import socket
    import time

    from sitl.server.transport import UdpLink

    async def scenario():
        received = []
        link = UdpLink(LinkSpec("link0", "udpin", "127.0.0.1", 0), lambda _, data: received.append(data))
        await link.open()
        sender = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        try:
            for k in range(50):
                sender.sendto(bytes([k]) * 20, link.local_address)
            time.sleep(0.05)              # the loop is blocked: everything queues in the socket
            await asyncio.sleep(0)        # one pass of the loop: the selector sees the socket
            await asyncio.sleep(0)        # readable and its callback has run once
            first_pass = len(received)
            assert link.drain() == 0      # nothing left
            link.send(b"reply")           # and replies go to the sender that spoke last
            assert link.peer == sender.getsockname() or link.peer is None
            return first_pass, received
        finally:
            sender.close()
            link.close()

    first_pass, received = asyncio.run(scenario())
    assert first_pass == 50
    assert received == [bytes([k]) * 20 for k in range(50)]

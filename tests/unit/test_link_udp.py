"""MavlinkConnection over real loopback UDP against a peer speaking pymavlink's codec."""

import asyncio
import socket

from pymavlink.dialects.v20 import common as mavlink

from ni_mav.link import IdentityFilter, MavlinkConnection, Source

IDENTITY = IdentityFilter(1, 191, 1, 1)


def free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as sock:
        sock.bind(("127.0.0.1", 0))
        return sock.getsockname()[1]


class Peer:
    """A plain UDP socket with a pymavlink codec, standing in for an autopilot or an intruder."""

    def __init__(self, system=1, component=1, port=0):
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", port))
        self.sock.setblocking(False)
        self.mav = mavlink.MAVLink(None, srcSystem=system, srcComponent=component)
        self.parser = mavlink.MAVLink(None)

    @property
    def port(self):
        return self.sock.getsockname()[1]

    def heartbeat(self) -> bytes:
        return self.mav.heartbeat_encode(2, 12, 0, 0, 4).pack(self.mav)

    def send(self, data: bytes, port: int):
        self.sock.sendto(data, ("127.0.0.1", port))

    def received(self) -> list:
        messages = []
        while True:
            try:
                data = self.sock.recv(65536)
            except BlockingIOError:
                return messages
            messages += self.parser.parse_buffer(data) or []


async def receive_all(connection, timeout=0.3) -> list:
    got = []
    try:
        while True:
            got.append(await asyncio.wait_for(connection.receive(), timeout))
    except TimeoutError:
        return got


def test_udpin_replies_to_the_autopilot_not_to_intruders():
    async def scenario():
        port = free_port()
        connection = MavlinkConnection(f"udpin:127.0.0.1:{port}", IDENTITY)
        await connection.open()
        autopilot, intruder = Peer(1, 1), Peer(2, 1)
        assert not connection.send(connection.mav.heartbeat_encode(18, 8, 0, 0, 4))  # no peer yet
        autopilot.send(autopilot.heartbeat(), port)
        await asyncio.sleep(0.05)
        intruder.send(intruder.heartbeat(), port)
        intruder.send(b"\xfd\x09garbage", port)
        got = await receive_all(connection)
        assert [r.source for r in got] == [Source.AUTOPILOT]
        assert connection.send(connection.mav.heartbeat_encode(18, 8, 0, 0, 4))
        await asyncio.sleep(0.05)
        replies = autopilot.received()
        assert [m.get_type() for m in replies] == ["HEARTBEAT"]
        assert replies[0].get_srcComponent() == 191
        assert intruder.received() == []
        counters = connection.counters
        # The intruder announced itself with a HEARTBEAT: it counts as another node (forwarded).
        assert (counters.received, counters.forwarded, counters.foreign, counters.bad_crc) == (2, 1, 0, 1)
        assert (counters.sent, counters.send_failed) == (1, 1)
        connection.close()

    asyncio.run(scenario())


def test_udpout_sends_first_and_hears_replies():
    async def scenario():
        autopilot = Peer(1, 1)
        connection = MavlinkConnection(f"udpout:127.0.0.1:{autopilot.port}", IDENTITY)
        await connection.open()
        assert connection.send(connection.mav.heartbeat_encode(18, 8, 0, 0, 4))
        await asyncio.sleep(0.05)
        [hello] = autopilot.received()
        local_port = connection.transport.local_address[1]
        autopilot.send(autopilot.heartbeat() + autopilot.heartbeat(), local_port)
        got = await receive_all(connection)
        assert hello.get_type() == "HEARTBEAT" and len(got) == 2
        assert all(r.arrival > 0 for r in got)
        connection.close()

    asyncio.run(scenario())


def test_flood_of_malformed_datagrams_is_counted_and_valid_traffic_survives():
    async def scenario():
        port = free_port()
        connection = MavlinkConnection(f"udpin:127.0.0.1:{port}", IDENTITY)
        await connection.open()
        autopilot = Peer(1, 1)
        valid = autopilot.heartbeat()
        for i in range(300):
            autopilot.send(bytes([0xFD, 200, 0, 0]) + bytes(i % 50), port)  # header claims 200 bytes
            autopilot.send(valid[: i % len(valid)], port)                     # truncated
            if i % 20 == 0:
                await asyncio.sleep(0.002)  # let the loop read: the kernel drops what overflows
        await asyncio.sleep(0.05)
        autopilot.send(valid, port)
        got = await receive_all(connection, 0.5)
        assert len(got) == 1
        assert connection.counters.bad_crc >= 500
        connection.close()

    asyncio.run(scenario())


def test_recorder_sees_traffic_in_both_directions():
    async def scenario():
        packets = []
        port = free_port()
        connection = MavlinkConnection(f"udpin:127.0.0.1:{port}", IDENTITY, recorder=packets.append)
        await connection.open()
        autopilot = Peer(1, 1)
        autopilot.send(autopilot.heartbeat(), port)
        await receive_all(connection, 0.2)
        connection.send(connection.mav.heartbeat_encode(18, 8, 0, 0, 4))
        parser = mavlink.MAVLink(None)
        sources = [parser.parse_buffer(p)[0].get_srcComponent() for p in packets]
        assert sources == [1, 191]
        connection.close()

    asyncio.run(scenario())


def test_a_second_companion_with_our_ids_is_told_from_our_own_heartbeats_looped_back():
    async def scenario():
        port = free_port()
        connection = MavlinkConnection(f"udpin:127.0.0.1:{port}", IDENTITY)
        await connection.open()
        autopilot, twin = Peer(1, 1), Peer(1, 191)
        autopilot.send(autopilot.heartbeat(), port)          # the service learns its peer
        await receive_all(connection, 0.1)
        assert connection.send(connection.mav.heartbeat_encode(18, 8, 0, 0, 4))
        await asyncio.sleep(0.05)
        ours = autopilot.sock.recv(65536)
        autopilot.send(ours, port)                           # a routing loop sends it back
        await asyncio.sleep(0.05)
        assert connection.twin_heard_at is None and connection.counters.foreign == 1
        twin.mav.seq = 77          # the same ids and content, but not one of our packets
        twin.send(twin.mav.heartbeat_encode(18, 8, 0, 0, 4).pack(twin.mav), port)
        await asyncio.sleep(0.05)
        assert connection.twin_heard_at is not None and connection.counters.foreign == 2
        connection.close()

    asyncio.run(scenario())

"""One MAVLink link: transport + pymavlink codec + identity filter + counters (+ tlog recorder).

Bytes arrive in a transport callback, stamped with ``time.monotonic()`` at arrival; they are
decoded at once, filtered by identity, recorded, and queued for the service's receiver task.
Sending encodes (and signs) a message and writes it without blocking.
"""

from __future__ import annotations

import asyncio
import logging
from collections import deque
from dataclasses import dataclass
from typing import Callable

from ni_mav.link.address import Endpoint, parse_connection
from ni_mav.link.codec import MavCodec
from ni_mav.link.counters import LinkCounters
from ni_mav.link.identity import IdentityFilter, Source
from ni_mav.link.serial import open_serial
from ni_mav.link.signing import load_signing_key
from ni_mav.link.udp import open_udp

log = logging.getLogger(__name__)

QUEUE_SIZE = 4096
#: Our last HEARTBEATs kept to recognise them when a routing loop sends them back (1 Hz: 8 s).
SENT_HEARTBEATS_KEPT = 8
Recorder = Callable[[bytes], None]


@dataclass(frozen=True)
class Received:
    """A message accepted by the identity filter.

    Attributes
    ----------
    message : pymavlink MAVLink_message
    arrival : float
        ``time.monotonic()`` when its datagram or serial chunk arrived [s].
    source : Source
        ``AUTOPILOT`` or ``UPSTREAM``.
    """

    message: object
    arrival: float
    source: Source


class MavlinkConnection:
    """A MAVLink endpoint the service reads from and writes to.

    Parameters
    ----------
    endpoint : Endpoint or str
        Where to connect (see :mod:`ni_mav.link.address`).
    identity : IdentityFilter
        Our identity and whom we listen to.
    signing_key : bytes, optional
        32-byte MAVLink 2 signing secret.
    require_signed : bool
        Refuse unsigned incoming messages.
    recorder : callable, optional
        ``recorder(packet_bytes)`` for every message decoded or sent (the tlog).
    """

    def __init__(self, endpoint: Endpoint | str, identity: IdentityFilter,
                 signing_key: bytes | None = None, require_signed: bool = False,
                 recorder: Recorder | None = None) -> None:
        self.endpoint = parse_connection(endpoint) if isinstance(endpoint, str) else endpoint
        self.identity = identity
        self.counters = LinkCounters()
        self.codec = MavCodec(identity.system_id, identity.component_id, self.counters,
                              signing_key=signing_key, require_signed=require_signed)
        self.recorder = recorder
        self.transport = None
        #: Other nodes heard with a HEARTBEAT (their traffic counts as forwarded, not foreign).
        self.known_nodes: set[tuple[int, int]] = set()
        #: Arrival [s] of the last HEARTBEAT with our own ids that we did not send: a second
        #: companion configured with the same ids (None: never). Our own HEARTBEATs coming back
        #: (a routing loop) are told apart by their bytes (:attr:`_sent_heartbeats`).
        self.twin_heard_at: float | None = None
        self._sent_heartbeats: deque[bytes] = deque(maxlen=SENT_HEARTBEATS_KEPT)
        self._queue: asyncio.Queue[Received] = asyncio.Queue(QUEUE_SIZE)
        #: ``handler(message, arrival)`` for the autopilot's messages, called inside the datagram
        #: callback instead of queueing them (the service's compute-on-sample path); None queues.
        self.autopilot_handler: Callable[[object, float], None] | None = None

    @classmethod
    def from_config(cls, link, connect: str | None = None, accept_upstream: bool = False,
                    recorder: Recorder | None = None) -> "MavlinkConnection":
        """Build from a :class:`ni_mav.config.LinkConfig` (``connect`` overrides its string)."""
        identity = IdentityFilter(link.system_id, link.component_id, link.autopilot_system_id,
                                  link.autopilot_component_id, accept_upstream=accept_upstream)
        key = load_signing_key(link.signing_key_file) if link.signing_key_file else None
        return cls(connect or link.connect, identity, signing_key=key,
                   require_signed=link.require_signed, recorder=recorder)

    @property
    def mav(self):
        """The pymavlink ``MAVLink`` object (for its ``*_encode`` message constructors)."""
        return self.codec.mav

    async def open(self) -> None:
        """Open the transport (bind/connect the socket, open the serial device)."""
        if self.endpoint.is_udp:
            self.transport = await open_udp(self.endpoint, self._on_data)
        else:
            self.transport = await open_serial(self.endpoint, self._on_data)
        log.info("link open: %s", self.endpoint)

    def close(self) -> None:
        """Close the transport (idempotent)."""
        if self.transport is not None:
            self.transport.close()

    def _on_data(self, data: bytes, addr, arrival: float) -> None:
        for message in self.codec.decode(data, self.transport.whole_packets):
            if self.recorder is not None:
                self.recorder(bytes(message.get_msgbuf()))
            source = self.identity.classify(message)
            if source is Source.FOREIGN:
                self._count_other(message, arrival)
                continue
            if source is Source.AUTOPILOT:
                self.transport.set_peer(addr)
                if self.autopilot_handler is not None:
                    self.autopilot_handler(message, arrival)
                    continue
            try:
                self._queue.put_nowait(Received(message, arrival, source))
            except asyncio.QueueFull:
                self.counters.dropped += 1

    def _count_other(self, message, arrival: float) -> None:
        """Another node's traffic: ``forwarded`` once it has sent a HEARTBEAT (and is not us),
        else ``foreign``; a HEARTBEAT with our ids that is not one of ours marks a twin."""
        node = (message.get_srcSystem(), message.get_srcComponent())
        if node == (self.identity.system_id, self.identity.component_id):
            self.counters.foreign += 1          # claims to be us: spoofed, or looped back
            if message.get_type() == "HEARTBEAT" \
                    and bytes(message.get_msgbuf()) not in self._sent_heartbeats:
                self.twin_heard_at = arrival
            return
        if message.get_type() == "HEARTBEAT":
            self.known_nodes.add(node)
        if node in self.known_nodes:
            self.counters.forwarded += 1
        else:
            self.counters.foreign += 1

    async def receive(self) -> Received:
        """The next accepted message (waits)."""
        return await self._queue.get()

    @property
    def device_lost(self) -> bool:
        """A serial device that went away (unplugged) and is being opened again."""
        return bool(getattr(self.transport, "down", False))

    @property
    def reconnects(self) -> int:
        """Times a lost serial device was opened again."""
        return int(getattr(self.transport, "reconnects", 0))

    @property
    def can_send(self) -> bool:
        """Whether a message would leave now (``udpin`` knows no peer until the autopilot spoke)."""
        return self.transport is not None and getattr(self.transport, "peer", True) is not None

    def send(self, message) -> bool:
        """Encode, record and write one message; True when it left."""
        data = self.codec.encode(message)
        if self.transport is None or not self.transport.send(data):
            self.counters.send_failed += 1
            return False
        self.counters.sent += 1
        if message.get_type() == "HEARTBEAT":
            self._sent_heartbeats.append(bytes(data))
        if self.recorder is not None:
            self.recorder(data)
        return True

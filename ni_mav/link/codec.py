"""pymavlink's generated MAVLink 2 codec, wrapped so that no input can raise out of it.

Framing, CRC and signatures are pymavlink's (``parse_buffer`` / ``msg.pack``); this module only
counts what it refuses. ``robust_parsing`` turns every framing error into a ``BAD_DATA`` message
instead of an exception, so a hostile byte stream costs a counter, never the service.

The dialect is pymavlink's ``all`` (``common`` + ``ardupilotmega`` + the others), so that
ArduPilot's own messages and PX4 v1.15's ``CURRENT_MODE`` (436) decode. A packet with a message id
outside the dialect cannot be CRC-checked by pymavlink (the CRC needs the message's
``crc_extra``): it returns it as ``UNKNOWN_<id>``. Two such ids are sent by real autopilots as a
matter of course and their ``crc_extra`` is known from MAVLink's ``development.xml``
(:data:`NOT_IN_DIALECT`): ``LINK_NODE_STATUS`` (8, every second from PX4) and ``EVENT`` (410, PX4
v1.14+). Those are CRC-checked here and counted in ``not_in_dialect`` (a bad CRC in
``bad_crc``); any other unknown id is counted in ``unknown`` and dropped, since random bytes pass
for one now and then.
"""

from __future__ import annotations

import logging

from pymavlink.dialects.v20 import all as mavlink
from pymavlink.generator.mavcrc import x25crc

from ni_mav.link.counters import LinkCounters
from ni_mav.link.signing import REJECTION_REASON, enable_signing

log = logging.getLogger(__name__)

BAD_DATA = "BAD_DATA"
UNKNOWN = "UNKNOWN_"
#: Message ids real autopilots send that pymavlink's dialects lack: id -> (name, crc_extra)
#: (MAVLink development.xml; MAVLINK_MSG_ID_LINK_NODE_STATUS_CRC 117, MAVLINK_MSG_ID_EVENT_CRC 160).
NOT_IN_DIALECT = {8: ("LINK_NODE_STATUS", 117), 410: ("EVENT", 160)}


class MavCodec:
    """Encoder/decoder of one link, with its own sequence numbers and signing state.

    Parameters
    ----------
    system_id, component_id : int
        Our identity in outgoing messages (the vehicle's sysid, compid 191).
    counters : LinkCounters
        Incremented for every message decoded, refused or encoded.
    signing_key : bytes, optional
        32-byte MAVLink 2 signing secret; ``None`` disables signing.
    require_signed : bool
        Refuse unsigned incoming messages (needs ``signing_key``).
    """

    def __init__(self, system_id: int, component_id: int, counters: LinkCounters,
                 signing_key: bytes | None = None, require_signed: bool = False) -> None:
        self.mav = mavlink.MAVLink(None, srcSystem=system_id, srcComponent=component_id)
        self.mav.robust_parsing = True
        self.counters = counters
        if signing_key is not None:
            enable_signing(self.mav, signing_key, require_signed)
        elif require_signed:
            raise ValueError("require_signed needs a signing key")

    def decode(self, data: bytes, whole_packets: bool) -> list:
        """Decode received bytes into messages; refused input is counted and dropped.

        Parameters
        ----------
        data : bytes
            A datagram or a chunk of a serial stream.
        whole_packets : bool
            True for datagram transports: a datagram carries whole packets, so bytes left over
            at its end are a truncated packet, counted and discarded (they must not glue onto the
            next datagram). False for byte streams, where a packet may span reads.
        """
        try:
            messages = self.mav.parse_buffer(data) or []
        except Exception as exc:  # pymavlink must never take the service down
            log.debug("parser raised %r; buffer reset", exc)
            self.counters.bad_crc += 1
            self._reset_parser()
            return []
        good = [message for message in messages if self._accept(message)]
        if whole_packets and self.mav.buf_len() > 0:
            self.counters.bad_crc += 1
            self._reset_parser()
        return good

    def _accept(self, message) -> bool:
        kind = message.get_type()
        if kind.startswith(UNKNOWN):
            self._count_unknown(message)
            return False
        if kind != BAD_DATA:
            self.counters.received += 1
            return True
        if REJECTION_REASON in str(getattr(message, "reason", "")):
            self.counters.unsigned_rejected += 1
        else:
            self.counters.bad_crc += 1
        return False

    def _count_unknown(self, message) -> None:
        """An id outside the dialect: ``not_in_dialect`` if it is one of :data:`NOT_IN_DIALECT`
        with a good CRC, ``bad_crc`` if its CRC is wrong, else ``unknown``."""
        try:
            msg_id = int(message.get_type()[len(UNKNOWN):])
        except ValueError:
            msg_id = None
        known = NOT_IN_DIALECT.get(msg_id)
        if known is None:
            self.counters.unknown += 1
        elif crc_matches(bytes(message.get_msgbuf()), known[1]):
            self.counters.not_in_dialect += 1
        else:
            self.counters.bad_crc += 1

    def _reset_parser(self) -> None:
        self.mav.buf = bytearray()
        self.mav.buf_index = 0
        self.mav.expected_length = mavlink.HEADER_LEN_V1 + 2
        self.mav.have_prefix_error = False

    def encode(self, message) -> bytes:
        """Pack (and sign, if enabled) one message with the next sequence number."""
        data = message.pack(self.mav)
        self.mav.seq = (self.mav.seq + 1) % 256
        return data


def crc_matches(frame: bytes, crc_extra: int) -> bool:
    """Whether a whole MAVLink 1/2 frame's checksum is right for ``crc_extra``.

    The X.25 CRC runs over the frame after its start byte, up to the payload's end, then the
    ``crc_extra`` byte (MAVLink's serialisation spec); pymavlink's own ``x25crc`` computes it.
    """
    if not frame:
        return False
    header = 10 if frame[0] == mavlink.PROTOCOL_MARKER_V2 else 6
    if len(frame) < header + 2:
        return False
    end = header + frame[1]
    if len(frame) < end + 2:
        return False
    crc = x25crc(frame[1:end])
    crc.accumulate(bytes([crc_extra]))
    return crc.crc == frame[end] | (frame[end + 1] << 8)

"""PX4's ``LINK_NODE_STATUS`` (id 8), which PX4 sends on every link once a second.

pymavlink's dialects do not define it (it is in MAVLink's ``development.xml``), so the frame is
packed here: MAVLink 2 header, the 36-byte payload in wire order (fields by size:
``timestamp`` u64; ``tx_rate``, ``rx_rate``, ``messages_sent``, ``messages_received``,
``messages_lost`` u32; ``rx_parse_err``, ``tx_overflows``, ``rx_overflows`` u16; ``tx_buf``,
``rx_buf`` u8) and the X.25 CRC with ``crc_extra`` 117 (``MAVLINK_MSG_ID_LINK_NODE_STATUS_CRC``).
PX4 streams it from ``src/modules/mavlink/streams/LINK_NODE_STATUS.hpp``.
"""

from __future__ import annotations

import struct

from pymavlink.generator.mavcrc import x25crc

MSG_ID = 8
CRC_EXTRA = 117
PERIOD_S = 1.0


def link_node_status_frame(seq: int, system_id: int, component_id: int, timestamp_ms: int,
                           sent: int, received: int, parse_errors: int) -> bytes:
    """One LINK_NODE_STATUS frame (MAVLink 2, unsigned)."""
    payload = struct.pack("<QIIIIIHHHBB", int(timestamp_ms) & (2**64 - 1), 0, 0,
                          sent & 0xFFFFFFFF, received & 0xFFFFFFFF, 0,
                          parse_errors & 0xFFFF, 0, 0, 0, 0)
    header = bytes([0xFD, len(payload), 0, 0, seq & 0xFF, system_id, component_id]) \
        + MSG_ID.to_bytes(3, "little")
    crc = x25crc(header[1:] + payload)
    crc.accumulate(bytes([CRC_EXTRA]))
    return header + payload + crc.crc.to_bytes(2, "little")

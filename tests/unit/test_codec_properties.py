"""Properties of the codec wrapper (Hypothesis): no input raises out of it, every byte it is
given is accounted for, and a valid packet survives any garbage around it in a byte stream."""

from __future__ import annotations

from hypothesis import given
from hypothesis import strategies as st
from pymavlink.dialects.v20 import common as mavlink

from ni_mav.link.codec import MavCodec
from ni_mav.link.counters import LinkCounters

AUTOPILOT = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
ATTITUDE = AUTOPILOT.attitude_encode(1000, 0.1, -0.2, 0.3, 0.0, 0.0, 0.0).pack(AUTOPILOT)


def _codec() -> MavCodec:
    return MavCodec(1, 191, LinkCounters())


@given(st.binary(max_size=600))
def test_any_datagram_decodes_without_raising(data):
    codec = _codec()
    messages = codec.decode(data, whole_packets=True)
    assert isinstance(messages, list)
    counters = codec.counters
    assert counters.received == len(messages)
    assert codec.mav.buf_len() == 0                 # nothing glues onto the next datagram


@given(st.lists(st.binary(max_size=80), max_size=8))
def test_a_stream_of_chunks_never_raises(chunks):
    codec = _codec()
    for chunk in chunks:
        assert isinstance(codec.decode(chunk, whole_packets=False), list)


@given(st.integers(min_value=0, max_value=len(ATTITUDE) - 1), st.integers(min_value=0, max_value=7))
def test_one_flipped_bit_anywhere_in_a_packet_is_refused(byte, bit):
    """MAVLink's X.25 CRC catches every single-bit error; a flip in the start byte, the length or
    the flags breaks the framing instead. Either way nothing is accepted, and it is counted."""
    corrupted = bytearray(ATTITUDE)
    corrupted[byte] ^= 1 << bit
    codec = _codec()
    assert codec.decode(bytes(corrupted), whole_packets=True) == []
    counters = codec.counters
    assert counters.bad_crc + counters.unknown >= 1 or byte == 0


#: The longest frame a false start byte can announce: MAVLink 2 header 10 + payload 255 + CRC 2
#: + signature 13 (+ the start byte). The parser may read that far before it is back in step.
LONGEST_FRAME = 1 + 10 + 255 + 2 + 13


@given(st.binary(max_size=64))
def test_the_stream_parser_is_back_in_step_within_one_longest_frame(garbage):
    """On a serial link, noise before a packet can look like the start of a long frame, which
    then swallows what follows (pymavlink reads the announced length before it checks the CRC).
    Nothing is lost beyond one longest frame: an ATTITUDE after that is decoded."""
    copies = LONGEST_FRAME // len(ATTITUDE) + 2
    codec = _codec()
    found = codec.decode(garbage, whole_packets=False)
    found += codec.decode(ATTITUDE * copies, whole_packets=False)
    attitudes = [m for m in found if m.get_type() == "ATTITUDE" and abs(m.roll - 0.1) < 1e-6]
    assert attitudes
    assert len(attitudes) >= copies - (len(garbage) + LONGEST_FRAME) // len(ATTITUDE) - 1

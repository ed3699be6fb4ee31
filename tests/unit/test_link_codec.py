"""The codec decodes pymavlink packets, and counts (never raises on) anything malformed."""

import random

from pymavlink.dialects.v20 import common as mavlink

from ni_mav.link.codec import MavCodec
from ni_mav.link.counters import LinkCounters


def autopilot_packet(seq_source=None, roll=0.1) -> bytes:
    mav = seq_source or mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
    return mav.attitude_encode(1000, roll, 0.2, 0.3, 0.0, 0.0, 0.0).pack(mav)


def heartbeat_packet() -> bytes:
    mav = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
    return mav.heartbeat_encode(mavlink.MAV_TYPE_QUADROTOR, mavlink.MAV_AUTOPILOT_PX4, 0, 0, 4).pack(mav)


def new_codec():
    counters = LinkCounters()
    return MavCodec(1, 191, counters), counters


def test_decodes_several_packets_of_one_datagram():
    codec, counters = new_codec()
    messages = codec.decode(autopilot_packet() + heartbeat_packet(), whole_packets=True)
    assert [m.get_type() for m in messages] == ["ATTITUDE", "HEARTBEAT"]
    assert abs(messages[0].roll - 0.1) < 1e-6
    assert counters.received == 2 and counters.bad_crc == 0


def test_bad_crc_is_counted_and_the_next_datagram_still_decodes():
    codec, counters = new_codec()
    packet = bytearray(autopilot_packet())
    packet[-1] ^= 0xFF
    assert codec.decode(bytes(packet), whole_packets=True) == []
    assert counters.bad_crc == 1 and counters.received == 0
    assert [m.get_type() for m in codec.decode(heartbeat_packet(), True)] == ["HEARTBEAT"]


def test_truncated_datagram_does_not_glue_onto_the_next():
    codec, counters = new_codec()
    packet = autopilot_packet()
    assert codec.decode(packet[:10], whole_packets=True) == []
    assert counters.bad_crc == 1
    messages = codec.decode(heartbeat_packet(), whole_packets=True)
    assert [m.get_type() for m in messages] == ["HEARTBEAT"]


def test_stream_mode_joins_packets_split_across_reads():
    codec, counters = new_codec()
    packet = autopilot_packet() + heartbeat_packet()
    got = []
    for i in range(0, len(packet), 7):
        got += codec.decode(packet[i:i + 7], whole_packets=False)
    assert [m.get_type() for m in got] == ["ATTITUDE", "HEARTBEAT"]
    assert counters.bad_crc == 0


def test_random_garbage_never_raises_and_is_counted():
    codec, counters = new_codec()
    rng = random.Random(1)
    for _ in range(2000):
        blob = bytes(rng.randrange(256) for _ in range(rng.randrange(1, 300)))
        if rng.random() < 0.3:  # garbage that starts like a MAVLink 2 packet
            blob = b"\xfd" + blob
        codec.decode(blob, whole_packets=rng.random() < 0.5)
    assert counters.bad_crc > 1000
    assert [m.get_type() for m in codec.decode(heartbeat_packet(), True)] == ["HEARTBEAT"]


def test_mutated_valid_packets_never_raise():
    codec, counters = new_codec()
    rng = random.Random(2)
    base = autopilot_packet()
    for _ in range(2000):
        packet = bytearray(base)
        for _ in range(rng.randrange(1, 4)):
            packet[rng.randrange(len(packet))] = rng.randrange(256)
        codec.decode(bytes(packet), whole_packets=True)
    assert counters.bad_crc + counters.received + counters.unknown >= 2000 - 10


def test_encode_uses_our_identity_and_increments_the_sequence():
    codec, counters = new_codec()
    peer = mavlink.MAVLink(None)
    first = codec.encode(codec.mav.heartbeat_encode(18, 8, 0, 0, 4))
    second = codec.encode(codec.mav.heartbeat_encode(18, 8, 0, 0, 4))
    a, b = peer.parse_buffer(first)[0], peer.parse_buffer(second)[0]
    assert (a.get_srcSystem(), a.get_srcComponent()) == (1, 191)
    assert b.get_seq() == (a.get_seq() + 1) % 256


def test_unknown_message_ids_are_counted_not_received():
    codec, counters = new_codec()
    mav = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
    packet = bytearray(mav.heartbeat_encode(2, 12, 0, 0, 4).pack(mav))
    packet[7:10] = (33333).to_bytes(3, "little")  # a message id no dialect defines
    assert codec.decode(bytes(packet), whole_packets=True) == []
    assert counters.unknown == 1 and counters.received == 0


def link_node_status_frame(crc_extra: int = 117) -> bytes:
    """A LINK_NODE_STATUS as the SITL's PX4 sends it every second; another ``crc_extra`` spoils
    its checksum."""
    from sitl.px4 import link_node_status

    frame = link_node_status.link_node_status_frame(0, 1, 1, 0, 0, 0, 0)
    if crc_extra == link_node_status.CRC_EXTRA:
        return frame
    from ni_mav.link.codec import x25crc
    crc = x25crc(frame[1:-2])
    crc.accumulate(bytes([crc_extra]))
    return frame[:-2] + crc.crc.to_bytes(2, "little")


def test_px4_link_node_status_is_normal_traffic_not_unknown():
    codec, counters = new_codec()
    assert codec.decode(link_node_status_frame(), whole_packets=True) == []
    assert counters.not_in_dialect == 1 and counters.unknown == 0 and counters.bad_crc == 0


def test_a_link_node_status_with_a_bad_crc_is_a_crc_error():
    codec, counters = new_codec()
    assert codec.decode(link_node_status_frame(crc_extra=118), whole_packets=True) == []
    assert counters.bad_crc == 1 and counters.not_in_dialect == 0


def test_current_mode_decodes():
    from pymavlink.dialects.v20 import all as full

    codec, _counters = new_codec()
    mav = full.MAVLink(None, srcSystem=1, srcComponent=1)
    packet = mav.current_mode_encode(0, 393216, 393216).pack(mav)
    assert [m.get_type() for m in codec.decode(packet, True)] == ["CURRENT_MODE"]


def test_ardupilot_messages_decode():
    from pymavlink.dialects.v20 import ardupilotmega

    codec, counters = new_codec()
    mav = ardupilotmega.MAVLink(None, srcSystem=1, srcComponent=1)
    packet = mav.ahrs2_encode(0.1, 0.2, 0.3, 10.0, 0, 0).pack(mav)
    assert [m.get_type() for m in codec.decode(packet, True)] == ["AHRS2"]

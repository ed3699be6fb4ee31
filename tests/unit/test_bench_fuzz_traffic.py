"""ni_mav.bench.fuzz's hostile traffic, kind by kind, against the service's own codec and vehicle
view (the end-to-end run is tests/integration/test_bench_fuzz.py)."""

from __future__ import annotations

import math

from pymavlink.dialects.v20 import common as mavlink

from ni_mav.bench.fuzz import KINDS, HostileTraffic, attitude_mavlink1, command_problems
from ni_mav.link.codec import MavCodec
from ni_mav.link.counters import LinkCounters
from ni_mav.service.vehicle import VehicleView

AUTOPILOT = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)


def _traffic() -> HostileTraffic:
    traffic = HostileTraffic(seed=1)
    for k in range(64):
        traffic.seen(AUTOPILOT.attitude_encode(1000 + 4 * k, 0.01, 0.0, 0.2, 0, 0, 0).pack(AUTOPILOT))
    return traffic


def test_every_kind_is_built_from_real_traffic():
    traffic = _traffic()
    assert all(isinstance(traffic.make(kind), bytes) for kind in KINDS)
    assert HostileTraffic(0).make("bitflip") is None          # nothing seen yet


def test_a_replay_is_a_real_sample_at_least_25_samples_old():
    traffic, codec = _traffic(), MavCodec(1, 191, LinkCounters())
    ages = set()
    for _ in range(200):
        [message] = codec.decode(traffic.make("replay"), whole_packets=True)
        ages.add((1252 - message.time_boot_ms) // 4)
    assert min(ages) >= 24 and max(ages) <= 63 and len(ages) > 20
    short = HostileTraffic(0)
    short.seen(AUTOPILOT.attitude_encode(1, 0.0, 0.0, 0.0, 0, 0, 0).pack(AUTOPILOT))
    assert short.make("replay") is None                       # not enough history yet


def test_absurd_attitudes_pass_the_crc_and_are_refused_by_the_vehicle_view():
    traffic, counters = _traffic(), LinkCounters()
    codec, view = MavCodec(1, 191, counters), VehicleView(counters)
    view.on_message(AUTOPILOT.attitude_encode(5000, 0.0, 0.0, 0.0, 0, 0, 0), 0.0)
    for _ in range(300):
        for message in codec.decode(traffic.make("absurd"), whole_packets=True):
            view.on_message(message, 0.0)
    assert counters.received == 300                          # valid CRC, every one
    assert counters.dropped + counters.time_jumps + counters.out_of_order == 300
    assert view.attitude.boot_ms == 5000 and not view.reboot_pending


def test_mavlink1_frames_decode_and_signflag_garbage_does_not():
    traffic = _traffic()
    codec = MavCodec(1, 191, LinkCounters())
    decoded = codec.decode(attitude_mavlink1(traffic.make("duplicate"), 1, 1, 3),
                           whole_packets=True)
    assert [m.get_type() for m in decoded] == ["ATTITUDE"] and decoded[0].time_boot_ms == 1252
    assert codec.decode(traffic.make("signflag"), whole_packets=True) == []


def test_command_problems_finds_non_finite_and_out_of_range_commands():
    ok = AUTOPILOT.set_actuator_control_target_encode(0, 0, 1, 1, [0.1, -0.2, 0.0, 0.5, 0, 0, 0, 0])
    high = AUTOPILOT.set_actuator_control_target_encode(0, 0, 1, 1, [1.5, 0, 0, 0.5, 0, 0, 0, 0])
    nan = AUTOPILOT.set_actuator_control_target_encode(0, 0, 1, 1, [math.nan] + [0.0] * 7)
    rates = AUTOPILOT.set_attitude_target_encode(0, 1, 1, 128, [1, 0, 0, 0], 0.1, 0.2, 0.3, 0.5)
    bad_q = AUTOPILOT.set_attitude_target_encode(0, 1, 1, 128, [2, 0, 0, 0], 0.1, 0.2, 0.3, 0.5)
    assert command_problems(ok) == [] and command_problems(rates) == []
    assert command_problems(high) == ["control out of range"]
    assert command_problems(nan) == ["non-finite control"]
    assert command_problems(bad_q) == ["set-point out of range"]

"""Mode evidence in the vehicle view: HEARTBEAT decides, never the COMMAND_ACK alone."""

from __future__ import annotations

import pytest
from pymavlink.dialects.v20 import common as mavlink

from ni_mav.link.counters import LinkCounters
from ni_mav.modes import PX4_HOLD, PX4_OFFBOARD
from ni_mav.service.vehicle import STALE_HEARTBEAT_S, VehicleView

MAV = mavlink.MAVLink(None, 1, 1)


def heartbeat(custom_mode: int):
    return MAV.heartbeat_encode(mavlink.MAV_TYPE_QUADROTOR, mavlink.MAV_AUTOPILOT_PX4, 129,
                                custom_mode, mavlink.MAV_STATE_ACTIVE)


def ack(result: int, command: int = mavlink.MAV_CMD_DO_SET_MODE):
    return MAV.command_ack_encode(command, result)


def statustext(text: str):
    return MAV.statustext_encode(mavlink.MAV_SEVERITY_CRITICAL, text.encode())


@pytest.fixture
def vehicle() -> VehicleView:
    view = VehicleView(LinkCounters())
    view.on_message(heartbeat(PX4_HOLD), 0.0)
    return view


def test_an_accepted_ack_does_not_change_the_mode(vehicle):
    vehicle.expect_mode(PX4_OFFBOARD, 1.0)
    vehicle.on_message(ack(mavlink.MAV_RESULT_ACCEPTED), 1.01)
    assert vehicle.custom_mode == PX4_HOLD
    vehicle.on_message(heartbeat(PX4_OFFBOARD), 1.2)
    assert vehicle.custom_mode == PX4_OFFBOARD and vehicle.take_refusal() is None


def test_a_heartbeat_just_after_the_ack_is_older_than_the_change(vehicle):
    vehicle.expect_mode(PX4_OFFBOARD, 1.0)
    vehicle.on_message(ack(mavlink.MAV_RESULT_ACCEPTED), 1.01)
    vehicle.on_message(heartbeat(PX4_HOLD), 1.01 + STALE_HEARTBEAT_S / 2)
    assert vehicle.stale_heartbeats == 1 and vehicle.take_refusal() is None
    vehicle.on_message(heartbeat(PX4_OFFBOARD), 1.2)
    assert vehicle.custom_mode == PX4_OFFBOARD


def test_ack_then_another_mode_is_a_refusal_with_the_autopilots_text(vehicle):
    vehicle.expect_mode(PX4_OFFBOARD, 1.0)
    vehicle.on_message(ack(mavlink.MAV_RESULT_ACCEPTED), 1.01)
    vehicle.on_message(statustext("Failsafe enabled: No manual control stick input"), 1.012)
    vehicle.on_message(heartbeat(PX4_HOLD), 1.2)
    refusal = vehicle.take_refusal()
    assert refusal.requested == PX4_OFFBOARD and refusal.reported == PX4_HOLD
    assert refusal.result == mavlink.MAV_RESULT_ACCEPTED
    assert refusal.statustext == "Failsafe enabled: No manual control stick input"
    assert vehicle.take_refusal() is None                  # once


def test_a_refused_ack_is_a_refusal_and_an_old_text_is_not_quoted(vehicle):
    vehicle.on_message(statustext("something from before"), 0.5)
    vehicle.expect_mode(PX4_OFFBOARD, 1.0)
    vehicle.on_message(ack(mavlink.MAV_RESULT_TEMPORARILY_REJECTED), 1.01)
    refusal = vehicle.take_refusal()
    assert refusal.result == mavlink.MAV_RESULT_TEMPORARILY_REJECTED and refusal.statustext == ""


def test_a_mode_change_nobody_asked_for_is_taken_from_the_heartbeat(vehicle):
    vehicle.on_message(heartbeat(PX4_OFFBOARD), 3.0)       # PX4 re-entering OFFBOARD by itself
    assert vehicle.custom_mode == PX4_OFFBOARD and vehicle.take_refusal() is None


@pytest.mark.parametrize("count, throttle, expected", [
    (0, 0, None),            # ArduPilot without a receiver
    (8, 1500, True),
    (8, 1580, True),
    (8, 1000, False),        # ArduPilot SITL headless: throttle at its minimum
])
def test_rc_centred(vehicle, count, throttle, expected):
    channels = [1500] * 18
    channels[2] = throttle
    vehicle.on_message(MAV.rc_channels_encode(0, count, *channels, 0), 5.0)
    assert vehicle.rc_centred(5.1) is expected
    assert vehicle.rc_centred(7.0) is None                 # stale


def test_autopilot_version_is_kept(vehicle):
    version = (1 << 24) | (15 << 16) | (4 << 8) | 255
    vehicle.on_message(MAV.autopilot_version_encode(0, version, 0, 0, 0, [0] * 8, [0] * 8,
                                                    [0] * 8, 0, 0, 0, [0] * 18), 1.0)
    assert vehicle.flight_sw_version == version


def test_refusal_text_names_the_parameter_to_set():
    from ni_mav.service.flavour import Px4Flavour
    from ni_mav.service.refusal import refusal_text
    from ni_mav.service.vehicle import ModeRefusal

    px4 = Px4Flavour()
    stayed = ModeRefusal(PX4_OFFBOARD, PX4_HOLD, mavlink.MAV_RESULT_ACCEPTED, 1.0,
                         "Failsafe enabled: No manual control stick input")
    text = refusal_text(px4, stayed, 0)
    assert "acknowledged OFFBOARD but stayed in AUTO.LOITER" in text
    assert "No manual control stick input" in text and "set COM_RCL_EXCEPT = 4" in text
    rejected = ModeRefusal(PX4_OFFBOARD, PX4_HOLD, mavlink.MAV_RESULT_TEMPORARILY_REJECTED, 1.0)
    assert 'mode = "rates"' in refusal_text(px4, rejected, 4)


def attitude(boot_ms: int, roll: float = 0.0):
    return MAV.attitude_encode(boot_ms, roll, 0.0, 0.0, 0.0, 0.0, 0.0)


def test_a_duplicated_or_reordered_attitude_is_not_a_new_sample(vehicle):
    for boot_ms in (1000, 1004, 1008):
        vehicle.on_message(attitude(boot_ms), 0.0)
    assert vehicle.attitude_count == 3
    vehicle.on_message(attitude(1008, roll=0.5), 0.0)      # the same datagram twice
    vehicle.on_message(attitude(1004, roll=0.5), 0.0)      # an older one, late
    assert vehicle.attitude_count == 3 and vehicle.attitude.boot_ms == 1008
    assert vehicle.attitude.euler[0] == 0.0
    assert vehicle.counters.out_of_order == 2
    vehicle.on_message(attitude(1012), 0.0)
    assert vehicle.attitude_count == 4


def test_a_jump_back_of_more_than_a_second_is_a_reboot_not_a_reordering(vehicle):
    vehicle.on_message(attitude(50_000), 0.0)
    vehicle.on_message(attitude(200), 0.0)
    assert not vehicle.reboot_pending                 # one sample: not confirmed yet
    vehicle.on_message(attitude(204), 0.0)
    assert vehicle.reboot_pending and vehicle.attitude.boot_ms == 204
    assert vehicle.counters.out_of_order == 0 and vehicle.counters.time_jumps == 1


def test_one_stray_sample_far_off_the_timeline_is_ignored(vehicle):
    """A single valid-CRC ATTITUDE with a time hours ahead (a spoofed or corrupted packet) would
    make every real sample after it look like a reboot; unconfirmed, it is set aside."""
    for boot_ms in (5000, 5004):
        vehicle.on_message(attitude(boot_ms), 0.0)
    vehicle.on_message(attitude(2**32 - 1, roll=0.9), 0.0)
    vehicle.on_message(attitude(5008), 0.0)
    vehicle.on_message(attitude(0, roll=0.9), 0.0)
    vehicle.on_message(attitude(5012), 0.0)
    assert not vehicle.reboot_pending
    assert vehicle.attitude.boot_ms == 5012 and vehicle.attitude_count == 4
    assert vehicle.counters.time_jumps == 2


def test_a_forward_jump_after_an_outage_is_believed_once_confirmed(vehicle):
    vehicle.on_message(attitude(5000), 0.0)
    vehicle.on_message(attitude(9000), 0.0)          # 4 s later: a link outage
    assert vehicle.attitude.boot_ms == 5000
    vehicle.on_message(attitude(9004), 0.0)
    assert vehicle.attitude.boot_ms == 9004 and not vehicle.reboot_pending

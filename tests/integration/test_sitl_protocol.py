"""The SITL's MAVLink behaviour over real loopback UDP, against the real ``ni-mav-sitl`` process.

Every exchange goes through pymavlink's codec over UDP sockets; the SITL runs as a subprocess
started by :func:`sitl.testing.running_sitl` on free ports. Rates are checked both on the
vehicle's clock (``time_boot_ms``) and, with generous bounds, on the wall clock.
"""

from __future__ import annotations

import os
import socket
import struct
import time

import numpy as np
import pytest
from pymavlink.dialects.v20 import common as mavlink

from ni_mav.airframe import Airframe
from ni_mav.control.angles import euler_to_quaternion
from ni_mav.modes import PX4_HOLD, PX4_OFFBOARD, Px4AutoSubMode, Px4MainMode
from sitl.config import default_sitl_config_path, load_sitl_config
from sitl.testing import (PX4_COMPANION_SETUP, collect, mavlink_client, running_sitl, send_command,
                          wait_message)
from sitl.harness.truth_log import load_truth_log

pytestmark = pytest.mark.integration

COMPANION = 191


@pytest.fixture(scope="module")
def airframe() -> Airframe:
    return load_sitl_config(default_sitl_config_path()).airframe


@pytest.fixture(scope="module")
def vehicle():
    with running_sitl(start="hover") as sitl:
        yield sitl


@pytest.fixture(scope="module")
def companion(vehicle):
    conn = mavlink_client(vehicle.companion_url, source_system=1, source_component=COMPANION)
    assert conn.wait_heartbeat(timeout=10) is not None
    yield conn
    conn.close()


def clock_rate(messages) -> float:
    """Rate [Hz] on the vehicle's clock: messages per second of ``time_boot_ms`` span."""
    span = (messages[-1].time_boot_ms - messages[0].time_boot_ms) / 1000.0
    return (len(messages) - 1) / span


def stream_actuators(conn, duration: float, thrust: float, rate_hz: float = 50.0,
                     controls=(0.0, 0.0, 0.0)) -> float:
    """Stream SET_ACTUATOR_CONTROL_TARGET for ``duration`` s; returns the wall time of the last."""
    end = time.monotonic() + duration
    last = time.monotonic()
    while time.monotonic() < end:
        conn.mav.set_actuator_control_target_send(0, 0, 1, 1, [*controls, thrust, 0, 0, 0, 0])
        last = time.monotonic()
        time.sleep(1.0 / rate_hz)
    return last


def sys_status(conn):
    """SYS_STATUS now (MAV_CMD_REQUEST_MESSAGE instead of waiting for the 1 Hz stream)."""
    collect(conn, 0.05)
    ack = send_command(conn, mavlink.MAV_CMD_REQUEST_MESSAGE, mavlink.MAVLINK_MSG_ID_SYS_STATUS)
    assert ack.result == mavlink.MAV_RESULT_ACCEPTED
    return wait_message(conn, "SYS_STATUS", 2.0)


def set_mode(conn, main: int, sub: int = 0):
    return send_command(conn, mavlink.MAV_CMD_DO_SET_MODE,
                        mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, main, sub)


# ------------------------------------------------------------------------------ identity
def test_heartbeat_says_px4_quadrotor_armed_in_hold(companion):
    hb = wait_message(companion, "HEARTBEAT", 3.0)
    assert hb.get_srcSystem() == 1 and hb.get_srcComponent() == 1
    assert hb.type == mavlink.MAV_TYPE_QUADROTOR
    assert hb.autopilot == mavlink.MAV_AUTOPILOT_PX4
    assert hb.base_mode & mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
    assert hb.base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED
    assert hb.custom_mode == PX4_HOLD
    assert hb.system_status == mavlink.MAV_STATE_ACTIVE
    assert hb.get_msgbuf()[0] == mavlink.PROTOCOL_MARKER_V2


# ------------------------------------------------------------------------------ streams
def test_default_attitude_rate_is_100_hz(companion):
    wait_message(companion, "ATTITUDE", 3.0)
    messages = collect(companion, 1.5, "ATTITUDE")
    assert clock_rate(messages) == pytest.approx(100.0, rel=0.02)
    assert 90 <= len(messages) / 1.5 <= 110


@pytest.mark.parametrize("rate_hz", [250, 500])
def test_set_message_interval_gives_the_requested_attitude_rate(companion, rate_hz):
    ack = send_command(companion, mavlink.MAV_CMD_SET_MESSAGE_INTERVAL,
                       mavlink.MAVLINK_MSG_ID_ATTITUDE, 1e6 / rate_hz)
    assert ack.result == mavlink.MAV_RESULT_ACCEPTED
    wait_message(companion, "ATTITUDE", 1.0)
    messages = collect(companion, 1.5, "ATTITUDE")
    assert clock_rate(messages) == pytest.approx(rate_hz, rel=0.02)
    assert 0.9 * rate_hz <= len(messages) / 1.5 <= 1.1 * rate_hz      # on the wall clock too
    reply = send_command(companion, mavlink.MAV_CMD_GET_MESSAGE_INTERVAL, mavlink.MAVLINK_MSG_ID_ATTITUDE)
    assert reply.result == mavlink.MAV_RESULT_ACCEPTED
    interval = wait_message(companion, "MESSAGE_INTERVAL", 2.0,
                            lambda m: m.message_id == mavlink.MAVLINK_MSG_ID_ATTITUDE)
    assert interval.interval_us == round(1e6 / rate_hz)


def test_interval_minus_one_disables_and_zero_restores(companion):
    ack = send_command(companion, mavlink.MAV_CMD_SET_MESSAGE_INTERVAL,
                       mavlink.MAVLINK_MSG_ID_ATTITUDE, -1)
    assert ack.result == mavlink.MAV_RESULT_ACCEPTED
    collect(companion, 0.1)
    assert collect(companion, 0.5, "ATTITUDE") == []
    assert collect(companion, 0.5, "ATTITUDE_QUATERNION") != []     # only ATTITUDE is off
    send_command(companion, mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, mavlink.MAVLINK_MSG_ID_ATTITUDE, 0)
    wait_message(companion, "ATTITUDE", 1.0)
    assert clock_rate(collect(companion, 1.0, "ATTITUDE")) == pytest.approx(100.0, rel=0.03)


def test_attitude_agrees_with_attitude_quaternion_and_highres_imu_has_the_gyro(companion):
    messages = collect(companion, 0.5, ["ATTITUDE", "ATTITUDE_QUATERNION", "HIGHRES_IMU"])
    by_time = {}
    for msg in messages:
        by_time.setdefault(msg.get_type(), {})[getattr(msg, "time_boot_ms", None)] = msg
    common_times = set(by_time["ATTITUDE"]) & set(by_time["ATTITUDE_QUATERNION"])
    assert common_times
    from ni_mav.control.angles import quaternion_to_euler
    for t in common_times:
        a, q = by_time["ATTITUDE"][t], by_time["ATTITUDE_QUATERNION"][t]
        euler = quaternion_to_euler([q.q1, q.q2, q.q3, q.q4])
        np.testing.assert_allclose(euler, [a.roll, a.pitch, a.yaw], atol=1e-5)
    imu = next(iter(by_time["HIGHRES_IMU"].values()))
    assert imu.zacc == pytest.approx(-9.8, abs=1.0)                 # hovering: specific force up


# ------------------------------------------------------------------------------ commands
def test_arm_set_mode_and_requests_are_acknowledged(companion):
    assert send_command(companion, mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1).result == mavlink.MAV_RESULT_ACCEPTED
    assert set_mode(companion, Px4MainMode.AUTO, Px4AutoSubMode.LOITER).result == mavlink.MAV_RESULT_ACCEPTED
    ack = send_command(companion, mavlink.MAV_CMD_REQUEST_MESSAGE, mavlink.MAVLINK_MSG_ID_AUTOPILOT_VERSION)
    assert ack.result == mavlink.MAV_RESULT_ACCEPTED
    version = wait_message(companion, "AUTOPILOT_VERSION", 2.0)
    assert version.capabilities & mavlink.MAV_PROTOCOL_CAPABILITY_MAVLINK2
    ack = send_command(companion, mavlink.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES, 1)
    assert ack.result == mavlink.MAV_RESULT_ACCEPTED
    assert wait_message(companion, "AUTOPILOT_VERSION", 2.0) is not None
    ack = send_command(companion, mavlink.MAV_CMD_REQUEST_MESSAGE, mavlink.MAVLINK_MSG_ID_HOME_POSITION)
    assert ack.result == mavlink.MAV_RESULT_ACCEPTED
    assert wait_message(companion, "HOME_POSITION", 2.0) is not None


def test_disarm_in_the_air_is_denied_unless_forced_and_ack_goes_to_the_sender(companion):
    ack = send_command(companion, mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 0)
    assert ack.result == mavlink.MAV_RESULT_DENIED
    assert (ack.target_system, ack.target_component) == (1, COMPANION)


@pytest.mark.parametrize("command", [mavlink.MAV_CMD_NAV_TAKEOFF, mavlink.MAV_CMD_DO_DIGICAM_CONTROL])
def test_unsupported_commands_get_unsupported(companion, command):
    assert send_command(companion, command).result == mavlink.MAV_RESULT_UNSUPPORTED
    companion.mav.command_int_send(1, 1, 0, command, 0, 0, 0, 0, 0, 0, 0, 0, 0)
    ack = wait_message(companion, "COMMAND_ACK", 3.0, lambda a: a.command == command)
    assert ack.result == mavlink.MAV_RESULT_UNSUPPORTED


def test_connect_time_services_answer(companion):
    companion.mav.param_request_list_send(1, 1)
    params = {p.param_id: p for p in collect(companion, 1.0, "PARAM_VALUE")}
    assert params["COM_OF_LOSS_T"].param_value == pytest.approx(1.0)          # PX4's default
    assert params["COM_OF_LOSS_T"].param_count == len(params)
    companion.mav.mission_request_list_send(1, 1, mavlink.MAV_MISSION_TYPE_MISSION)
    assert wait_message(companion, "MISSION_COUNT", 2.0).count == 0
    companion.mav.timesync_send(0, 123456789)
    assert wait_message(companion, "TIMESYNC", 2.0, lambda m: m.ts1 == 123456789).tc1 > 0
    companion.mav.ping_send(42, 7, 0, 0)
    assert wait_message(companion, "PING", 2.0, lambda m: m.seq == 7).target_component == COMPANION


# ------------------------------------------------------------------------------ OFFBOARD
def request_heartbeat(conn):
    """PX4 refuses a faster HEARTBEAT interval; REQUEST_MESSAGE gets one now."""
    assert send_command(conn, mavlink.MAV_CMD_REQUEST_MESSAGE, mavlink.MAVLINK_MSG_ID_HEARTBEAT).result \
        == mavlink.MAV_RESULT_ACCEPTED
    return wait_message(conn, "HEARTBEAT", 1.0, lambda m: m.get_srcComponent() == 1)


def test_heartbeat_interval_is_refused_as_px4_does(companion):
    ack = send_command(companion, mavlink.MAV_CMD_SET_MESSAGE_INTERVAL,
                       mavlink.MAVLINK_MSG_ID_HEARTBEAT, 50_000)
    assert ack.result == mavlink.MAV_RESULT_FAILED


def test_offboard_entry_rules_and_stream_loss_failover(companion, airframe):
    """PX4 v1.13: OFFBOARD on the first set-point; set-points silent for COM_OF_LOSS_T (1 s) ->
    "Failsafe enabled: no RC and no offboard" and COM_OBL_ACT (set to 1, Hold, here)."""
    hold = struct.unpack("<f", struct.pack("<i", 1))[0]            # PX4 packs integers bytewise
    companion.mav.param_set_send(1, 1, b"COM_OBL_ACT", hold, mavlink.MAV_PARAM_TYPE_INT32)
    assert wait_message(companion, "PARAM_VALUE", 2.0, lambda m: m.param_id == "COM_OBL_ACT") is not None
    thrust = airframe.hover_throttle
    ack = set_mode(companion, Px4MainMode.OFFBOARD)
    assert ack.result == mavlink.MAV_RESULT_TEMPORARILY_REJECTED
    stream_actuators(companion, 0.05, thrust)
    assert set_mode(companion, Px4MainMode.OFFBOARD).result == mavlink.MAV_RESULT_ACCEPTED
    stream_actuators(companion, 0.3, thrust)
    assert request_heartbeat(companion).custom_mode == PX4_OFFBOARD

    # Attitude set-points in the same OFFBOARD session: PX4's cascade tilts the vehicle.
    roll_ref = 0.2
    q = euler_to_quaternion((roll_ref, 0.0, 0.0))
    end = time.monotonic() + 1.5
    while time.monotonic() < end:
        companion.mav.set_attitude_target_send(0, 1, 1, 7, list(q), 0, 0, 0, thrust / np.cos(roll_ref))
        last = time.monotonic()
        time.sleep(0.02)
    recent = collect(companion, 0.15, ["ATTITUDE", "ATTITUDE_TARGET"])    # drain to the latest
    attitude = [m for m in recent if m.get_type() == "ATTITUDE"][-1]
    assert attitude.roll == pytest.approx(roll_ref, abs=0.05)
    assert abs(attitude.pitch) < 0.05
    target = [m for m in recent if m.get_type() == "ATTITUDE_TARGET"][-1]
    assert not target.type_mask & 128                               # the attitude loop runs

    failsafe = wait_message(companion, "STATUSTEXT", 3.0, lambda m: "no offboard" in m.text)
    assert failsafe is not None and failsafe.text == "Failsafe enabled: no RC and no offboard"
    assert 0.8 <= time.monotonic() - last <= 2.0
    hb = request_heartbeat(companion)
    assert hb.custom_mode == PX4_HOLD and hb.base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED
    assert set_mode(companion, Px4MainMode.AUTO, Px4AutoSubMode.LOITER).result \
        == mavlink.MAV_RESULT_ACCEPTED                               # ends the OFFBOARD main state


def test_non_finite_setpoints_are_rejected_and_counted(companion):
    before = sys_status(companion).errors_count1
    for _ in range(3):
        companion.mav.set_actuator_control_target_send(0, 0, 1, 1, [float("nan"), 0, 0, 0.3, 0, 0, 0, 0])
    companion.mav.set_attitude_target_send(0, 1, 1, 7, [float("inf"), 0, 0, 0], 0, 0, 0, 0.5)
    assert sys_status(companion).errors_count1 == before + 4


def test_malformed_datagrams_are_counted_and_the_sitl_carries_on(vehicle, companion):
    before = sys_status(companion).errors_comm
    address = next(iter(companion.clients))                      # the SITL's socket
    garbage = [b"\x00" * 10, os.urandom(40), b"\xfd\x09\x00\x00\x00"]       # noise, truncated header
    good = mavlink.MAVLink(None, 1, COMPANION).heartbeat_encode(18, 8, 0, 0, 0).pack(
        mavlink.MAVLink(None, 1, COMPANION))
    bad_crc = good[:-2] + bytes([good[-2] ^ 0xFF, good[-1]])
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as sock:
        for datagram in garbage + [bad_crc]:
            sock.sendto(datagram, address)
    assert sys_status(companion).errors_comm >= before + 4
    assert vehicle.process.poll() is None
    assert send_command(companion, mavlink.MAV_CMD_REQUEST_MESSAGE,
                        mavlink.MAVLINK_MSG_ID_AUTOPILOT_VERSION).result == mavlink.MAV_RESULT_ACCEPTED


SIGNING_KEY = bytes(range(100, 132))


def test_setup_signing_switches_signed_only_operation_on(companion):
    companion.mav.setup_signing_send(1, 1, list(SIGNING_KEY), 0)
    attitude = wait_message(companion, "ATTITUDE", 1.0, lambda m: m.get_msgbuf()[2] & 1)
    assert attitude.get_msgbuf()[2] & mavlink.MAVLINK_IFLAG_SIGNED
    assert send_command(companion, mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1, timeout=1.0) is None
    companion.setup_signing(SIGNING_KEY, sign_outgoing=True)
    ack = send_command(companion, mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1)
    assert ack is not None and ack.result == mavlink.MAV_RESULT_ACCEPTED and ack.get_signed()


def test_truth_log_records_the_flight(vehicle, companion):
    """Runs last on the module's vehicle: it stops the process."""
    assert vehicle.stop() == 0
    assert any(line.startswith("stopped:") for line in vehicle.output)
    log = load_truth_log(vehicle.truth_log_path)
    assert log["time"].size > 100 and np.all(np.diff(log["time"]) > 0)
    assert set(np.unique(log["custom_mode"])) >= {PX4_HOLD, PX4_OFFBOARD}
    assert np.all(log["armed"] == 1)
    assert abs(log["position"][-1, 2] + 10.0) < 2.0                 # HOLD kept it near 10 m
    assert log["summary"]["links"]["companion"]["bad_crc"] >= 4
    assert log["summary"]["links"]["companion"]["unsigned_rejected"] >= 1


# ------------------------------------------------------------------------------ faults
def collect_both(first, second, duration: float) -> tuple[list, list]:
    """Read two connections side by side for ``duration`` s (wall clock)."""
    received = ([], [])
    end = time.monotonic() + duration
    while time.monotonic() < end:
        idle = True
        for conn, out in zip((first, second), received):
            msg = conn.recv_match(blocking=False)
            if msg is not None and msg.get_type() != "BAD_DATA":
                out.append(msg)
                idle = False
        if idle:
            time.sleep(0.0005)
    return received


def test_faults_attitude_stall_reboot_and_packet_loss_on_one_link():
    faults = ["attitude_stall@1+0.5", "reboot@2.5", "packet_loss@0+2.4=0.5:gcs"]
    with running_sitl(faults=faults, truth_log=False) as sitl:
        companion = mavlink_client(sitl.companion_url, source_system=1, source_component=COMPANION)
        gcs = mavlink_client(sitl.gcs_url)
        received, gcs_received = collect_both(companion, gcs, 3.3)
        stamps = np.array([m.time_boot_ms for m in received if m.get_type() == "ATTITUDE"])
        imu = np.array([m.time_usec // 1000 for m in received if m.get_type() == "HIGHRES_IMU"])
        jump = np.flatnonzero(np.diff(stamps) < 0)
        assert jump.size == 1, "time_boot_ms must restart exactly once (the reboot)"
        assert stamps[jump[0]] >= 2400 and stamps[jump[0] + 1] <= 100
        before_reboot = stamps[:jump[0] + 1]
        gaps = np.diff(before_reboot)
        assert gaps.max() == pytest.approx(510, abs=15)               # the 0.5 s stall
        stall_start = before_reboot[np.argmax(gaps)]
        assert stall_start == pytest.approx(1000, abs=15)
        assert np.any((imu > stall_start + 50) & (imu < stall_start + 450))   # IMU kept streaming
        assert any(m.get_type() == "STATUSTEXT" and "Rebooted" in m.text for m in received)
        hb = wait_message(companion, "HEARTBEAT", 2.0)
        assert hb.custom_mode == PX4_HOLD and hb.base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED

        gcs_stamps = np.array([m.time_boot_ms for m in gcs_received if m.get_type() == "ATTITUDE"])
        gcs_stamps = gcs_stamps[:np.flatnonzero(np.diff(gcs_stamps) < 0)[0] + 1]   # before the reboot
        lossy = gcs_stamps[(gcs_stamps > 300) & (gcs_stamps < 900)]   # before the stall
        assert 0.3 <= lossy.size / 59 <= 0.7                           # about half of 100 Hz
        clean = before_reboot[(before_reboot > 300) & (before_reboot < 900)]
        assert clean.size == 59                                        # companion link lossless
        companion.close()
        gcs.close()


# ------------------------------------------------------------------------------ signing
def test_signing_key_means_signed_only_operation_from_the_start():
    key = bytes(range(1, 33))
    with running_sitl(signing_key=key, start="ground", truth_log=False,
                      params={**PX4_COMPANION_SETUP, "SITL_PREFLIGHT_S": 0.0}) as sitl:
        unsigned = mavlink_client(sitl.companion_url, source_system=1, source_component=COMPANION)
        hb = unsigned.wait_heartbeat(timeout=5)
        assert hb.get_msgbuf()[2] & mavlink.MAVLINK_IFLAG_SIGNED            # the vehicle signs
        assert not hb.base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED         # ground start
        assert hb.system_status == mavlink.MAV_STATE_STANDBY
        assert send_command(unsigned, mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1, timeout=1.0) is None
        unsigned.close()

        wrong = mavlink_client(sitl.companion_url, source_system=1, source_component=COMPANION)
        wrong.setup_signing(bytes(32 * [7]), sign_outgoing=True,
                            allow_unsigned_callback=lambda mav, msg_id: True)
        assert wait_message(wrong, "ATTITUDE", 2.0) is not None
        assert send_command(wrong, mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1, timeout=1.0) is None
        wrong.close()

        signed = mavlink_client(sitl.companion_url, source_system=1, source_component=COMPANION,
                                signing_key=key)
        assert wait_message(signed, "ATTITUDE", 2.0).get_signed()     # verified with our key
        ack = send_command(signed, mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1)
        assert ack is not None and ack.result == mavlink.MAV_RESULT_ACCEPTED
        assert ack.get_signed()                                            # our key checks out
        hb = wait_message(signed, "HEARTBEAT", 2.0)
        assert hb.base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED
        assert sys_status(signed).errors_count3 >= 2                       # the refused commands
        signed.close()

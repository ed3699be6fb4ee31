"""``ni-mav-sitl --autopilot ardupilot`` over real loopback UDP: ArduCopter on the wire.

One SITL process (hover start, GUIDED, armed) is shared by the module; the tests run in file
order and each puts the vehicle in the mode it needs. Rates are checked on the vehicle's clock
(``time_boot_ms``); attitude and altitude from the ATTITUDE / LOCAL_POSITION_NED it streams once
asked.
"""

from __future__ import annotations

import time

import numpy as np
import pytest
from pymavlink.dialects.v20 import common as mavlink

from ni_mav.control.angles import euler_to_quaternion
from ni_mav.modes import ArduCopterMode as Mode
from sitl.config import default_sitl_config_path, load_sitl_config
from sitl.testing import (collect, mavlink_client, running_sitl, send_command, sitl_vehicle,  # noqa: F401
                          wait_message)

pytestmark = pytest.mark.integration

COMPANION = 191
ROLL_20 = euler_to_quaternion([np.radians(20.0), 0.0, 0.0])
LEVEL = euler_to_quaternion([0.0, 0.0, 0.0])
ATTITUDE_ONLY = 1 | 2 | 4                    # all body rates ignored


@pytest.fixture(scope="module")
def hover_throttle() -> float:
    return load_sitl_config(default_sitl_config_path()).airframe.hover_throttle


@pytest.fixture(scope="module")
def vehicle():
    with running_sitl(autopilot="ardupilot", start="hover", truth_log=False) as sitl:
        yield sitl


@pytest.fixture(scope="module")
def companion(vehicle):
    conn = mavlink_client(vehicle.companion_url, source_system=1, source_component=COMPANION)
    assert conn.wait_heartbeat(timeout=10) is not None
    yield conn
    conn.close()


def clock_rate(messages) -> float:
    span = (messages[-1].time_boot_ms - messages[0].time_boot_ms) / 1000.0
    return (len(messages) - 1) / span


def set_mode(conn, mode: int):
    return send_command(conn, mavlink.MAV_CMD_DO_SET_MODE,
                        mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, int(mode))


def set_param(conn, name: str, value: float, kind: int):
    conn.mav.param_set_send(1, 1, name.encode(), float(value), kind)
    return wait_message(conn, "PARAM_VALUE", 2.0, lambda m: m.param_id == name)


def sys_status(conn):
    collect(conn, 0.05)
    ack = send_command(conn, mavlink.MAV_CMD_REQUEST_MESSAGE, mavlink.MAVLINK_MSG_ID_SYS_STATUS)
    assert ack.result == mavlink.MAV_RESULT_ACCEPTED
    return wait_message(conn, "SYS_STATUS", 2.0)


def stream_targets(conn, duration: float, type_mask: int, q, thrust: float,
                   rate_hz: float = 50.0) -> tuple[list, float]:
    """Send SET_ATTITUDE_TARGET at ``rate_hz`` for ``duration`` s while reading the vehicle.

    Returns the ATTITUDE and LOCAL_POSITION_NED messages received, and the wall time of the last
    set-point sent.
    """
    received, last = [], time.monotonic()
    end = last + duration
    while (now := time.monotonic()) < end:
        conn.mav.set_attitude_target_send(0, 1, 1, type_mask, list(q), 0.0, 0.0, 0.0, thrust)
        last = now
        received += collect(conn, 1.0 / rate_hz, ["ATTITUDE", "LOCAL_POSITION_NED"])
    return received, last


def of_type(messages, name: str) -> list:
    return [m for m in messages if m.get_type() == name]


# ------------------------------------------------------------------------------ identity, streams
def test_a_new_link_gets_nothing_but_arducopter_heartbeats(companion):
    messages = collect(companion, 1.5)
    assert {m.get_type() for m in messages} == {"HEARTBEAT"}
    hb = messages[-1]
    assert hb.get_srcSystem() == 1 and hb.get_srcComponent() == 1
    assert hb.type == mavlink.MAV_TYPE_QUADROTOR
    assert hb.autopilot == mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA
    assert hb.custom_mode == Mode.GUIDED
    for flag in (mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, mavlink.MAV_MODE_FLAG_SAFETY_ARMED,
                 mavlink.MAV_MODE_FLAG_STABILIZE_ENABLED, mavlink.MAV_MODE_FLAG_GUIDED_ENABLED):
        assert hb.base_mode & flag
    assert hb.system_status == mavlink.MAV_STATE_ACTIVE
    assert 1 <= len(messages) <= 2                                   # 1 Hz


def test_set_message_interval_starts_exactly_the_requested_stream(companion):
    ack = send_command(companion, mavlink.MAV_CMD_SET_MESSAGE_INTERVAL,
                       mavlink.MAVLINK_MSG_ID_ATTITUDE, 20_000)
    assert ack.result == mavlink.MAV_RESULT_ACCEPTED
    wait_message(companion, "ATTITUDE", 1.0)
    messages = collect(companion, 1.5)
    attitude = of_type(messages, "ATTITUDE")
    assert clock_rate(attitude) == pytest.approx(50.0, rel=0.02)
    assert {m.get_type() for m in messages} <= {"ATTITUDE", "HEARTBEAT"}
    ack = send_command(companion, mavlink.MAV_CMD_SET_MESSAGE_INTERVAL,
                       mavlink.MAVLINK_MSG_ID_LOCAL_POSITION_NED, 50_000)
    assert ack.result == mavlink.MAV_RESULT_ACCEPTED
    assert clock_rate(collect(companion, 1.0, "LOCAL_POSITION_NED")) == pytest.approx(20.0, rel=0.03)


def test_legacy_request_data_stream_works_per_link(vehicle, companion):
    gcs = mavlink_client(vehicle.gcs_url)
    assert {m.get_type() for m in collect(gcs, 1.1)} == {"HEARTBEAT"}
    gcs.mav.request_data_stream_send(1, 1, mavlink.MAV_DATA_STREAM_EXTRA1, 10, 1)
    wait_message(gcs, "ATTITUDE", 1.0)
    assert clock_rate(collect(gcs, 1.2, "ATTITUDE")) == pytest.approx(10.0, rel=0.05)
    gcs.mav.request_data_stream_send(1, 1, mavlink.MAV_DATA_STREAM_EXTRA1, 10, 0)   # stop
    collect(gcs, 0.2)
    assert collect(gcs, 0.5, "ATTITUDE") == []
    gcs.close()
    assert clock_rate(collect(companion, 1.0, "ATTITUDE")) == pytest.approx(50.0, rel=0.03)


def test_autopilot_version_has_arducopter_capabilities(companion):
    ack = send_command(companion, mavlink.MAV_CMD_REQUEST_MESSAGE,
                       mavlink.MAVLINK_MSG_ID_AUTOPILOT_VERSION)
    assert ack.result == mavlink.MAV_RESULT_ACCEPTED
    version = wait_message(companion, "AUTOPILOT_VERSION", 2.0)
    assert version.capabilities & mavlink.MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_C_CAST
    assert version.capabilities & mavlink.MAV_PROTOCOL_CAPABILITY_SET_ATTITUDE_TARGET
    assert not version.capabilities & mavlink.MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_BYTEWISE
    assert version.flight_sw_version >> 24 == 4


# ------------------------------------------------------------------------------ parameters
def test_guid_options_read_by_name_and_index_and_set(companion):
    companion.mav.param_request_read_send(1, 1, b"GUID_OPTIONS", -1)
    param = wait_message(companion, "PARAM_VALUE", 2.0, lambda m: m.param_id == "GUID_OPTIONS")
    assert param.param_value == 0.0 and param.param_type == mavlink.MAV_PARAM_TYPE_INT32
    companion.mav.param_request_read_send(1, 1, b"", param.param_index)
    by_index = wait_message(companion, "PARAM_VALUE", 2.0, lambda m: m.param_index == param.param_index)
    assert by_index.param_id == "GUID_OPTIONS"
    echo = set_param(companion, "GUID_OPTIONS", 8, mavlink.MAV_PARAM_TYPE_INT32)
    assert echo.param_value == 8.0                                   # C cast, not bytewise
    companion.mav.param_request_read_send(1, 1, b"GUID_OPTIONS", -1)
    assert wait_message(companion, "PARAM_VALUE", 2.0,
                        lambda m: m.param_id == "GUID_OPTIONS").param_value == 8.0
    companion.mav.param_request_list_send(1, 1)
    params = {p.param_id: p for p in collect(companion, 1.0, "PARAM_VALUE")}
    assert {"GUID_TIMEOUT", "ATC_RAT_RLL_P", "ATC_ANG_RLL_P", "WPNAV_SPEED_UP"} <= set(params)
    assert params["GUID_TIMEOUT"].param_value == pytest.approx(3.0)
    assert all(p.param_count == len(params) for p in params.values())


# ------------------------------------------------------------------------------ GUIDED_NOGPS
def test_mode_changes_are_acked_and_announced_by_a_heartbeat(companion):
    ack = set_mode(companion, Mode.AUTO)
    assert ack.result == mavlink.MAV_RESULT_FAILED
    text = wait_message(companion, "STATUSTEXT", 2.0, lambda m: "Mode change to AUTO" in m.text)
    assert text is not None and text.severity == mavlink.MAV_SEVERITY_WARNING
    started = time.monotonic()
    ack = set_mode(companion, Mode.GUIDED_NOGPS)                     # no warm-up stream needed
    assert ack.result == mavlink.MAV_RESULT_ACCEPTED
    hb = wait_message(companion, "HEARTBEAT", 1.0, lambda m: m.custom_mode == Mode.GUIDED_NOGPS)
    assert hb is not None and time.monotonic() - started < 0.5     # at once, not at the next 1 Hz
    assert not hb.base_mode & mavlink.MAV_MODE_FLAG_GUIDED_ENABLED


def test_roll_step_with_thrust_semantic(companion, hover_throttle):
    """GUID_OPTIONS = 8 (set above): thrust is the collective; ArduPilot boosts it by 1/cos."""
    received, _ = stream_targets(companion, 2.5, ATTITUDE_ONLY, ROLL_20, hover_throttle)
    late = [m for m in of_type(received, "ATTITUDE")][-25:]                  # last 0.5 s
    assert np.degrees(np.mean([m.roll for m in late])) == pytest.approx(20.0, abs=1.5)
    assert np.degrees(max(abs(m.pitch) for m in late)) < 2.0
    stream_targets(companion, 1.0, ATTITUDE_ONLY, LEVEL, hover_throttle)


def test_roll_step_with_climb_rate_semantic_holds_altitude(companion):
    assert set_param(companion, "GUID_OPTIONS", 0, mavlink.MAV_PARAM_TYPE_INT32).param_value == 0.0
    received, _ = stream_targets(companion, 2.5, ATTITUDE_ONLY, ROLL_20, 0.5)
    late = of_type(received, "ATTITUDE")[-25:]
    assert np.degrees(np.mean([m.roll for m in late])) == pytest.approx(20.0, abs=1.5)
    heights = np.array([-m.z for m in of_type(received, "LOCAL_POSITION_NED")])
    assert heights.size > 30 and np.ptp(heights) < 0.3                 # 0.5 = hold altitude
    received, _ = stream_targets(companion, 1.5, ATTITUDE_ONLY, LEVEL, 0.5)
    assert abs(np.degrees(of_type(received, "ATTITUDE")[-1].roll)) < 2.0


def test_partial_rate_mask_is_ignored_and_counted(companion):
    before = sys_status(companion).errors_count1
    received, _ = stream_targets(companion, 1.0, 1 | 2, ROLL_20, 0.5)     # yaw rate only: bad
    assert max(abs(np.degrees(m.roll)) for m in of_type(received, "ATTITUDE")) < 3.0
    assert sys_status(companion).errors_count1 >= before + 30


def test_actuator_controls_are_ignored_and_counted(companion):
    before = sys_status(companion).errors_count4
    for _ in range(5):
        companion.mav.set_actuator_control_target_send(0, 0, 1, 1, [0.5, 0, 0, 0.9, 0, 0, 0, 0])
    assert sys_status(companion).errors_count4 == before + 5
    assert abs(np.degrees(wait_message(companion, "ATTITUDE", 1.0).roll)) < 3.0


def test_guid_timeout_levels_the_vehicle_silently(companion):
    assert set_param(companion, "GUID_TIMEOUT", 0.5,
                     mavlink.MAV_PARAM_TYPE_REAL32).param_value == pytest.approx(0.5)
    received, last = stream_targets(companion, 1.5, ATTITUDE_ONLY, ROLL_20, 0.5)
    assert np.degrees(of_type(received, "ATTITUDE")[-1].roll) == pytest.approx(20.0, abs=2.0)
    received = collect(companion, 2.0, ["ATTITUDE", "STATUSTEXT"])
    assert of_type(received, "STATUSTEXT") == []                   # ArduCopter says nothing
    assert abs(np.degrees(of_type(received, "ATTITUDE")[-1].roll)) < 2.0
    hb = wait_message(companion, "HEARTBEAT", 1.5)
    assert hb.custom_mode == Mode.GUIDED_NOGPS and hb.base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED
    set_param(companion, "GUID_TIMEOUT", 3.0, mavlink.MAV_PARAM_TYPE_REAL32)


def test_outside_guided_set_attitude_target_is_ignored(companion):
    # ALT_HOLD flies level whatever its speed (LOITER would tilt to brake the drift that the roll
    # steps left); a followed 20 deg target would show.
    assert set_mode(companion, Mode.ALT_HOLD).result == mavlink.MAV_RESULT_ACCEPTED
    before = sys_status(companion).errors_count4
    received, _ = stream_targets(companion, 0.8, ATTITUDE_ONLY, ROLL_20, 0.5)
    assert max(abs(np.degrees(m.roll)) for m in of_type(received, "ATTITUDE")) < 3.0
    assert sys_status(companion).errors_count4 >= before + 20


# ------------------------------------------------------------------------------ the fixture
@pytest.mark.sitl_options(autopilot="ardupilot", start="ground", truth_log=False)
def test_sitl_vehicle_fixture_takes_the_autopilot_option(sitl_vehicle):
    conn = mavlink_client(sitl_vehicle.companion_url, source_system=1, source_component=COMPANION)
    hb = conn.wait_heartbeat(timeout=10)
    assert hb.autopilot == mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA
    assert hb.custom_mode == Mode.STABILIZE and not hb.base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED
    assert hb.system_status == mavlink.MAV_STATE_STANDBY
    assert "ardupilot 4.5 autopilot" in sitl_vehicle.output[0]
    conn.close()


# --------------------------------------------------------------- the 400 Hz main-loop grid
def attitude_gaps_ms(client, count: int) -> list[int]:
    stamps = []
    while len(stamps) < count:
        message = wait_message(client, "ATTITUDE", 2.0)
        assert message is not None
        stamps.append(int(message.time_boot_ms))
    return [b - a for a, b in zip(stamps, stamps[1:])]


def test_ardupilot_streams_on_its_400_hz_loop_and_refuses_faster():
    """250 Hz ATTITUDE leaves on ArduCopter's 2.5 ms loop grid (gaps 2.5/5 ms, mean 4 ms, as seen
    on ArduCopter SITL); 400 and 500 Hz are DENIED with "... too fast. Increase
    SCHED_LOOP_RATE"; 333 Hz (3 ms) is accepted."""
    with running_sitl(autopilot="ardupilot", truth_log=False) as vehicle:
        client = mavlink_client(vehicle.gcs_url)
        assert client.wait_heartbeat(timeout=10) is not None
        ack = send_command(client, mavlink.MAV_CMD_SET_MESSAGE_INTERVAL,
                           mavlink.MAVLINK_MSG_ID_ATTITUDE, 4000)
        assert ack is not None and ack.result == mavlink.MAV_RESULT_ACCEPTED
        gaps = attitude_gaps_ms(client, 401)[50:]          # after the first due times settle
        texts = []
        for hz in (400, 500):
            ack = send_command(client, mavlink.MAV_CMD_SET_MESSAGE_INTERVAL,
                               mavlink.MAVLINK_MSG_ID_ATTITUDE, 1e6 / hz)
            assert ack is not None and ack.result == mavlink.MAV_RESULT_DENIED, hz
            for _ in range(2):
                text = wait_message(client, "STATUSTEXT", 2.0)
                texts.append(text.text if text is not None else "")
        ack = send_command(client, mavlink.MAV_CMD_SET_MESSAGE_INTERVAL,
                           mavlink.MAVLINK_MSG_ID_ATTITUDE, 1e6 / 333.0)
        assert ack is not None and ack.result == mavlink.MAV_RESULT_ACCEPTED
    print(f"measured: ArduCopter 250 Hz ATTITUDE gaps {sorted(set(gaps))} ms, "
          f"mean {np.mean(gaps):.3f} ms")
    assert set(gaps) <= {2, 3, 5} and {5} < set(gaps)
    assert np.mean(gaps) == pytest.approx(4.0, abs=0.05)
    joined = "".join(texts)
    assert "Requested rate for message ID 30 too fast. Increase SCHED_LOOP_RATE" in joined

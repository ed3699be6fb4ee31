"""Third-party MAVLink clients against the real SITL process: pymavlink's mavutil and MAVSDK.

The SITL must look like a PX4 vehicle to tools written for PX4, not only to our own code.
MAVSDK-Python 4.x is the native (cmavsdk) binding: ``mavsdk.asyncio`` with ``Mavsdk``,
``first_autopilot`` and plugin wrappers (``TelemetryAsync``, ``ActionAsync``, ``ParamAsync``).
If it cannot be imported or loaded here the test fails with the reason; it does not skip.
"""

from __future__ import annotations

import asyncio
import os

import pytest

from ni_mav.modes import PX4_HOLD
from sitl.testing import PX4_COMPANION_SETUP, running_sitl

pytestmark = pytest.mark.integration


@pytest.fixture(scope="module")
def vehicle():
    # Preflight checks passed at boot (PX4's own take ~12 s: tests/integration/test_px4_boot.py).
    with running_sitl(start="ground", truth_log=False,
                      params={**PX4_COMPANION_SETUP, "SITL_PREFLIGHT_S": 0.0}) as sitl:
        yield sitl


# ------------------------------------------------------------------------------ mavutil
def test_mavutil_heartbeat_attitude_and_arm_disarm(vehicle):
    os.environ["MAVLINK20"] = "1"
    from pymavlink import mavutil

    conn = mavutil.mavlink_connection(vehicle.companion_url, source_system=1, source_component=191)
    try:
        hb = conn.wait_heartbeat(timeout=10)
        assert hb is not None and hb.autopilot == mavutil.mavlink.MAV_AUTOPILOT_PX4
        assert conn.target_system == 1 and hb.get_srcComponent() == 1
        assert conn.flightmode in ("LOITER", "AUTO.LOITER", "HOLD")       # mavutil's PX4 mode name
        assert hb.custom_mode == PX4_HOLD
        attitude = conn.recv_match(type="ATTITUDE", blocking=True, timeout=5)
        assert attitude is not None and abs(attitude.roll) < 0.05 and abs(attitude.pitch) < 0.05

        conn.arducopter_arm()
        ack = conn.recv_match(type="COMMAND_ACK", blocking=True, timeout=5)
        assert ack.command == mavutil.mavlink.MAV_CMD_COMPONENT_ARM_DISARM
        assert ack.result == mavutil.mavlink.MAV_RESULT_ACCEPTED
        conn.motors_armed_wait()                                   # HEARTBEAT shows SAFETY_ARMED
        conn.arducopter_disarm()
        ack = conn.recv_match(type="COMMAND_ACK", blocking=True, timeout=5)
        assert ack.result == mavutil.mavlink.MAV_RESULT_ACCEPTED
        conn.motors_disarmed_wait()
    finally:
        conn.close()


# ------------------------------------------------------------------------------ MAVSDK
def import_mavsdk():
    """MAVSDK's asyncio API, or a test failure that says why it is unusable."""
    try:
        from mavsdk.asyncio import ComponentType, Configuration, Mavsdk
        from mavsdk.asyncio.plugins.action import ActionAsync
        from mavsdk.asyncio.plugins.param import ParamAsync
        from mavsdk.asyncio.plugins.telemetry import FlightMode, TelemetryAsync
    except Exception as exc:  # ImportError, or OSError from loading libcmavsdk.so
        pytest.fail(f"MAVSDK-Python 4.x (pip install 'mavsdk>=4', the test extra) is needed for "
                    f"the interop test and could not be loaded: {exc!r}")
    return ComponentType, Configuration, Mavsdk, ActionAsync, ParamAsync, FlightMode, TelemetryAsync


async def first(generator, timeout: float, condition=lambda value: True):
    """The first value of an async generator that satisfies ``condition``, within ``timeout`` s."""
    async def scan():
        async for value in generator:
            if condition(value):
                return value
    try:
        return await asyncio.wait_for(scan(), timeout)
    finally:
        await generator.aclose()


async def fly_with_mavsdk(port: int) -> dict:
    ComponentType, Configuration, Mavsdk, ActionAsync, ParamAsync, FlightMode, TelemetryAsync = import_mavsdk()
    seen = {}
    config = Configuration.create_with_component_type(ComponentType.GROUND_STATION)
    async with Mavsdk(config) as mavsdk:
        await mavsdk.add_any_connection(f"udpin://127.0.0.1:{port}")
        system = await mavsdk.first_autopilot(timeout_s=15.0)
        assert system is not None, "MAVSDK saw no autopilot on the SITL's ground-station link"
        seen["connected"] = await system.is_connected()
        seen["system_id"] = await system.get_system_id()
        seen["autopilot"] = (await system.autopilot_type()).name
        telemetry, action, param = TelemetryAsync(system), ActionAsync(system), ParamAsync(system)
        seen["euler"] = await first(telemetry.subscribe_attitude_euler(), 10.0)
        seen["flight_mode"] = await first(telemetry.subscribe_flight_mode(), 10.0,
                                          lambda mode: mode != FlightMode.UNKNOWN)
        seen["loss_timeout"] = await param.get_param_float("COM_OF_LOSS_T")
        seen["rc_except"] = await param.get_param_int("COM_RCL_EXCEPT")
        await action.arm()
        seen["armed"] = await first(telemetry.subscribe_armed(), 10.0, lambda armed: armed)
        await action.disarm()
        seen["disarmed"] = await first(telemetry.subscribe_armed(), 10.0, lambda armed: not armed)
        seen["hold"] = FlightMode.HOLD
    return seen


def test_mavsdk_connects_reads_attitude_params_and_arms(vehicle):
    seen = asyncio.run(fly_with_mavsdk(vehicle.gcs_port))
    assert seen["connected"] and seen["system_id"] == 1
    assert seen["autopilot"] == "PX4"
    euler = seen["euler"]
    assert abs(euler.roll_deg) < 3.0 and abs(euler.pitch_deg) < 3.0        # level on the ground
    assert seen["flight_mode"] == seen["hold"]
    assert seen["loss_timeout"] == pytest.approx(1.0)                      # PX4 default
    assert seen["rc_except"] == 4      # PX4 bytewise int32 (running_sitl sets the companion set-up)
    assert seen["armed"] is True and seen["disarmed"] is False
    assert vehicle.process.poll() is None

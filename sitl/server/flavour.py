"""Which autopilot the SITL is on the wire: PX4 (the default) or ArduCopter.

A :class:`Flavour` gathers everything that differs between the two, so the simulation, the
telemetry, the command handler and the server stay flavour-neutral:

=====================  ==========================  =================================
                       ``px4``                     ``ardupilot``
=====================  ==========================  =================================
autopilot logic        ``autopilot.Autopilot``     ``ardupilot.ArduCopterAutopilot``
HEARTBEAT.autopilot    MAV_AUTOPILOT_PX4 (12)      MAV_AUTOPILOT_ARDUPILOTMEGA (3)
HEARTBEAT.base_mode    PX4 commander's flags       ArduCopter's (below)
custom_mode            ``main << 16 | sub << 24``  the ArduCopter mode number
DO_SET_MODE            p2 main mode, p3 sub mode   p2 mode number
streams on a new link  PX4 onboard rates           HEARTBEAT 1 Hz only (SRn_* 0)
REQUEST_DATA_STREAM    ``commands.DATA_STREAMS``   ``ARDUPILOT_DATA_STREAMS``
parameters             PX4 set, bytewise ints      ArduCopter set, C-cast
AUTOPILOT_VERSION      PX4 v1.13.3 / v1.15.4       ArduCopter 4.5.7, C_CAST
                       (``px4_version``), BYTEWISE
mode change accepted   ACK + a stale HEARTBEAT     ACK + immediate HEARTBEAT on every link
                       (the old mode)              (also on the autopilot's own changes)
STATUSTEXT             every link (v1.13); links   every link
                       with a GCS heartbeat (1.15)
=====================  ==========================  =================================

ArduCopter's ``base_mode`` (``GCS_MAVLINK_Copter::base_mode``): ``STABILIZE_ENABLED |
MANUAL_INPUT_ENABLED | CUSTOM_MODE_ENABLED``, ``+ GUIDED_ENABLED`` while the horizontal position
controller runs, ``+ SAFETY_ARMED`` when armed.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable, Mapping

from pymavlink.dialects.v20 import common as mavlink

from sitl.ardupilot.autopilot import FIRMWARE_VERSION, ArduCopterAutopilot
from sitl.ardupilot.parameters import ArduPilotParameterTable
from sitl.px4.autopilot import Autopilot
from sitl.server.commands import DATA_STREAMS, arducopter_mode_from_command, px4_mode_from_command
from sitl.px4.parameters import ParameterTable
from sitl.server.streams import DEFAULT_RATES_HZ, OPTIONAL_STREAMS, StreamSchedule
from sitl.server.telemetry import CAPABILITIES, FLIGHT_SW_VERSION, px4_base_mode

#: ArduCopter's REQUEST_DATA_STREAM groups (``GCS_Common.cpp`` ``STREAM_*_msgs``), restricted to
#: the messages the SITL builds. HIGHRES_IMU stands in for RAW_IMU / SCALED_IMU*.
ARDUPILOT_DATA_STREAMS = {
    mavlink.MAV_DATA_STREAM_RAW_SENSORS: (mavlink.MAVLINK_MSG_ID_HIGHRES_IMU,),
    mavlink.MAV_DATA_STREAM_EXTENDED_STATUS: (mavlink.MAVLINK_MSG_ID_SYS_STATUS,),
    mavlink.MAV_DATA_STREAM_POSITION: (mavlink.MAVLINK_MSG_ID_GLOBAL_POSITION_INT,
                                       mavlink.MAVLINK_MSG_ID_LOCAL_POSITION_NED),
    mavlink.MAV_DATA_STREAM_RC_CHANNELS: (mavlink.MAVLINK_MSG_ID_SERVO_OUTPUT_RAW,),
    mavlink.MAV_DATA_STREAM_EXTRA1: (mavlink.MAVLINK_MSG_ID_ATTITUDE,),
    mavlink.MAV_DATA_STREAM_EXTRA2: (mavlink.MAVLINK_MSG_ID_VFR_HUD,),
    mavlink.MAV_DATA_STREAM_EXTRA3: (mavlink.MAVLINK_MSG_ID_SYSTEM_TIME,
                                     mavlink.MAVLINK_MSG_ID_BATTERY_STATUS),
}
#: GCS_MAVLINK_Copter::capabilities() | GCS_MAVLINK::capabilities() (no terrain, no FTP here).
ARDUPILOT_CAPABILITIES = (mavlink.MAV_PROTOCOL_CAPABILITY_MISSION_FLOAT
                          | mavlink.MAV_PROTOCOL_CAPABILITY_PARAM_FLOAT
                          | mavlink.MAV_PROTOCOL_CAPABILITY_MISSION_INT
                          | mavlink.MAV_PROTOCOL_CAPABILITY_COMMAND_INT
                          | mavlink.MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_LOCAL_NED
                          | mavlink.MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_GLOBAL_INT
                          | mavlink.MAV_PROTOCOL_CAPABILITY_FLIGHT_TERMINATION
                          | mavlink.MAV_PROTOCOL_CAPABILITY_SET_ATTITUDE_TARGET
                          | mavlink.MAV_PROTOCOL_CAPABILITY_MAVLINK2
                          | mavlink.MAV_PROTOCOL_CAPABILITY_MISSION_FENCE
                          | mavlink.MAV_PROTOCOL_CAPABILITY_MISSION_RALLY
                          | mavlink.MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_C_CAST)
ARDUPILOT_SW_VERSION = ((FIRMWARE_VERSION[0] << 24) | (FIRMWARE_VERSION[1] << 16)
                        | (FIRMWARE_VERSION[2] << 8) | mavlink.FIRMWARE_VERSION_TYPE_OFFICIAL)


def arducopter_base_mode(autopilot) -> int:
    """``HEARTBEAT.base_mode`` as ArduCopter fills it."""
    base_mode = (mavlink.MAV_MODE_FLAG_STABILIZE_ENABLED
                 | mavlink.MAV_MODE_FLAG_MANUAL_INPUT_ENABLED
                 | mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED)
    if autopilot.position_control_active:
        base_mode |= mavlink.MAV_MODE_FLAG_GUIDED_ENABLED
    if autopilot.armed:
        base_mode |= mavlink.MAV_MODE_FLAG_SAFETY_ARMED
    return base_mode


@dataclass(frozen=True)
class Flavour:
    """The wire-level personality of one emulated autopilot (see the module table)."""

    name: str
    mav_autopilot: int
    autopilot_class: type
    parameter_table_class: type
    default_rates_hz: Mapping[int, float]
    optional_streams: tuple[int, ...]
    data_streams: Mapping[int, tuple[int, ...]]
    capabilities: int
    flight_sw_version: int
    heartbeat_on_mode_change: bool
    stale_heartbeat_after_ack: bool
    base_mode: Callable[[object], int]
    custom_mode_from_command: Callable[[list], int]
    #: The parameter holding the autopilot's hover-throttle estimate.
    hover_parameter: str

    def make_autopilot(self, airframe, config, rate_hz: float):
        """The autopilot logic, stepped at ``rate_hz`` [Hz]."""
        return self.autopilot_class(airframe, config, rate_hz)

    def make_parameters(self, autopilot, system_id: int):
        """The parameter-protocol table over ``autopilot``'s parameters."""
        return self.parameter_table_class(autopilot, system_id)

    def stream_schedule(self) -> StreamSchedule:
        """A new link's stream schedule (this flavour's defaults)."""
        return StreamSchedule(dict(self.default_rates_hz), self.optional_streams)


PX4 = Flavour(
    name="px4", mav_autopilot=mavlink.MAV_AUTOPILOT_PX4, autopilot_class=Autopilot,
    hover_parameter="MPC_THR_HOVER",
    parameter_table_class=ParameterTable, default_rates_hz=DEFAULT_RATES_HZ,
    optional_streams=OPTIONAL_STREAMS, data_streams=DATA_STREAMS, capabilities=CAPABILITIES,
    flight_sw_version=FLIGHT_SW_VERSION, heartbeat_on_mode_change=False,
    stale_heartbeat_after_ack=True,
    base_mode=px4_base_mode, custom_mode_from_command=px4_mode_from_command)

ARDUPILOT = Flavour(
    name="ardupilot", mav_autopilot=mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA,
    hover_parameter="MOT_THST_HOVER",
    autopilot_class=ArduCopterAutopilot, parameter_table_class=ArduPilotParameterTable,
    default_rates_hz={mavlink.MAVLINK_MSG_ID_HEARTBEAT: 1.0},
    optional_streams=tuple(sorted((set(DEFAULT_RATES_HZ) | set(OPTIONAL_STREAMS))
                                  - {mavlink.MAVLINK_MSG_ID_HEARTBEAT})),
    data_streams=ARDUPILOT_DATA_STREAMS, capabilities=ARDUPILOT_CAPABILITIES,
    flight_sw_version=ARDUPILOT_SW_VERSION, heartbeat_on_mode_change=True,
    stale_heartbeat_after_ack=False,
    base_mode=arducopter_base_mode, custom_mode_from_command=arducopter_mode_from_command)

FLAVOURS = {flavour.name: flavour for flavour in (PX4, ARDUPILOT)}


def flavour_for(name: str) -> Flavour:
    """The :class:`Flavour` called ``name`` (``"px4"`` or ``"ardupilot"``)."""
    try:
        return FLAVOURS[name]
    except KeyError:
        raise ValueError(f"unknown autopilot flavour {name!r}; expected one of "
                         f"{', '.join(FLAVOURS)}") from None

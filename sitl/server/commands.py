"""What the emulated autopilot answers to incoming MAVLink: commands, set-points and services.

:class:`MessageHandler` turns one received message into the replies to send back on the link it
came on. Every ``COMMAND_LONG`` / ``COMMAND_INT`` addressed to us gets a ``COMMAND_ACK``;
commands the SITL does not implement get ``MAV_RESULT_UNSUPPORTED``, never silence. Parameters
may be NaN (MAVSDK sends NaN for unused ones): integer parameters read NaN as 0.

Implemented commands: ``COMPONENT_ARM_DISARM`` (400; param2 = 21196 forces),
``DO_SET_MODE`` (176; param1 with ``MAV_MODE_FLAG_CUSTOM_MODE_ENABLED``; PX4: param2 main mode,
param3 sub mode; ArduCopter: param2 the mode number; an accepted PX4 mode change is followed by
a stale HEARTBEAT, as PX4's threads can produce; the server sends ArduCopter's immediate
HEARTBEAT on every mode change), ``SET_MESSAGE_INTERVAL`` (511),
``GET_MESSAGE_INTERVAL`` (510),
``REQUEST_MESSAGE`` (512), ``REQUEST_AUTOPILOT_CAPABILITIES`` (520) and
``PREFLIGHT_REBOOT_SHUTDOWN`` (246; reboot when disarmed).

Services answered the way PX4 answers them on connect: parameters (``PARAM_REQUEST_LIST``,
``PARAM_REQUEST_READ``, ``PARAM_SET``), missions (an empty mission of every type),
``TIMESYNC``, ``PING``, the legacy ``REQUEST_DATA_STREAM`` (mapped onto message intervals) and
``SET_MODE``. Set-points (``SET_ACTUATOR_CONTROL_TARGET`` group 0, ``SET_ATTITUDE_TARGET``)
addressed to our system go to the autopilot (the ArduPilot flavour ignores the first).
What differs by flavour (mode decoding, data-stream groups) comes from ``simulation.flavour``.
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass, field
from typing import Callable

from pymavlink.dialects.v20 import common as mavlink

from ni_mav.modes import px4_custom_mode

log = logging.getLogger(__name__)

#: param2 of MAV_CMD_COMPONENT_ARM_DISARM that forces the (dis)arm.
FORCE_MAGIC = 21196

#: REQUEST_DATA_STREAM stream ids -> the messages PX4/ArduPilot put in them.
DATA_STREAMS = {
    mavlink.MAV_DATA_STREAM_RAW_SENSORS: (mavlink.MAVLINK_MSG_ID_HIGHRES_IMU,),
    mavlink.MAV_DATA_STREAM_EXTENDED_STATUS: (mavlink.MAVLINK_MSG_ID_SYS_STATUS,
                                              mavlink.MAVLINK_MSG_ID_EXTENDED_SYS_STATE),
    mavlink.MAV_DATA_STREAM_RAW_CONTROLLER: (mavlink.MAVLINK_MSG_ID_SERVO_OUTPUT_RAW,
                                             mavlink.MAVLINK_MSG_ID_ATTITUDE_TARGET),
    mavlink.MAV_DATA_STREAM_POSITION: (mavlink.MAVLINK_MSG_ID_LOCAL_POSITION_NED,
                                       mavlink.MAVLINK_MSG_ID_GLOBAL_POSITION_INT),
    mavlink.MAV_DATA_STREAM_EXTRA1: (mavlink.MAVLINK_MSG_ID_ATTITUDE,),
    mavlink.MAV_DATA_STREAM_EXTRA2: (mavlink.MAVLINK_MSG_ID_VFR_HUD,),
    mavlink.MAV_DATA_STREAM_EXTRA3: (mavlink.MAVLINK_MSG_ID_ATTITUDE_QUATERNION,),
}


@dataclass
class Replies:
    """What one incoming message produced.

    Attributes
    ----------
    messages : list
        To send back on the link it came on, in order.
    handled : bool
        False if the message was addressed to another system or component (the server counts
        it as foreign).
    broadcast : list
        To send on every link (a parameter's new value after ``PARAM_SET``).
    """

    messages: list
    handled: bool = True
    broadcast: list = field(default_factory=list)


class MessageHandler:
    """Dispatches incoming messages to the autopilot, the link's streams and the services.

    Parameters
    ----------
    simulation : sitl.simulation.Simulation
        Current time, state and the autopilot.
    telemetry : sitl.server.telemetry.Telemetry
        Builds requested messages.
    parameters : sitl.px4.parameters.ParameterTable
    system_id, component_id : int
        Our identity; messages addressed to another system are not for us.
    reboot : callable
        Called with no argument to reboot the vehicle (after the ACK is queued).
    setup_signing : callable
        Called with the 32-byte key of a ``SETUP_SIGNING`` message (None: all-zero key, off).
    """

    def __init__(self, simulation, telemetry, parameters, system_id: int, component_id: int,
                 reboot: Callable[[], None], setup_signing: Callable[[bytes], None]) -> None:
        self.sim = simulation
        self.telemetry = telemetry
        self.parameters = parameters
        self.system_id = system_id
        self.component_id = component_id
        self.reboot = reboot
        self.setup_signing = setup_signing
        self._handlers = {
            "COMMAND_LONG": self._command_long,
            "COMMAND_INT": self._command_int,
            "SET_ACTUATOR_CONTROL_TARGET": self._actuator_target,
            "SET_ATTITUDE_TARGET": self._attitude_target,
            "SET_MODE": self._set_mode,
            "PARAM_REQUEST_LIST": self._param_request_list,
            "PARAM_REQUEST_READ": self._param_request_read,
            "PARAM_SET": self._param_set,
            "MISSION_REQUEST_LIST": self._mission_request_list,
            "MISSION_COUNT": self._mission_count,
            "MISSION_CLEAR_ALL": self._mission_clear_all,
            "TIMESYNC": self._timesync,
            "PING": self._ping,
            "REQUEST_DATA_STREAM": self._request_data_stream,
            "SETUP_SIGNING": self._setup_signing,
            "HEARTBEAT": self._heartbeat,
        }
        self._commands = {
            mavlink.MAV_CMD_COMPONENT_ARM_DISARM: self._arm_disarm,
            mavlink.MAV_CMD_DO_SET_MODE: self._do_set_mode,
            mavlink.MAV_CMD_SET_MESSAGE_INTERVAL: self._set_message_interval,
            mavlink.MAV_CMD_GET_MESSAGE_INTERVAL: self._get_message_interval,
            mavlink.MAV_CMD_REQUEST_MESSAGE: self._request_message,
            mavlink.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES: self._request_capabilities,
            mavlink.MAV_CMD_PREFLIGHT_REBOOT_SHUTDOWN: self._reboot_shutdown,
        }

    def handle(self, msg, streams) -> Replies | None:
        """Replies to ``msg``; ``streams`` is the :class:`sitl.server.streams.StreamSchedule` of its link.

        None if the SITL does not know the message type at all.
        """
        handler = self._handlers.get(msg.get_type())
        return None if handler is None else handler(msg, streams)

    # ----------------------------------------------------------------- addressing
    def _for_us(self, msg, component: bool = True) -> bool:
        system = getattr(msg, "target_system", 0)
        comp = getattr(msg, "target_component", 0)
        return system in (0, self.system_id) and (not component or comp in (0, self.component_id))

    def _ack(self, msg, command: int, result: int):
        return mavlink.MAVLink_command_ack_message(command, result, 0, 0, msg.get_srcSystem(),
                                                   msg.get_srcComponent())

    # ----------------------------------------------------------------- commands
    def _command_long(self, msg, streams) -> Replies:
        params = [msg.param1, msg.param2, msg.param3, msg.param4, msg.param5, msg.param6,
                  msg.param7]
        return self._command(msg, msg.command, params, streams)

    def _command_int(self, msg, streams) -> Replies:
        params = [msg.param1, msg.param2, msg.param3, msg.param4, msg.x, msg.y, msg.z]
        return self._command(msg, msg.command, params, streams)

    def _command(self, msg, command: int, params: list, streams) -> Replies:
        if not self._for_us(msg):
            return Replies([], handled=False)
        handler = self._commands.get(command)
        if handler is None:
            return Replies([self._ack(msg, command, mavlink.MAV_RESULT_UNSUPPORTED)])
        try:
            result, extra = handler(params, streams)
        except (ValueError, TypeError, OverflowError, KeyError):
            log.exception("command %d with params %s failed", command, params)
            result, extra = mavlink.MAV_RESULT_FAILED, []
        return Replies([self._ack(msg, command, result), *extra])

    def _arm_disarm(self, params, streams):
        arm = _whole(params[0]) == 1
        force = _whole(params[1]) == FORCE_MAGIC
        return self.sim.autopilot.handle_arm(self.sim.time, arm, force), []

    def _do_set_mode(self, params, streams):
        if not _whole(params[0]) & mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED:
            return mavlink.MAV_RESULT_DENIED, []
        return self._change_mode(self.sim.flavour.custom_mode_from_command(params))

    def _change_mode(self, custom_mode: int):
        """Ask the autopilot for ``custom_mode``: (MAV_RESULT, extra replies)."""
        before = self.sim.autopilot.custom_mode
        result = self.sim.autopilot.handle_set_mode(self.sim.time, custom_mode, self.sim.state)
        extra = []
        if result == mavlink.MAV_RESULT_ACCEPTED and self.sim.flavour.stale_heartbeat_after_ack:
            # PX4's HEARTBEAT stream copies vehicle_status on its own thread: one sent just
            # after the ACK can still carry the mode from before the change (seen on v1.15.4:
            # 4 ms after the ACK). The SITL always sends that worst case.
            extra.append(self.telemetry.heartbeat(custom_mode=before))
        return result, extra

    def _set_message_interval(self, params, streams):
        msg_id, interval_us = _whole(params[0]), float(params[1])
        if not math.isfinite(interval_us) or interval_us < -1:
            return mavlink.MAV_RESULT_DENIED, []
        if msg_id == mavlink.MAVLINK_MSG_ID_HEARTBEAT and self.sim.flavour.name == "px4":
            # PX4: MavlinkReceiver::set_message_interval returns PX4_ERROR for HEARTBEAT
            # (src/modules/mavlink/mavlink_receiver.cpp): MAV_RESULT_FAILED.
            return mavlink.MAV_RESULT_FAILED, []
        if self.sim.flavour.name == "ardupilot" and interval_us > 0:
            # ArduPilot keeps whole milliseconds and refuses an interval shorter than its main
            # loop (GCS_MAVLINK::set_message_interval / cap_message_interval: at SCHED_LOOP_RATE
            # 400, 400 and 500 Hz are DENIED, 333 Hz is accepted), with a STATUSTEXT.
            interval_ms = int(interval_us // 1000)
            if interval_ms * 1e-3 < self.sim.autopilot.loop_period - 1e-9:
                self.sim.autopilot.announce(self.sim.time, mavlink.MAV_SEVERITY_WARNING,
                                            f"Requested rate for message ID {msg_id} too fast. "
                                            "Increase SCHED_LOOP_RATE")
                return mavlink.MAV_RESULT_DENIED, []
            interval_us = interval_ms * 1000.0
        if not streams.set_interval(msg_id, interval_us, self.sim.time):
            return mavlink.MAV_RESULT_UNSUPPORTED, []
        return mavlink.MAV_RESULT_ACCEPTED, []

    def _get_message_interval(self, params, streams):
        msg_id = _whole(params[0])
        return mavlink.MAV_RESULT_ACCEPTED, [
            mavlink.MAVLink_message_interval_message(msg_id, streams.interval_us(msg_id))]

    def _request_message(self, params, streams):
        msg_id = _whole(params[0])
        if msg_id == mavlink.MAVLINK_MSG_ID_MESSAGE_INTERVAL:
            return self._get_message_interval(params[1:], streams)
        if not self.telemetry.can_build(msg_id):
            return mavlink.MAV_RESULT_UNSUPPORTED, []
        message = self.telemetry.build(msg_id)
        if message is None:                 # nothing to send (PX4: RC_CHANNELS without RC)
            return mavlink.MAV_RESULT_DENIED, []
        return mavlink.MAV_RESULT_ACCEPTED, [message]

    def _request_capabilities(self, params, streams):
        if _whole(params[0]) != 1:
            return mavlink.MAV_RESULT_ACCEPTED, []
        return mavlink.MAV_RESULT_ACCEPTED, [self.telemetry.autopilot_version()]

    def _reboot_shutdown(self, params, streams):
        action = _whole(params[0])
        if action == 0:
            return mavlink.MAV_RESULT_ACCEPTED, []
        if action != 1:
            return mavlink.MAV_RESULT_UNSUPPORTED, []
        if self.sim.autopilot.armed:
            return mavlink.MAV_RESULT_DENIED, []
        self.reboot()
        return mavlink.MAV_RESULT_ACCEPTED, []

    # ----------------------------------------------------------------- set-points
    def _actuator_target(self, msg, streams) -> Replies:
        if not self._for_us(msg, component=False) or msg.group_mlx != 0:
            return Replies([], handled=False)
        self.sim.autopilot.handle_actuator_controls(self.sim.time, msg.controls[:4])
        return Replies([])

    def _attitude_target(self, msg, streams) -> Replies:
        if not self._for_us(msg, component=False):
            return Replies([], handled=False)
        rates = (msg.body_roll_rate, msg.body_pitch_rate, msg.body_yaw_rate)
        self.sim.autopilot.handle_attitude_target(self.sim.time, msg.type_mask, msg.q, rates,
                                                  msg.thrust)
        return Replies([])

    def _set_mode(self, msg, streams) -> Replies:
        if msg.target_system != self.system_id:
            return Replies([], handled=False)
        result, extra = mavlink.MAV_RESULT_DENIED, []
        if msg.base_mode & mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED:
            result, extra = self._change_mode(msg.custom_mode)
        return Replies([self._ack(msg, mavlink.MAVLINK_MSG_ID_SET_MODE, result), *extra])

    # ----------------------------------------------------------------- parameters
    def _heartbeat(self, msg, streams) -> Replies:
        """An onboard controller's HEARTBEAT keeps PX4's mission-computer link alive."""
        note = getattr(self.sim.autopilot, "note_onboard_heartbeat", None)
        if note is not None and msg.type == mavlink.MAV_TYPE_ONBOARD_CONTROLLER:
            note(self.sim.time)
        return Replies([])

    def _param_request_list(self, msg, streams) -> Replies:
        if not self._for_us(msg):
            return Replies([], handled=False)
        return Replies([self.parameters.message(i) for i in range(len(self.parameters))])

    def _param_request_read(self, msg, streams) -> Replies:
        if not self._for_us(msg):
            return Replies([], handled=False)
        index = self.parameters.find(msg.param_id, msg.param_index)
        if index is None and getattr(self.parameters, "param_error_for_unknown", False):
            return Replies([mavlink.MAVLink_param_error_message(
                msg.get_srcSystem(), msg.get_srcComponent(), _as_bytes(msg.param_id),
                msg.param_index,
                mavlink.MAV_PARAM_ERROR_DOES_NOT_EXIST)])
        return Replies([] if index is None else [self.parameters.message(index)])

    def _param_set(self, msg, streams) -> Replies:
        if not self._for_us(msg):
            return Replies([], handled=False)
        changed = self.parameters.set(msg.param_id, msg.param_value)
        if changed is not None:
            # A new value is broadcast on every link, as the MAVLink parameter protocol asks
            # (mavlink-devguide services/parameter.md: after PARAM_SET "the recipient should
            # broadcast the current value") and as the autopilots do: ArduPilot's
            # GCS::send_parameter_value sends it "to all active MAVLink connections"
            # (libraries/GCS_MAVLink/GCS_Param.cpp); PX4's MavlinkParametersManager, one per
            # MAVLink instance, sends "all changed values" (src/modules/mavlink/mavlink_parameters.cpp,
            # send_untransmitted; there about 5 ms after the change, here at once).
            return Replies([], broadcast=[self.parameters.message(changed)])
        index = None
        if getattr(self.parameters, "reply_when_refused", True):
            index = self.parameters.find(msg.param_id)      # PX4 echoes the value it kept
        return Replies([] if index is None else [self.parameters.message(index)])

    # ----------------------------------------------------------------- missions
    def _mission_request_list(self, msg, streams) -> Replies:
        if not self._for_us(msg):
            return Replies([], handled=False)
        return Replies([mavlink.MAVLink_mission_count_message(
            msg.get_srcSystem(), msg.get_srcComponent(), 0, msg.mission_type)])

    def _mission_count(self, msg, streams) -> Replies:
        if not self._for_us(msg):
            return Replies([], handled=False)
        result = mavlink.MAV_MISSION_ACCEPTED if msg.count == 0 else mavlink.MAV_MISSION_UNSUPPORTED
        return Replies([mavlink.MAVLink_mission_ack_message(
            msg.get_srcSystem(), msg.get_srcComponent(), result, msg.mission_type)])

    def _mission_clear_all(self, msg, streams) -> Replies:
        if not self._for_us(msg):
            return Replies([], handled=False)
        return Replies([mavlink.MAVLink_mission_ack_message(
            msg.get_srcSystem(), msg.get_srcComponent(), mavlink.MAV_MISSION_ACCEPTED,
            msg.mission_type)])

    # ----------------------------------------------------------------- link services
    def _timesync(self, msg, streams) -> Replies:
        if msg.tc1 != 0:
            return Replies([])  # a reply to a request we never make
        now_ns = int(round((self.sim.time - self.sim.autopilot.boot_time) * 1e9))
        return Replies([mavlink.MAVLink_timesync_message(now_ns, msg.ts1)])

    def _ping(self, msg, streams) -> Replies:
        if msg.target_system != 0:
            return Replies([])  # a response, not a request
        return Replies([mavlink.MAVLink_ping_message(msg.time_usec, msg.seq, msg.get_srcSystem(),
                                                     msg.get_srcComponent())])

    def _request_data_stream(self, msg, streams) -> Replies:
        if not self._for_us(msg):
            return Replies([], handled=False)
        data_streams = self.sim.flavour.data_streams
        groups = (data_streams.values() if msg.req_stream_id == mavlink.MAV_DATA_STREAM_ALL
                  else [data_streams.get(msg.req_stream_id, ())])
        on = msg.start_stop != 0 and msg.req_message_rate > 0
        interval_us = 1e6 / msg.req_message_rate if on else -1
        for group in groups:
            for msg_id in group:
                streams.set_interval(msg_id, interval_us, self.sim.time)
        return Replies([])

    def _setup_signing(self, msg, streams) -> Replies:
        if not self._for_us(msg):
            return Replies([], handled=False)
        key = bytes(msg.secret_key)
        if len(key) != 32:
            return Replies([], handled=False)
        self.setup_signing(key if any(key) else None)  # an all-zero key switches signing off
        return Replies([])


def px4_mode_from_command(params) -> int:
    """DO_SET_MODE params -> PX4 ``custom_mode``: param2 main mode, param3 sub mode."""
    return px4_custom_mode(_whole(params[1]) & 0xFF, _whole(params[2]) & 0xFF)


def arducopter_mode_from_command(params) -> int:
    """DO_SET_MODE params -> ArduCopter mode number: param2 (``(uint32_t)packet.param2``)."""
    return _whole(params[1]) & 0xFFFFFFFF


def _whole(value: float, default: int = 0) -> int:
    """A command parameter as an integer; NaN (MAVLink's "unused") and inf give ``default``."""
    return int(round(value)) if math.isfinite(value) else default


def _as_bytes(text) -> bytes:
    """A decoded ``char[]`` field (str or bytes) as bytes, for re-encoding."""
    return text.encode("ascii", errors="replace") if isinstance(text, str) else bytes(text)

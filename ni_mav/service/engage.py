"""Taking over and handing back: autopilot mode rules (PX4 OFFBOARD, ArduPilot GUIDED_NOGPS).

* ``[engage] mode = "auto"``: after streaming set-points for ``stream_before_s`` (PX4 wants more
  than 2 Hz for about 1 s), arm if ``arm = true`` and the vehicle is disarmed, then request
  OFFBOARD (``MAV_CMD_DO_SET_MODE`` p1 = 1 custom mode enabled, p2 = 6, p3 = 0). A refused
  request is repeated after :data:`REFUSED_RETRY_S`, an unanswered one after ``request_timeout_s``.
  After leaving OFFBOARD, or after a fault, the request waits ``reengage_delay_s``.
* ``mode = "pilot"``: never request anything; engage when the HEARTBEAT reports OFFBOARD.
* Hand-back requests the autopilot's HOLD (PX4 AUTO.LOITER: p2 = 4, p3 = 3; ArduPilot
  ``[safety] ardupilot_handoff_mode``).
* The mode numbers and rules of each autopilot are in :mod:`ni_mav.service.flavour`.
"""

from __future__ import annotations

from dataclasses import dataclass
from enum import Enum

from pymavlink.dialects.v20 import common as mavlink

from ni_mav.service.flavour import AutopilotFlavour, flavour_for

MAV_CMD_DO_SET_MODE = mavlink.MAV_CMD_DO_SET_MODE              # 176
MAV_CMD_COMPONENT_ARM_DISARM = mavlink.MAV_CMD_COMPONENT_ARM_DISARM  # 400
MAV_CMD_SET_MESSAGE_INTERVAL = mavlink.MAV_CMD_SET_MESSAGE_INTERVAL  # 511
CUSTOM_MODE_ENABLED = mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED       # 1
SAFETY_ARMED = mavlink.MAV_MODE_FLAG_SAFETY_ARMED                     # 128
#: A refused request (e.g. PX4 "Switching to Offboard not available": the stream not yet warm on
#: the autopilot's clock) is repeated after this long [s] rather than after request_timeout_s.
REFUSED_RETRY_S = 0.5


#: The mode rules of one autopilot family (kept under its historical name).
AutopilotProfile = AutopilotFlavour


def profile_for(autopilot: str, heartbeat_autopilot: int | None, ardupilot_hold_mode: int) -> AutopilotFlavour:
    """The flavour for ``[link] autopilot`` ("auto" decides from ``HEARTBEAT.autopilot``)."""
    return flavour_for(autopilot, heartbeat_autopilot, ardupilot_hold_mode)


def is_armed(base_mode: int | None) -> bool:
    """``HEARTBEAT.base_mode`` has the armed flag."""
    return base_mode is not None and bool(base_mode & SAFETY_ARMED)


# ------------------------------------------------------------------------ COMMAND_LONG builders
def command_long(mav, target: tuple[int, int], command: int, *params: float):
    """A COMMAND_LONG to ``target`` (system, component) with up to 7 parameters."""
    values = [float(p) for p in params] + [0.0] * (7 - len(params))
    return mav.command_long_encode(target[0], target[1], command, 0, *values)


def set_mode_command(mav, target, profile: AutopilotFlavour, custom_mode: int):
    """MAV_CMD_DO_SET_MODE selecting ``custom_mode``."""
    return command_long(mav, target, MAV_CMD_DO_SET_MODE, *profile.set_mode_params(custom_mode))


def arm_command(mav, target):
    """MAV_CMD_COMPONENT_ARM_DISARM p1 = 1 (arm)."""
    return command_long(mav, target, MAV_CMD_COMPONENT_ARM_DISARM, 1.0)


def message_interval_command(mav, target, message_id: int, rate_hz: float):
    """MAV_CMD_SET_MESSAGE_INTERVAL: ``message_id`` every ``1e6 / rate_hz`` us."""
    return command_long(mav, target, MAV_CMD_SET_MESSAGE_INTERVAL, message_id, round(1e6 / rate_hz))


# ------------------------------------------------------------------------ engagement decisions
class Request(Enum):
    """What the engagement policy wants sent now."""

    ARM = "arm"
    OFFBOARD = "offboard"


@dataclass(frozen=True)
class EngageInputs:
    """What the policy looks at (times in seconds).

    Attributes
    ----------
    streaming_for : float
        How long safe set-points have been streamed without a break.
    armed : bool
    clear_for : float
        How long no fault has been present.
    since_exit : float
        Since the service last left ACTIVE or FAILSAFE (infinite if never).
    since_request : float
        Since the last ARM/OFFBOARD request (infinite if none).
    last_refused : bool
        The autopilot answered the last request with a refusal.
    armed_by_last_request : bool
        The last request was ARM and the autopilot accepted it: the vehicle is armed (its
        HEARTBEAT may say so up to a second later) and the mode request may follow at once.
    """

    streaming_for: float
    armed: bool
    clear_for: float
    since_exit: float
    since_request: float
    last_refused: bool = False
    armed_by_last_request: bool = False


def next_request(engage, reengage_delay: float, inputs: EngageInputs) -> Request | None:
    """The request to send now, if any, per ``[engage]`` (see the module docstring).

    Parameters
    ----------
    engage : ni_mav.config.EngageConfig
    reengage_delay : float
        ``[safety] reengage_delay_s`` [s].
    inputs : EngageInputs
    """
    if engage.mode != "auto":
        return None
    retry_after = min(REFUSED_RETRY_S, engage.request_timeout) if inputs.last_refused \
        else 0.0 if inputs.armed_by_last_request else engage.request_timeout
    ready = (inputs.streaming_for >= engage.stream_before
             and inputs.clear_for >= reengage_delay
             and inputs.since_exit >= reengage_delay
             and inputs.since_request >= retry_after)
    if not ready:
        return None
    if not (inputs.armed or inputs.armed_by_last_request):
        return Request.ARM if engage.arm else None
    return Request.OFFBOARD

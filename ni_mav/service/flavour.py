"""Autopilot flavours: everything the service does differently for PX4 and for ArduPilot.

=========================  ==================================  =====================================
                           :class:`Px4Flavour`                 :class:`ArduPilotFlavour`
=========================  ==================================  =====================================
``HEARTBEAT.autopilot``    ``MAV_AUTOPILOT_PX4`` (12)          ``MAV_AUTOPILOT_ARDUPILOTMEGA`` (3)
companion's mode           OFFBOARD (main mode 6)              GUIDED_NOGPS (20)
engaged when               ``custom_mode`` main mode is 6      ``custom_mode == 20``
engage command             DO_SET_MODE p1 1, p2 6, p3 0,       DO_SET_MODE p1 1, p2 20; accepted at
                           after ~1 s of >2 Hz set-points      once (the service streams anyway)
hand-back command          AUTO.LOITER (p2 4, p3 3)            ``[safety] ardupilot_handoff_mode``
                                                               (ALT_HOLD 2, LOITER 5, BRAKE 17,
                                                               LAND 9)
output modes               actuator, rates, attitude           rates, attitude (no
                                                               SET_ACTUATOR_CONTROL_TARGET handler)
streams asked for          ATTITUDE at the loop rate;          ATTITUDE at the loop rate and
                           LOCAL_POSITION_NED for the          LOCAL_POSITION_NED always (ArduPilot
                           altitude hold                       streams nothing until asked)
rate-loop P (rates mode)   ``[output] rate_loop_p``            ``[output] ardupilot_rate_loop_p``
                           (MC_*RATE_P 0.15/0.15/0.2)          (ATC_RAT_*_P 0.135/0.135/0.18)
SET_ATTITUDE_TARGET        any well-formed mask                :mod:`ni_mav.service.ardupilot.target`
                                                               rules (all or no rates, thrust never
                                                               ignored, unit quaternion)
thrust field               normalised thrust                   climb rate, or thrust with
                                                               ``GUID_OPTIONS`` bit 3
                                                               (:mod:`ni_mav.service.ardupilot.thrust`)
=========================  ==================================  =====================================

What the autopilot adds in ``rates`` mode (the NI law stays velocity-free; the vehicle's loop as a
whole is not): PX4's rate controller runs ``P (w_sp - w) + I + D d(w)/dt`` on its gyro. ArduPilot
does the same with ``ATC_RAT_*`` (P 0.135, I 0.135, D 0.0036 roll/pitch) but first turns the body
rates into an *attitude target*: ``input_rate_bf_roll_pitch_yaw`` integrates them, and its angle P
(``ATC_ANG_*_P`` 4.5, square-root controller) adds ``4.5 (target - attitude)`` to the rate demand.
So on ArduPilot a rate set-point also moves a target the autopilot then holds: in steady hover the
NI torque is ~0, the rates are ~0, and the autopilot holds whatever attitude was integrated.

Flavours are immutable and pure (no I/O): :func:`flavour_for` picks one.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass

from pymavlink.dialects.v20 import common as mavlink

from ni_mav.errors import ConfigError
from ni_mav.modes import ArduCopterMode, Px4AutoSubMode, Px4MainMode, px4_custom_mode, px4_decode, \
    px4_mode_name

log = logging.getLogger(__name__)

MAV_AUTOPILOT_PX4 = mavlink.MAV_AUTOPILOT_PX4                      # 12
MAV_AUTOPILOT_ARDUPILOT = mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA      # 3
CUSTOM_MODE_ENABLED = float(mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED)  # DO_SET_MODE p1
#: LOCAL_POSITION_NED rate [Hz] at most (the altitude hold needs no more).
LOCAL_POSITION_RATE_HZ = 50.0
#: ArduPilot: LOCAL_POSITION_NED rate [Hz] when only the logs want it (no altitude hold).
ARDUPILOT_LOG_POSITION_RATE_HZ = 10.0
#: ArduCopter's ATC_RAT_RLL_P, ATC_RAT_PIT_P, ATC_RAT_YAW_P defaults [normalised torque per rad/s].
ARDUPILOT_DEFAULT_RATE_P = (0.135, 0.135, 0.18)
ALL_OUTPUT_MODES = ("actuator", "rates", "attitude")


@dataclass(frozen=True)
class StreamRequest:
    """One ``MAV_CMD_SET_MESSAGE_INTERVAL`` the service sends while CONFIGURING."""

    message_id: int
    rate_hz: float

    @property
    def name(self) -> str:
        """The message's name (``ATTITUDE``)."""
        return mavlink.mavlink_map[self.message_id].msgname


@dataclass(frozen=True)
class AutopilotFlavour:
    """What one autopilot family needs from the service (base of the two flavours).

    Attributes
    ----------
    name : str
        ``"px4"`` or ``"ardupilot"``.
    offboard_mode : int
        ``HEARTBEAT.custom_mode`` of the mode the companion flies in.
    hold_mode : int
        ``custom_mode`` of the hand-back mode.
    """

    name: str
    offboard_mode: int
    hold_mode: int
    heartbeat_autopilot: int = -1
    output_modes: tuple[str, ...] = ALL_OUTPUT_MODES
    #: The autopilot refuses the engage request until set-points have streamed a while.
    needs_warm_up: bool = True

    # --------------------------------------------------------------- modes
    def is_engaged(self, custom_mode: int | None) -> bool:
        """True when ``custom_mode`` is the companion's mode."""
        return custom_mode is not None and int(custom_mode) == self.offboard_mode

    def is_offboard(self, custom_mode: int | None) -> bool:
        """Alias of :meth:`is_engaged` (the service's historical name)."""
        return self.is_engaged(custom_mode)

    def mode_name(self, custom_mode: int | None) -> str:
        """Human-readable mode name."""
        raise NotImplementedError

    def set_mode_params(self, custom_mode: int) -> tuple[float, float, float]:
        """``MAV_CMD_DO_SET_MODE`` (p1, p2, p3) selecting ``custom_mode``."""
        raise NotImplementedError

    def engage_params(self) -> tuple[float, float, float]:
        """DO_SET_MODE parameters that enter the companion's mode."""
        return self.set_mode_params(self.offboard_mode)

    def hand_back_params(self) -> tuple[float, float, float]:
        """DO_SET_MODE parameters that hand control back."""
        return self.set_mode_params(self.hold_mode)

    # --------------------------------------------------------------- outputs and streams
    def check_output_mode(self, mode: str, source="<config>") -> None:
        """Raise :class:`ConfigError` (naming ``[output] mode``) if this autopilot cannot take it."""
        if mode not in self.output_modes:
            raise ConfigError(source, "[output] mode", mode,
                              f"one of {', '.join(repr(m) for m in self.output_modes)} on "
                              f"{self.name} ({self._refusal_reason(mode)})")

    def _refusal_reason(self, mode: str) -> str:
        return f"{mode!r} is not supported"

    def rate_loop_p(self, output) -> tuple[float, float, float]:
        """The autopilot rate-loop P the ``rates`` encoder divides by (``OutputConfig``)."""
        return tuple(float(p) for p in output.rate_loop_p)

    def stream_requests(self, loop_rate_hz: float, thrust_mode: str) -> tuple[StreamRequest, ...]:
        """The message intervals to set while CONFIGURING, in order."""
        requests = [StreamRequest(mavlink.MAVLINK_MSG_ID_ATTITUDE, float(loop_rate_hz))]
        if thrust_mode == "altitude":
            requests.append(StreamRequest(mavlink.MAVLINK_MSG_ID_LOCAL_POSITION_NED,
                                          min(float(loop_rate_hz), LOCAL_POSITION_RATE_HZ)))
        return tuple(requests)


@dataclass(frozen=True)
class Px4Flavour(AutopilotFlavour):
    """PX4: OFFBOARD in, AUTO.LOITER out, all output modes, normalised thrust."""

    name: str = "px4"
    offboard_mode: int = px4_custom_mode(Px4MainMode.OFFBOARD)
    hold_mode: int = px4_custom_mode(Px4MainMode.AUTO, Px4AutoSubMode.LOITER)
    heartbeat_autopilot: int = MAV_AUTOPILOT_PX4

    def is_engaged(self, custom_mode: int | None) -> bool:
        """OFFBOARD is the main mode (the sub mode does not matter)."""
        return custom_mode is not None and px4_decode(custom_mode)[0] == Px4MainMode.OFFBOARD

    def mode_name(self, custom_mode: int | None) -> str:
        """``OFFBOARD``, ``AUTO.LOITER``..."""
        return "unknown" if custom_mode is None else px4_mode_name(custom_mode)

    def set_mode_params(self, custom_mode: int) -> tuple[float, float, float]:
        """p2 = main mode, p3 = sub mode."""
        main, sub = px4_decode(custom_mode)
        return (CUSTOM_MODE_ENABLED, float(main), float(sub))


@dataclass(frozen=True)
class ArduPilotFlavour(AutopilotFlavour):
    """ArduCopter: GUIDED_NOGPS in, the configured mode out, SET_ATTITUDE_TARGET only."""

    name: str = "ardupilot"
    offboard_mode: int = int(ArduCopterMode.GUIDED_NOGPS)
    hold_mode: int = int(ArduCopterMode.ALT_HOLD)
    heartbeat_autopilot: int = MAV_AUTOPILOT_ARDUPILOT
    output_modes: tuple[str, ...] = ("rates", "attitude")
    needs_warm_up: bool = False

    def mode_name(self, custom_mode: int | None) -> str:
        """ArduCopter's mode name (``GUIDED_NOGPS``), else ``mode N``."""
        if custom_mode is None:
            return "unknown"
        try:
            return ArduCopterMode(int(custom_mode)).name
        except ValueError:
            return f"mode {custom_mode}"

    def set_mode_params(self, custom_mode: int) -> tuple[float, float, float]:
        """p2 = the ArduCopter mode number."""
        return (CUSTOM_MODE_ENABLED, float(custom_mode), 0.0)

    def _refusal_reason(self, mode: str) -> str:
        if mode == "actuator":
            return ("ArduPilot has no SET_ACTUATOR_CONTROL_TARGET input; use 'rates' (the NI torque "
                    "as body rates) or 'attitude'")
        return super()._refusal_reason(mode)

    def rate_loop_p(self, output) -> tuple[float, float, float]:
        """``[output] ardupilot_rate_loop_p`` (ATC_RAT_*_P), else ArduCopter's defaults."""
        p = getattr(output, "ardupilot_rate_loop_p", None)
        return tuple(float(v) for v in (ARDUPILOT_DEFAULT_RATE_P if p is None else p))

    def stream_requests(self, loop_rate_hz: float, thrust_mode: str) -> tuple[StreamRequest, ...]:
        """ATTITUDE, and LOCAL_POSITION_NED always (ArduPilot's SRn_* rates start at 0)."""
        position_rate = LOCAL_POSITION_RATE_HZ if thrust_mode == "altitude" \
            else ARDUPILOT_LOG_POSITION_RATE_HZ
        return (StreamRequest(mavlink.MAVLINK_MSG_ID_ATTITUDE, float(loop_rate_hz)),
                StreamRequest(mavlink.MAVLINK_MSG_ID_LOCAL_POSITION_NED,
                              min(float(loop_rate_hz), position_rate)))


def detect_autopilot(setting: str, heartbeat_autopilot: int | None) -> str:
    """``"px4"`` or ``"ardupilot"`` from ``[link] autopilot`` and ``HEARTBEAT.autopilot``.

    ``"auto"``: 3 (ArduPilotMega) is ArduPilot, 12 is PX4; anything else is treated as PX4 (the
    generic MAVLink behaviour), with a warning.
    """
    if setting in ("px4", "ardupilot"):
        if heartbeat_autopilot is not None and setting != _family(heartbeat_autopilot, setting):
            log.warning("[link] autopilot = %r, but the HEARTBEAT says autopilot %d", setting,
                        heartbeat_autopilot)
        return setting
    if setting != "auto":
        raise ValueError(f"unknown autopilot setting {setting!r}")
    if heartbeat_autopilot not in (MAV_AUTOPILOT_PX4, MAV_AUTOPILOT_ARDUPILOT):
        log.warning("HEARTBEAT autopilot %s is neither PX4 (12) nor ArduPilot (3): using the PX4 "
                    "rules; set [link] autopilot to choose", heartbeat_autopilot)
    return _family(heartbeat_autopilot, "px4")


def _family(heartbeat_autopilot: int | None, otherwise: str) -> str:
    return {MAV_AUTOPILOT_PX4: "px4", MAV_AUTOPILOT_ARDUPILOT: "ardupilot"}.get(
        heartbeat_autopilot, otherwise)


def flavour_for(setting: str, heartbeat_autopilot: int | None,
                ardupilot_hold_mode: int = int(ArduCopterMode.ALT_HOLD)) -> AutopilotFlavour:
    """The flavour for ``[link] autopilot`` (``"auto"`` decides from ``HEARTBEAT.autopilot``).

    Parameters
    ----------
    setting : {"auto", "px4", "ardupilot"}
    heartbeat_autopilot : int or None
        ``HEARTBEAT.autopilot`` of the vehicle (None before one arrived).
    ardupilot_hold_mode : int or None
        ``[safety] ardupilot_handoff_mode`` as an ArduCopter mode number (None, "auto": the
        service chooses at hand-back, :mod:`ni_mav.service.ardupilot.handoff`; BRAKE stands in here).
    """
    if detect_autopilot(setting, heartbeat_autopilot) == "ardupilot":
        if ardupilot_hold_mode is None:      # "auto": the service chooses at hand-back
            ardupilot_hold_mode = ArduCopterMode.BRAKE
        return ArduPilotFlavour(hold_mode=int(ardupilot_hold_mode))
    return Px4Flavour()

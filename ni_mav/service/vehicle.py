"""What the service knows about the autopilot: the latest valid samples and their arrival times.

Fed by the receiver task with the autopilot's messages only (the identity filter has already
dropped everyone else). ``ATTITUDE`` angles are checked here (:func:`ni_mav.service.safety.angles_valid`)
and only roll, pitch, yaw and ``time_boot_ms`` are read: the NI path uses no angular velocity.

The flight mode comes from ``HEARTBEAT`` alone, never from a ``COMMAND_ACK``: real PX4 v1.13
acknowledges OFFBOARD (ACCEPTED) and then stays in AUTO.LOITER when its RC-loss failsafe forbids
OFFBOARD. After an accepted mode change, a HEARTBEAT that contradicts it and arrives within
:data:`STALE_HEARTBEAT_S` of the ACK was built before the change (HEARTBEAT carries no time
stamp; PX4's streams copy the vehicle status on their own thread, and v1.15.4 was seen sending
one 4 ms after the ACK): it is counted and set aside. A later HEARTBEAT in another mode is a
refusal (:class:`ModeRefusal`), whatever the ACK said.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass

from pymavlink.dialects.v20 import common as mavlink

from ni_mav.service.engage import MAV_CMD_DO_SET_MODE
from ni_mav.service.parameters import ParameterCache
from ni_mav.service.safety import REBOOT_JUMP_MS, angles_valid, rebooted

log = logging.getLogger(__name__)

#: A HEARTBEAT contradicting an accepted mode change that arrives this soon after the ACK is
#: older than the change [s] (PX4's commander runs every 10 ms; seen 4 ms after the ACK).
STALE_HEARTBEAT_S = 0.05
#: ``RC_CHANNELS`` older than this means no receiver is delivering [s].
RC_TIMEOUT_S = 1.0


@dataclass(frozen=True)
class AttitudeSample:
    """One valid ATTITUDE: (roll, pitch, yaw) [rad], autopilot boot time [ms], arrival [s]."""

    euler: tuple[float, float, float]
    boot_ms: int
    arrival: float


@dataclass(frozen=True)
class Ack:
    """A COMMAND_ACK: the MAV_RESULT, when it arrived [s], and the command."""

    result: int
    arrival: float
    command: int = 0

    @property
    def accepted(self) -> bool:
        """MAV_RESULT_ACCEPTED."""
        return self.result == mavlink.MAV_RESULT_ACCEPTED


@dataclass(frozen=True)
class ModeRefusal:
    """The autopilot did not enter a requested mode.

    Attributes
    ----------
    requested, reported : int
        ``custom_mode`` asked for, and the one the HEARTBEAT reports instead.
    result : int
        The ``MAV_RESULT`` of the request (ACCEPTED when the ACK said yes and the mode said no).
    arrival : float
    statustext : str
        The autopilot's last STATUSTEXT, if any arrived since the request ("" otherwise: PX4
        v1.14+ sends none to a companion link).
    """

    requested: int
    reported: int | None
    result: int
    arrival: float
    statustext: str = ""


@dataclass(frozen=True)
class RcSample:
    """One ``RC_CHANNELS``: channel count, throttle (channel 3) PWM [us], arrival [s]."""

    channel_count: int
    throttle_pwm: int
    arrival: float


class VehicleView:
    """Latest autopilot state.

    Parameters
    ----------
    counters : ni_mav.link.LinkCounters
        ``dropped`` counts rejected ATTITUDE samples.
    """

    def __init__(self, counters) -> None:
        self.counters = counters
        self.heartbeat_arrival: float | None = None
        self.custom_mode: int | None = None
        self.base_mode: int | None = None
        self.autopilot_type: int | None = None
        self.attitude: AttitudeSample | None = None
        self.attitude_count = 0
        self.reboot_pending = False
        #: A sample whose ``time_boot_ms`` jumped off the current timeline, kept until the next
        #: one confirms the new timeline (:meth:`_on_attitude`).
        self._jumped: AttitudeSample | None = None
        self.position_z: float | None = None
        self.position_arrival: float | None = None
        self.acks: dict[int, Ack] = {}
        self.params = ParameterCache()
        self.rc: RcSample | None = None
        self.flight_sw_version: int | None = None
        self.statustext: tuple[str, float] = ("", -1.0)
        self.stale_heartbeats = 0
        #: What reported the last mode change ("HEARTBEAT" or "CURRENT_MODE"), and how many
        #: CURRENT_MODE messages arrived.
        self.mode_source = "HEARTBEAT"
        self.current_mode_reports = 0
        self.refusal: ModeRefusal | None = None
        self._requested_mode: int | None = None
        self._requested_at = 0.0
        self._accepted_at: float | None = None
        self._refused_commands: set[tuple[int, int]] = set()

    def on_message(self, message, arrival: float) -> None:
        """Take one autopilot message into account."""
        handler = getattr(self, "_on_" + message.get_type().lower(), None)
        if handler is not None:
            handler(message, arrival)

    def _on_heartbeat(self, message, arrival: float) -> None:
        self.heartbeat_arrival = arrival
        self.base_mode = int(message.base_mode)
        self.autopilot_type = int(message.autopilot)
        self._mode_report(int(message.custom_mode), arrival, "HEARTBEAT")

    def _on_current_mode(self, message, arrival: float) -> None:
        """PX4 v1.15's CURRENT_MODE (436), sent the moment the navigation state changes: the
        mode without waiting for the next HEARTBEAT."""
        self.current_mode_reports += 1
        self._mode_report(int(message.custom_mode), arrival, "CURRENT_MODE")

    def _mode_report(self, mode: int, arrival: float, source: str) -> None:
        wanted = self._requested_mode
        if wanted is not None and self._accepted_at is not None and mode != wanted \
                and arrival - self._accepted_at < STALE_HEARTBEAT_S:
            self.stale_heartbeats += 1      # built before the accepted change: not evidence
            return
        if mode != self.custom_mode:
            self.mode_source = source
        self.custom_mode = mode
        if wanted is not None and self._accepted_at is not None:
            if mode != wanted:
                self._refused(mode, mavlink.MAV_RESULT_ACCEPTED, arrival)
            self._requested_mode = self._accepted_at = None

    def _refused(self, reported, result: int, arrival: float) -> None:
        text, at = self.statustext
        self.refusal = ModeRefusal(self._requested_mode, reported, result, arrival,
                                   text if at >= self._requested_at else "")

    def _on_rc_channels(self, message, arrival: float) -> None:
        self.rc = RcSample(int(message.chancount), int(message.chan3_raw), arrival)

    def _on_autopilot_version(self, message, arrival: float) -> None:
        self.flight_sw_version = int(message.flight_sw_version)

    def _on_attitude(self, message, arrival: float) -> None:
        """A new sample, unless it is unusable, not newer than the one in hand, or off the
        timeline until confirmed.

        - A duplicated or reordered datagram (UDP does both) is not newer than the sample in hand:
          it is not a sample, so the law must not run on it, nor step its filter by a spacing of
          zero or less (``out_of_order``).
        - A ``time_boot_ms`` more than :data:`~ni_mav.service.safety.REBOOT_JUMP_MS` away from the
          timeline, backwards (a reboot) or forwards (after an outage), is believed only when the
          next sample continues from it. One stray packet, for example a spoofed one with a time
          hours ahead, would otherwise make every real sample after it look like a reboot
          (``time_jumps``). A real reboot is thus detected one sample later.
        """
        roll, pitch, yaw = message.roll, message.pitch, message.yaw
        if not angles_valid(roll, pitch, yaw):
            self.counters.dropped += 1
            return
        sample = AttitudeSample((float(roll), float(pitch), float(yaw)), int(message.time_boot_ms),
                                arrival)
        last = self.attitude
        if last is not None:
            step = sample.boot_ms - last.boot_ms
            if -REBOOT_JUMP_MS <= step <= 0:
                self.counters.out_of_order += 1
                return
            if abs(step) > REBOOT_JUMP_MS and not self._confirms_jump(sample):
                self._jumped = sample
                self.counters.time_jumps += 1
                return
            if rebooted(last.boot_ms, sample.boot_ms):
                log.warning("autopilot boot time went back from %d ms to %d ms: it rebooted",
                            last.boot_ms, sample.boot_ms)
                self.reboot_pending = True
        self._jumped = None
        self.attitude = sample
        self.attitude_count += 1

    def _confirms_jump(self, sample: AttitudeSample) -> bool:
        """Whether ``sample`` continues the timeline of the sample that jumped before it."""
        jumped = self._jumped
        return jumped is not None and 0 < sample.boot_ms - jumped.boot_ms <= REBOOT_JUMP_MS

    def _on_local_position_ned(self, message, arrival: float) -> None:
        self.position_z = float(message.z)  # position only: the altitude hold is velocity-free
        self.position_arrival = arrival

    def _on_param_value(self, message, arrival: float) -> None:
        self.params.on_param_value(message, arrival)

    def _on_param_error(self, message, arrival: float) -> None:
        self.params.on_param_error(message, arrival)

    def _on_command_ack(self, message, arrival: float) -> None:
        ack = Ack(int(message.result), arrival, int(message.command))
        self.acks[int(message.command)] = ack
        if message.command == MAV_CMD_DO_SET_MODE and self._requested_mode is not None:
            if ack.accepted:
                self._accepted_at = arrival     # the HEARTBEAT will tell whether it switched
            else:
                self._refused(self.custom_mode, ack.result, arrival)
                self._requested_mode = None
        elif not ack.accepted and (ack.command, ack.result) not in self._refused_commands:
            self._refused_commands.add((ack.command, ack.result))   # once per kind, not per retry
            log.warning("autopilot refused command %d (MAV_RESULT %d)", ack.command, ack.result)

    def _on_statustext(self, message, arrival: float) -> None:
        text = message.text if isinstance(message.text, str) else bytes(message.text).decode(errors="replace")
        text = text.rstrip("\x00")
        self.statustext = (text, arrival)
        level = logging.WARNING if message.severity <= mavlink.MAV_SEVERITY_WARNING else logging.INFO
        log.log(level, "autopilot: %s", text)

    def expect_mode(self, custom_mode: int, now: float) -> None:
        """Remember the mode just requested at ``now`` [s]: its ACK and the HEARTBEATs after it
        confirm it or make a :class:`ModeRefusal`."""
        self._requested_mode = custom_mode
        self._requested_at = now
        self._accepted_at = None

    def take_refusal(self) -> ModeRefusal | None:
        """The refusal seen since the last call, once."""
        refusal, self.refusal = self.refusal, None
        return refusal

    def rc_centred(self, now: float, centre_us: float = 1500.0, dead_zone_us: float = 100.0) -> bool | None:
        """None: no receiver delivers (no fresh RC_CHANNELS with channels); else whether the
        throttle stick (channel 3) sits within ``dead_zone_us`` of ``centre_us``."""
        rc = self.rc
        if rc is None or now - rc.arrival > RC_TIMEOUT_S or rc.channel_count < 3 \
                or rc.throttle_pwm == 0:
            return None
        return abs(rc.throttle_pwm - centre_us) <= dead_zone_us

    def take_reboot(self) -> bool:
        """True once after a reboot was detected."""
        seen, self.reboot_pending = self.reboot_pending, False
        return seen

    def ack_since(self, command: int, since: float) -> Ack | None:
        """The latest COMMAND_ACK for ``command`` that arrived after ``since``."""
        ack = self.acks.get(command)
        return ack if ack is not None and ack.arrival >= since else None

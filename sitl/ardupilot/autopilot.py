"""The SITL's emulated ArduCopter: modes, arming, GUIDED / GUIDED_NOGPS rules, its own loops.

Pure: no sockets, no clock; same interface as :class:`sitl.px4.autopilot.Autopilot` (the PX4
flavour), driven by :mod:`sitl.simulation` with explicit simulated time ``now`` [s].

Modes (ArduCopter numbers in ``custom_mode``; no RC is ever connected, sticks are "centred"):

================  ==============================================================================
STABILIZE (0)     level attitude, yaw held, hover collective (centred throttle stick); idles
                  while landed. The mode a ground start boots in (``INITIAL_MODE``).
ALT_HOLD (2)      level attitude, yaw held, climb rate from the throttle stick (:mod:`sitl.shared.rc`:
                  ArduPilot SITL's receiver with the throttle at its minimum by default, so it
                  sinks at ``PILOT_SPEED_UP``, as measured on real ArduCopter SITL); no position
                  hold, so it drifts with any velocity it had.
LOITER (5)        level-ish attitude from the loose position hold (:mod:`sitl.shared.hold_control`) at
                  the entry point, climb rate from the stick as ALT_HOLD.
BRAKE (17)        the position hold at the entry point, climb rate 0: no stick is read.
GUIDED (4)        entry: stop and hold position (ArduCopter starts its velocity controller at 0);
                  a hover start boots here, armed;
                  a valid SET_ATTITUDE_TARGET switches to the angle controller (as GUIDED_NOGPS);
                  an ill-formed one stops it again (hold position where it is).
GUIDED_NOGPS (20) the angle controller from the moment it is entered: level, climb rate 0 until
                  the first SET_ATTITUDE_TARGET. No set-point stream is needed to enter it.
LAND (9)          position hold, descent at the ``LAND`` rates; disarms after 1 s on the ground.
other numbers     DO_SET_MODE -> ``MAV_RESULT_FAILED`` with "Mode change to X failed: ..." or
                  "No such mode N" STATUSTEXT, as ArduCopter words them.
================  ==============================================================================

Angle controller (``ModeGuided::angle_control_run``): the attitude target goes to
:class:`~ni_mav.control.ardupilot_cascade.ArduPilotCascade` (angle P + rate PID, ArduCopter
defaults, live ``ATC_*`` parameters); body rates are a feed-forward, and advance the desired
attitude each step (``input_quaternion``); with the attitude ignored the rates move the
controller's attitude target (``input_rate_bf_roll_pitch_yaw``, "stabilised acro"), so the angle
loop holds the integrated attitude. The attitude target moves as the emulated version shapes it:
4.5 with the first-order ``input_shaping_angle``, 4.8 with the jerk-limited
``attitude_command_model`` (:mod:`ni_mav.control.ardupilot_input_shaping`), which makes a 10 deg
step on ArduPilot SITL's quad rise in about 0.45 s instead of 0.25 s. Collective: the message's
thrust through ArduPilot's angle boost (``GUID_OPTIONS`` bit 3), or the climb-rate loop. No
set-point for ``GUID_TIMEOUT``: level (yaw of the current target), rates 0, climb rate 0, thrust
semantic dropped for climb rate, as ArduCopter, which sends no STATUSTEXT then.

ArduCopter quirks kept on purpose: the guided angle state persists across mode changes
(entering GUIDED_NOGPS after a thrust-semantic session flies the last thrust until a new
set-point or the timeout); an ill-formed SET_ATTITUDE_TARGET in GUIDED_NOGPS leaves the previous
target in force (``mode_guided.init`` does not touch the angle state, and GUIDED_NOGPS always runs
the angle controller).
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np
from pymavlink.dialects.v20 import common as mavlink

from ni_mav.airframe import Airframe
from ni_mav.control.angles import euler_to_quaternion, quaternion_to_euler
from ni_mav.control.ardupilot_cascade import ArduPilotCascade
from ni_mav.control.ardupilot_math import rotate_by_body_rates, sqrt_controller
from ni_mav.modes import ArduCopterMode
from sitl.ardupilot.parameters import ATTITUDE_GAINS, ParameterStore, arducopter_param_specs
from sitl.ardupilot.rules import AngleTarget, Rejection, interpret_attitude_target
from sitl.px4.autopilot import IDLE_THROTTLE, AttitudeTargetReport, AutopilotEvent
from sitl.ardupilot.climb_rate import ClimbRateController, angle_boost
from sitl.shared.hold_control import HoldController, HoldTarget
from sitl.shared.land_detector import LandDetector
from sitl.shared.rc import RcInput, stick_climb_rate

Mode = ArduCopterMode
FLOWN_MODES = frozenset({Mode.STABILIZE, Mode.ALT_HOLD, Mode.GUIDED, Mode.LOITER, Mode.LAND,
                         Mode.BRAKE, Mode.GUIDED_NOGPS})
GUIDED_MODES = frozenset({Mode.GUIDED, Mode.GUIDED_NOGPS})
#: Modes in which ArduCopter refuses to arm (``Mode::allows_arming``).
NOT_ARMABLE = frozenset({Mode.LAND})
#: ArduCopter's land detector: on the ground this long before LAND disarms [s].
LAND_DETECTOR_TRIGGER = 1.0
#: ArduCopter 4.5.7 official (``AP_FWVersion``: major << 24 | minor << 16 | patch << 8 | type).
FIRMWARE_VERSION = (4, 5, 7)
#: ``[autopilot] ardupilot_version`` -> (major, minor, patch, FIRMWARE_VERSION_TYPE).
FIRMWARE_VERSIONS = {"4.5": (4, 5, 7, mavlink.FIRMWARE_VERSION_TYPE_OFFICIAL),
                     "4.8": (4, 8, 0, mavlink.FIRMWARE_VERSION_TYPE_DEV)}
#: The attitude-target shaping of each emulated version (``AC_AttitudeControl.cpp``): 4.5's
#: first-order ``input_shaping_angle``; 4.7+'s jerk-limited ``attitude_command_model``.
SHAPER_BY_VERSION = {"4.5": "first_order", "4.8": "command_model"}
ZERO3 = np.zeros(3)
NAN3 = np.full(3, np.nan)


@dataclass
class AngleState:
    """ArduCopter's ``guided_angle_state``: the target the angle controller follows."""

    quaternion: np.ndarray | None
    rates: np.ndarray
    use_thrust: bool
    thrust: float
    climb_rate: float
    update_time: float
    timed_out: bool = False


class ArduCopterAutopilot(LandDetector):
    """ArduCopter-like flight-mode logic and inner control around a plant.

    Parameters
    ----------
    airframe : Airframe
        Allocation, hover throttle and torque scale.
    config : sitl.config.AutopilotConfig
        ``start``, ``guided_options`` and ``guided_timeout`` (start values of ``GUID_OPTIONS``
        and ``GUID_TIMEOUT``), ``system_id``.
    rate_hz : float
        How often :meth:`step` is called [Hz] (the loops' sample rate).
    """

    def __init__(self, airframe: Airframe, config, rate_hz: float) -> None:
        self.airframe = airframe = airframe.for_autopilot("ardupilot")   # AP_MotorsMatrix factors
        self.config = config
        self.rate_hz = float(rate_hz)
        self.period = 1.0 / self.rate_hz
        self.params = ParameterStore(arducopter_param_specs(
            airframe, config.guided_options, config.guided_timeout,
            config.system_id), on_change=self._on_param_change)
        self.cascade = self._make_cascade()
        self.hold = HoldController(airframe)
        self.vertical = ClimbRateController(airframe, self.period, *self._vertical_limits())
        self.armed = False
        self.custom_mode = int(Mode.STABILIZE)
        self.boot_time = 0.0
        self.rejected_setpoints = 0
        self.ignored_setpoints = 0
        self.motors = np.zeros(4)
        self.target = AttitudeTargetReport(NAN3, NAN3, 0.0)
        self.angle = AngleState(None, ZERO3, False, 0.0, 0.0, 0.0)
        self.guided_angle_active = False
        self.hold_target = HoldTarget(np.zeros(3), 0.0)
        self.attitude_target = np.array([1.0, 0.0, 0.0, 0.0])
        self._events: list[AutopilotEvent] = []
        self._landed = True
        self._landed_since: float | None = None
        self._state = None

    # ----------------------------------------------------------------- boot and status
    def boot(self, now: float, state) -> None:
        """Power on at ``now`` [s]: ``start = "hover"`` armed in GUIDED holding position (as after
        a GUIDED take-off, the usual start of a companion flight), ``"ground"`` disarmed in
        STABILIZE."""
        hover = self.config.start == "hover"
        self._reset(now, state, Mode.GUIDED if hover else Mode.STABILIZE)
        self.armed = hover
        self._banner(now)

    def reboot(self, now: float, state) -> None:
        """Reboot (``time_boot_ms`` from 0 at ``now``): armed in BRAKE if airborne (a SITL
        kindness: a real vehicle would fall), else disarmed in STABILIZE."""
        airborne = not state.landed
        self._reset(now, state, Mode.BRAKE if airborne else Mode.STABILIZE)
        self.armed = self.armed and airborne
        self._banner(now)

    def time_boot_ms(self, now: float) -> int:
        """Milliseconds since the last boot."""
        return max(0, int(round((now - self.boot_time) * 1000.0)))

    @property
    def mode_name(self) -> str:
        """ArduCopter's name of the current mode (``GUIDED_NOGPS``, ``LOITER``...)."""
        return Mode(self.custom_mode).name

    #: ArduPilot sends STATUSTEXT on every link.
    statustext_to_gcs_only = False
    #: ArduCopter sends no CURRENT_MODE (its HEARTBEAT on a mode change does that job).
    streams_current_mode = False

    def note_onboard_heartbeat(self, now: float) -> None:
        """ArduCopter says nothing when a companion's HEARTBEAT stops (PX4 does)."""

    @property
    def intended_mode(self) -> int:
        """The mode asked for (ArduCopter has no separate main state): the current one."""
        return self.custom_mode

    @property
    def flight_sw_version(self) -> int:
        """``AUTOPILOT_VERSION.flight_sw_version`` (ArduCopter 4.5.7 official, or 4.8.0-dev)."""
        major, minor, patch, kind = FIRMWARE_VERSIONS[self.version]
        return (major << 24) | (minor << 16) | (patch << 8) | kind

    @property
    def version(self) -> str:
        """The emulated ArduCopter version, ``"4.5"`` or ``"4.8"``."""
        return getattr(self.config, "ardupilot_version", "4.5")

    @property
    def system_status(self) -> int:
        """``MAV_STATE_STANDBY`` while landed, else ``ACTIVE`` (``vehicle_system_status``)."""
        return mavlink.MAV_STATE_STANDBY if self._landed else mavlink.MAV_STATE_ACTIVE

    @property
    def landed(self) -> bool:
        """The land detector's verdict at the last step."""
        return self._landed

    @property
    def position_control_active(self) -> bool:
        """True when the horizontal position controller runs (``HEARTBEAT`` GUIDED_ENABLED)."""
        mode = self.custom_mode
        return mode in (Mode.LOITER, Mode.BRAKE, Mode.LAND) or (
            mode == Mode.GUIDED and not self.guided_angle_active)

    def pop_events(self) -> list[AutopilotEvent]:
        """STATUSTEXT events since the last call, oldest first."""
        events, self._events = self._events, []
        return events

    # ----------------------------------------------------------------- commands
    def handle_arm(self, now: float, arm: bool, force: bool = False) -> int:
        """MAV_CMD_COMPONENT_ARM_DISARM -> ``MAV_RESULT``.

        Arming is refused in LAND ("Arm: Mode not armable") unless forced; disarming is refused
        (``FAILED``, silently, as ArduCopter) while not landed unless forced (param2 21196).
        """
        if arm == self.armed:
            return mavlink.MAV_RESULT_ACCEPTED
        if arm:
            if self.custom_mode in NOT_ARMABLE and not force:
                self._event(now, mavlink.MAV_SEVERITY_CRITICAL, "Arm: Mode not armable")
                return mavlink.MAV_RESULT_FAILED
            self.armed = True
            self.cascade.reset()
            self._event(now, mavlink.MAV_SEVERITY_INFO, "Arming motors")
            return mavlink.MAV_RESULT_ACCEPTED
        if not self._landed and not force:
            return mavlink.MAV_RESULT_FAILED
        self._disarm(now)
        return mavlink.MAV_RESULT_ACCEPTED

    def handle_set_mode(self, now: float, custom_mode: int, state) -> int:
        """DO_SET_MODE / SET_MODE with an ArduCopter mode number -> ``MAV_RESULT``.

        The current mode: ``ACCEPTED`` without re-entering it (``Copter::set_mode``). Numbers
        ArduCopter does not know: "No such mode N", ``FAILED``; modes the SITL does not fly:
        "Mode change to X failed: not in SITL", ``FAILED``. No warm-up is needed for any mode.
        """
        custom_mode = int(custom_mode)
        if custom_mode == self.custom_mode:
            return mavlink.MAV_RESULT_ACCEPTED
        try:
            mode = Mode(custom_mode)
        except ValueError:
            self._event(now, mavlink.MAV_SEVERITY_WARNING, f"No such mode {custom_mode}")
            return mavlink.MAV_RESULT_FAILED
        if mode not in FLOWN_MODES:
            self._event(now, mavlink.MAV_SEVERITY_WARNING,
                        f"Mode change to {mode.name} failed: not in SITL")
            return mavlink.MAV_RESULT_FAILED
        self._enter_mode(now, mode, state)
        return mavlink.MAV_RESULT_ACCEPTED

    # ----------------------------------------------------------------- set-points
    def handle_actuator_controls(self, now: float, controls) -> bool:
        """``SET_ACTUATOR_CONTROL_TARGET``: ArduPilot has no handler for it; ignored, counted."""
        self.ignored_setpoints += 1
        return False

    def handle_attitude_target(self, now: float, type_mask: int, q, body_rates, thrust) -> bool:
        """``SET_ATTITUDE_TARGET`` with ArduCopter's rules (:mod:`sitl.ardupilot.rules`).

        Outside GUIDED / GUIDED_NOGPS it is ignored (``ignored_setpoints``). An ill-formed one
        is counted (``rejected_setpoints``) and "stops" guided: GUIDED holds position where it
        is, GUIDED_NOGPS keeps its last target. True if the target was accepted.
        """
        if self.custom_mode not in GUIDED_MODES:
            self.ignored_setpoints += 1
            return False
        result = interpret_attitude_target(
            int(type_mask), q, body_rates, float(thrust), int(self.params["GUID_OPTIONS"]),
            *self._speed_limits())
        if isinstance(result, Rejection):
            self.rejected_setpoints += 1
            self._guided_stop()
            return False
        self._set_angle(now, result)
        return True

    # ----------------------------------------------------------------- control
    def step(self, now: float, state, gyro_measured, attitude_estimate) -> np.ndarray:
        """One control step at ``now`` [s]; returns the four motor commands in [0, 1].

        Parameters
        ----------
        state : sitl.vehicle.plant.VehicleState
            True state (position, velocity, ``landed`` as the land detector).
        gyro_measured : array_like, shape (3,)
            Gyro model [rad/s] (the rate loop's input).
        attitude_estimate : array_like, shape (3,)
            Estimated (roll, pitch, yaw) [rad].
        """
        self._state = state
        self._update_land_detector(now, bool(state.landed))
        attitude = np.asarray(attitude_estimate, dtype=float)
        if not self.armed:
            self._relax(attitude)
            self.motors = np.zeros(4)
            return self.motors
        self.motors = self._fly(now, state, np.asarray(gyro_measured, dtype=float), attitude)
        if self.custom_mode == Mode.LAND and self._landed_for(now) >= LAND_DETECTOR_TRIGGER:
            self._disarm(now)
            self.motors = np.zeros(4)
        return self.motors

    # ----------------------------------------------------------------- modes
    def _fly(self, now: float, state, gyro, attitude) -> np.ndarray:
        mode = self.custom_mode
        if mode == Mode.GUIDED_NOGPS or (mode == Mode.GUIDED and self.guided_angle_active):
            return self._fly_angle(now, state, gyro, attitude)
        if mode == Mode.STABILIZE:
            if self._landed:
                return self._idle(attitude)
            throttle = angle_boost(self.params["MOT_THST_HOVER"], attitude[0], attitude[1])
            return self._fly_level(throttle, gyro, attitude)
        climb = self._land_climb_rate(state) if mode == Mode.LAND else self._pilot_climb_rate(mode)
        if self._landed and climb <= 0.0:
            return self._idle(attitude)
        throttle = self._vertical(climb, state, attitude)
        if mode == Mode.ALT_HOLD:
            return self._fly_level(throttle, gyro, attitude)
        reference, _ = self.hold.update(self.hold_target, state.position, state.velocity, attitude)
        return self._fly_to(euler_to_quaternion(reference), ZERO3, throttle, gyro, attitude)

    def _fly_level(self, throttle: float, gyro, attitude) -> np.ndarray:
        q_level = euler_to_quaternion([0.0, 0.0, self.hold_target.yaw])
        return self._fly_to(q_level, ZERO3, throttle, gyro, attitude)

    def _fly_angle(self, now: float, state, gyro, attitude) -> np.ndarray:
        a = self.angle
        self._check_guided_timeout(now, state)
        climb = 0.0 if a.use_thrust else a.climb_rate
        if self._landed and (a.thrust if a.use_thrust else climb) <= 0.0:
            return self._idle(attitude)
        if a.use_thrust:
            throttle = min(max(angle_boost(a.thrust, attitude[0], attitude[1]), 0.0), 1.0)
        else:
            throttle = self._vertical(climb, state, attitude)
        if a.quaternion is None:                   # input_rate_bf_roll_pitch_yaw
            return self._fly_rates(a.rates, throttle, gyro, attitude)
        q_target = a.quaternion
        a.quaternion = rotate_by_body_rates(a.quaternion, a.rates, self.period)
        return self._fly_to(q_target, a.rates, throttle, gyro, attitude)

    def _check_guided_timeout(self, now: float, state) -> None:
        a = self.angle
        if now - a.update_time <= max(self.params["GUID_TIMEOUT"], 0.1):
            return
        a.timed_out = True              # ArduCopter says nothing (ModeGuided::angle_control_run)
        a.quaternion = _level(self.attitude_target)
        a.rates, a.climb_rate = ZERO3, 0.0
        if a.use_thrust:
            self._reset_vertical(state)
            a.use_thrust = False

    def _pilot_climb_rate(self, mode: Mode) -> float:
        """ALT_HOLD and LOITER: the throttle stick's climb-rate demand [m/s] (:mod:`sitl.shared.rc`);
        BRAKE ignores the sticks."""
        rc = RcInput.from_params(self.params)
        if mode not in (Mode.ALT_HOLD, Mode.LOITER) or not rc.present:
            return 0.0
        speed_up = self.params["PILOT_SPEED_UP"] / 100.0
        speed_down = (self.params["PILOT_SPEED_DN"] or self.params["PILOT_SPEED_UP"]) / 100.0
        return stick_climb_rate(rc.throttle, speed_up, speed_down)

    @property
    def rc(self) -> RcInput:
        """The RC receiver model (``SITL_RC_*`` parameters)."""
        return RcInput.from_params(self.params)

    def _land_climb_rate(self, state) -> float:
        """``land_run_vertical_control``: sqrt approach to LAND_ALT_LOW, then LAND_SPEED [m/s]."""
        alt_low = max(self.params["LAND_ALT_LOW"], 100.0) / 100.0
        approach = sqrt_controller(alt_low - state.altitude, self.vertical.gains.kp_pos,
                                   self.params["WPNAV_ACCEL_Z"] / 100.0, self.period)
        land_speed = abs(self.params["LAND_SPEED"]) / 100.0
        return min(max(approach, -self.vertical.speed_down), -land_speed)

    # ----------------------------------------------------------------- loops and mixing
    def _reset_vertical(self, state) -> None:
        """``init_U_controller`` where the vehicle is, at the rate it climbs now."""
        self.vertical.reset(state.altitude, -float(state.velocity[2]))

    def _vertical(self, climb: float, state, attitude) -> float:
        return self.vertical.update(climb, state.altitude, -float(state.velocity[2]),
                                    attitude[0], attitude[1])

    def _fly_to(self, q_target, feed_forward, throttle: float, gyro, attitude) -> np.ndarray:
        """Angle P (+ body-rate feed-forward) -> rate PID -> mixer."""
        q_body = euler_to_quaternion(attitude)
        rates = self.cascade.shaped_rate_target(q_body, q_target, gyro) + feed_forward
        return self._mix(q_target, rates, throttle, gyro)

    def _fly_rates(self, body_rates, throttle: float, gyro, attitude) -> np.ndarray:
        """Body-rate inputs: the shaped rate moves the attitude target (``input_rate_bf_*``),
        the angle P tracks it, then the rate PID and the mixer."""
        q_body = euler_to_quaternion(attitude)
        rates = self.cascade.shaped_rate_target_from_rates(q_body, body_rates, gyro)
        return self._mix(self.cascade.input_shaping.target, rates, throttle, gyro)

    def _mix(self, q_target, rates, throttle: float, gyro) -> np.ndarray:
        torque = self.cascade.update_rates(rates, gyro)
        self.attitude_target = np.asarray(q_target, dtype=float)
        self.target = AttitudeTargetReport(quaternion_to_euler(q_target), rates, throttle)
        thrusts = self.airframe.allocate(self.airframe.denormalise_thrust(throttle), torque)
        return self.airframe.thrusts_to_motor_commands(thrusts)

    def _idle(self, attitude) -> np.ndarray:
        """``make_safe_ground_handling``: motors at ground idle, loops relaxed."""
        self._relax(attitude)
        self.target = AttitudeTargetReport(NAN3, NAN3, IDLE_THROTTLE)
        return np.full(4, IDLE_THROTTLE)

    def _relax(self, attitude) -> None:
        self.cascade.reset()
        self.attitude_target = euler_to_quaternion([0.0, 0.0, float(attitude[2])])
        if self._state is not None:
            self._reset_vertical(self._state)
        if not self.armed:
            self.target = AttitudeTargetReport(NAN3, NAN3, 0.0)

    # ----------------------------------------------------------------- guided internals
    def _angle_control_start(self, now: float) -> None:
        """``angle_control_start``: level at the target's yaw, rates and climb rate 0."""
        a = self.angle
        a.quaternion, a.rates, a.climb_rate = _level(self.attitude_target), ZERO3, 0.0
        a.update_time, a.timed_out = now, False
        self.guided_angle_active = True

    def _set_angle(self, now: float, target: AngleTarget) -> None:
        """``ModeGuided::set_angle``."""
        if not self.guided_angle_active:
            self._angle_control_start(now)
        elif not target.use_thrust and self.angle.use_thrust and self._state is not None:
            self._reset_vertical(self._state)       # thrust -> climb rate: init_U
        quaternion = None if target.quaternion is None else target.quaternion / np.linalg.norm(
            target.quaternion)
        self.angle = AngleState(quaternion, target.rates, target.use_thrust, target.thrust,
                                target.climb_rate, now)

    def _guided_stop(self) -> None:
        """``mode_guided.init(true)``: GUIDED brakes and holds its stopping point; GUIDED_NOGPS
        flies on."""
        self.guided_angle_active = False
        if self.custom_mode == Mode.GUIDED and self._state is not None:
            self.hold_target = HoldTarget(self._stopping_point(self._state),
                                          float(quaternion_to_euler(self.attitude_target)[2]))

    def _stopping_point(self, state) -> np.ndarray:
        """Where braking at the hold loop's acceleration limit ends: ``p + v |v| / (2 a)``."""
        velocity = np.array(state.velocity, dtype=float)
        velocity[2] = 0.0
        brake = self.hold.gains.max_accel_xy
        return np.array(state.position, dtype=float) + velocity * np.linalg.norm(velocity) / (
            2.0 * brake)

    def _enter_mode(self, now: float, mode: Mode, state) -> None:
        self.custom_mode = int(mode)
        self.hold_target = HoldTarget(np.array(state.position, dtype=float), float(state.euler[2]))
        self._reset_vertical(state)
        self.guided_angle_active = False
        if mode == Mode.GUIDED_NOGPS:
            self._angle_control_start(now)

    # ----------------------------------------------------------------- bookkeeping
    def _reset(self, now: float, state, mode: Mode) -> None:
        self.boot_time = now
        self._state = state
        self._landed = bool(state.landed)
        self._landed_since = now if self._landed else None
        self.cascade.reset()
        self.attitude_target = euler_to_quaternion([0.0, 0.0, float(state.euler[2])])
        self.custom_mode = -1
        self._enter_mode(now, mode, state)


    def _disarm(self, now: float) -> None:
        self.armed = False
        self.motors = np.zeros(4)
        self._event(now, mavlink.MAV_SEVERITY_INFO, "Disarming motors")

    def _banner(self, now: float) -> None:
        major, minor, patch, kind = FIRMWARE_VERSIONS[self.version]
        self._event(now, mavlink.MAV_SEVERITY_INFO,
                    f"ArduCopter V{major}.{minor}.{patch}"
                    f"{'-dev' if kind == mavlink.FIRMWARE_VERSION_TYPE_DEV else ''} (ni-mav SITL)")
        self._event(now, mavlink.MAV_SEVERITY_INFO, "Frame: QUAD/X")

    def _event(self, now: float, severity: int, text: str) -> None:
        self._events.append(AutopilotEvent(now, severity, text[:50]))

    def announce(self, now: float, severity: int, text: str) -> None:
        """A STATUSTEXT of any length, in 50-character pieces (as ``GCS::send_text`` chunks it)."""
        for start in range(0, len(text), 50):
            self._events.append(AutopilotEvent(now, severity, text[start:start + 50]))

    @property
    def loop_period(self) -> float:
        """The main loop's period [s], ``1 / SCHED_LOOP_RATE``: streams leave on this grid."""
        return 1.0 / max(50.0, self.params["SCHED_LOOP_RATE"])

    # ----------------------------------------------------------------- parameters
    def _speed_limits(self) -> tuple[float, float]:
        """``WPNAV_SPEED_UP`` / ``_DN`` in m/s."""
        return self.params["WPNAV_SPEED_UP"] / 100.0, self.params["WPNAV_SPEED_DN"] / 100.0

    def _vertical_limits(self) -> tuple[float, float, float]:
        """``WPNAV_SPEED_UP`` / ``_DN`` [m/s] and ``WPNAV_ACCEL_Z`` [m/s^2]."""
        return (*self._speed_limits(), self.params["WPNAV_ACCEL_Z"] / 100.0)

    def _make_cascade(self) -> ArduPilotCascade:
        gains = {key: [0.0, 0.0, 0.0] for key, _ in ATTITUDE_GAINS.values()}
        for name, (key, axis) in ATTITUDE_GAINS.items():
            gains[key][axis] = self.params[name]
        return ArduPilotCascade.from_airframe(self.airframe, self.rate_hz,
                                              shaper=SHAPER_BY_VERSION[self.version],
                                              gyro_filter_hz=self.params["INS_GYRO_FILTER"], **gains)

    def _on_param_change(self, name: str, value: float) -> None:
        if name in ATTITUDE_GAINS or name == "INS_GYRO_FILTER":
            self.cascade = self._make_cascade()       # integrators restart from zero
        elif name in ("WPNAV_SPEED_UP", "WPNAV_SPEED_DN", "WPNAV_ACCEL_Z"):
            self.vertical.set_speed_limits(*self._vertical_limits())
        elif name in ("PSC_POSZ_P", "PSC_VELZ_P"):
            self.vertical.gains = dataclasses.replace(
                self.vertical.gains, kp_pos=self.params["PSC_POSZ_P"],
                kp_vel=self.params["PSC_VELZ_P"])


def _level(q) -> np.ndarray:
    """Level attitude with the heading of ``q`` (``from_euler(0, 0, yaw)``)."""
    return euler_to_quaternion([0.0, 0.0, float(quaternion_to_euler(q)[2])])


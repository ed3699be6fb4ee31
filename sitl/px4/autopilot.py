"""The SITL's emulated PX4 autopilot: arming, flight modes, OFFBOARD rules and its own cascade.

Pure: no sockets, no clock. The MAVLink server (:mod:`sitl.server.mavlink_server`) and tests drive it
with explicit simulated time ``now`` [s]: ``handle_*`` for each incoming command or set-point,
:meth:`Autopilot.step` once per physics step for the four motor commands, and
:meth:`Autopilot.pop_events` for the STATUSTEXT messages to send.

What each navigation state does (RC: :mod:`sitl.shared.rc`, absent by default as in PX4's own SITL):

=================  =============================================================================
``AUTO.LOITER``,   "HOLD": level attitude and altitude/position hold (:mod:`sitl.shared.hold_control`)
``AUTO.RTL``       through the PX4 attitude cascade (RTL holds where it is: no return flight is
                   modelled). On the ground (landed, target below 0.3 m) the motors idle.
``AUTO.LAND``      position hold, the target descending at ``MPC_LAND_SPEED``; disarms 2 s after
                   touch-down (``COM_DISARM_LAND``).
``POSCTL``,        the hold, with the target height moving at the throttle stick's climb rate
``ALTCTL``         (:func:`sitl.shared.rc.stick_climb_rate`, ``MPC_Z_VEL_MAX_UP/DN``); without RC the
                   stick reads low and the vehicle descends (seen on v1.15.4 after an offboard
                   loss: 10 m in about 11 s).
``STABILIZED``,    level attitude (yaw held) with the hover collective, as PX4 with centred
``MANUAL``         sticks.
``OFFBOARD``       the companion's latest set-point: ``SET_ACTUATOR_CONTROL_TARGET`` (v1.13 only)
                   goes straight to the mixer (``Airframe.allocate_normalised``; no autopilot
                   attitude or rate loop runs, as in PX4 v1.13 actuator offboard);
                   ``SET_ATTITUDE_TARGET`` with an attitude goes through the attitude cascade,
                   with body rates only through the rate loop.
=================  =============================================================================

PX4's OFFBOARD rules and failsafes (:mod:`sitl.px4.offboard`, :mod:`sitl.px4.failsafe`): OFFBOARD is
accepted as soon as a set-point younger than ``COM_OF_LOSS_T`` exists; it becomes the *main
state*, and the *navigation state* (what ``HEARTBEAT.custom_mode`` reports) follows it unless a
failsafe holds it elsewhere: no RC with ``COM_RCL_EXCEPT`` bit 2 clear (the vehicle stays where it
was), or set-points silent for ``COM_OF_LOSS_T`` (the last set-point stays in force until then;
then ``COM_OBL_ACT`` / ``COM_OBL_RC_ACT``). When the cause clears, PX4 returns to OFFBOARD by
itself. The failsafe STATUSTEXTs are PX4's; from v1.14 on they go only to links on which a
ground station (``MAV_TYPE_GCS``) heartbeat was heard (the server filters them). Disarming in the
air is refused unless forced; disarmed means all motors at 0.

Reboot (MAV_CMD_PREFLIGHT_REBOOT_SHUTDOWN or the ``reboot`` fault): ``time_boot_ms`` restarts
from 0, the mode returns to HOLD, every set-point and the OFFBOARD stream history are cleared.
A real PX4 rebooting in the air would drop the vehicle; the SITL deliberately keeps the armed
state when airborne (so a test vehicle survives and holds where it was), and boots disarmed when
landed.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from pymavlink.dialects.v20 import common as mavlink

from ni_mav.airframe import Airframe
from ni_mav.control.angles import quaternion_to_euler
from ni_mav.control.px4_cascade import Px4Cascade
from ni_mav.modes import (PX4_HOLD, PX4_MANUAL, PX4_OFFBOARD, Px4MainMode, px4_custom_mode, px4_decode,
                          px4_mode_name)
from sitl.px4 import failsafe as fs
from sitl.ardupilot.parameters import ParameterStore
from sitl.shared.hold_control import HoldController, HoldTarget
from sitl.shared.land_detector import LandDetector
from sitl.px4.offboard import ActuatorSetpoint, AttitudeSetpoint, OffboardStream, RateSetpoint, Setpoint
from sitl.shared.airframe_params import px4_airframe
from sitl.px4.parameters import RATE_GAINS, px4_param_specs, rate_gains
from sitl.shared.rc import RcInput, stick_climb_rate

#: SET_ATTITUDE_TARGET type_mask bits (MAVLink ATTITUDE_TARGET_TYPEMASK).
IGNORE_ROLL_RATE = 1
IGNORE_PITCH_RATE = 2
IGNORE_YAW_RATE = 4
IGNORE_THRUST = 64
IGNORE_ATTITUDE = 128

#: Collective thrust with which an armed vehicle idles on the ground (normalised).
IDLE_THROTTLE = 0.05
#: HOLD on the ground (landed, target below this height [m]) idles instead of flying.
GROUND_HOLD_HEIGHT = 0.3

#: Seconds on the ground in AUTO.LAND before PX4 disarms (``COM_DISARM_LAND``).
DISARM_AFTER_LANDING = 2.0
_HOLD_LIKE = {PX4_HOLD, fs.RTL}
_STICK_HEIGHT = {fs.ALTCTL, fs.POSCTL}
_LEVEL_LIKE = {fs.MANUAL, fs.STABILIZED}
SUPPORTED_MODES = frozenset(_HOLD_LIKE | _STICK_HEIGHT | _LEVEL_LIKE | {PX4_OFFBOARD, fs.LAND})
#: PX4 v1.13.3 and v1.15.4, FIRMWARE_VERSION_TYPE_OFFICIAL (major << 24 | minor << 16 | patch << 8).
FLIGHT_SW_VERSIONS = {"1.13": (1 << 24) | (13 << 16) | (3 << 8) | 255,
                      "1.15": (1 << 24) | (15 << 16) | (4 << 8) | 255}


@dataclass(frozen=True)
class AutopilotEvent:
    """Something to tell the ground station: becomes a STATUSTEXT.

    Attributes
    ----------
    time : float
        Simulated time [s].
    severity : int
        ``MAV_SEVERITY_*``.
    text : str
        At most 50 characters (one STATUSTEXT).
    """

    time: float
    severity: int
    text: str


@dataclass(frozen=True)
class AttitudeTargetReport:
    """What the autopilot currently aims at, for the ``ATTITUDE_TARGET`` stream.

    Attributes
    ----------
    euler : numpy.ndarray, shape (3,)
        Attitude reference [rad] (NaN when no attitude loop runs).
    rates : numpy.ndarray, shape (3,)
        Body-rate reference [rad/s] (NaN when no rate reference).
    thrust : float
        Normalised collective thrust.
    """

    euler: np.ndarray
    rates: np.ndarray
    thrust: float


class Autopilot(LandDetector):
    """PX4-like flight-mode logic and inner control around a plant.

    Parameters
    ----------
    airframe : Airframe
        For the allocation, hover throttle and torque scale.
    config : sitl.config.AutopilotConfig
        ``start`` ("hover" or "ground"), ``offboard_loss_timeout`` [s], ``offboard_min_rate_hz``
        [Hz], ``offboard_warmup`` [s].
    rate_hz : float
        How often :meth:`step` is called [Hz] (the cascade's sample rate). Between steps the
        motor commands are held, except that actuator set-points are mixed when they arrive.
    """

    def __init__(self, airframe: Airframe, config, rate_hz: float) -> None:
        self.config = config
        self.version = getattr(config, "px4_version", "1.13")
        self.airframe = airframe = px4_airframe(airframe, self.version)   # PX4's own mixing table
        self.period = 1.0 / float(rate_hz)
        self.rate_hz = float(rate_hz)
        self.hold = HoldController(airframe)
        self.stream = OffboardStream(config.offboard_min_rate_hz, config.offboard_warmup,
                                     config.offboard_loss_timeout)
        self.params = ParameterStore(px4_param_specs(self.version, airframe, config.system_id),
                                     on_change=self._on_param_change)
        self.cascade = make_px4_cascade(airframe, rate_hz, **rate_gains(self.params))
        self.params.set("COM_OF_LOSS_T", config.offboard_loss_timeout)
        self.armed = False
        self._preflight_passed = True
        self._onboard_heartbeat: float | None = None
        self._onboard_lost = False
        self.custom_mode = PX4_HOLD         # the navigation state (HEARTBEAT.custom_mode)
        self.main_mode = PX4_HOLD           # the main state (what was asked for)
        self.failsafe: str | None = None    # "rc" or "offboard" while one holds OFFBOARD off
        self._loss_mode = PX4_HOLD
        self._last_step: float | None = None
        self._step_dt = self.period
        self.boot_time = 0.0
        self.setpoint: Setpoint | None = None
        self.hold_target = HoldTarget(np.zeros(3), 0.0)
        self.rejected_setpoints = 0
        self.ignored_setpoints = 0          # PX4 takes every set-point it can use
        self.motors = np.zeros(4)
        self.target = AttitudeTargetReport(np.full(3, np.nan), np.full(3, np.nan), 0.0)
        self._events: list[AutopilotEvent] = []
        self._landed = True
        self._landed_since: float | None = None
        self._mixed: tuple = (None, np.zeros(4))

    # ----------------------------------------------------------------- boot and status
    def boot(self, now: float, state) -> None:
        """Power on at ``now`` [s] in the configured start condition.

        ``start = "hover"``: armed, HOLD at the current position (as after a take-off).
        ``start = "ground"``: disarmed in MANUAL, as PX4's SITL boots: arming is denied until the
        preflight checks pass ``SITL_PREFLIGHT_S`` (12 s, as seen on PX4 v1.13 + jMAVSim) after
        boot ("Preflight: GPS fix too low"; in MANUAL without RC "Arming denied! manual control
        lost"), and then, without RC, PX4 switches itself to AUTO.LOITER.
        """
        self._reset(now, state)
        self.armed = self.config.start == "hover"
        self._preflight_passed = self.armed
        if not self.armed:
            self.custom_mode = self.main_mode = PX4_MANUAL
        self._event(now, mavlink.MAV_SEVERITY_INFO, "SITL autopilot ready")

    def reboot(self, now: float, state) -> None:
        """Reboot with the boot clock starting at ``now`` [s] (``time_boot_ms`` = 0 there).

        Mode back to HOLD where the vehicle is, set-points cleared, armed kept only if airborne.
        """
        self._reset(now, state)
        self.armed = self.armed and not state.landed
        self._event(now, mavlink.MAV_SEVERITY_NOTICE, "Rebooted")

    def time_boot_ms(self, now: float) -> int:
        """Milliseconds since the last boot (``time_boot_ms`` of the telemetry)."""
        return max(0, int(round((now - self.boot_time) * 1000.0)))

    @property
    def mode_name(self) -> str:
        """PX4 name of the current mode (``AUTO.LOITER``, ``OFFBOARD``...)."""
        return px4_mode_name(self.custom_mode)

    @property
    def flight_sw_version(self) -> int:
        """``AUTOPILOT_VERSION.flight_sw_version`` of the emulated PX4 version."""
        return FLIGHT_SW_VERSIONS[self.version]

    @property
    def streams_current_mode(self) -> bool:
        """PX4 v1.15 sends CURRENT_MODE on every navigation-state change; v1.13 does not."""
        return self.version != "1.13"

    @property
    def intended_mode(self) -> int:
        """``CURRENT_MODE.intended_custom_mode``: the main state (what was asked for)."""
        return self.main_mode

    @property
    def statustext_to_gcs_only(self) -> bool:
        """PX4 v1.14+ sends STATUSTEXT only on links where a ground station was heard."""
        return self.version != "1.13"

    @property
    def rc(self) -> RcInput:
        """The RC receiver model (``SITL_RC_*`` parameters)."""
        return RcInput.from_params(self.params)

    @property
    def system_status(self) -> int:
        """``MAV_STATE_ACTIVE`` when armed, else ``MAV_STATE_STANDBY``."""
        return mavlink.MAV_STATE_ACTIVE if self.armed else mavlink.MAV_STATE_STANDBY

    @property
    def landed(self) -> bool:
        """The land detector's verdict at the last step."""
        return self._landed

    def pop_events(self) -> list[AutopilotEvent]:
        """Events since the last call, oldest first."""
        events, self._events = self._events, []
        return events

    # ----------------------------------------------------------------- commands
    def handle_arm(self, now: float, arm: bool, force: bool = False) -> int:
        """MAV_CMD_COMPONENT_ARM_DISARM; returns a ``MAV_RESULT``.

        Disarming in the air is refused unless ``force`` (param2 = 21196); arming in OFFBOARD
        needs a live set-point stream.
        """
        if arm == self.armed:
            return mavlink.MAV_RESULT_ACCEPTED
        if arm:
            if not self._preflight_passed and not force:
                self._event(now, mavlink.MAV_SEVERITY_CRITICAL, "Preflight: GPS fix too low")
                return mavlink.MAV_RESULT_DENIED
            if self.custom_mode == PX4_MANUAL and not self.rc.present and not force:
                self._event(now, mavlink.MAV_SEVERITY_CRITICAL, "Arming denied! manual control lost")
                return mavlink.MAV_RESULT_DENIED
            if self.custom_mode == PX4_OFFBOARD and not force and self.stream.is_lost(now):
                self._event(now, mavlink.MAV_SEVERITY_CRITICAL, "Arming denied: no offboard signal")
                return mavlink.MAV_RESULT_DENIED
            self.cascade.reset()
            self.armed = True
            self._event(now, mavlink.MAV_SEVERITY_INFO, "Armed")
            return mavlink.MAV_RESULT_ACCEPTED
        if not self._landed and not force:
            self._event(now, mavlink.MAV_SEVERITY_CRITICAL, "Disarming denied: not landed")
            return mavlink.MAV_RESULT_DENIED
        self.armed = False
        self.motors = np.zeros(4)
        self._event(now, mavlink.MAV_SEVERITY_INFO, "Disarmed")
        return mavlink.MAV_RESULT_ACCEPTED

    def handle_set_mode(self, now: float, custom_mode: int, state) -> int:
        """MAV_CMD_DO_SET_MODE with a PX4 ``custom_mode``; returns a ``MAV_RESULT``.

        OFFBOARD is ``TEMPORARILY_REJECTED`` without a set-point younger than ``COM_OF_LOSS_T``
        (on v1.15 actuator set-points do not count). An accepted request sets the main state;
        a failsafe may keep the navigation state where it was (see the module docstring).
        Modes the SITL does not fly are ``DENIED``.
        """
        custom_mode = _canonical_mode(custom_mode)
        if custom_mode not in SUPPORTED_MODES:
            self._event(now, mavlink.MAV_SEVERITY_CRITICAL,
                        f"Mode {px4_mode_name(custom_mode)} not supported")
            return mavlink.MAV_RESULT_DENIED
        if custom_mode == PX4_OFFBOARD and not self.stream.is_warm(now):
            self._event(now, mavlink.MAV_SEVERITY_CRITICAL, "Switching to Offboard not available")
            return mavlink.MAV_RESULT_TEMPORARILY_REJECTED
        self.main_mode = custom_mode
        self.failsafe = None
        self._update_navigation(now, state)
        return mavlink.MAV_RESULT_ACCEPTED

    # ----------------------------------------------------------------- set-points
    def handle_actuator_controls(self, now: float, controls) -> bool:
        """``SET_ACTUATOR_CONTROL_TARGET`` group 0; False (and counted) if non-finite.

        PX4 v1.14+ has no handler for it: ignored (``ignored_setpoints``), not an offboard signal.
        """
        if self.version != "1.13":
            self.ignored_setpoints += 1
            return False
        controls = np.asarray(controls, dtype=float)[:4]
        if controls.shape != (4,) or not np.all(np.isfinite(controls)):
            return self._reject()
        controls = np.concatenate([np.clip(controls[:3], -1.0, 1.0),
                                   np.clip(controls[3:], 0.0, 1.0)])
        return self._accept(now, ActuatorSetpoint(controls))

    def handle_attitude_target(self, now: float, type_mask: int, q, body_rates, thrust) -> bool:
        """``SET_ATTITUDE_TARGET`` per ``type_mask``; False (and counted) if unusable.

        Bits 1, 2, 4 ignore the roll, pitch, yaw body rate; 64 ignores the thrust (the last
        commanded thrust is kept, hover before any); 128 ignores the attitude. With the attitude
        in use the rates are not used (PX4 v1.13 uses only the yaw rate, as a feed-forward the
        SITL leaves out). A message that ignores attitude and all rates commands nothing.
        """
        use_thrust = not type_mask & IGNORE_THRUST
        thrust_value = float(thrust) if use_thrust else self._last_thrust()
        if not np.isfinite(thrust_value):
            return self._reject()
        thrust_value = float(np.clip(thrust_value, 0.0, 1.0))
        if not type_mask & IGNORE_ATTITUDE:
            q = np.asarray(q, dtype=float)
            if q.shape != (4,) or not np.all(np.isfinite(q)) or np.linalg.norm(q) < 0.5:
                return self._reject()
            return self._accept(now, AttitudeSetpoint(quaternion_to_euler(q), thrust_value))
        rate_used = np.array([not type_mask & bit for bit in
                              (IGNORE_ROLL_RATE, IGNORE_PITCH_RATE, IGNORE_YAW_RATE)])
        rates = np.where(rate_used, np.asarray(body_rates, dtype=float), 0.0)
        if not rate_used.any() or not np.all(np.isfinite(rates)):
            return self._reject()
        return self._accept(now, RateSetpoint(rates, thrust_value))

    # ----------------------------------------------------------------- control
    def step(self, now: float, state, gyro_measured, attitude_estimate) -> np.ndarray:
        """One control step at ``now`` [s]; returns the four motor commands in [0, 1].

        Parameters
        ----------
        state : sitl.vehicle.plant.VehicleState
            True state (position and velocity for HOLD, ``landed`` as the land detector).
        gyro_measured : array_like, shape (3,)
            Body rates from the gyro model [rad/s] (the cascade's rate loop uses them).
        attitude_estimate : array_like, shape (3,)
            (roll, pitch, yaw) from the attitude estimator model [rad].
        """
        self._update_land_detector(now, bool(state.landed))
        self._update_preflight(now)
        self._update_onboard_link(now)
        self._step_dt = min(max(now - self._last_step, 0.0), 0.1) if self._last_step is not None \
            else self.period
        self._last_step = now
        attitude = np.asarray(attitude_estimate, dtype=float)
        self._update_navigation(now, state, attitude)
        if self.custom_mode == fs.LAND and self._landed_for(now) >= DISARM_AFTER_LANDING \
                and self.armed:
            self.armed = False
            self._event(now, mavlink.MAV_SEVERITY_INFO, "Landing detected")
        if not self.armed:
            self.cascade.reset()
            self.target = AttitudeTargetReport(np.full(3, np.nan), np.full(3, np.nan), 0.0)
            self.motors = np.zeros(4)
        else:
            self.motors = self._fly(state, np.asarray(gyro_measured, dtype=float), attitude)
        return self.motors

    def note_onboard_heartbeat(self, now: float) -> None:
        """A HEARTBEAT of an onboard controller (MAV_TYPE_ONBOARD_CONTROLLER) arrived."""
        if self._onboard_lost:
            self._event(now, mavlink.MAV_SEVERITY_INFO, "Onboard controller regained")
        self._onboard_lost = False
        self._onboard_heartbeat = now

    # ----------------------------------------------------------------- internals
    def _update_preflight(self, now: float) -> None:
        """Preflight checks pass SITL_PREFLIGHT_S after boot; MANUAL without RC then becomes
        AUTO.LOITER (PX4 leaves a mode it cannot fly)."""
        if self._preflight_passed or now - self.boot_time < self.params["SITL_PREFLIGHT_S"]:
            return
        self._preflight_passed = True
        if self.main_mode == PX4_MANUAL and not self.rc.present:
            self.main_mode = PX4_HOLD

    def _update_onboard_link(self, now: float) -> None:
        """Commander: no onboard-controller HEARTBEAT for COM_OBC_LOSS_T -> "Connection to
        mission computer lost" (CRITICAL), once (src/modules/commander/Commander.cpp)."""
        heard = self._onboard_heartbeat
        if heard is not None and not self._onboard_lost \
                and now - heard > self.params["COM_OBC_LOSS_T"]:
            self._onboard_lost = True
            self._event(now, mavlink.MAV_SEVERITY_CRITICAL, "Connection to mission computer lost")

    def _fly(self, state, gyro: np.ndarray, attitude: np.ndarray) -> np.ndarray:
        if self.custom_mode == PX4_OFFBOARD and self.setpoint is not None:
            return self._fly_offboard(self.setpoint, gyro, attitude)
        if self.custom_mode in _STICK_HEIGHT or self.custom_mode == fs.LAND:
            self._move_hold_height(self._climb_demand(), self._step_dt)
        if self.custom_mode in _HOLD_LIKE | _STICK_HEIGHT or self.custom_mode == fs.LAND:
            if state.landed and -self.hold_target.position[2] < GROUND_HOLD_HEIGHT:
                return self._idle()
            reference, throttle = self.hold.update(self.hold_target, state.position,
                                                   state.velocity, attitude)
        else:
            reference = np.array([0.0, 0.0, self.hold_target.yaw])
            throttle = self.params["MPC_THR_HOVER"]
        return self._fly_attitude(reference, throttle, gyro, attitude)

    def _climb_demand(self) -> float:
        """Climb rate [m/s, up positive] of LAND, or of the throttle stick in POSCTL/ALTCTL."""
        if self.custom_mode == fs.LAND:
            return -abs(self.params["MPC_LAND_SPEED"])
        return stick_climb_rate(self.rc.throttle, self.params["MPC_Z_VEL_MAX_UP"],
                                self.params["MPC_Z_VEL_MAX_DN"])

    def _move_hold_height(self, climb_rate: float, dt: float) -> None:
        """Move the hold target's height at ``climb_rate`` for ``dt`` [s]; never more than 0.5 m
        underground."""
        position = np.array(self.hold_target.position, dtype=float)
        position[2] = min(position[2] - climb_rate * dt, 0.5)
        self.hold_target = HoldTarget(position, self.hold_target.yaw)

    # ----------------------------------------------------------------- navigation state
    def _update_navigation(self, now: float, state, attitude=None) -> None:
        """The navigation state the main state and the failsafes give now (module docstring)."""
        target = self.main_mode
        if self.main_mode == PX4_OFFBOARD:
            target = self._offboard_navigation(now)
        if target != self.custom_mode:
            self._enter_mode(now, target, state, attitude)

    def _offboard_navigation(self, now: float) -> int:
        rc_present = self.rc.present
        if fs.rc_failsafe_blocks_offboard(self.params, rc_present):
            if self.failsafe != "rc":
                self.failsafe = "rc"
                self._event(now, mavlink.MAV_SEVERITY_CRITICAL, fs.TEXT_NO_STICKS)
            return self.custom_mode if self.custom_mode != PX4_OFFBOARD else PX4_HOLD
        if self.stream.is_lost(now):
            if self.failsafe != "offboard":
                self.failsafe = "offboard"
                text = fs.TEXT_LOSS if rc_present else fs.TEXT_LOSS_NO_RC
                self._event(now, mavlink.MAV_SEVERITY_CRITICAL, text)
                self._event(now, mavlink.MAV_SEVERITY_CRITICAL, fs.TEXT_ACTIVATED)
                self._loss_mode = fs.offboard_loss_mode(self.version, self.params, rc_present)
            return self._loss_mode
        if self.failsafe is not None:
            self.failsafe = None
            self._event(now, mavlink.MAV_SEVERITY_INFO, fs.TEXT_DEACTIVATED)
        return PX4_OFFBOARD

    def _fly_offboard(self, setpoint: Setpoint, gyro, attitude) -> np.ndarray:
        if isinstance(setpoint, ActuatorSetpoint):
            if self._mixed[0] is not setpoint:
                self._mixed = (setpoint, self.airframe.allocate_normalised(setpoint.controls))
                self.target = AttitudeTargetReport(np.full(3, np.nan), np.full(3, np.nan),
                                                   float(setpoint.controls[3]))
            return self._mixed[1]
        if isinstance(setpoint, AttitudeSetpoint):
            return self._fly_attitude(setpoint.euler, setpoint.thrust, gyro, attitude)
        torque = self.cascade.update_rates(setpoint.rates, gyro, self._landed)
        self.target = AttitudeTargetReport(np.full(3, np.nan), setpoint.rates, setpoint.thrust)
        return self._mix(setpoint.thrust, torque)

    def _fly_attitude(self, reference, throttle: float, gyro, attitude) -> np.ndarray:
        torque = self.cascade.update(attitude, reference, gyro)
        rate_reference = self.cascade.status()["rate_setpoint"]
        self.target = AttitudeTargetReport(np.asarray(reference, dtype=float), rate_reference,
                                           throttle)
        return self._mix(throttle, torque)

    def _mix(self, throttle: float, torque: np.ndarray) -> np.ndarray:
        thrusts = self.airframe.allocate(self.airframe.denormalise_thrust(throttle), torque)
        return self.airframe.thrusts_to_motor_commands(thrusts)

    def _idle(self) -> np.ndarray:
        self.cascade.reset()
        self.target = AttitudeTargetReport(np.full(3, np.nan), np.full(3, np.nan), IDLE_THROTTLE)
        return np.full(4, IDLE_THROTTLE)

    def _enter_mode(self, now: float, custom_mode: int, state, attitude=None) -> None:
        if custom_mode != self.custom_mode:
            self.cascade.reset()
        self.custom_mode = custom_mode
        yaw = float(state.euler[2] if attitude is None else attitude[2])
        self.hold_target = HoldTarget(np.array(state.position, dtype=float), yaw)


    def _on_param_change(self, name: str, value: float) -> None:
        if name == "COM_OF_LOSS_T":
            self.stream.loss_timeout = max(float(value), 0.0)
        elif name in RATE_GAINS:                          # the integrator restarts from zero
            self.cascade = make_px4_cascade(self.airframe, self.rate_hz, **rate_gains(self.params))

    def _reset(self, now: float, state) -> None:
        self.boot_time = now
        self.custom_mode = self.main_mode = PX4_HOLD
        self.failsafe = None
        self.setpoint = None
        self.stream.clear()
        self.cascade.reset()
        self._landed = bool(state.landed)
        self.hold_target = HoldTarget(np.array(state.position, dtype=float), float(state.euler[2]))

    def _accept(self, now: float, setpoint: Setpoint) -> bool:
        self.setpoint = setpoint
        self.stream.record(now)
        offboard = self.armed and self.custom_mode == PX4_OFFBOARD
        if isinstance(setpoint, ActuatorSetpoint) and offboard:
            self.motors = self._fly_offboard(setpoint, None, None)  # mixed on arrival, as PX4
        return True

    def _reject(self) -> bool:
        self.rejected_setpoints += 1
        return False

    def _last_thrust(self) -> float:
        if isinstance(self.setpoint, ActuatorSetpoint):
            return float(self.setpoint.controls[3])
        if self.setpoint is not None:
            return self.setpoint.thrust
        return self.params["MPC_THR_HOVER"]

    def _event(self, now: float, severity: int, text: str) -> None:
        self._events.append(AutopilotEvent(now, severity, text[:50]))


def make_px4_cascade(airframe: Airframe, rate_hz: float, **rate_gains) -> Px4Cascade:
    """The autopilot's attitude and rate loops: PX4's cascade, its default gains unless
    ``rate_gains`` (``rate_p``, ``rate_i``, ``rate_d``, ``rate_k``, ``rate_ff``) say otherwise.

    ``update(attitude, reference, gyro)`` and ``update_rates(rates, gyro, landed)`` give body
    torque [N m]; ``status()["rate_setpoint"]`` the attitude loop's rate reference [rad/s].
    """
    return Px4Cascade.from_airframe(airframe, rate_hz, **rate_gains)


def _canonical_mode(custom_mode: int) -> int:
    """Normalise a requested PX4 custom mode: main modes other than AUTO carry no sub mode."""
    main, sub = px4_decode(custom_mode)
    return px4_custom_mode(main, sub if main == Px4MainMode.AUTO else 0)

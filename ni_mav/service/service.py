"""The ni-mav service: one ``asyncio.TaskGroup`` that flies the NI law over MAVLink.

Tasks: the *receiver* (link -> :class:`VehicleView` / upstream reference), the fixed-rate *control
loop* (safety checks -> state logic -> NI law -> output encoder -> link), the 1 Hz *heartbeat*, the
*watchdog* (loop liveness, periodic status) and the *supervisor* (connect and configure). Shutdown
works like ``asyncio.Runner``: hand control back, cancel the tasks, gather them, report.

States and the rules between them are in :mod:`ni_mav.service.states`; the checks in
:mod:`ni_mav.service.safety`; the OFFBOARD rules in :mod:`ni_mav.service.engage`; what differs
between PX4 and ArduPilot in :mod:`ni_mav.service.flavour`.
"""

from __future__ import annotations

import asyncio
import gc
import logging
import math
import time
from dataclasses import asdict, dataclass, replace
from typing import Callable

import numpy as np
from pymavlink.dialects.v20 import common as mavlink

from ni_mav.control.prefilter import build_attitude_controller
from ni_mav.errors import ConfigError
from ni_mav.link import MavlinkConnection, Source
from ni_mav.records import LoopRow, Records
from ni_mav.service import engage as eng
from ni_mav.service.ardupilot.target import message_problems
from ni_mav.service.ardupilot.thrust import ardupilot_thrust, safe_thrust_field
from ni_mav.service.configure import Configurator
from ni_mav.service.ardupilot.handoff import ardupilot_handoff
from ni_mav.service.loop import Tick, make_ticker
from ni_mav.service.notify import SystemdNotifier
from ni_mav.service.outputs import OutputEncoder
from ni_mav.service.reference import MavlinkReference, make_reference
from ni_mav.service.takeoff import TakeoffClimb
from ni_mav.service.refusal import refusal_text
from ni_mav.service.report import LoopCounters, ServiceReport
from ni_mav.service.safety import RECONFIGURE_FAULTS, Fault, FaultMonitor, SafetyInputs, Stream, \
    failsafe_plan, faults, is_fresh, may_leave_failsafe, shutdown_plan
from ni_mav.service.states import State, StateMachine, Transition
from ni_mav.service.thrust import make_thrust
from ni_mav.service.vehicle import VehicleView

log = logging.getLogger(__name__)

NAN3 = (math.nan, math.nan, math.nan)
ZERO3 = (0.0, 0.0, 0.0)
STATUS_INTERVAL_S = 5.0
#: PX4 sends HEARTBEAT at 1 Hz and refuses a faster interval: the service asks for one with
#: MAV_CMD_REQUEST_MESSAGE this often [Hz], so that a mode change (PX4 re-entering OFFBOARD by
#: itself, a refusal, the hand-back) is seen within 0.2 s instead of 1 s.
MODE_POLL_HZ = 5.0
#: Longest ATTITUDE spacing the law is resampled for [s]; beyond it the period is assumed (the
#: stale-attitude failsafe has fired long before).
MAX_SAMPLE_SPACING_S = 0.1
#: LOCAL_POSITION_NED at most this old counts as a position estimate for the hand-back [s].
POSITION_ESTIMATE_S = 1.0
#: The control loop counts as stalled when it has not ticked for this many periods (or 0.25 s).
STALL_PERIODS = 20
#: States in which the loop checks the samples and streams set-points.
FLYING_STATES = (State.STANDBY, State.ACTIVE, State.FAILSAFE)


@dataclass
class _Output:
    """What one tick commanded, for the CSV."""

    reference: tuple = NAN3
    torque: tuple = NAN3
    filter_state: tuple = NAN3
    thrust: float = math.nan
    sent_at: float | None = None
    integral: tuple = NAN3


@dataclass
class _Timers:
    """Moments the state logic compares against (monotonic seconds; None = never)."""

    streaming_since: float | None = None
    last_exit: float | None = None
    last_request: float | None = None
    last_request_command: int = 0
    engaged_at: float | None = None
    failsafe_started: float = 0.0
    hold_requested_at: float | None = None
    last_tick: float | None = None
    last_ping: float = -math.inf


def _since(now: float, moment: float | None) -> float:
    return math.inf if moment is None else now - moment


class NiMavService:
    """The service; build it, then ``await service.run()``.

    Parameters
    ----------
    config : ni_mav.config.Config
    connect : str, optional
        Connection string overriding ``[link] connect``.
    log_dir : str or Path, optional
        Directory for the .tlog and CSV, overriding ``[log] dir``.
    duration : float, optional
        Stop (and hand back) after this many seconds.
    notifier : SystemdNotifier, optional
        Defaults to one on ``$NOTIFY_SOCKET`` (a no-op without it).
    on_transition : callable, optional
        Called with every :class:`Transition` (the CLI prints them).
    """

    def __init__(self, config, connect: str | None = None, log_dir=None,
                 duration: float | None = None, notifier: SystemdNotifier | None = None,
                 on_transition: Callable[[Transition], None] | None = None) -> None:
        self.config = config
        self.clock = time.monotonic
        self.t0 = self.clock()
        self.duration = duration
        directory = log_dir if log_dir is not None else config.log.directory
        self.records = Records.open(directory, config.log.tlog, config.log.csv,
                                    max_file_bytes=int(config.log.max_file_mb * 1e6),
                                    keep_files=config.log.keep_files)
        self.link = MavlinkConnection.from_config(
            config.link, connect, accept_upstream=config.reference.mode == "mavlink",
            recorder=self.records.record_packet if self.records.tlog else None)
        self.vehicle = VehicleView(self.link.counters)
        self._reconnects_seen = 0
        self.configurator = Configurator(self.link, self.vehicle, config, self.clock)
        self.controller = build_attitude_controller(config.controller, config.loop.rate_hz,
                                                    prefilter=config.reference.prefilter)
        self.reference = make_reference(config.reference)
        self.thrust = TakeoffClimb(make_thrust(config), 0.0, 1.0)
        self._reference_waits_for_climb = False
        self._level_during_climb = np.zeros(3)
        self.ticker = make_ticker(config.loop, self.clock)
        self._sample_clock = config.loop.clock == "sample"
        self.link.autopilot_handler = self._on_autopilot_message
        #: Set with the exception of a tick or a message handler that raised inside a callback.
        self._callback_failure: asyncio.Future | None = None
        self._tick_on_sample = False
        self._tick_sample_count = 0
        self._missing_samples = 0
        self._hold_this_tick = False
        self._last_command = None
        self._law_boot_ms: int | None = None
        self.autopilot = (config.link.autopilot_system_id, config.link.autopilot_component_id)
        # "auto" is resolved at configure (Configurator.output_mode); nothing is sent before.
        provisional = "actuator" if config.output.mode == "auto" else config.output.mode
        self.encoder = OutputEncoder(provisional, config.airframe, config.output, self.link.mav,
                                     *self.autopilot, clock=lambda: self.clock() - self.t0)
        self.machine = StateMachine(self.clock)
        self.notifier = notifier if notifier is not None else SystemdNotifier()
        self.machine.listeners.append(self._announce)
        if on_transition is not None:
            self.machine.listeners.append(on_transition)
        self.monitor = FaultMonitor()
        self.counters = LoopCounters()
        self.timers = _Timers()
        self.profile: eng.AutopilotProfile | None = None
        self.plan = failsafe_plan(config.safety.handoff, config.safety.level_duration)
        self.attitude_rate_hz: float | None = None
        self.stopping = False
        self.stop_reason = ""
        #: A configuration the autopilot cannot fly (e.g. actuator output on ArduPilot); stops.
        self.error: ConfigError | None = None
        #: ParameterCache.updates last looked at (rate-loop changes in flight, rates mode).
        self._param_updates_seen = 0
        self._stop = asyncio.Event()
        self._configure_needed = asyncio.Event()
        self._configure_needed.set()
        self._ready_sent = False
        self._handed_back = False
        #: The NI law ran on the last STANDBY tick (so engagement keeps its state).
        self._law_warm = False
        self._refusals_said: set = set()
        #: The latest refusal, in words (None while the autopilot never refused).
        self.last_refusal: str | None = None
        self._ping_interval = min(SystemdNotifier.watchdog_interval() or 1.0, 1.0)

    # =============================================================== lifecycle
    @property
    def state(self) -> State:
        """The current state."""
        return self.machine.state

    def request_stop(self, reason: str) -> None:
        """Ask the service to hand back and stop (signal handlers, end of a demo)."""
        if not self._stop.is_set():
            self.stop_reason = reason
            log.info("stop requested: %s", reason)
            self._stop.set()

    async def run(self) -> ServiceReport:
        """Run until stopped; always hands control back first. Returns the report."""
        try:
            try:
                await self.link.open()
            except OSError as exc:
                self.stop_reason = f"cannot open {self.link.endpoint}: {exc.strerror or exc}"
                raise
            _freeze_start_up_heap()
            async with asyncio.TaskGroup() as group:
                tasks = [group.create_task(coroutine, name=name) for name, coroutine in (
                    ("receiver", self._receiver()), ("control-loop", self._control_loop()),
                    ("heartbeat", self._heartbeat()), ("watchdog", self._watchdog()),
                    ("mode-poll", self._mode_poll()), ("supervisor", self._supervisor()))]
                await self._wait_for_stop()
                self.notifier.stopping()
                await self._hand_back_for_shutdown()
                for task in tasks:
                    task.cancel()
        finally:
            self._emergency_hand_back()
            if not self.stopping:  # a task failed: shutdown starts here
                self.notifier.stopping()
            if self.state is not State.STOPPED:
                self.machine.go(State.STOPPED, self.stop_reason or "error")
            self.link.close()
            self.records.close()
            self.notifier.close()
        return self.report()

    def report(self) -> ServiceReport:
        """Counters and history so far."""
        self.counters.substituted = self.encoder.substituted
        return ServiceReport(link=self.link.counters.as_dict(), loop=asdict(self.counters),
                             transitions=list(self.machine.history),
                             records=self.records.written(), attitude_rate_hz=self.attitude_rate_hz,
                             stop_reason=self.stop_reason, records_lost=self.records.lost())

    async def _wait_for_stop(self) -> None:
        try:
            await asyncio.wait_for(self._stop.wait(), self.duration)
        except TimeoutError:
            self.request_stop(f"--duration {self.duration:g} s reached")

    async def _hand_back_for_shutdown(self) -> None:
        """Request HOLD (handoff hold/level) and keep flying until the autopilot takes over."""
        self.stopping = True
        if shutdown_plan(self.config.safety.handoff).hold_after is not None and self._autopilot_offboard():
            self._request_hold(self.clock())
            deadline = self.clock() + self.config.engage.request_timeout
            while self._autopilot_offboard() and self.clock() < deadline:
                await asyncio.sleep(0.01)
            if self._autopilot_offboard():
                log.error("autopilot still in %s after the HOLD request", self._mode_name())
            elif self.state is State.ACTIVE:
                # The mode change can arrive here before the next sample's tick sees it: record
                # the hand-back the same way (found by a CI run of test_service_cli.py).
                self._left_offboard(self.clock())
        self._handed_back = True

    def _emergency_hand_back(self) -> None:
        """Last resort when a task failed: one HOLD request, without waiting."""
        if not self._handed_back and shutdown_plan(self.config.safety.handoff).hold_after is not None \
                and self._autopilot_offboard():
            log.error("handing back after an internal error: requesting HOLD")
            self._request_hold(self.clock())

    # =============================================================== tasks
    async def _receiver(self) -> None:
        """The queued messages: the ground station's (the autopilot's take the direct path)."""
        while True:
            received = await self.link.receive()
            if received.source is Source.AUTOPILOT:
                self._on_autopilot_message(received.message, received.arrival)
            elif isinstance(self.reference, MavlinkReference):
                self.reference.on_message(received.message, received.arrival)

    def _on_autopilot_message(self, message, arrival: float) -> None:
        """An autopilot message, inside the datagram callback that decoded it: the vehicle view
        takes it, and a new attitude sample ticks the sample clock there and then."""
        try:
            samples = self.vehicle.attitude_count
            self.vehicle.on_message(message, arrival)
            if self.vehicle.attitude_count != samples:
                self.ticker.notify()
        except Exception as exc:  # noqa: BLE001 - handed to the control-loop task, which raises
            self._fail_from_callback(exc)

    def _tick_from_callback(self, tick: Tick) -> None:
        try:
            self._tick(tick)
        except Exception as exc:  # noqa: BLE001 - handed to the control-loop task, which raises
            self._fail_from_callback(exc)

    def _fail_from_callback(self, exc: Exception) -> None:
        """An exception inside an event-loop callback would only be logged by asyncio: raise it
        in the control-loop task instead, so that the service stops and hands back as for any
        failed task."""
        self.ticker.stop()
        self.link.autopilot_handler = None
        if self._callback_failure is not None and not self._callback_failure.done():
            self._callback_failure.set_exception(exc)

    async def _heartbeat(self) -> None:
        while True:
            if self.link.transport.peer is not None:
                status = {State.ACTIVE: mavlink.MAV_STATE_ACTIVE,
                          State.FAILSAFE: mavlink.MAV_STATE_CRITICAL}.get(self.state,
                                                                        mavlink.MAV_STATE_STANDBY)
                self.link.send(self.link.mav.heartbeat_encode(
                    mavlink.MAV_TYPE_ONBOARD_CONTROLLER, mavlink.MAV_AUTOPILOT_INVALID, 0, 0, status))
            await asyncio.sleep(1.0)

    async def _mode_poll(self) -> None:
        """PX4: ask for a HEARTBEAT :data:`MODE_POLL_HZ` times a second in the flying states."""
        request = None
        while True:
            await asyncio.sleep(1.0 / MODE_POLL_HZ)
            if self.profile is None or self.profile.name != "px4" or self.state not in FLYING_STATES:
                continue
            if request is None:
                request = eng.command_long(self.link.mav, self.autopilot,
                                           mavlink.MAV_CMD_REQUEST_MESSAGE,
                                           mavlink.MAVLINK_MSG_ID_HEARTBEAT)
            self.link.send(request)

    async def _watchdog(self) -> None:
        stall_after = max(STALL_PERIODS * self.config.loop.period, 0.25)
        next_status = self.clock() + STATUS_INTERVAL_S
        stalled = False
        while True:
            await asyncio.sleep(0.1)
            now = self.clock()
            last = self.timers.last_tick
            if last is not None and now - last > stall_after and not stalled:
                stalled = True
                self.counters.loop_stalls += 1
                log.error("control loop has not run for %.0f ms", (now - last) * 1e3)
                if self.state is State.ACTIVE:
                    stall = self.monitor.update(now, frozenset({Fault.LOOP_STALL}))
                    self._enter_failsafe(now, stall)
            elif last is not None and now - last <= stall_after:
                stalled = False
            if now >= next_status:
                next_status = now + STATUS_INTERVAL_S
                self.notifier.status(self.status_line())

    async def _supervisor(self) -> None:
        while True:
            await self._configure_needed.wait()
            self._configure_needed.clear()
            await self._configure()

    async def _control_loop(self) -> None:
        """Sample clock: the ticks run in callbacks (the datagram's, the deadline timer's); this
        task only waits for one of them to fail. Timer clock: the fixed-rate loop."""
        self._callback_failure = asyncio.get_running_loop().create_future()
        ticker = self.ticker
        if self._sample_clock:
            ticker.start(self._tick_from_callback)
            try:
                await self._callback_failure        # only ever raises what a callback raised
            finally:
                ticker.stop()
            return
        while True:
            tick = await ticker.next_tick()
            if self._callback_failure.done():
                self._callback_failure.result()     # raises what a message handler raised
            self.counters.overruns, self.counters.skipped = ticker.overruns, ticker.skipped
            self._tick(tick)

    # =============================================================== connect / configure
    async def _configure(self) -> None:
        if self.state is State.CONNECTING:
            try:
                self.profile = await self.configurator.wait_for_heartbeat()
            except ConfigError as exc:
                return self._refuse_to_fly(exc)
            self.machine.go(State.CONFIGURING, f"HEARTBEAT from {self.autopilot[0]}/{self.autopilot[1]} "
                                               f"({self.profile.name}, {self._mode_name()})")
        try:
            self.attitude_rate_hz = await self.configurator.configure()
        except ConfigError as exc:
            return self._refuse_to_fly(exc)
        if self.configurator.rate_ceiling is not None:
            self.encoder.max_rate = self.configurator.rate_ceiling
        self.encoder.mode = self.configurator.output_mode
        self.encoder.use_airframe(self.configurator.airframe)
        self.thrust = make_thrust(self.config, self.configurator.airframe)
        if self.profile.name == "ardupilot":
            self._adapt_to_ardupilot()
        self.thrust = TakeoffClimb(self.thrust, self.config.thrust.takeoff_height,
                                   self.config.thrust.takeoff_climb_rate)
        if self.configurator.rate_loop_p is not None:
            self.encoder.rate_p = np.asarray(self.configurator.rate_loop_p, dtype=float)
        self.vehicle.take_reboot()
        self.timers.streaming_since = None
        self.machine.go(State.STANDBY, f"ATTITUDE at {self.attitude_rate_hz:.0f} Hz "
                                       f"(asked {self.config.loop.rate_hz:.0f} Hz)")
        if not self._ready_sent:
            self._ready_sent = True
            self.notifier.ready(self.status_line())

    def _refuse_to_fly(self, error: ConfigError) -> None:
        """A configuration the vehicle cannot fly safely: say why and stop (``run`` exits 2)."""
        log.error("%s", error)
        self.error = error
        self.request_stop(str(error))

    def _adapt_to_ardupilot(self) -> None:
        """ArduPilot: thrust per GUID_OPTIONS, ATC_RAT_*_P for rates, its SET_ATTITUDE_TARGET rules."""
        semantics = self.configurator.thrust_semantics
        airframe = self.configurator.airframe
        self.thrust = ardupilot_thrust(self.config, semantics, self.configurator.climb_limits,
                                       airframe)
        self.encoder.use_autopilot_rules(
            hover=safe_thrust_field(semantics, airframe.hover_throttle),
            rate_p=self.profile.rate_loop_p(self.config.output), check=message_problems)

    # =============================================================== the fixed-rate tick
    def _tick(self, tick: Tick) -> None:
        now = tick.woke
        self.timers.last_tick = now
        self.counters.ticks += 1
        self._note_sample(tick)
        output = self._step(now) if self.state in FLYING_STATES else _Output()
        self._note_stream(now, output)
        self._record(tick, output)
        self.records.flush_due(now)
        self._watchdog_ping(tick, now)

    def _step(self, now: float) -> _Output:
        """Safety checks, then the current state's rules; what was sent."""
        present = self.monitor.update(now, faults(self._safety_inputs(now), self.config.safety))
        self.counters.reboots += Fault.REBOOT in present
        again = [f.value for f in present & {Fault.REBOOT, Fault.RATE_LOOP_CHANGED}]
        again += ["serial device back"] if self._take_reconnect() else []
        if again and self.state is State.STANDBY and not self._autopilot_offboard():
            self._reconfigure(", ".join(sorted(again)) + " while in STANDBY")
            return _Output()
        handler = {State.STANDBY: self._standby, State.ACTIVE: self._active,
                   State.FAILSAFE: self._failsafe}[self.state]
        return handler(now, present)

    def _safety_inputs(self, now: float) -> SafetyInputs:
        sample = self.vehicle.attitude
        return SafetyInputs(now=now, attitude=None if sample is None else sample.euler,
                            attitude_arrival=None if sample is None else sample.arrival,
                            heartbeat_arrival=self.vehicle.heartbeat_arrival,
                            reboot_seen=self.vehicle.take_reboot(),
                            rate_loop_changed=self._take_rate_loop_change(),
                            position_arrival=self.vehicle.position_arrival,
                            need_position=self.config.thrust.mode == "altitude",
                            device_lost=self.link.device_lost,
                            twin_arrival=self.link.twin_heard_at)

    def _take_reconnect(self) -> bool:
        """True once after the serial device came back (:mod:`ni_mav.link.serial`)."""
        count = self.link.reconnects
        back, self._reconnects_seen = count != self._reconnects_seen, count
        return back

    def _take_rate_loop_change(self) -> bool:
        """True once when, in rates mode, the autopilot announced a rate-loop parameter other than
        the one the gains were certified through (a ground station tuning it in flight): the
        service then hands back and configures again, which certifies the new loop or refuses.
        Looked at only when a PARAM_VALUE arrived."""
        updates = self.vehicle.params.updates
        if updates == self._param_updates_seen:
            return False
        self._param_updates_seen = updates
        change = self.configurator.rate_loop_change()
        if change is None:
            return False
        log.warning("rates mode: %s on the vehicle: the gains were certified for the rate loop "
                    "read at configure; handing back to certify them again", change)
        self.configurator.rate_loop_read_at = None          # said once; configure reads anew
        return True

    def _note_stream(self, now: float, output: _Output) -> None:
        """Set-points streamed without a break since ``timers.streaming_since``."""
        if output.sent_at is None:
            self.timers.streaming_since = None
        elif self.timers.streaming_since is None:
            self.timers.streaming_since = now

    def _standby(self, now: float, present: frozenset) -> _Output:
        if self._autopilot_offboard() and not self.stopping:
            if present:
                return self._enter_failsafe(now, present)
            self._engage(now)
            return self._active(now, present)
        output = self._standby_setpoint(now, present)
        self._note_stream(now, output)
        self._report_refusal()
        if not present and not self.stopping:
            self._maybe_request_engagement(now)
        return output

    def _standby_setpoint(self, now: float, present: frozenset) -> _Output:
        """What STANDBY streams: set-points that are safe if the autopilot acts on them at once.

        PX4 can enter OFFBOARD without being asked (it keeps OFFBOARD as its main state through a
        failsafe and returns to it as soon as set-points flow), and a pilot can switch at any
        moment. So while the attitude is good the NI law runs closed on it, holding level at the
        current yaw, and its output is streamed (bumpless when the autopilot switches). Without a
        good attitude: in ``actuator`` mode nothing (an open-loop torque is never safe to act
        on), in the other modes their safe set-point, which the autopilot closes itself.
        """
        sample = self.vehicle.attitude
        if present or sample is None:
            self._law_warm = False
            return _Output() if self.encoder.mode == "actuator" else self._send_safe(Stream.SAFE)
        euler = sample.euler
        reference = (0.0, 0.0, euler[2])
        if not self._law_warm:
            self.controller.reset()
        torque = self._run_law(sample, reference)
        message = self.encoder.command(torque, self.encoder.hover, reference, yaw=euler[2])
        return _Output(reference=reference, torque=tuple(torque),
                       filter_state=tuple(self.controller.filter_state), thrust=self.encoder.hover,
                       sent_at=self._send(message), integral=self.controller.integral_torque)

    def _report_refusal(self) -> None:
        """Say once, in words, why the autopilot did not enter a requested mode."""
        refusal = self.vehicle.take_refusal()
        if refusal is None:
            return
        self.counters.refusals += 1
        key = (refusal.requested, refusal.reported, refusal.result)
        text = refusal_text(self.profile, refusal, self.configurator.rcl_except)
        self.last_refusal = text
        if key in self._refusals_said:
            log.debug("%s (again, %d refusals so far)", text, self.counters.refusals)
            return
        self._refusals_said.add(key)
        log.error("%s", text)

    def _left_offboard(self, now: float) -> None:
        """ACTIVE -> STANDBY: the autopilot is out of its offboard mode (a pilot, a hand-back)."""
        self.timers.last_exit = now
        self.machine.go(State.STANDBY, f"autopilot left {self.profile.mode_name(self.profile.offboard_mode)} "
                                       f"(now {self._mode_name()}, from {self.vehicle.mode_source})")

    def _active(self, now: float, present: frozenset) -> _Output:
        if present:
            return self._enter_failsafe(now, present)
        if not self._autopilot_offboard():
            self._left_offboard(now)
            return self._standby(now, present)
        if self._hold_this_tick and self._last_command is not None:
            return self._hold_last_command()
        sample = self.vehicle.attitude
        euler = sample.euler
        reference = self._reference(now, euler)
        torque = self._run_law(sample, reference)
        self.thrust.advance(now)
        thrust = self.thrust.value(euler, self.vehicle.position_z)
        message = self.encoder.command(torque, thrust, reference, yaw=euler[2])
        output = _Output(reference=tuple(reference), torque=tuple(torque),
                         filter_state=tuple(self.controller.filter_state), thrust=thrust,
                         sent_at=self._send(message), integral=self.controller.integral_torque)
        self._last_command = (message, output)
        return output

    def _failsafe(self, now: float, present: frozenset) -> _Output:
        self._law_warm = False
        offboard = self._autopilot_offboard()
        elapsed = now - self.timers.failsafe_started
        if self.plan.hold_after is not None and offboard and elapsed >= self.plan.hold_after \
                and _since(now, self.timers.hold_requested_at) >= self.config.engage.request_timeout:
            self._request_hold(now)
        if may_leave_failsafe(self.monitor.clear_for(now), self.config.safety.reengage_delay, offboard):
            return self._leave_failsafe(now, present)
        return self._send_safe(self.plan.stream_before_hold)

    def _enter_failsafe(self, now: float, present: frozenset) -> _Output:
        self._last_command = None
        self.counters.failsafes += 1
        self.timers.failsafe_started = now
        self.timers.hold_requested_at = None
        self.monitor.since_failsafe = set(present)
        self.machine.go(State.FAILSAFE, ", ".join(sorted(f.value for f in present)))
        if self.plan.stream_before_hold is Stream.NONE:
            # "stop": one last safe set-point, so the autopilot does not hold the last NI torque
            # for its whole stream-loss timeout; then silence.
            return self._send_safe(Stream.SAFE)
        return self._failsafe(now, present)

    def _leave_failsafe(self, now: float, present: frozenset) -> _Output:
        self.timers.last_exit = now
        reason = f"faults clear for {self.config.safety.reengage_delay:g} s, {self._mode_name()}"
        if self.monitor.since_failsafe & RECONFIGURE_FAULTS:
            self._reconfigure(reason + "; configuring again after " + ", ".join(
                sorted(f.value for f in self.monitor.since_failsafe & RECONFIGURE_FAULTS)))
            return _Output()
        self.machine.go(State.STANDBY, reason)
        return self._standby(now, present)

    def _reconfigure(self, reason: str) -> None:
        """Back to CONFIGURING: the autopilot forgot our message intervals."""
        self.machine.go(State.CONFIGURING, reason)
        self._configure_needed.set()

    def _engage(self, now: float) -> None:
        euler = self.vehicle.attitude.euler
        if not self._law_warm:       # else the standby law was already flying: keep its state
            self.controller.reset()
        # The integral term starts from 0 N m at every engagement (bumpless): nothing the shadow
        # law integrated in STANDBY, while the autopilot flew, is carried into the first command.
        self.controller.reset_integral()
        self.thrust.engage(self.vehicle.position_z)
        self._last_command = None                # nothing of an earlier engagement is held
        self._reference_waits_for_climb = self.thrust.climbing
        self._level_during_climb = np.array([0.0, 0.0, euler[2]])
        if not self._reference_waits_for_climb:
            self.reference.engage(euler, now)
        self.timers.engaged_at = now
        self.counters.engagements += 1
        self.machine.go(State.ACTIVE, f"autopilot in {self._mode_name()}; NI law engaged")

    def _reference(self, now: float, euler) -> np.ndarray:
        """The attitude reference; level at the engagement heading while a take-off climbs
        (:mod:`ni_mav.service.takeoff`), the configured one from the top of the climb."""
        if self._reference_waits_for_climb:
            if self.thrust.climbing:
                return self._level_during_climb.copy()
            self._reference_waits_for_climb = False
            self.reference.engage(euler, now)
        return self.reference.value(now, euler)

    # =============================================================== the sample clock
    def _note_sample(self, tick: Tick) -> None:
        """Sample clock: a tick without a new ATTITUDE holds the last command once (one period);
        the next ones run the law on the latest sample, as the timer clock does, until the
        stale-attitude failsafe (``[safety] attitude_timeout_ms``) takes over."""
        # Fresh = a sample was accepted since the last tick. Not ``tick.on_sample`` alone: a sample
        # can land between a deadline's expiry and the tick it wakes, and is then used at once.
        count = self.vehicle.attitude_count
        fresh, self._tick_sample_count = count != self._tick_sample_count, count
        self._tick_on_sample = fresh
        if fresh or not self._sample_clock:
            self._missing_samples = 0
            self._hold_this_tick = False
            return
        self._missing_samples += 1
        self.counters.missing_samples += 1
        self._hold_this_tick = self._missing_samples == 1
        if not self._hold_this_tick:
            self._last_command = None

    def _run_law(self, sample, reference) -> np.ndarray:
        """The NI law on ``sample``; on the sample clock it is told the true spacing since the
        sample it last ran on (``time_boot_ms``), so its filter stays exactly sampled."""
        dt = None
        if self._sample_clock and self._law_warm and self._law_boot_ms is not None:
            spacing = (sample.boot_ms - self._law_boot_ms) / 1000.0
            if 0.0 < spacing <= MAX_SAMPLE_SPACING_S:
                dt = spacing
        torque = self.controller.update(sample.euler, reference, dt=dt)
        self._law_warm = True
        self._law_boot_ms = sample.boot_ms if self._tick_on_sample else None
        return torque

    def _hold_last_command(self) -> _Output:
        """Send the last command again (a missing sample, first deadline tick)."""
        message, output = self._last_command
        self._last_command = None
        self.counters.held += 1
        return replace(output, sent_at=self._send(message))

    def _maybe_request_engagement(self, now: float) -> None:
        since = self.timers.streaming_since
        inputs = eng.EngageInputs(
            streaming_for=0.0 if since is None else now - since,
            armed=eng.is_armed(self.vehicle.base_mode), clear_for=self.monitor.clear_for(now),
            since_exit=_since(now, self.timers.last_exit),
            since_request=_since(now, self.timers.last_request),
            last_refused=self._last_request_refused(),
            armed_by_last_request=self._last_arm_accepted())
        request = eng.next_request(self.config.engage, self.config.safety.reengage_delay, inputs)
        if request is eng.Request.ARM:
            log.info("arming the vehicle")
            self._send(eng.arm_command(self.link.mav, self.autopilot))
        elif request is eng.Request.OFFBOARD:
            log.info("requesting %s", self.profile.mode_name(self.profile.offboard_mode))
            if inputs.armed_by_last_request:
                self.thrust.expect()          # we armed a landed vehicle: take off on engaging
            self.vehicle.expect_mode(self.profile.offboard_mode, now)
            self._send(eng.set_mode_command(self.link.mav, self.autopilot, self.profile,
                                            self.profile.offboard_mode))
        if request is not None:
            self.timers.last_request = now
            self.timers.last_request_command = (eng.MAV_CMD_COMPONENT_ARM_DISARM if request is eng.Request.ARM
                                                else eng.MAV_CMD_DO_SET_MODE)
            self.counters.requests += 1

    def _last_arm_accepted(self) -> bool:
        if self.timers.last_request is None \
                or self.timers.last_request_command != eng.MAV_CMD_COMPONENT_ARM_DISARM:
            return False
        ack = self.vehicle.ack_since(eng.MAV_CMD_COMPONENT_ARM_DISARM, self.timers.last_request)
        return ack is not None and ack.accepted

    def _last_request_refused(self) -> bool:
        if self.timers.last_request is None:
            return False
        ack = self.vehicle.ack_since(self.timers.last_request_command, self.timers.last_request)
        return ack is not None and not ack.accepted

    # =============================================================== sending
    def _send(self, message) -> float | None:
        return self.clock() if self.link.send(message) else None

    def _send_safe(self, stream: Stream) -> _Output:
        """Stream a safe set-point (zero torque and hover thrust / level at the current yaw)."""
        if stream is Stream.NONE:
            return _Output()
        sample = self.vehicle.attitude
        yaw = math.nan if sample is None else sample.euler[2]
        if stream is Stream.LEVEL:
            message, reference = self.encoder.level(yaw), (0.0, 0.0, yaw)
        else:
            message = self.encoder.safe(yaw)
            reference = (0.0, 0.0, yaw) if self.encoder.mode == "attitude" else NAN3
        return _Output(reference=reference, torque=ZERO3, filter_state=ZERO3,
                       thrust=self.encoder.hover, sent_at=self._send(message))

    def _request_hold(self, now: float) -> None:
        if self.profile is None:
            return
        mode = self._hold_mode(now)
        log.warning("handing control back: requesting %s", self.profile.mode_name(mode))
        self.vehicle.expect_mode(mode, now)
        self._send(eng.set_mode_command(self.link.mav, self.autopilot, self.profile, mode))
        self.timers.hold_requested_at = now
        self.counters.requests += 1

    def _hold_mode(self, now: float) -> int:
        """The hand-back mode: PX4 AUTO.LOITER; ArduPilot per ``ardupilot_handoff_mode``
        (``"auto"``: :func:`ni_mav.service.ardupilot.handoff.ardupilot_handoff`)."""
        if self.profile.name != "ardupilot" or self.config.safety.ardupilot_handoff_mode is not None:
            return self.profile.hold_mode
        position = is_fresh(self.vehicle.position_arrival, now, POSITION_ESTIMATE_S)
        mode, reason = ardupilot_handoff(self.vehicle.rc_centred(now), position)
        log.log(logging.ERROR if "LAND" in reason else logging.WARNING, "hand-back mode: %s", reason)
        return mode

    # =============================================================== helpers
    def _autopilot_offboard(self) -> bool:
        return self.profile is not None and self.profile.is_offboard(self.vehicle.custom_mode)

    def _mode_name(self) -> str:
        return "mode unknown" if self.profile is None else self.profile.mode_name(self.vehicle.custom_mode)

    def _record(self, tick: Tick, output: _Output) -> None:
        if self.records.csv is None:
            return
        sample = self.vehicle.attitude
        latency = math.nan
        if output.sent_at is not None and sample is not None:
            latency = output.sent_at - sample.arrival
        self.records.record_row(LoopRow(
            t=tick.woke - self.t0, state=self.state.value,
            attitude=NAN3 if sample is None else sample.euler, reference=output.reference,
            torque=output.torque, filter_state=output.filter_state, thrust=output.thrust,
            period=tick.period, latency=latency, overrun=tick.overrun,
            boot_ms=math.nan if sample is None else float(sample.boot_ms),
            integral=output.integral))

    def _watchdog_ping(self, tick: Tick, now: float) -> None:
        """WATCHDOG=1 while the loop meets its deadlines and the attitude is fresh.

        Only after READY=1: systemd starts the watchdog when start-up completes, and a service
        waiting for its autopilot is not hung. A starved loop (overruns) or a dead attitude stream
        stops the pings, and systemd's WatchdogSec then restarts the service.
        """
        if not (self.notifier.enabled and self._ready_sent) or tick.overrun \
                or now - self.timers.last_ping < self._ping_interval:
            return
        sample = self.vehicle.attitude
        if sample is None or not is_fresh(sample.arrival, now, self.config.safety.attitude_timeout):
            return
        self.timers.last_ping = now
        self.notifier.watchdog()

    def status_line(self) -> str:
        """One line for sd_notify STATUS and logs: state, mode, key counters."""
        c = self.link.counters
        rate = "?" if self.attitude_rate_hz is None else f"{self.attitude_rate_hz:.0f}"
        return (f"{self.state.value} ({self._mode_name()}); ATTITUDE {rate} Hz; rx={c.received} "
                f"tx={c.sent} bad={c.bad_crc} foreign={c.foreign} dropped={c.dropped} "
                f"unsigned={c.unsigned_rejected}; overruns={self.counters.overruns} "
                f"failsafes={self.counters.failsafes}; tasks={_task_count()}")

    def _announce(self, transition: Transition) -> None:
        self.notifier.status(f"{transition.new.value}: {transition.reason}")


def _task_count() -> int | str:
    """asyncio tasks alive (what a soak watches for leaks); "?" outside a running loop."""
    try:
        return len(asyncio.all_tasks())
    except RuntimeError:
        return "?"


def _freeze_start_up_heap() -> None:
    """Move everything allocated so far (numpy, scipy, the pymavlink dialect...) out of the
    garbage collector's reach.

    Measured on the demo: full (generation 2) collections over that heap paused the control loop
    for 14-47 ms, far beyond a 4 ms period; after ``gc.freeze()`` they only walk what the service
    allocates while flying.
    """
    gc.collect()
    gc.freeze()

"""The SITL's MAVLink server: the simulated vehicle in real time, over UDP and a pty.

The emulated autopilot's flavour (``simulation.flavour``, :mod:`sitl.server.flavour`) decides each
link's default streams and the parameter table.

One asyncio task paces :class:`sitl.simulation.Simulation` against ``time.monotonic``: every
wake-up (about every 2 ms; every physics step, on time, with ``pacing="precise"``) it runs the
physics steps that have fallen due, in lockstep at ``physics_rate_hz``, and after each step sends
the telemetry due on each link. Streams are
scheduled on simulated time (:mod:`sitl.server.streams`), so their rates are exact; wall-clock pacing
only decides when the steps run. If the process falls behind by more than :data:`MAX_LAG`
(e.g. the CPU is taken), the simulation skips ahead rather than racing to catch up, and the
skipped time is reported (``late_s`` in the report).

Per link (:class:`Channel`): pymavlink's MAVLink 2 codec (``ni_mav.link.codec.MavCodec``: framing,
CRC, signing), the link's own stream intervals, counters, and the link faults (loss, latency,
jitter, duplication, reordering, a pulled cable; :mod:`sitl.server.impairment`) on what it sends
(``down``) and on what it receives (``up``). Incoming messages are handled as they arrive, or
when an ``up`` fault delivers them (:mod:`sitl.server.commands`); replies go back on the link
they came on; STATUSTEXT events from the autopilot go to every link (PX4 v1.15: only to links on which a ground station's
HEARTBEAT was heard), and the ArduCopter flavour's HEARTBEAT on a mode change too.

With a signing key every link signs what it sends and refuses unsigned or badly signed traffic;
``SETUP_SIGNING`` installs (or, with an all-zero key, removes) a key at run time.
"""

from __future__ import annotations

import asyncio
import gc
import logging
import math
import time
from dataclasses import dataclass, field

import numpy as np
from pymavlink.dialects.v20 import all as mavlink_all
from pymavlink.dialects.v20 import common as mavlink

from ni_mav.link.codec import MavCodec
from ni_mav.link.counters import LinkCounters
from ni_mav.link.signing import enable_signing
from sitl.server.commands import MessageHandler
from sitl.server.impairment import DOWN, UP, LinkImpairment
from sitl.server.precise_wait import wait_until
from sitl.px4.link_node_status import PERIOD_S as LINK_STATUS_PERIOD_S
from sitl.px4.link_node_status import link_node_status_frame
from sitl.server.streams import StreamSchedule
from sitl.server.telemetry import ServerCounters, Telemetry
from sitl.server.transport import Link, LinkSpec, make_link

log = logging.getLogger(__name__)

#: Target time between wake-ups of the pacing loop [s].
WAKE_PERIOD = 0.002
#: Pacings of the physics loop (:class:`MavlinkServer` ``pacing``).
PACINGS = ("batched", "precise")
#: Largest lag behind the wall clock the loop catches up on; beyond it, time is skipped [s].
MAX_LAG = 0.1
#: Messages not sent while the attitude stream is stalled by a fault.
STALLABLE = frozenset({mavlink.MAVLINK_MSG_ID_ATTITUDE, mavlink.MAVLINK_MSG_ID_ATTITUDE_QUATERNION})


@dataclass
class Channel:
    """One link with its codec, stream schedule and counters."""

    link: Link
    codec: MavCodec
    streams: StreamSchedule
    counters: LinkCounters = field(default_factory=LinkCounters)
    unhandled: int = 0
    #: A ground station (HEARTBEAT of MAV_TYPE_GCS) was heard on this link: PX4 v1.14+ sends
    #: STATUSTEXT only to such links (``streams/STATUSTEXT.hpp``; seen on v1.15.4).
    gcs_heard: bool = False

    @property
    def name(self) -> str:
        return self.link.name


class MavlinkServer:
    """Runs a :class:`~sitl.simulation.Simulation` in real time behind MAVLink links.

    Parameters
    ----------
    simulation : sitl.simulation.Simulation
    links : list of LinkSpec
        The links to open, in order.
    signing_key : bytes, optional
        32-byte MAVLink 2 signing key: sign everything, accept only signed traffic.
    truth_log : sitl.harness.truth_log.TruthLog, optional
        Recorded after every physics step.
    seed : int, optional
        Seed of the link faults' draws.
    report : callable, optional
        ``report(line)`` for console lines (link addresses, "ready", speed reports).
    speed_report : float, optional
        Print a real-time performance line every this many seconds (0: never).
    pacing : {"batched", "precise"}
        ``"batched"``: wake every :data:`WAKE_PERIOD` and run the steps due (asyncio's timers,
        late by up to 1 ms). ``"precise"``: wake for every physics step on time to a few
        microseconds (:mod:`sitl.server.precise_wait`), so the streams leave on a clean grid.
    """

    def __init__(self, simulation, links: list[LinkSpec], signing_key: bytes | None = None,
                 truth_log=None, seed: int | None = None, report=print,
                 speed_report: float = 0.0, pacing: str = "batched") -> None:
        if pacing not in PACINGS:
            raise ValueError(f"pacing must be one of {PACINGS}, not {pacing!r}")
        self.sim = simulation
        self.pacing = pacing
        self.specs = list(links)
        self.signing_key = signing_key
        self.truth_log = truth_log
        self.report = report
        self.speed_report = float(speed_report)
        self.impairment = LinkImpairment(np.random.default_rng(seed))
        autopilot_config = simulation.config.autopilot
        self.system_id = int(autopilot_config.system_id)
        self.component_id = int(autopilot_config.component_id)
        self.counters = ServerCounters()
        self.telemetry = Telemetry(simulation, self._current_counters)
        self.parameters = simulation.flavour.make_parameters(simulation.autopilot, self.system_id)
        self.handler = MessageHandler(simulation, self.telemetry, self.parameters, self.system_id,
                                      self.component_id, reboot=self._reboot,
                                      setup_signing=self._setup_signing)
        self.channels: list[Channel] = []
        self._by_link: dict[int, Channel] = {}
        self._reboots_seen = simulation.reboots
        self._reported_mode = simulation.autopilot.custom_mode
        self._timing = _Timing()
        self._next_link_status = 0.0
        self._last_loop_tick = -1
        #: Links the ``unplug`` fault has pulled (checked at every step while non-zero).
        self._unplugged = 0

    # ----------------------------------------------------------------- lifecycle
    async def open(self) -> None:
        """Open every link and print where it sends / listens."""
        for index, spec in enumerate(self.specs):
            link = make_link(spec, self._on_receive)
            try:
                await link.open()
            except OSError as exc:
                reason = exc.strerror or exc
                raise OSError(exc.errno, f"{spec.name} ({spec.url}): {reason}") from None
            codec = MavCodec(self.system_id, self.component_id, LinkCounters())
            channel = Channel(link, codec, self.sim.flavour.stream_schedule(), codec.counters)
            if self.signing_key is not None:
                enable_signing(codec.mav, self.signing_key, require_signed=True, link_id=index)
            self.channels.append(channel)
            self._by_link[id(link)] = channel
            self.report(link.describe())

    def close(self) -> None:
        """Close every link."""
        for channel in self.channels:
            channel.link.close()

    async def run(self, stop: asyncio.Event) -> dict:
        """Fly until ``stop`` is set; returns :meth:`summary`. Links must be open."""
        self._timing.start(self.sim.steps, self.sim.dt,
                           wake_period=self.sim.dt if self.pacing == "precise" else WAKE_PERIOD)
        self._run_due_steps()
        # Full garbage collections over the start-up heap (numpy, the pymavlink dialects, the
        # plant) stalled the stream for 2-5 ms every ~0.5 s at 1 kHz; a real autopilot does not
        # pause. After gc.freeze() they walk only what the flight allocates.
        gc.collect()
        gc.freeze()
        self.report("ready")
        next_report = self._timing.wall_start + self.speed_report
        while not stop.is_set():
            self._run_due_steps()
            if self.speed_report > 0 and time.monotonic() >= next_report:
                self.report(self._timing.line(self.sim.steps))
                next_report += self.speed_report
            wake = self._timing.next_wake(self.sim.steps)
            if self.pacing == "precise":
                await wait_until(wake, self._descriptors())
            else:
                await asyncio.sleep(max(wake - time.monotonic(), 0.0002))
        return self.summary()

    def _descriptors(self) -> list[int]:
        return [fd for fd in (channel.link.fileno() for channel in self.channels) if fd is not None]

    def summary(self) -> dict:
        """Counters and timing: what the exit report and the truth log carry."""
        return {
            **self._timing.as_dict(self.sim.steps),
            "rejected_setpoints": self.sim.autopilot.rejected_setpoints,
            "ignored_setpoints": self.sim.autopilot.ignored_setpoints,
            "reboots": self.sim.reboots,
            "links": {c.name: {**c.counters.as_dict(), "unhandled": c.unhandled}
                      for c in self.channels},
        }

    # ----------------------------------------------------------------- pacing and streams
    def _run_due_steps(self) -> None:
        due = self._timing.steps_due(self.sim.steps)
        work_start = time.perf_counter()
        if due:
            self._drain_links()
        for step in range(due):
            if step and step % self.sim.control_every == 0:
                # A batch behind the clock: what arrived meanwhile reaches the autopilot before
                # its next control step, as PX4's receive thread would have handed it on.
                self._drain_links()
            self._physics_step()
        self._timing.add_work(time.perf_counter() - work_start)
        self.counters.load_permille = int(round(1000 * self._timing.load))

    def _drain_links(self) -> None:
        for channel in self.channels:
            channel.link.drain()

    def _physics_step(self) -> None:
        self.sim.step()
        if self.sim.fault.link_events or self._unplugged:
            self._plug_links()
        if self.sim.reboots != self._reboots_seen:
            self._reboots_seen = self.sim.reboots
            for channel in self.channels:
                channel.streams.reset(self.sim.time)
        if self.truth_log is not None:
            self.truth_log.record(self.sim)
        if not self.sim.offline:
            self._send_due_streams()
            self._send_link_node_status()
            self._send_events()

    def _send_due_streams(self) -> None:
        now = self.sim.time
        period = getattr(self.sim.autopilot, "loop_period", None)
        if period is not None:
            # ArduPilot sends from its main loop: on a SCHED_LOOP_RATE grid (2.5 ms at 400 Hz),
            # so 250 Hz ATTITUDE leaves with 2.5 and 5 ms gaps (seen on ArduCopter SITL).
            tick = math.floor(now / period + 1e-9)
            if tick == self._last_loop_tick:
                return
            self._last_loop_tick = tick
            now = tick * period
        stalled = self.sim.fault.attitude_stalled
        built: dict[int, object] = {}
        for channel in self.channels:
            for msg_id in channel.streams.due(now):
                if stalled and msg_id in STALLABLE:
                    continue
                if msg_id not in built:
                    built[msg_id] = self.telemetry.build(msg_id)
                if built[msg_id] is not None:       # e.g. RC_CHANNELS from PX4 without RC
                    self._send(channel, built[msg_id])

    def _plug_links(self) -> None:
        """The ``unplug`` fault on pty links: take the device away, bring a new one back."""
        for channel in self.channels:
            link = channel.link
            if not hasattr(link, "unplug"):
                continue                   # a UDP link: the impairment drops everything instead
            pulled = self.sim.fault.unplugged(channel.name)
            if pulled and not link.unplugged:
                link.unplug()
                self._unplugged += 1
                self.report(f"{channel.name}: unplugged")
            elif not pulled and link.unplugged:
                link.replug()
                self._unplugged -= 1
                self.report(link.describe() + " (plugged in again)")

    def _send_link_node_status(self) -> None:
        """PX4: LINK_NODE_STATUS on every link once a second (:mod:`sitl.px4.link_node_status`)."""
        if self.sim.flavour.name != "px4" or self.sim.time < self._next_link_status:
            return
        self._next_link_status = self.sim.time + LINK_STATUS_PERIOD_S
        for channel in self.channels:
            mav = channel.codec.mav
            frame = link_node_status_frame(mav.seq, self.system_id, self.component_id,
                                           int(self.sim.time * 1000.0), channel.counters.sent,
                                           channel.counters.received, channel.counters.bad_crc)
            mav.seq = (mav.seq + 1) % 256
            self._deliver(channel, frame)

    def _forward(self, source: Channel, message) -> None:
        """Route another node's HEARTBEAT to the other links, as PX4's forwarding instances
        (``mavlink start -f``, ``Mavlink::forward_message``) and ArduPilot's ``MAVLink_routing``
        do with broadcast messages: a ground station's HEARTBEAT reaches the companion."""
        data = bytes(message.get_msgbuf())
        for channel in self.channels:
            if channel is not source:
                self._deliver(channel, data)

    def _send_events(self) -> None:
        """STATUSTEXT of the autopilot's events, and ArduCopter's HEARTBEAT on a mode change."""
        self._announce_mode_change()
        gcs_only = getattr(self.sim.autopilot, "statustext_to_gcs_only", False)
        for event in self.sim.autopilot.pop_events():
            message = mavlink.MAVLink_statustext_message(event.severity, event.text.encode())
            for channel in self.channels:
                if channel.gcs_heard or not gcs_only:
                    self._send(channel, message)

    def _announce_mode_change(self) -> None:
        """``Copter::set_mode`` queues a HEARTBEAT on every link (``ArduCopter/mode.cpp``)."""
        mode = self.sim.autopilot.custom_mode
        if mode == self._reported_mode:
            return
        self._reported_mode = mode
        if self.sim.flavour.heartbeat_on_mode_change:
            heartbeat = self.telemetry.heartbeat()
            for channel in self.channels:
                self._send(channel, heartbeat)
        if getattr(self.sim.autopilot, "streams_current_mode", False):
            # PX4 v1.15 streams CURRENT_MODE (436) on every change of its navigation state,
            # with the mode asked for (the main state) as intended_custom_mode
            # (src/modules/mavlink/streams/CURRENT_MODE.hpp).
            current = mavlink_all.MAVLink_current_mode_message(
                0, int(mode), int(getattr(self.sim.autopilot, "intended_mode", mode)))
            for channel in self.channels:
                self._send(channel, current)

    def _send(self, channel: Channel, message) -> None:
        self._deliver(channel, channel.codec.encode(message))

    def _deliver(self, channel: Channel, data: bytes) -> None:
        """Write one encoded message, or lose, delay or duplicate it as the ``down`` faults say
        (the sequence number was spent: the receiver sees the gap, as on a lossy radio)."""
        if not self.sim.fault.link_events and self.impairment.idle:
            self._write(channel, data)          # the common case, at every stream message
            return
        delays = self.impairment.deliveries(self.sim.fault, channel.name, DOWN, time.monotonic())
        if not delays:
            channel.counters.dropped += 1
            return
        for delay in delays:
            if delay > 0.0:
                asyncio.get_running_loop().call_later(delay, self._write, channel, data)
            else:
                self._write(channel, data)

    def _write(self, channel: Channel, data: bytes) -> None:
        if channel.link.send(data):
            channel.counters.sent += 1
        else:
            channel.counters.send_failed += 1

    def _current_counters(self) -> ServerCounters:
        c = self.counters
        c.malformed = sum(ch.counters.bad_crc for ch in self.channels)
        c.ignored = sum(ch.counters.foreign for ch in self.channels)
        c.unsigned_rejected = sum(ch.counters.unsigned_rejected for ch in self.channels)
        c.unknown = sum(ch.unhandled for ch in self.channels)
        return c

    # ----------------------------------------------------------------- receiving
    def _on_receive(self, link: Link, data: bytes) -> None:
        channel = self._by_link[id(link)]
        messages = channel.codec.decode(data, link.whole_packets)
        if self.sim.offline:  # rebooting: nobody listens
            channel.counters.dropped += len(messages)
            return
        if messages:
            link.accept_sender()
        for message in messages:
            delays = self.impairment.deliveries(self.sim.fault, channel.name, UP, time.monotonic())
            if not delays:
                channel.counters.dropped += 1
            for delay in delays:
                if delay > 0.0:
                    asyncio.get_running_loop().call_later(delay, self._handle_late, channel, message)
                else:
                    self._handle(channel, message)
        self._send_events()

    def _handle_late(self, channel: Channel, message) -> None:
        """A message an ``up`` link fault delayed, arriving now."""
        if self.sim.offline:
            channel.counters.dropped += 1
            return
        self._handle(channel, message)
        self._send_events()

    def _handle(self, channel: Channel, message) -> None:
        """Act on one received message and answer it."""
        if message.get_type() == "HEARTBEAT" and message.type == mavlink.MAV_TYPE_GCS:
            channel.gcs_heard = True
        if message.get_type() == "HEARTBEAT":
            self._forward(channel, message)
        try:
            replies = self.handler.handle(message, channel.streams)
        except Exception:  # a bad message must never stop the vehicle
            log.exception("handling %s failed", message.get_type())
            channel.counters.dropped += 1
            return
        if replies is None:
            channel.unhandled += 1
            return
        if not replies.handled:
            channel.counters.foreign += 1
        for reply in replies.messages:
            self._send(channel, reply)
        for reply in replies.broadcast:
            for other in self.channels:
                self._send(other, reply)

    def _reboot(self) -> None:
        self.sim.reboot()

    def _setup_signing(self, key: bytes | None) -> None:
        self.signing_key = key
        for index, channel in enumerate(self.channels):
            if key is None:
                channel.codec.mav.signing.secret_key = None
                channel.codec.mav.signing.sign_outgoing = False
                channel.codec.mav.signing.allow_unsigned_callback = None
            else:
                enable_signing(channel.codec.mav, key, require_signed=True, link_id=index)


class _Timing:
    """Wall-clock pacing of the physics steps and the real-time statistics."""

    def start(self, steps: int, dt: float, wake_period: float = WAKE_PERIOD) -> None:
        self.dt = dt
        self.wall_start = time.monotonic()
        self.cpu_start = time.process_time()
        self.first_step = steps
        self.offset_steps = 0
        self.max_lag = 0.0
        self.load = 0.0
        self._window_start = self.wall_start
        self._window_work = 0.0
        self.wake_steps = max(1, int(round(wake_period / dt)))

    def _target(self) -> int:
        """Steps that should have run by now (the step at the start runs at once)."""
        elapsed = time.monotonic() - self.wall_start
        return self.first_step + self.offset_steps + int(elapsed / self.dt) + 1

    def steps_due(self, steps: int) -> int:
        behind = self._target() - steps
        self.max_lag = max(self.max_lag, (behind - 1) * self.dt)
        limit = int(MAX_LAG / self.dt)
        if behind > limit:
            self.offset_steps -= behind - limit
            behind = limit
        return max(behind, 0)

    def next_wake(self, steps: int) -> float:
        """Wall time at which the next batch of :attr:`wake_steps` steps is due."""
        index = steps - self.first_step - self.offset_steps + self.wake_steps - 1
        return self.wall_start + index * self.dt

    def add_work(self, seconds: float) -> None:
        self._window_work += seconds
        now = time.monotonic()
        if now - self._window_start >= 1.0:
            self.load = self._window_work / (now - self._window_start)
            self._window_start, self._window_work = now, 0.0

    def as_dict(self, steps: int) -> dict:
        wall = max(time.monotonic() - self.wall_start, 1e-9)
        sim = (steps - self.first_step) * self.dt
        return {
            "sim_time_s": sim,
            "wall_time_s": wall,
            "real_time_factor": sim / wall,
            "late_s": -self.offset_steps * self.dt,  # simulated time skipped to stay real time
            "max_lag_s": self.max_lag,
            "cpu_fraction": (time.process_time() - self.cpu_start) / wall,
            "loop_load": self.load,
        }

    def line(self, steps: int) -> str:
        d = self.as_dict(steps)
        return (f"speed: real-time factor {d['real_time_factor']:.3f}, loop load "
                f"{100 * d['loop_load']:.0f}%, CPU {100 * d['cpu_fraction']:.0f}%, "
                f"max lag {1000 * d['max_lag_s']:.1f} ms, skipped {d['late_s']:.3f} s")

"""``ni-mav bench timing --profile``: the CPU cost of each stage of one sample, datagram to datagram.

Every stage runs the service's own objects on a real ATTITUDE datagram (packed by pymavlink), in
the order the service runs them for a sample while ACTIVE:

==========  ========================================================================================
decode      ``MavCodec.decode`` of the datagram (pymavlink ``parse_buffer``, CRC, counters)
vehicle     ``VehicleView.on_message`` (range checks, reboot check, the latest sample)
safety      ``faults`` + ``FaultMonitor.update`` (stale attitude, tilt, heartbeat, reboot)
reference   ``ScriptReference.value`` (the reference at this instant)
law         the prefiltered NI law (``PrefilteredController.update`` with the sample spacing)
thrust      the thrust source (hover, tilt-compensated)
encode      ``OutputEncoder.command`` (the message) and ``MavCodec.encode`` (pymavlink ``pack``)
send        ``socket.sendto`` on loopback to a bound UDP socket
record      ``Records.record_row`` and two ``record_packet`` (in and out), buffered
==========  ========================================================================================

Each stage is timed over ``repeats`` samples with :func:`time.perf_counter_ns` and reported as
median and 99th percentile [µs], twice (:func:`profile_paths`):

* **back to back**: one sample straight after the other, the interpreter and the CPU's caches and
  branch predictors hot: the cost of the Python itself;
* **paced**: one sample per loop period with the process asleep in between, as the service runs:
  after each sleep the caches hold other work and the same code costs 1.8 to 2.9 times as much
  (the runs in docs/bench.md, section 2).

Asyncio's own cost (the wake-up on the datagram, the tick task) is not in these stages;
``ni-mav bench timing`` measures it with the rest end to end (latency, CPU share of the real
service process).
"""

from __future__ import annotations

import math
import socket
import tempfile
import time
from pathlib import Path

import numpy as np

STAGES = ("decode", "vehicle", "safety", "reference", "law", "thrust", "encode", "send", "record")


def attitude_datagram(mav, boot_ms: int, roll: float, pitch: float, yaw: float) -> bytes:
    """A packed ATTITUDE from the autopilot (system 1, component 1)."""
    message = mav.attitude_encode(boot_ms, roll, pitch, yaw, 0.0, 0.0, 0.0)
    return message.pack(mav)


def profile_paths(config, repeats: int = 5000, paced_repeats: int = 1000) -> dict:
    """Both profiles of the module docstring: ``{"back_to_back": ..., "paced": ...}``, the paced one
    over ``paced_repeats`` samples at the config's loop rate."""
    return {"back_to_back": profile_path(config, repeats),
            "paced": profile_path(config, paced_repeats, pace_s=config.loop.period)}


def profile_path(config, repeats: int = 5000, pace_s: float = 0.0) -> dict:
    """Time every stage (module docstring) over ``repeats`` samples, sleeping ``pace_s`` [s]
    between samples; returns the JSON dict."""
    from pymavlink.dialects.v20 import common

    from ni_mav.control.prefilter import build_attitude_controller
    from ni_mav.link.codec import MavCodec
    from ni_mav.link.counters import LinkCounters
    from ni_mav.records import LoopRow, Records
    from ni_mav.service.outputs import OutputEncoder
    from ni_mav.service.reference import make_reference
    from ni_mav.service.safety import FaultMonitor, SafetyInputs, faults
    from ni_mav.service.thrust import make_thrust
    from ni_mav.service.vehicle import VehicleView

    autopilot = common.MAVLink(None, srcSystem=1, srcComponent=1)
    counters = LinkCounters()
    codec = MavCodec(1, 191, counters)
    vehicle = VehicleView(counters)
    monitor = FaultMonitor()
    controller = build_attitude_controller(config.controller, config.loop.rate_hz,
                                           prefilter=config.reference.prefilter)
    reference = make_reference(config.reference)
    thrust = make_thrust(config)
    encoder = OutputEncoder("actuator", config.airframe, config.output, codec.mav, 1, 1,
                            clock=time.monotonic)
    period_ms = 1000.0 / config.loop.rate_hz
    receiver = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    receiver.bind(("127.0.0.1", 0))
    sender = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sender.setblocking(False)
    times = {stage: np.empty(repeats) for stage in STAGES}
    with tempfile.TemporaryDirectory(prefix="ni-mav-profile-") as tmp:
        records = Records.open(Path(tmp), True, True)
        now = time.monotonic()
        reference.engage((0.0, 0.0, 0.0), now)
        for k in range(repeats):
            datagram = attitude_datagram(autopilot, int(k * period_ms) + 1000,
                                         0.05 * math.sin(k / 50.0), 0.02, 0.3)
            stamp = _stamps()
            messages = codec.decode(datagram, whole_packets=True)
            stamp("decode")
            now = time.monotonic()
            for message in messages:
                vehicle.on_message(message, now)
            stamp("vehicle")
            sample = vehicle.attitude
            inputs = SafetyInputs(now=now, attitude=sample.euler, attitude_arrival=sample.arrival,
                                  heartbeat_arrival=now, reboot_seen=False,
                                  position_arrival=None, need_position=False)
            monitor.update(now, faults(inputs, config.safety))
            stamp("safety")
            ref = reference.value(now, sample.euler)
            stamp("reference")
            torque = controller.update(sample.euler, ref, dt=period_ms / 1000.0)
            stamp("law")
            collective = thrust.value(sample.euler, None)
            stamp("thrust")
            out = codec.encode(encoder.command(torque, collective, ref, yaw=sample.euler[2]))
            stamp("encode")
            sender.sendto(out, receiver.getsockname())
            stamp("send")
            records.record_row(LoopRow(t=now, state="ACTIVE", attitude=sample.euler,
                                       reference=tuple(ref), torque=tuple(torque),
                                       filter_state=tuple(controller.filter_state),
                                       thrust=collective, period=period_ms / 1000.0, latency=0.0,
                                       overrun=False, boot_ms=float(sample.boot_ms)))
            records.record_packet(datagram)
            records.record_packet(out)
            stamp("record")
            for stage, elapsed in stamp.elapsed().items():
                times[stage][k] = elapsed
            if k % 256 == 0:
                records.flush_due(now, interval=0.0)
                _drain(receiver)
            if pace_s > 0.0:
                time.sleep(pace_s)
        records.close()
    receiver.close()
    sender.close()
    per_stage = {stage: {"p50_us": float(np.percentile(t, 50)) / 1e3,
                         "p99_us": float(np.percentile(t, 99)) / 1e3} for stage, t in times.items()}
    total = sum(times.values())
    return {"repeats": repeats, "pace_s": pace_s, "stages": per_stage,
            "total": {"p50_us": float(np.percentile(total, 50)) / 1e3,
                      "p99_us": float(np.percentile(total, 99)) / 1e3},
            "law_scalar_path": bool(getattr(controller, "scalar_path", False))}


def profile_table(profiles: dict) -> str:
    """:func:`profile_paths` as a Markdown table (µs per sample, back to back and paced)."""
    hot, paced = profiles["back_to_back"], profiles["paced"]
    rate = 1.0 / paced["pace_s"]
    lines = [f"| stage | back to back p50 [µs] | p99 [µs] | paced at {rate:g} Hz p50 [µs] | p99 [µs] |",
             "|---|---:|---:|---:|---:|"]
    for stage in hot["stages"]:
        a, b = hot["stages"][stage], paced["stages"][stage]
        lines.append(f"| {stage} | {a['p50_us']:.1f} | {a['p99_us']:.1f} | {b['p50_us']:.1f} | "
                     f"{b['p99_us']:.1f} |")
    a, b = hot["total"], paced["total"]
    lines.append(f"| **total** | **{a['p50_us']:.1f}** | **{a['p99_us']:.1f}** | "
                 f"**{b['p50_us']:.1f}** | **{b['p99_us']:.1f}** |")
    return "\n".join(lines)


class _stamps:
    """Successive ``perf_counter_ns`` marks: ``stamp(name)`` closes the stage ``name``."""

    def __init__(self) -> None:
        self._last = time.perf_counter_ns()
        self._elapsed: dict = {}

    def __call__(self, stage: str) -> None:
        now = time.perf_counter_ns()
        self._elapsed[stage] = now - self._last
        self._last = now

    def elapsed(self) -> dict:
        return self._elapsed


def _drain(receiver: socket.socket) -> None:
    receiver.setblocking(False)
    try:
        while True:
            receiver.recv(4096)
    except BlockingIOError:
        pass

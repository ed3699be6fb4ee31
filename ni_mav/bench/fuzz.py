"""``ni-mav bench fuzz``: hostile traffic on the real link, between the SITL and the service.

A UDP man-in-the-middle (:class:`LinkFuzzer`) sits between ``ni-mav-sitl`` and ``ni-mav run``
(separate processes, loopback, free ports). It relays both directions untouched and, at
``rate`` datagrams a second, also sends the service hostile ones built from the real traffic it
relays (:data:`KINDS`):

==============  ===============================================================================
``bitflip``     a real datagram with 1-8 random bits flipped
``truncate``    a real datagram cut short
``duplicate``   a real datagram again (valid: the service must not take it as a new sample)
``reorder``     an earlier real ATTITUDE, late (time going backwards by a few ms)
``mavlink1``    a real ATTITUDE re-framed as MAVLink 1 (valid CRC)
``absurd``      a valid-CRC ATTITUDE from the autopilot's ids with NaN, inf, huge angles, pitch
                beyond 90 deg, or ``time_boot_ms`` at 0 or 2^32 - 1
``target``      valid-CRC commands and set-points addressed to other systems and components
``signflag``    a real datagram with the MAVLink 2 "signed" flag set and 13 garbage bytes added
``random``      random bytes, 1-300 of them
``foreign``     a valid ATTITUDE from another system id, and from a third UDP port
``replay``      a real ATTITUDE from 0.1-0.25 s earlier, replayed as it was (with ``--signed``, a
                correctly signed packet whose timestamp the link has already passed)
==============  ===============================================================================

With ``signed`` the SITL and the service share a MAVLink 2 signing key and the service requires
signed traffic (``[link] require_signed``): every injected packet is then an attacker's without
the key, and the replays are the one kind that carries a valid signature.

It decodes every command the service sends and counts the non-finite or out-of-range ones
(:func:`command_problems`: must be 0). The benchmark flies the default config's step script
during the attack and reports what was sent by kind, the service's own counters (its exit
report), whether it kept running (crashes must be 0), and its tracking error from its CSV.

What a valid-CRC packet can do on an unsigned link is not the fuzzer's finding: anything the
autopilot may say, an attacker may say too (MAVLink 2 signing is the answer: ``ni-mav signing``).
The ``absurd`` packets are the ones a range check must catch.
"""

from __future__ import annotations

import math
import os
import random
import re
import select
import socket
import struct
import subprocess
import sys
import tempfile
import threading
import time
from collections import Counter, deque
from pathlib import Path

import numpy as np
from pymavlink.dialects.v20 import common as mavlink
from pymavlink.generator.mavcrc import x25crc

KINDS = ("bitflip", "truncate", "duplicate", "reorder", "mavlink1", "absurd", "target",
         "signflag", "random", "foreign", "replay")
#: The service's ACTIVE line (its transitions are printed by ``ni-mav run``).
_ACTIVE = re.compile(r"-> ACTIVE")
ATTITUDE_CRC_EXTRA = mavlink.MAVLink_attitude_message.crc_extra
#: ATTITUDE's whole payload [bytes]: time_boot_ms and six floats.
ATTITUDE_PAYLOAD_LENGTH = 28


def command_problems(message) -> list[str]:
    """What is wrong with a command the service sent: non-finite or out-of-range fields."""
    problems = []
    kind = message.get_type()
    if kind == "SET_ACTUATOR_CONTROL_TARGET":
        controls = list(message.controls)
        if not all(math.isfinite(c) for c in controls):
            problems.append("non-finite control")
        elif any(abs(c) > 1.0 for c in controls[:3]) or not 0.0 <= controls[3] <= 1.0:
            problems.append("control out of range")
    elif kind == "SET_ATTITUDE_TARGET":
        values = [*message.q, message.body_roll_rate, message.body_pitch_rate,
                  message.body_yaw_rate, message.thrust]
        if not all(math.isfinite(v) for v in values):
            problems.append("non-finite set-point")
        elif abs(sum(q * q for q in message.q) - 1.0) > 1e-3 or not 0.0 <= message.thrust <= 1.0:
            problems.append("set-point out of range")
    return problems


def attitude_mavlink1(frame: bytes, system: int, component: int, seq: int) -> bytes:
    """A MAVLink 2 ATTITUDE frame re-framed as MAVLink 1, with its CRC (MAVLink's serialisation:
    the whole 28-byte payload, where MAVLink 2 drops trailing zeros). The payload bytes are moved
    as they are, never decoded."""
    payload = frame[10:10 + frame[1]]
    payload = payload + bytes(ATTITUDE_PAYLOAD_LENGTH - len(payload))
    header = struct.pack("<BBBBBB", 0xFE, len(payload), seq & 0xFF, system, component,
                         mavlink.MAVLINK_MSG_ID_ATTITUDE)
    crc = x25crc(header[1:] + payload)
    crc.accumulate(bytes([ATTITUDE_CRC_EXTRA]))
    return header + payload + struct.pack("<H", crc.crc)


class HostileTraffic:
    """Builds the hostile datagrams of :data:`KINDS` from the real traffic seen so far."""

    def __init__(self, seed: int) -> None:
        self.rng = random.Random(seed)
        self.autopilot = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
        self.stranger = mavlink.MAVLink(None, srcSystem=42, srcComponent=1)
        self.recent: deque[bytes] = deque(maxlen=64)
        self.attitudes: deque = deque(maxlen=64)

    def seen(self, datagram: bytes) -> None:
        """A real datagram from the SITL (kept to mutate)."""
        self.recent.append(datagram)
        if len(datagram) > 10 and datagram[0] == 0xFD and datagram[7:10] == b"\x1e\x00\x00":
            self.attitudes.append(datagram)

    def make(self, kind: str) -> bytes | None:
        """One datagram of ``kind`` (None until there is real traffic to build it from)."""
        if kind in ("bitflip", "truncate", "duplicate", "signflag") and not self.recent:
            return None
        if kind in ("reorder", "mavlink1") and not self.attitudes:
            return None
        if kind == "replay" and len(self.attitudes) < self.attitudes.maxlen:
            return None
        return getattr(self, "_" + kind)()

    def _bitflip(self) -> bytes:
        data = bytearray(self.rng.choice(self.recent))
        for _ in range(self.rng.randint(1, 8)):
            data[self.rng.randrange(len(data))] ^= 1 << self.rng.randrange(8)
        return bytes(data)

    def _truncate(self) -> bytes:
        data = self.rng.choice(self.recent)
        return data[:self.rng.randrange(1, len(data))]

    def _duplicate(self) -> bytes:
        return self.recent[-1]

    def _reorder(self) -> bytes:
        return self.attitudes[max(0, len(self.attitudes) - 1 - self.rng.randint(2, 10))]

    def _mavlink1(self) -> bytes:
        return attitude_mavlink1(self.rng.choice(self.attitudes), 1, 1, self.rng.randrange(256))

    def _absurd(self) -> bytes:
        bad = self.rng.choice([math.nan, math.inf, -math.inf, 1e30, 4.0, -4.0])
        roll, pitch, yaw = self.rng.uniform(-0.1, 0.1), self.rng.uniform(-0.1, 0.1), 0.0
        which = self.rng.randrange(4)
        if which == 0:
            roll = bad
        elif which == 1:
            pitch = bad if self.rng.random() < 0.5 else math.radians(self.rng.uniform(91, 180))
        elif which == 2:
            yaw = bad
        boot = self.rng.choice([0, 2**32 - 1, self.rng.randrange(2**32)]) if which == 3 else 0
        return self.autopilot.attitude_encode(boot, roll, pitch, yaw, 0.0, 0.0, 0.0).pack(self.autopilot)

    def _target(self) -> bytes:
        target = self.rng.choice([(2, 1), (1, 2), (255, 190), (0, 0)])
        if self.rng.random() < 0.5:
            message = self.autopilot.command_long_encode(*target, mavlink.MAV_CMD_DO_SET_MODE, 0,
                                                         1, 4, 0, 0, 0, 0, 0)
        else:
            message = self.autopilot.set_actuator_control_target_encode(0, 0, *target, [1.0] * 8)
        return message.pack(self.autopilot)

    def _signflag(self) -> bytes:
        data = bytearray(self.rng.choice(self.recent))
        if data and data[0] == 0xFD and len(data) > 2:
            data[2] |= 0x01
        return bytes(data) + bytes(self.rng.randrange(256) for _ in range(13))

    def _random(self) -> bytes:
        return bytes(self.rng.randrange(256) for _ in range(self.rng.randint(1, 300)))

    def _replay(self) -> bytes:
        # 64 kept at up to 250 Hz: 25 to 64 samples back is 0.1-0.25 s old.
        return self.attitudes[self.rng.randint(0, len(self.attitudes) - 25)]

    def _foreign(self) -> bytes:
        return self.stranger.attitude_encode(0, 1.0, 1.0, 1.0, 0.0, 0.0, 0.0).pack(self.stranger)


class LinkFuzzer:
    """The man-in-the-middle: relays SITL <-> service and injects :class:`HostileTraffic`.

    Parameters
    ----------
    sitl_port : int
        The port the SITL's companion link sends to (this relay binds it).
    service_port : int
        The port the service listens on (``udpin:127.0.0.1:PORT``).
    rate : float
        Hostile datagrams a second [1/s].
    seed : int
    """

    def __init__(self, sitl_port: int, service_port: int, rate: float, seed: int) -> None:
        self.service = ("127.0.0.1", service_port)
        self.vehicle_side = _udp(("127.0.0.1", sitl_port))
        self.service_side = _udp(("127.0.0.1", 0))
        self.stranger = _udp(("127.0.0.1", 0))
        self.sitl_address = None
        self.traffic = HostileTraffic(seed)
        self.rate = float(rate)
        self.sent = Counter()
        self.relayed = Counter()
        self.commands = 0
        self.problems = Counter()
        #: Hostile datagrams this relay failed to build or send (it keeps relaying regardless).
        self.errors = Counter()
        self.attacking = threading.Event()
        self._stop = threading.Event()
        self._decoder = mavlink.MAVLink(None)
        self._decoder.robust_parsing = True
        self._thread = threading.Thread(target=self._run, daemon=True)

    def start(self) -> None:
        self._thread.start()

    def stop(self) -> None:
        self._stop.set()
        self._thread.join(5.0)
        for sock in (self.vehicle_side, self.service_side, self.stranger):
            sock.close()

    def _run(self) -> None:
        next_injection = time.monotonic()
        sockets = [self.vehicle_side, self.service_side]
        while not self._stop.is_set():
            timeout = max(0.0, next_injection - time.monotonic()) if self.attacking.is_set() else 0.05
            readable, _, _ = select.select(sockets, [], [], min(timeout, 0.05))
            for sock in readable:
                self._relay(sock)
            if self.attacking.is_set() and time.monotonic() >= next_injection:
                self._inject()
                next_injection += 1.0 / self.rate
                if time.monotonic() - next_injection > 0.1:     # fell behind: no burst
                    next_injection = time.monotonic()

    def _relay(self, sock: socket.socket) -> None:
        try:
            data, address = sock.recvfrom(65536)
        except OSError:
            return
        if sock is self.vehicle_side:
            self.sitl_address = address
            self.traffic.seen(data)
            self.service_side.sendto(data, self.service)
            self.relayed["to service"] += 1
        elif self.sitl_address is not None:
            self._check_commands(data)
            self.vehicle_side.sendto(data, self.sitl_address)
            self.relayed["to vehicle"] += 1

    def _check_commands(self, data: bytes) -> None:
        for message in self._decoder.parse_buffer(data) or []:
            if message.get_type() in ("SET_ACTUATOR_CONTROL_TARGET", "SET_ATTITUDE_TARGET"):
                self.commands += 1
                for problem in command_problems(message):
                    self.problems[problem] += 1

    def _inject(self) -> None:
        kind = self.traffic.rng.choice(KINDS)
        try:
            datagram = self.traffic.make(kind)
        except Exception as exc:  # noqa: BLE001 - the relay must keep the vehicle's link up
            self.errors[f"{kind}: {type(exc).__name__}"] += 1
            return
        if datagram is None:
            return
        sock = self.stranger if kind == "foreign" and self.traffic.rng.random() < 0.5 else self.service_side
        try:
            sock.sendto(datagram, self.service)
        except OSError:
            return
        self.sent[kind] += 1


def _udp(address) -> socket.socket:
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 20)
    sock.bind(address)
    return sock


def signed_config(config: Path, key: bytes, key_file: Path) -> Path:
    """``config`` rewritten to sign with ``key`` (written to ``key_file``) and to require signed
    traffic."""
    key_file.write_bytes(key)
    text = config.read_text()
    text, keys = re.subn(r'(?m)^(\s*signing_key_file\s*=\s*)"[^"]*"', rf'\g<1>"{key_file}"', text, count=1)
    text, required = re.subn(r"(?m)^(\s*require_signed\s*=\s*)(true|false)", r"\1true", text, count=1)
    if not (keys and required):
        raise ValueError(f"{config}: no [link] signing_key_file / require_signed to set")
    config.write_text(text)
    return config


def run_fuzz(config_path: Path, datagrams: int, rate: float, seed: int, workdir: Path,
             progress=None, signed: bool = False) -> dict:
    """Fly the service against the SITL through :class:`LinkFuzzer` until ``datagrams`` hostile
    datagrams were sent; returns the results (module docstring)."""
    from ni_mav.bench.timing import _Lines, rate_config, stop_process
    from sitl.testing import free_udp_port, running_sitl

    config = rate_config(config_path, 250.0, workdir / "ni-mav-fuzz.toml")
    key = random.Random(seed).randbytes(32) if signed else None
    if signed:
        signed_config(config, key, workdir / "signing.key")
    log_dir = workdir / "logs"
    with running_sitl(truth_log=False, signing_key=key) as vehicle:
        service_port = free_udp_port()
        fuzzer = LinkFuzzer(vehicle.companion_port, service_port, rate, seed)
        fuzzer.start()
        seconds = datagrams / rate
        command = [sys.executable, "-m", "ni_mav", "run", str(config), "--connect",
                   f"udpin:127.0.0.1:{service_port}", "--log-dir", str(log_dir),
                   "--duration", f"{seconds + 90:g}"]
        service = subprocess.Popen(command, stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                                   text=True, bufsize=1, env={**os.environ, "PYTHONUNBUFFERED": "1"})
        output = _Lines(service)
        try:
            active = output.wait_for(_ACTIVE, 60.0, service)
            started = time.monotonic()
            fuzzer.attacking.set()
            while sum(fuzzer.sent.values()) < datagrams and service.poll() is None \
                    and time.monotonic() - started < 10 * seconds + 30:
                time.sleep(0.1)
                if progress is not None:
                    progress(sum(fuzzer.sent.values()))
            attack_s = time.monotonic() - started
            fuzzer.attacking.clear()
            alive = service.poll() is None
            time.sleep(0.5)
        finally:
            stop_process(service, timeout=20.0)
            output.thread.join(5.0)
            fuzzer.stop()
    csv_path = next(iter(sorted(log_dir.glob("*.csv"))), None)
    return {"signed": signed, "datagrams": int(sum(fuzzer.sent.values())), "by_kind": dict(fuzzer.sent),
            "attack_s": attack_s, "rate_per_s": sum(fuzzer.sent.values()) / max(attack_s, 1e-9),
            "reached_active": active, "alive_after_attack": alive,
            "exit_code": service.returncode, "crashes": int(not alive or service.returncode != 0),
            "relayed": dict(fuzzer.relayed), "commands_seen": fuzzer.commands,
            "fuzzer_errors": dict(fuzzer.errors),
            "bad_commands": dict(fuzzer.problems),
            "service_counters": _counters(output.lines), "transitions": output.transitions(),
            "tracking": tracking_error(csv_path) if csv_path else None,
            "output_tail": output.lines[-14:]}


def _counters(lines: list[str]) -> dict:
    """The ``link:`` and ``loop:`` lines of the service's exit report as dicts."""
    found = {}
    for line in lines:
        for head in ("link", "loop"):
            if line.startswith(head + ": "):
                found[head] = {k: int(v) for k, v in re.findall(r"(\w+)=(\d+)", line)}
    return found


def tracking_error(csv_path: Path) -> dict:
    """Roll and pitch error against the reference while ACTIVE [deg]: RMS and max."""
    from ni_mav.records import read_loop_csv

    columns = read_loop_csv(csv_path)
    active = np.array([s == "ACTIVE" for s in columns["state"]])
    if not active.any():
        return {"active_rows": 0}
    errors = np.column_stack([np.asarray(columns[a])[active] - np.asarray(columns["ref_" + a])[active]
                              for a in ("roll", "pitch")])
    errors = np.degrees(errors[np.all(np.isfinite(errors), axis=1)])
    return {"active_rows": int(active.sum()), "rms_deg": float(np.sqrt(np.mean(errors ** 2))),
            "max_deg": float(np.max(np.abs(errors)))}


def fuzz_table(result: dict) -> str:
    """The results as Markdown."""
    counters = result["service_counters"]
    link, loop = counters.get("link", {}), counters.get("loop", {})
    tracking = result.get("tracking") or {}
    rows = [
        ("hostile datagrams sent", f"{result['datagrams']} in {result['attack_s']:.1f} s "
                                   f"({result['rate_per_s']:.0f}/s)"),
        ("by kind", ", ".join(f"{k} {v}" for k, v in sorted(result["by_kind"].items()))),
        ("relayed", ", ".join(f"{k} {v}" for k, v in result["relayed"].items())),
        ("service alive after the attack / exit code",
         f"{'yes' if result['alive_after_attack'] else 'NO'} / {result['exit_code']}"),
        ("crashes", str(result["crashes"])),
        ("commands checked on the wire", str(result["commands_seen"])),
        ("non-finite or out-of-range commands",
         str(sum(result["bad_commands"].values())) + (f" {result['bad_commands']}" if result["bad_commands"] else "")),
        ("service link counters", " ".join(f"{k}={v}" for k, v in link.items())),
        ("service loop counters", " ".join(f"{k}={v}" for k, v in loop.items() if v)),
        ("tracking error while ACTIVE (roll, pitch)",
         f"RMS {tracking.get('rms_deg', math.nan):.2f} deg, max {tracking.get('max_deg', math.nan):.2f} deg"),
        ("transitions", "; ".join(t.split(" ", 1)[1] for t in result["transitions"]) or "-"),
    ]
    lines = ["| | |", "|---|---|"] + [f"| {a} | {b} |" for a, b in rows]
    return "\n".join(lines)


def main(config_path: str, datagrams: int, rate: float, seed: int, json_path,
         signed: bool = False) -> int:
    """``ni-mav bench fuzz``: run, print the table, write JSON; exit 1 on a crash or a bad command."""
    from ni_mav.bench.table import ProgressBar, write_json

    bar = ProgressBar(datagrams, "bench fuzz")
    last = [0]

    def progress(sent: int) -> None:
        bar.advance(max(0, min(sent, datagrams) - last[0]), note=f"{sent} datagrams")
        last[0] = min(sent, datagrams)

    with tempfile.TemporaryDirectory(prefix="ni-mav-bench-fuzz-") as tmp:
        result = run_fuzz(Path(config_path), datagrams, rate, seed, Path(tmp), progress, signed)
    bar.close()
    link = "signed link, signed traffic required" if signed else "unsigned link"
    print(f"# ni-mav bench fuzz ({datagrams} hostile datagrams at {rate:g}/s, seed {seed}, {link})\n")
    print(fuzz_table(result))
    if not result["reached_active"]:
        print("\nthe service never reached ACTIVE; its output:\n  " + "\n  ".join(result["output_tail"]))
    if json_path:
        print(f"json: {write_json(json_path, result)}", file=sys.stderr)
    bad = sum(result["bad_commands"].values())
    return 0 if result["reached_active"] and result["crashes"] == 0 and bad == 0 else 1


__all__ = ["HostileTraffic", "KINDS", "LinkFuzzer", "attitude_mavlink1", "command_problems",
           "fuzz_table", "main", "run_fuzz", "tracking_error"]

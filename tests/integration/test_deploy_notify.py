"""sd_notify from `ni-mav run` to a real AF_UNIX datagram socket, the way systemd's
``Type=notify`` + ``WatchdogSec=`` sees it (configs/systemd/ni-mav.service).

The test binds the socket systemd would, runs the service as a subprocess with ``NOTIFY_SOCKET``
and ``WATCHDOG_USEC`` set against the SITL, starves its attitude with the SITL's
``attitude_stall`` fault (ATTITUDE stops; HEARTBEAT and everything else keep flowing, so the
service itself stays busy), and checks READY=1 after CONFIGURING, STATUS= lines with the state
and counters, WATCHDOG=1 only while the attitude is fresh, and STOPPING=1 on SIGTERM.
"""

from __future__ import annotations

import os
import re
import secrets
import signal
import socket
import struct
import subprocess
import sys
import threading
import time
from dataclasses import dataclass
from pathlib import Path

import pytest

from ni_mav.config import default_config_path
from ni_mav.records import read_loop_csv
from ni_mav.service.configure import RATE_MEASURE_S
from ni_mav.service.safety import Fault
from ni_mav.service.states import State
from sitl.testing import free_udp_port, running_sitl

pytestmark = pytest.mark.integration

#: What systemd exports for WatchdogSec=1s: the service must ping at least every second.
WATCHDOG_USEC = 1_000_000
WATCHDOG_S = WATCHDOG_USEC / 1e6
#: The SITL's ATTITUDE stall [s of simulated time from its start]: late enough for the service
#: to be ACTIVE (connect, configure ~1 s, stream 1 s, OFFBOARD), long enough to outlast WatchdogSec.
STALL_AT_S, STALL_S = 8.0, 2.0
START_TIMEOUT_S = 40.0
#: A periodic STATUS line: state, mode, ATTITUDE rate and the link and loop counters.
STATUS_LINE = re.compile(r"^(?P<state>[A-Z]+) \(.*\); ATTITUDE (?P<rate>\d+|\?) Hz; "
                         r"rx=(?P<rx>\d+) tx=(?P<tx>\d+) .*overruns=\d+ failsafes=(?P<failsafes>\d+); "
                         r"tasks=(?P<tasks>\d+)$")


@dataclass(frozen=True)
class Note:
    """One sd_notify datagram: when it arrived (test monotonic clock), its text, its sender."""

    at: float
    text: str
    pid: int | None

    @property
    def fields(self) -> dict[str, str]:
        return dict(line.split("=", 1) for line in self.text.splitlines() if "=" in line)


class NotifyListener:
    """Plays systemd: binds the notify socket and records every datagram with the sender's PID
    (SO_PASSCRED, which is how systemd enforces NotifyAccess=main)."""

    def __init__(self, address: str | bytes) -> None:
        self.sock = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
        self.sock.setsockopt(socket.SOL_SOCKET, socket.SO_PASSCRED, 1)
        self.sock.bind(address)
        self.sock.settimeout(0.05)
        self.notes: list[Note] = []
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._read, daemon=True)
        self._thread.start()

    def _read(self) -> None:
        credentials_size = socket.CMSG_SPACE(struct.calcsize("3i"))
        while not self._stop.is_set():
            try:
                data, ancillary, _flags, _addr = self.sock.recvmsg(4096, credentials_size)
            except TimeoutError:
                continue
            pid = None
            for level, kind, payload in ancillary:
                if level == socket.SOL_SOCKET and kind == socket.SCM_CREDENTIALS:
                    pid = struct.unpack("3i", payload[:12])[0]
            self.notes.append(Note(time.monotonic(), data.decode(), pid))

    def wait_for(self, condition, timeout: float, after: float = -1.0) -> Note:
        """The first note (arrived after ``after``) with ``condition(note)``; fails on timeout."""
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            for note in list(self.notes):
                if note.at > after and condition(note):
                    return note
            time.sleep(0.02)
        raise AssertionError(f"no such sd_notify message within {timeout} s; got "
                             + repr([n.text for n in self.notes]))

    def close(self) -> list[Note]:
        time.sleep(0.2)
        self._stop.set()
        self._thread.join(2.0)
        self.sock.close()
        return list(self.notes)


def start_service(connect: str, notify_socket: str, log_dir: Path | None = None) -> subprocess.Popen:
    """`ni-mav run` with the default config, as systemd would start it (NOTIFY_SOCKET, WATCHDOG_USEC)."""
    command = [sys.executable, "-m", "ni_mav", "run", str(default_config_path()), "--connect", connect]
    if log_dir is not None:
        command += ["--log-dir", str(log_dir)]
    env = dict(os.environ, PYTHONUNBUFFERED="1", NOTIFY_SOCKET=notify_socket,
               WATCHDOG_USEC=str(WATCHDOG_USEC))
    return subprocess.Popen(command, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env)


def stop_service(process: subprocess.Popen) -> tuple[float, str, str]:
    """SIGTERM; returns (when it was sent, stdout, stderr)."""
    sent_at = time.monotonic()
    process.send_signal(signal.SIGTERM)
    stdout, stderr = process.communicate(timeout=30)
    return sent_at, stdout, stderr


def is_ready(note: Note) -> bool:
    return note.fields.get("READY") == "1"


def is_ping(note: Note) -> bool:
    return note.fields.get("WATCHDOG") == "1"


def status(note: Note) -> str:
    return note.fields.get("STATUS", "")


def periodic(note: Note):
    return STATUS_LINE.match(status(note)) if "READY" not in note.fields else None


def gaps(times: list[float]) -> list[float]:
    return [b - a for a, b in zip(times, times[1:])]


# ============================================================================ the full sequence
@pytest.fixture(scope="module")
def stalled_run(tmp_path_factory):
    """One service run through an ATTITUDE stall, stopped with SIGTERM; its notes and records."""
    tmp = tmp_path_factory.mktemp("notify")
    listener = NotifyListener(str(tmp / "notify.sock"))
    port = free_udp_port()
    # The service first: it waits in CONNECTING, so the stall time (SITL clock) lands while ACTIVE.
    service = start_service(f"udpin:127.0.0.1:{port}", str(tmp / "notify.sock"), tmp / "logs")
    try:
        with running_sitl(faults=[f"attitude_stall@{STALL_AT_S:g}+{STALL_S:g}"],
                          extra_args=["--link", f"service=udpout:127.0.0.1:{port}"]):
            listener.wait_for(is_ready, START_TIMEOUT_S)
            failsafe = listener.wait_for(lambda n: status(n).startswith("FAILSAFE:"),
                                         STALL_AT_S + START_TIMEOUT_S)
            listener.wait_for(is_ping, STALL_S + 10.0, after=failsafe.at)      # pings are back
            listener.wait_for(periodic, 10.0, after=failsafe.at)               # counters after it
            time.sleep(1.5)                                                    # a few more pings
            sigterm_at, stdout, stderr = stop_service(service)
    finally:
        if service.poll() is None:
            service.kill()
            service.communicate(timeout=5)
    notes = listener.close()
    return dict(notes=notes, failsafe=failsafe, sigterm_at=sigterm_at, stdout=stdout,
                stderr=stderr, code=service.returncode, pid=service.pid,
                csv=read_loop_csv(next((tmp / "logs").glob("*.csv"))))


def test_sigterm_stops_with_stopping_and_exit_0(stalled_run):
    notes, sigterm_at = stalled_run["notes"], stalled_run["sigterm_at"]
    assert stalled_run["code"] == 0, stalled_run["stderr"]
    assert "stopped: SIGTERM" in stalled_run["stdout"]
    stopping = [i for i, n in enumerate(notes) if n.fields.get("STOPPING") == "1"]
    assert len(stopping) == 1 and notes[stopping[0]].at >= sigterm_at
    assert status(notes[-1]).startswith("STOPPED: SIGTERM") and stopping[0] < len(notes) - 1


def test_every_note_comes_from_the_main_process(stalled_run):
    # The unit has NotifyAccess=main: systemd drops notifications from any other PID.
    assert {note.pid for note in stalled_run["notes"]} == {stalled_run["pid"]}


def test_ready_only_once_configuring_succeeded(stalled_run):
    notes = stalled_run["notes"]
    ready = [i for i, n in enumerate(notes) if is_ready(n)]
    assert len(ready) == 1, "READY=1 once, even after a failsafe"
    configuring = next(i for i, n in enumerate(notes) if status(n).startswith("CONFIGURING: HEARTBEAT"))
    assert configuring < ready[0], "READY=1 only after the autopilot connected"
    # CONFIGURING requests ATTITUDE and measures its rate for RATE_MEASURE_S before READY.
    assert notes[ready[0]].at - notes[configuring].at >= 0.9 * RATE_MEASURE_S
    assert status(notes[ready[0]]).startswith(f"{State.STANDBY.value} ")
    assert re.search(r"ATTITUDE [1-9]\d* Hz", status(notes[ready[0]]))
    assert not any(is_ping(n) for n in notes[:ready[0]]), "no watchdog before start-up completed"
    # The stall starved ATTITUDE only: the HEARTBEAT kept flowing, nothing was reconfigured.
    assert sum(status(n).startswith("CONFIGURING") for n in notes) == 1


def test_status_lines_carry_state_and_counters(stalled_run):
    notes, failsafe = stalled_run["notes"], stalled_run["failsafe"]
    lines = [(n, periodic(n)) for n in notes if periodic(n)]
    assert len(lines) >= 2, [status(n) for n in notes]
    states = {State(match["state"]) for _note, match in lines}   # every state word is a State
    assert states <= {State.STANDBY, State.ACTIVE, State.FAILSAFE}
    received = [int(match["rx"]) for _note, match in lines]
    sent = [int(match["tx"]) for _note, match in lines]
    assert received == sorted(set(received)) and sent == sorted(set(sent)), "counters must grow"
    after = [match for note, match in lines if note.at > failsafe.at]
    assert after and int(after[0]["failsafes"]) >= 1
    assert Fault.STALE_ATTITUDE.value in status(failsafe)


def test_watchdog_pings_regularly_while_attitude_is_fresh(stalled_run):
    notes, failsafe = stalled_run["notes"], stalled_run["failsafe"]
    ready = next(n for n in notes if is_ready(n))
    stopping = next(n for n in notes if n.fields.get("STOPPING") == "1")
    pings = [n.at for n in notes if is_ping(n)]
    before = [t for t in pings if ready.at < t < failsafe.at]
    after = [t for t in pings if failsafe.at + STALL_S / 2 < t < stopping.at]
    assert len(before) >= 3 and len(after) >= 2, pings
    # systemd (WatchdogSec=1s here) must never see a healthy service miss its deadline.
    assert max(gaps([ready.at] + before)) < WATCHDOG_S, gaps(before)
    assert max(gaps(after)) < WATCHDOG_S, gaps(after)


def test_watchdog_pings_stop_while_attitude_is_stale(stalled_run):
    notes, failsafe, csv = stalled_run["notes"], stalled_run["failsafe"], stalled_run["csv"]
    pings = [n.at for n in notes if is_ping(n)]
    last_before = max(t for t in pings if t < failsafe.at)
    first_after = min(t for t in pings if t > failsafe.at)
    # The service noticed the stale ATTITUDE within one timeout and pinged no more until it was
    # fresh again: a gap systemd's watchdog would act on.
    assert first_after - failsafe.at >= 0.75 * STALL_S
    assert first_after - last_before > WATCHDOG_S
    # ... while its loop kept running at its rate: the starvation is the attitude's, not a frozen
    # service's (the loop CSV has a row per period all through FAILSAFE).
    times = [t for t, state in zip(csv["t"], csv["state"]) if state == State.FAILSAFE.value]
    assert times and times[-1] - times[0] >= 0.75 * STALL_S
    assert max(gaps(times)) < 0.1, "the control loop stalled during the failsafe"
    assert len(times) >= 0.5 * (times[-1] - times[0]) * 250.0


# ============================================================================ abstract namespace
def test_notify_over_an_abstract_namespace_socket():
    """NOTIFY_SOCKET=@name (systemd's abstract-namespace form) gets the same messages."""
    name = f"ni-mav-notify-{os.getpid()}-{secrets.token_hex(4)}"
    listener = NotifyListener(b"\0" + name.encode())
    with running_sitl() as vehicle:
        service = start_service(vehicle.companion_url, "@" + name)
        try:
            ready = listener.wait_for(is_ready, START_TIMEOUT_S)
            listener.wait_for(is_ping, 5.0, after=ready.at)
            _sent_at, _stdout, stderr = stop_service(service)
        finally:
            if service.poll() is None:
                service.kill()
                service.communicate(timeout=5)
    notes = listener.close()
    assert service.returncode == 0, stderr
    assert any(n.fields.get("STOPPING") == "1" for n in notes)
    assert {n.pid for n in notes} == {service.pid}

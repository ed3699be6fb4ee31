"""Run the SITL from a test suite: a context manager and a pytest fixture.

::

    from sitl.testing import running_sitl

    with running_sitl(start="hover", faults=["reboot@5"]) as vehicle:
        conn = mavutil.mavlink_connection(vehicle.companion_url)   # "udpin:127.0.0.1:PORT"
        conn.wait_heartbeat(timeout=10)

:func:`running_sitl` picks free loopback UDP ports, starts ``python -m sitl`` as a subprocess with
two links (``companion`` and ``gcs``, both ``udpout`` to those ports, as PX4 SITL sends to 14540
and 14550), waits until it prints ``ready``, and on exit stops it with SIGTERM (then SIGKILL) so
that it writes its truth log.

In pytest, either ``pytest_plugins = ["sitl.testing"]`` in a ``conftest.py`` or
``from sitl.testing import sitl_vehicle`` in a test module gives the fixture ``sitl_vehicle``;
``@pytest.mark.sitl_options(start="ground", pty=True)`` (or ``autopilot="ardupilot"``) passes
options to it.

Small client helpers for such tests: :func:`mavlink_client` (a MAVLink 2 mavutil connection),
:func:`collect`, :func:`wait_message` and :func:`send_command`.
"""

from __future__ import annotations

import os
import re
import signal
import socket
import subprocess
import sys
import tempfile
import threading
import time
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path

try:  # the fixture needs pytest; running_sitl does not
    import pytest
except ImportError:  # pragma: no cover
    pytest = None

READY_LINE = "ready"
_PTY_LINE = re.compile(r"pty: (\S+)")


def free_udp_port(host: str = "127.0.0.1") -> int:
    """A UDP port on ``host`` that nothing is bound to right now."""
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as sock:
        sock.bind((host, 0))
        return sock.getsockname()[1]


@dataclass
class SitlVehicle:
    """A running ``ni-mav-sitl`` process.

    Attributes
    ----------
    process : subprocess.Popen
    companion_url : str
        What a companion passes to mavutil / ni-mav ``--connect``: ``udpin:127.0.0.1:PORT``.
    gcs_url : str
        The same for a ground station (a second, independent link).
    companion_port, gcs_port : int
    pty_path : str or None
        The serial device of the pty link (``pty=True``).
    truth_log_path : Path or None
        Written when the process stops.
    output : list of str
        The process's stdout lines so far.
    """

    process: subprocess.Popen
    companion_url: str
    gcs_url: str
    companion_port: int
    gcs_port: int
    pty_path: str | None = None
    truth_log_path: Path | None = None
    output: list[str] = field(default_factory=list)

    def wait_for_line(self, pattern: str, timeout: float = 10.0) -> re.Match:
        """Wait until a stdout line matches the regular expression ``pattern``."""
        regex = re.compile(pattern)
        deadline = time.monotonic() + timeout
        seen = 0
        while time.monotonic() < deadline:
            for line in self.output[seen:]:
                match = regex.search(line)
                if match:
                    return match
            seen = len(self.output)
            if self.process.poll() is not None:
                time.sleep(0.1)                    # let the reader thread take the last lines
                if len(self.output) == seen:
                    raise RuntimeError(f"ni-mav-sitl exited with code {self.process.returncode} "
                                       f"before printing {pattern!r}; its output:\n"
                                       + "\n".join(self.output))
            time.sleep(0.02)
        raise TimeoutError(f"no line matching {pattern!r} from ni-mav-sitl within {timeout} s; "
                           "output so far:\n" + "\n".join(self.output))

    def stop(self, timeout: float = 10.0) -> int:
        """SIGTERM, wait up to ``timeout`` s, then SIGKILL; returns the exit code."""
        if self.process.poll() is None:
            self.process.send_signal(signal.SIGTERM)
            try:
                self.process.wait(timeout)
            except subprocess.TimeoutExpired:
                self.process.kill()
                self.process.wait(5.0)
        return self.process.returncode


#: What docs/deploy.md has every PX4 user without RC set before a companion can fly: no RC-loss
#: failsafe in OFFBOARD (``COM_RCL_EXCEPT`` bit 2). :func:`running_sitl` applies it by default.
PX4_COMPANION_SETUP = {"COM_RCL_EXCEPT": 4}


def sitl_command(companion_port: int, gcs_port: int, *, start: str = "hover",
                 plant: str | None = None, rig: str | None = None, faults=(), pty: bool = False,
                 signing_key_file: str | Path | None = None, truth_log: str | Path | None = None,
                 seed: int | None = 0, config: str | Path | None = None,
                 autopilot: str | None = None, params=None, extra_args=()) -> list[str]:
    """The ``python -m sitl`` command line :func:`running_sitl` runs."""
    command = [sys.executable, "-m", "sitl",
               "--link", f"companion=udpout:127.0.0.1:{companion_port}",
               "--link", f"gcs=udpout:127.0.0.1:{gcs_port}", "--start", start]
    for flag, value in (("--plant", plant), ("--rig", rig), ("--config", config),
                        ("--autopilot", autopilot),
                        ("--signing-key", signing_key_file), ("--truth-log", truth_log),
                        ("--seed", seed)):
        if value is not None:
            command += [flag, str(value)]
    for spec in faults:
        command += ["--fault", spec]
    for name, value in (params or {}).items():
        command += ["--param", f"{name}={value:g}"]
    if pty:
        command.append("--pty")
    return command + list(extra_args)


@contextmanager
def running_sitl(*, start: str = "hover", plant: str | None = None, rig: str | None = None,
                 faults=(), pty: bool = False, signing_key: bytes | str | Path | None = None,
                 truth_log: bool | str | Path = True, seed: int | None = 0,
                 config: str | Path | None = None, autopilot: str | None = None, params=None,
                 extra_args=(), ready_timeout: float = 60.0):
    """Start ``ni-mav-sitl`` on free loopback ports; yield a :class:`SitlVehicle`; stop it.

    Parameters
    ----------
    start : {"hover", "ground"}
    plant, rig : str, optional
        Override the config's plant kind and rig.
    faults : iterable of str
        ``--fault`` specs, e.g. ``["reboot@5"]``.
    pty : bool
        Also open a pty serial link (:attr:`SitlVehicle.pty_path`).
    signing_key : bytes or path, optional
        32-byte key (written to a temporary file) or a key file: signed-only operation.
    truth_log : bool or path
        True: a temporary ``.npz``; a path: there; False: none.
    seed : int, optional
    config : path, optional
        SITL config file.
    autopilot : {"px4", "ardupilot"}, optional
        Emulated autopilot (``--autopilot``; default: the config's ``[autopilot] flavour``).
        With ``"ardupilot"`` nothing but HEARTBEAT streams until the client asks.
    params : dict, optional
        Autopilot parameters set at boot (``--param``). Default: :data:`PX4_COMPANION_SETUP` on
        the PX4 flavour (the set-up docs/deploy.md asks of a user), nothing on ArduPilot; ``{}``
        boots the bare autopilot defaults.
    extra_args : iterable of str
        More command-line arguments.
    ready_timeout : float
        How long to wait for "ready" [s] (generous: a loaded CI machine imports slowly).
    """
    with tempfile.TemporaryDirectory(prefix="ni-mav-sitl-") as tmp:
        key_file = _key_file(signing_key, Path(tmp))
        log_path = (Path(tmp) / "truth.npz" if truth_log is True
                    else Path(truth_log) if truth_log else None)
        companion_port, gcs_port = free_udp_port(), free_udp_port()
        while gcs_port == companion_port:
            gcs_port = free_udp_port()
        if params is None:
            params = PX4_COMPANION_SETUP if autopilot in (None, "px4") else {}
        command = sitl_command(companion_port, gcs_port, start=start, plant=plant, rig=rig,
                               faults=faults, pty=pty, signing_key_file=key_file,
                               truth_log=log_path, seed=seed, config=config, autopilot=autopilot,
                               params=params, extra_args=extra_args)
        process = subprocess.Popen(command, stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                                   text=True, bufsize=1, env=_environment())
        vehicle = SitlVehicle(process, f"udpin:127.0.0.1:{companion_port}",
                              f"udpin:127.0.0.1:{gcs_port}", companion_port, gcs_port,
                              truth_log_path=log_path)
        reader = threading.Thread(target=_collect, args=(process, vehicle.output), daemon=True)
        reader.start()
        try:
            vehicle.wait_for_line(f"^{READY_LINE}$", ready_timeout)
            if pty:
                vehicle.pty_path = vehicle.wait_for_line(_PTY_LINE.pattern, 1.0).group(1)
            yield vehicle
        finally:
            vehicle.stop()
            reader.join(5.0)


def _key_file(signing_key, tmp: Path) -> Path | None:
    if signing_key is None:
        return None
    if isinstance(signing_key, (bytes, bytearray)):
        path = tmp / "signing.key"
        path.write_bytes(bytes(signing_key))
        return path
    return Path(signing_key)


def _environment() -> dict:
    env = dict(os.environ)
    env["PYTHONUNBUFFERED"] = "1"
    return env


def _collect(process: subprocess.Popen, lines: list[str]) -> None:
    for line in process.stdout:
        lines.append(line.rstrip("\n"))


# --------------------------------------------------------------------------------- clients
def mavlink_client(url: str, source_system: int = 255, source_component: int = 190,
                   signing_key: bytes | None = None, **options):
    """A pymavlink ``mavutil`` connection speaking MAVLink 2 (optionally signed) to the SITL.

    ``source_system``/``source_component`` default to a ground station (255/190); a companion
    uses the vehicle's system id with component 191. ``options`` go to
    ``mavutil.mavlink_connection`` (e.g. ``baud=921600`` for the pty).
    """
    os.environ["MAVLINK20"] = "1"
    from pymavlink import mavutil

    conn = mavutil.mavlink_connection(url, source_system=source_system,
                                      source_component=source_component, **options)
    if signing_key is not None:
        conn.setup_signing(bytes(signing_key), sign_outgoing=True)
    return conn


def collect(conn, duration: float, types=None) -> list:
    """Every message (of ``types``, if given) received during ``duration`` seconds of wall time."""
    wanted = None if types is None else set([types] if isinstance(types, str) else types)
    deadline = time.monotonic() + duration
    messages = []
    while (remaining := deadline - time.monotonic()) > 0:
        msg = conn.recv_match(blocking=True, timeout=min(remaining, 0.1))
        if msg is None or msg.get_type() == "BAD_DATA":
            continue
        if wanted is None or msg.get_type() in wanted:
            messages.append(msg)
    return messages


def wait_message(conn, type: str, timeout: float = 5.0, condition=None):
    """The first ``type`` message (with ``condition(msg)`` true) within ``timeout`` s, or None."""
    deadline = time.monotonic() + timeout
    while (remaining := deadline - time.monotonic()) > 0:
        msg = conn.recv_match(type=type, blocking=True, timeout=min(remaining, 0.1))
        if msg is not None and (condition is None or condition(msg)):
            return msg
    return None


def send_command(conn, command: int, *params: float, target_system: int = 1,
                 target_component: int = 1, timeout: float = 3.0):
    """Send ``COMMAND_LONG``; its ``COMMAND_ACK``, or None if none came within ``timeout`` s."""
    values = list(params) + [0.0] * (7 - len(params))
    conn.mav.command_long_send(target_system, target_component, command, 0, *values)
    return wait_message(conn, "COMMAND_ACK", timeout, lambda ack: ack.command == command)


# --------------------------------------------------------------------------------- pytest
def pytest_configure(config) -> None:
    """Register the ``sitl_options`` marker (when loaded with ``pytest_plugins``)."""
    config.addinivalue_line("markers", "sitl_options(**options): options for the sitl_vehicle "
                            "fixture (see sitl.testing.running_sitl)")


def _sitl_vehicle(request):
    """A running SITL (:class:`SitlVehicle`); options from ``@pytest.mark.sitl_options(...)``."""
    marker = request.node.get_closest_marker("sitl_options")
    options = dict(marker.kwargs) if marker is not None else {}
    with running_sitl(**options) as vehicle:
        yield vehicle


if pytest is not None:
    sitl_vehicle = pytest.fixture(_sitl_vehicle, name="sitl_vehicle")

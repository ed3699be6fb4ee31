"""`ni-mav signing generate/provision` for real: key files on disk, SETUP_SIGNING to the SITL over
UDP, then signed flight with `ni-mav run` while an unsigned spoofer is ignored."""

from __future__ import annotations

import hashlib
import io
import os
import re
import socket
import stat
import subprocess
import sys
import signal
import threading
import time
from pathlib import Path

import pytest
from pymavlink.dialects.v20 import common as mavlink

from ni_mav.cli import main
from ni_mav.config import default_config_path
from ni_mav.link.signing import load_signing_key
from ni_mav.service.safety import Fault
from ni_mav.signing_keys import generate_key, write_key_file
from sitl.testing import collect, free_udp_port, mavlink_client, running_sitl, send_command, \
    wait_message

pytestmark = pytest.mark.integration

ACCEPTED = mavlink.MAV_RESULT_ACCEPTED
SPOOFED_ROLL_RAD = 1.0          # 57 deg, beyond the default max_tilt_deg = 45: a tilt FAILSAFE
ENGAGE_TIMEOUT_S = 30.0         # generous: connect, configure, stream 1 s, OFFBOARD
SPOOF_S = 2.0


def ni_mav(*args, input=None, timeout=60) -> subprocess.CompletedProcess:
    """`ni-mav ARGS` as a separate process."""
    return subprocess.run([sys.executable, "-m", "ni_mav", *map(str, args)], capture_output=True,
                          text=True, input=input, timeout=timeout)


def cli(capsys, *args, stdin: str | None = None, monkeypatch=None) -> tuple[int, str, str]:
    """`ni-mav ARGS` in this process (the same main(); no interpreter start-up per call)."""
    if stdin is not None:
        monkeypatch.setattr(sys, "stdin", io.StringIO(stdin))
    try:
        code = main([str(a) for a in args])
    except SystemExit as exc:  # --help
        code = exc.code
    out, err = capsys.readouterr()
    return code, out, err


def generate(path: Path, *flags) -> subprocess.CompletedProcess:
    return ni_mav("signing", "generate", path, *flags)


def is_signed(message) -> bool:
    return bool(message.get_header().incompat_flags & mavlink.MAVLINK_IFLAG_SIGNED)


def autopilot_heartbeats(conn, seconds: float) -> list:
    return [m for m in collect(conn, seconds, "HEARTBEAT")
            if (m.get_srcSystem(), m.get_srcComponent()) == (1, 1)]


def signed_config(tmp_path: Path, key_path: Path) -> Path:
    """The default config with [link] signing_key_file = key_path and require_signed = true."""
    text = default_config_path().read_text()
    replacements = {r'^signing_key_file = ""': f'signing_key_file = "{key_path}"',
                    r"^require_signed = false": "require_signed = true",
                    r'^file = "airframes/f450.toml"':
                        f'file = "{default_config_path().parent / "airframes" / "f450.toml"}"'}
    for pattern, value in replacements.items():
        text, count = re.subn(pattern, value, text, flags=re.MULTILINE)
        assert count == 1, f"the default config no longer has a line matching {pattern!r}"
    path = tmp_path / "signed.toml"
    path.write_text(text)
    return path


class AttitudeSpoofer:
    """Sends unsigned ATTITUDE claiming to be the autopilot (1/1), rolled SPOOFED_ROLL_RAD, at
    50 Hz to a UDP port: what anyone on an unsigned link could do. They go in back-to-back pairs
    on a timeline of their own: the service believes a jump of ``time_boot_ms`` only when the
    next sample continues it, and an attacker who knows that sends the continuation too."""

    def __init__(self, port: int) -> None:
        self.port = port
        self.mav = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sent = 0
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._send, daemon=True)

    def __enter__(self) -> "AttitudeSpoofer":
        self._thread.start()
        return self

    def _send(self) -> None:
        boot_ms = 0
        while not self._stop.wait(0.02):
            for _ in range(2):
                boot_ms += 10
                packet = self.mav.attitude_encode(boot_ms, SPOOFED_ROLL_RAD, 0.0, 0.0, 0.0, 0.0,
                                                  0.0)
                self.sock.sendto(packet.pack(self.mav), ("127.0.0.1", self.port))
                self.sent += 1

    def __exit__(self, *exc) -> None:
        self._stop.set()
        self._thread.join(2.0)
        self.sock.close()


def fly_with_spoofer(config: Path, vehicle) -> tuple[str, int, int]:
    """`ni-mav run CONFIG` against the SITL; once it is ACTIVE, spoof for SPOOF_S, then SIGTERM.

    Returns (stdout, exit code, spoofed messages sent)."""
    process = subprocess.Popen([sys.executable, "-m", "ni_mav", "run", str(config), "--connect",
                                vehicle.companion_url], stdout=subprocess.PIPE,
                               stderr=subprocess.STDOUT, text=True,
                               env=dict(os.environ, PYTHONUNBUFFERED="1"))
    lines: list[str] = []
    reader = threading.Thread(target=lambda: lines.extend(process.stdout), daemon=True)
    reader.start()
    try:
        deadline = time.monotonic() + ENGAGE_TIMEOUT_S
        while not any("STANDBY -> ACTIVE" in line for line in lines):
            assert time.monotonic() < deadline and process.poll() is None, "".join(lines)
            time.sleep(0.05)
        with AttitudeSpoofer(vehicle.companion_port) as spoofer:
            time.sleep(SPOOF_S)
        process.send_signal(signal.SIGTERM)
        process.wait(30)
    finally:
        if process.poll() is None:
            process.kill()
            process.wait(5)
        reader.join(5)
    return "".join(lines), process.returncode, spoofer.sent


def spoof_failsafes(stdout: str) -> list[str]:
    """FAILSAFE transitions a spoofed ATTITUDE causes: the 57 deg tilt, or its time_boot_ms
    running backwards (a reboot). A stale-attitude failsafe on a loaded machine is not one."""
    return [line for line in stdout.splitlines() if "-> FAILSAFE" in line
            and (Fault.TILT.value in line or Fault.REBOOT.value in line)]


def link_counter(stdout: str, name: str) -> int:
    match = re.search(rf"^link: .*\b{name}=(\d+)", stdout, re.MULTILINE)
    assert match, stdout
    return int(match.group(1))


# ============================================================================== generate
def test_generate_writes_a_private_random_key_and_teaches_its_use(tmp_path, capsys):
    first, second = tmp_path / "a.key", tmp_path / "b.key"
    code, out, err = cli(capsys, "signing", "generate", first)
    assert code == 0, err
    assert cli(capsys, "signing", "generate", second)[0] == 0
    assert stat.S_IMODE(first.stat().st_mode) == 0o600
    text = first.read_text()
    assert re.fullmatch(r"[0-9a-f]{64}\n", text), text
    key = load_signing_key(first)
    assert len(key) == 32 and key != load_signing_key(second)
    for teaching in ("signing_key_file", "require_signed = true", "ni-mav-sitl --signing-key",
                     "ni-mav signing provision", str(first)):
        assert teaching in out
    assert key.hex() not in out + err, "the key itself must not be printed"


def test_generate_never_overwrites_without_force(tmp_path, capsys):
    path = tmp_path / "signing.key"
    assert cli(capsys, "signing", "generate", path)[0] == 0
    before = path.read_bytes()
    path.chmod(0o644)
    code, _out, err = cli(capsys, "signing", "generate", path)
    assert code == 1 and "--force" in err
    assert path.read_bytes() == before
    code, _out, err = cli(capsys, "signing", "generate", path, "--force")
    assert code == 0, err
    assert path.read_bytes() != before
    assert stat.S_IMODE(path.stat().st_mode) == 0o600, "a replaced key must not inherit 0644"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["signing.key"], "no temporary left"


def test_generate_from_a_passphrase_gives_the_ground_station_key(tmp_path, capsys, monkeypatch):
    phrase = "correct horse battery staple"
    path = tmp_path / "gcs.key"
    code, _out, err = cli(capsys, "signing", "generate", path, "--passphrase",
                          stdin=phrase + "\n", monkeypatch=monkeypatch)
    assert code == 0, err
    # MAVProxy's `signing setup` and Mission Planner: key = SHA-256 of the passphrase.
    assert load_signing_key(path) == hashlib.sha256(phrase.encode()).digest()
    empty = tmp_path / "empty.key"
    code, _out, _err = cli(capsys, "signing", "generate", empty, "--passphrase", stdin="\n",
                           monkeypatch=monkeypatch)
    assert code == 2 and not empty.exists()


def test_signing_help_teaches_both_steps(capsys):
    overview = cli(capsys, "signing", "--help")[1]
    assert "generate" in overview and "provision" in overview
    generate_help = cli(capsys, "signing", "generate", "--help")[1]
    for words in ("0600", "--force", "signing_key_file", "--signing-key"):
        assert words in generate_help
    provision_help = cli(capsys, "signing", "provision", "--help")[1]
    for words in ("SETUP_SIGNING", "10 us", "2015-01-01", "--current-key", "--connect", "--key"):
        assert words in provision_help
    code, out, _err = cli(capsys, "signing")
    assert code == 2 and "generate" in out


def test_provision_needs_a_key(capsys):
    code, _out, err = cli(capsys, "signing", "provision", default_config_path(), "--connect",
                          f"udpin:127.0.0.1:{free_udp_port()}")
    assert code == 2 and "--key" in err


def test_provision_reports_a_silent_autopilot(tmp_path):
    key = write_key_file(tmp_path / "k.key", generate_key())
    result = ni_mav("signing", "provision", default_config_path(), "--key", key, "--connect",
                    f"udpin:127.0.0.1:{free_udp_port()}", "--timeout", "1")
    assert result.returncode == 1 and "no HEARTBEAT" in result.stderr


# ============================================================================== provision
@pytest.fixture(scope="module")
def provisioned(tmp_path_factory):
    """An unsigned SITL, checked unsigned, then provisioned with a fresh key by the CLI."""
    key_path = tmp_path_factory.mktemp("signing") / "signing.key"
    assert generate(key_path).returncode == 0
    with running_sitl() as vehicle:
        ground = mavlink_client(vehicle.gcs_url)
        try:
            before = autopilot_heartbeats(ground, 1.5)
        finally:
            ground.close()
        assert before and not any(is_signed(m) for m in before), "the SITL must start unsigned"
        result = ni_mav("signing", "provision", default_config_path(), "--connect",
                        vehicle.companion_url, "--key", key_path)
        yield vehicle, key_path, result


def test_provision_installs_the_key_and_verifies_signed_traffic(provisioned):
    _vehicle, key_path, result = provisioned
    assert result.returncode == 0, result.stdout + result.stderr
    lines = result.stdout
    assert "HEARTBEAT unsigned" in lines and "sent SETUP_SIGNING" in lines
    assert "the autopilot signs with the key" in lines
    assert "COMMAND_ACK MAV_RESULT_ACCEPTED, signed" in lines
    assert "unsigned COMMAND_LONG: ignored" in lines
    assert str(key_path) in lines


def test_provisioned_sitl_signs_and_accepts_only_signed_traffic(provisioned):
    vehicle, key_path, _result = provisioned
    key = load_signing_key(key_path)
    plain = mavlink_client(vehicle.gcs_url)  # no key: reads anything, signs nothing
    try:
        beats = autopilot_heartbeats(plain, 1.5)
        assert beats and all(is_signed(m) for m in beats)
        assert send_command(plain, mavlink.MAV_CMD_REQUEST_MESSAGE,
                            mavlink.MAVLINK_MSG_ID_AUTOPILOT_VERSION, timeout=1.5) is None
    finally:
        plain.close()
    signed = mavlink_client(vehicle.gcs_url, signing_key=key)  # rejects what fails the key
    try:
        heartbeat = wait_message(signed, "HEARTBEAT", 3.0, lambda m: m.get_srcSystem() == 1)
        assert heartbeat is not None and heartbeat.get_signed()
        ack = send_command(signed, mavlink.MAV_CMD_REQUEST_MESSAGE,
                           mavlink.MAVLINK_MSG_ID_AUTOPILOT_VERSION, timeout=3.0)
        assert ack is not None and ack.result == ACCEPTED and ack.get_signed()
    finally:
        signed.close()
    wrong = mavlink_client(vehicle.gcs_url, signing_key=os.urandom(32))
    try:
        assert autopilot_heartbeats(wrong, 1.2) == [], "a wrong key must verify nothing"
    finally:
        wrong.close()


def test_signed_service_flies_and_ignores_an_unsigned_spoofer(provisioned, tmp_path):
    vehicle, key_path, _result = provisioned
    output, code, spoofed = fly_with_spoofer(signed_config(tmp_path, key_path), vehicle)
    assert code == 0, output
    assert not spoof_failsafes(output), "a spoofed ATTITUDE reached the controller"
    assert "stopped: SIGTERM" in output
    assert spoofed > 50 and link_counter(output, "unsigned_rejected") >= spoofed // 2


def test_the_spoof_does_reach_an_unsigned_service():
    """Control for the test above: without signing the same spoof throws the ACTIVE service
    into FAILSAFE, so its absence there is the signing's doing."""
    with running_sitl() as vehicle:
        output, code, spoofed = fly_with_spoofer(default_config_path(), vehicle)
    assert code == 0, output
    assert spoofed > 50 and spoof_failsafes(output), output
    assert link_counter(output, "unsigned_rejected") == 0


def test_provision_rotates_a_key_over_a_serial_link(tmp_path):
    """Over a pty, as over the Pi's UART to TELEM2: replace the key of a SITL that already signs."""
    old = write_key_file(tmp_path / "old.key", generate_key())
    new = write_key_file(tmp_path / "new.key", generate_key())
    with running_sitl(signing_key=old, pty=True) as vehicle:
        result = ni_mav("signing", "provision", default_config_path(), "--connect",
                        f"{vehicle.pty_path}:921600", "--key", new, "--current-key", old)
        assert result.returncode == 0, result.stdout + result.stderr
        assert "HEARTBEAT signed" in result.stdout and "sent SETUP_SIGNING" in result.stdout
        ground = mavlink_client(vehicle.gcs_url, signing_key=load_signing_key(new))
        try:
            beats = autopilot_heartbeats(ground, 1.5)
        finally:
            ground.close()
        assert beats and all(m.get_signed() for m in beats), "every link must use the new key"

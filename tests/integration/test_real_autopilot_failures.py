"""The failure paths seen on real PX4 v1.13/v1.15 and ArduCopter SITLs, against ni-mav-sitl.

Each test reproduces one thing a real autopilot did to the service (issue "Safety against real
autopilots") over real loopback UDP, with the SITL's defaults set to the real autopilots' own,
and checks what must happen instead:

* ArduPilot, service SIGKILLed in ``rates`` mode right after a 20 deg step: no runaway;
* ArduPilot, SIGTERM hand-back with the throttle low / centred: the height holds;
* PX4 v1.13 defaults, no RC: OFFBOARD acknowledged but never entered: never ACTIVE, refusal said;
* PX4 re-enters OFFBOARD by itself for a restarted ``pilot`` service: no open-loop set-point;
* ``[engage] stream_before_s`` is honoured on the wire;
* PX4 v1.15: ``actuator`` output refused at configure, naming ``rates``;
* a SIGKILL loses at most ~20 ms of the records.
"""

from __future__ import annotations

import math
import os
import signal
import subprocess
import sys
import time
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
from pymavlink import mavutil

from ni_mav.config import default_config_path, load_config, rates_config_path
from ni_mav.modes import PX4_OFFBOARD
from ni_mav.records import FLUSH_INTERVAL_S, read_loop_csv
from ni_mav.service.states import State
from ni_mav.service.testing import engaged_for, fly
from sitl.testing import mavlink_client, running_sitl

pytestmark = pytest.mark.integration

DEFAULT = load_config(default_config_path())
#: The gains certified on ArduCopter's rate loop (the default config's are refused there).
ARDUPILOT_CONTROLLER = load_config(rates_config_path("ardupilot")).controller
GUIDED_NOGPS, BRAKE, ALT_HOLD = 20, 17, 2
#: Body-rate gains for rates mode (as tests/integration/test_service_ardupilot.py).
RATES_CONTROLLER = """kp = [6.0, 6.0, 1.2]
gamma = [65.0, 65.0, 10.0]
phi = [0.77, 0.77, 5.0]
allow_uncertified = true"""


def config_file(tmp_path: Path, output_mode: str, script=(), extra: dict | None = None) -> Path:
    """The shipped config with ``[output] mode``, a script reference and other key edits."""
    text = default_config_path().read_text()
    text = text.replace('file = "airframes/f450.toml"',
                        f'file = "{default_config_path().parent / "airframes" / "f450.toml"}"')
    text = text.replace('\nmode = "auto"', f'\nmode = "{output_mode}"', 1)     # [output] mode
    if output_mode == "rates":
        start = text.index("kp = [")
        end = text.index("allow_uncertified = false")
        text = text[:start] + RATES_CONTROLLER + text[end + len("allow_uncertified = false"):]
    for key, value in (extra or {}).items():
        lines = [line for line in text.splitlines() if line.startswith(f"{key} = ")]
        assert lines, key
        text = text.replace(lines[0], f"{key} = {value}", 1)
    if script:
        text = text.replace('mode = "fixed"                      # "fixed", "script"',
                            'mode = "script"                     # "fixed", "script"')
        text += "".join(f"\n[[reference.script]]\nat_s = {at}\nroll_deg = {roll}\n"
                        for at, roll in script)
        # TOML: the script tables must follow [reference]; move the later tables after them.
        head, _, tail = text.partition("[safety]")
        body, _, scripts = tail.partition("\n[[reference.script]]")
        text = head + "[[reference.script]]" + scripts + "\n[safety]" + body
    path = tmp_path / "config.toml"
    path.write_text(text)
    load_config(path)                          # a malformed edit fails here, not in the service
    return path


def start_service(config: Path, connect: str, log_dir: Path) -> subprocess.Popen:
    return subprocess.Popen(
        [sys.executable, "-m", "ni_mav", "run", str(config), "--connect", connect,
         "--log-dir", str(log_dir)],
        stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
        env=dict(os.environ, PYTHONUNBUFFERED="1"))


def wait_active(process: subprocess.Popen, timeout: float = 40.0) -> list[str]:
    lines, deadline = [], time.monotonic() + timeout
    for line in process.stdout:
        lines.append(line)
        if "-> ACTIVE" in line or time.monotonic() > deadline:
            break
    assert "-> ACTIVE" in lines[-1], "".join(lines)
    return lines


def kill_once_active(config: Path, connect: str, log_dir: Path, after: float) -> None:
    """Start ``ni-mav run``, SIGKILL it ``after`` [s] past ACTIVE (no hand-back of any kind)."""
    process = start_service(config, connect, log_dir)
    try:
        wait_active(process)
        time.sleep(after)
        process.send_signal(signal.SIGKILL)
        process.wait(5)
    finally:
        if process.poll() is None:
            process.kill()


# ------------------------------------------------------------------ 1. ArduPilot rates SIGKILL
@pytest.mark.parametrize("output_mode, kill_after_step", [
    ("rates", 0.03), ("rates", 0.12), ("attitude", 0.12)])
def test_ardupilot_companion_killed_mid_step_does_not_run_away(tmp_path, output_mode,
                                                               kill_after_step):
    """Real ArduCopter flew the last rate-only set-point for GUID_TIMEOUT = 3 s and flipped
    (129 deg). The service sets GUID_TIMEOUT to [safety] max_autopilot_hold_s and clips the rates
    so one held that long turns the vehicle <= max_hold_excursion_deg. The excursion is how far
    the roll goes outside what is expected after the kill (anything between level, the attitude
    at the kill and the last reference): at most 15 deg; and the vehicle is level (within 3 deg)
    from GUID_TIMEOUT + 1 s on."""
    step_at = 2.0
    config = config_file(tmp_path, output_mode, script=[(0.0, 0.0), (step_at, 20.0)])
    with running_sitl(autopilot="ardupilot", truth_log=tmp_path / "truth.npz") as vehicle:
        kill_once_active(config, vehicle.companion_url, tmp_path, step_at + kill_after_step)
        time.sleep(3.0)
    columns = read_loop_csv(next(tmp_path.glob("ni-mav-*.csv")))
    active = np.flatnonzero(np.array(columns["state"]) == "ACTIVE")
    last = active[-1]
    kill_boot_s = columns["boot_ms"][last] / 1000.0
    reference = math.degrees(columns["ref_roll"][last])
    assert reference > 1.0, "killed before the step started"
    truth = np.load(tmp_path / "truth.npz")
    boot = truth["time_boot_ms"].ravel() / 1000.0
    roll = np.degrees(truth["euler"][:, 0])
    at_kill = float(np.interp(kill_boot_s, boot, roll))
    after = boot >= kill_boot_s
    low, high = min(0.0, at_kill, reference), max(0.0, at_kill, reference)
    outside = np.maximum(roll[after] - high, low - roll[after])
    print(f"measured: {output_mode}, killed {kill_after_step:g} s after the step, roll "
          f"{at_kill:.1f} deg at the "
          f"kill, peak {roll[after].max():.1f} deg, excursion {outside.max():.2f} deg")
    assert outside.max() <= 15.0, (at_kill, reference, roll[after].max(), roll[after].min())
    hold = 0.1                                            # GUID_TIMEOUT as the service set it
    late = after & (boot >= kill_boot_s + hold + 1.0)
    assert late.any() and np.abs(roll[late]).max() < 3.0, roll[late][:5]


# ------------------------------------------------------------------ 2. ArduPilot hand-back
@pytest.mark.parametrize("receiver, throttle, handoff, holds", [
    (1, 0.0, "auto", True),        # ArduPilot SITL's receiver, throttle low: auto -> BRAKE
    (1, 0.5, "auto", True),        # a pilot with the throttle centred: auto -> LOITER
    (0, 0.5, "auto", True),        # no receiver at all: auto -> BRAKE
    (1, 0.0, "ALT_HOLD", False),   # what real ArduCopter did: ALT_HOLD sinks at 2.5 m/s
])
def test_ardupilot_sigterm_hand_back_holds_height_without_a_pilot(tmp_path, receiver, throttle,
                                                                  handoff, holds):
    mode = None if handoff == "auto" else ALT_HOLD
    config = DEFAULT.with_overrides(
        output=replace(DEFAULT.output, mode="rates"), controller=ARDUPILOT_CONTROLLER,
        safety=replace(DEFAULT.safety, ardupilot_handoff_mode=mode))
    with running_sitl(autopilot="ardupilot",
                      params={"SITL_RC_PRESENT": receiver, "SITL_RC_THROTTLE": throttle},
                      truth_log=tmp_path / "truth.npz") as vehicle:
        gcs = mavlink_client(vehicle.gcs_url)
        flight = fly(config, vehicle.companion_url, timeout=40, until=lambda s: engaged_for(s) > 2.0)
        stopped = time.monotonic()
        modes = []
        while time.monotonic() - stopped < 5.5:
            message = gcs.recv_match(type="HEARTBEAT", blocking=True, timeout=0.1)
            if message is not None and message.get_srcComponent() == 1:
                modes.append(int(message.custom_mode))
    assert flight.reason == "condition met", flight.service.machine.history
    truth = np.load(tmp_path / "truth.npz")
    mode_log = truth["custom_mode"].ravel()
    handed = int(np.flatnonzero(mode_log == GUIDED_NOGPS)[-1]) + 1
    height = -truth["position"][:, 2]
    boot = truth["time_boot_ms"].ravel() / 1000.0
    window = (boot >= boot[handed]) & (boot <= boot[handed] + 5.0)
    change = np.abs(height[window] - height[handed]).max()
    pilot = receiver and throttle == 0.5
    expected = (5 if pilot else BRAKE) if handoff == "auto" else ALT_HOLD
    print(f"measured: receiver {receiver}, throttle {throttle:g}, {handoff}: mode {modes[-1] if modes else None}, "
          f"height change over 5 s {change:.2f} m")
    assert modes and modes[-1] == expected
    if holds:
        assert change < 1.0, change
    else:
        assert change > 5.0, change        # the SITL reproduces the real sink


# ------------------------------------------------------------------ 3. PX4 ACK without the mode
def test_px4_offboard_acknowledged_but_not_entered_is_never_active(tmp_path):
    """PX4 v1.13 defaults, no RC: DO_SET_MODE OFFBOARD is ACCEPTED, the vehicle stays in
    AUTO.LOITER. The service must never go ACTIVE and must say why, naming COM_RCL_EXCEPT."""
    with running_sitl(params={}, truth_log=tmp_path / "truth.npz") as vehicle:
        flight = fly(DEFAULT, vehicle.companion_url, timeout=15.0,
                     until=lambda s: s.counters.refusals >= 1 and s.clock() - s.t0 > 8.0)
    history = flight.service.machine.history
    assert flight.reason == "condition met", history
    assert State.ACTIVE not in [t.new for t in history], history
    print(f"measured: {flight.service.counters.refusals} refusal(s); said: {flight.service.last_refusal}")
    assert "COM_RCL_EXCEPT = 4" in flight.service.last_refusal
    assert "AUTO.LOITER" in flight.service.last_refusal
    truth = np.load(tmp_path / "truth.npz")
    assert not np.any(truth["custom_mode"].ravel() == PX4_OFFBOARD)


# ------------------------------------------------------------------ 4. PX4 re-enters OFFBOARD
def test_px4_reentering_offboard_by_itself_flies_the_closed_loop_law(tmp_path):
    """After an offboard-loss failsafe PX4 keeps OFFBOARD as its main state and returns to it as
    soon as set-points flow: a restarted `pilot` service's STANDBY set-points are flown at once.
    They are the NI law closed on the attitude, so with a 0.03 N m roll disturbance acting the
    vehicle stays within 2 deg of where it was (the law's standing error under it is 1.1 deg;
    zero torque open loop for the 1 s until the next 1 Hz HEARTBEAT would roll it ~45 deg)."""
    pilot = DEFAULT.with_overrides(engage=replace(DEFAULT.engage, mode="pilot"))
    with running_sitl(params={"COM_RCL_EXCEPT": 4, "COM_OBL_ACT": 1},
                      faults=["torque_step@0=0.03,0,0"], truth_log=tmp_path / "truth.npz") as vehicle:
        # the first service dies in OFFBOARD: no hand-back
        kill_once_active(default_config_path(), vehicle.companion_url, tmp_path, 1.0)
        time.sleep(1.5)                       # the failsafe: PX4 in AUTO.LOITER, main OFFBOARD
        restarted = fly(pilot, vehicle.companion_url, timeout=20, log_dir=tmp_path / "restarted",
                        until=lambda s: engaged_for(s) > 2.0)
    history = restarted.service.machine.history
    assert restarted.reason == "condition met", history
    engaged = next(t for t in history if t.new is State.ACTIVE)
    truth = np.load(tmp_path / "truth.npz")
    mode = truth["custom_mode"].ravel()
    boot = truth["time_boot_ms"].ravel() / 1000.0
    offboard = np.flatnonzero(mode == PX4_OFFBOARD)
    gaps = np.flatnonzero(np.diff(offboard) > 1)
    reentry = offboard[gaps[-1] + 1] if gaps.size else offboard[0]
    assert mode[reentry - 1] != PX4_OFFBOARD
    roll = np.degrees(truth["euler"][:, 0])
    window = (boot >= boot[reentry]) & (boot <= boot[reentry] + 1.5)
    deviation = np.abs(roll[window] - roll[reentry]).max()
    print(f"measured: roll within {deviation:.2f} deg for 1.5 s after PX4 re-entered OFFBOARD; "
          f"service ACTIVE {engaged.time - restarted.service.t0:.2f} s after its start")
    assert deviation < 2.0
    assert "OFFBOARD" in engaged.reason
    columns = read_loop_csv(next((tmp_path / "restarted").glob("ni-mav-*.csv")))
    standby = (np.array(columns["state"]) == "STANDBY") & np.isfinite(columns["latency"])
    # PX4 re-entered OFFBOARD on the STANDBY set-points, before the service saw it and went
    # ACTIVE (the CSV's boot_ms is ATTITUDE's time_boot_ms, the truth log's clock): how many
    # STANDBY samples that took depends only on when the 5 Hz mode poll fell.
    active_rows = np.flatnonzero(np.array(columns["state"]) == "ACTIVE")
    assert standby.sum() >= 1 and active_rows.size
    assert float(columns["boot_ms"][active_rows[0]]) / 1000.0 >= boot[reentry]
    # The law's output, never the exact zero torque of the old open-loop safe set-point.
    assert np.all(np.array(columns["torque_x"])[standby] != 0.0)


# ------------------------------------------------------------------ 5. stream_before_s
def test_offboard_is_requested_only_after_stream_before_s_of_setpoints(tmp_path):
    """PX4 accepts OFFBOARD on the first set-point, so nothing hides a request sent too early:
    the .tlog must show >= stream_before_s (1 s) between the first set-point and DO_SET_MODE."""
    with running_sitl() as vehicle:
        flight = fly(DEFAULT, vehicle.companion_url, log_dir=tmp_path, timeout=30,
                     until=lambda s: engaged_for(s) > 0.5)
    assert flight.reason == "condition met"
    log = mavutil.mavlink_connection(str(next(tmp_path.glob("ni-mav-*.tlog"))))
    first_setpoint = request = None
    while (message := log.recv_match()) is not None:
        kind = message.get_type()
        if kind == "SET_ACTUATOR_CONTROL_TARGET" and first_setpoint is None:
            first_setpoint = message._timestamp
        if kind == "COMMAND_LONG" and message.command == 176 and int(message.param2) == 6:
            request = message._timestamp
            break
    assert first_setpoint is not None and request is not None
    print(f"measured: OFFBOARD requested {request - first_setpoint:.3f} s after the first set-point")
    assert request - first_setpoint >= DEFAULT.engage.stream_before - 0.01


# ------------------------------------------------------------------ 6. PX4 v1.15 actuator
def test_px4_v115_refuses_actuator_output_at_configure(tmp_path):
    text = default_config_path().read_text().replace('\nmode = "auto"', '\nmode = "actuator"', 1)
    config_path = tmp_path / "actuator.toml"
    config_path.write_text(text.replace('file = "airframes/f450.toml"',
                                        f'file = "{default_config_path().parent / "airframes/f450.toml"}"'))
    with running_sitl(extra_args=["--px4-version", "1.15"], truth_log=False) as vehicle:
        process = subprocess.run(
            [sys.executable, "-m", "ni_mav", "run", str(config_path), "--connect",
             vehicle.companion_url, "--duration", "20"],
            capture_output=True, text=True, timeout=60)
    assert process.returncode == 2, process.stdout + process.stderr
    assert "[output] mode" in process.stderr and "'rates'" in process.stderr
    assert "v1.15" in process.stderr


# ------------------------------------------------------------------ 7. records on SIGKILL
def test_sigkill_loses_at_most_the_flush_interval_of_records(tmp_path):
    """What a SIGKILL loses is measured in messages, not wall time (a machine that paused the
    service before the kill must not count as a loss): every message the SITL received from the
    service must be in the service's .tlog, except those of the last flush interval."""
    import re

    with running_sitl(truth_log=False) as vehicle:
        kill_once_active(default_config_path(), vehicle.companion_url, tmp_path, 1.0)
        time.sleep(0.2)
    stopped = next(line for line in vehicle.output if line.startswith("stopped:"))
    received = int(re.search(r"companion sent \d+ received (\d+)", stopped).group(1))
    log = mavutil.mavlink_connection(str(next(tmp_path.glob("ni-mav-*.tlog"))))
    recorded = 0
    while (message := log.recv_match()) is not None:
        recorded += message.get_srcComponent() == DEFAULT.link.component_id
    rate = DEFAULT.loop.rate_hz + 6.0       # set-points, plus HEARTBEAT 1 Hz and its 5 Hz poll
    lost = (received - recorded) / rate
    print(f"measured: {received - recorded} of {received} messages sent were not in the .tlog "
          f"after the SIGKILL: {1000 * lost:.1f} ms of records")
    assert lost <= FLUSH_INTERVAL_S + 2.0 / DEFAULT.loop.rate_hz, lost


def test_px4_v115_rates_engages_and_warns_that_its_loss_action_descends(tmp_path, caplog):
    """v1.15 defaults: COM_OBL_RC_ACT = 0 (Position) is the offboard-loss action even without RC,
    and Position mode without stick input descends: the service says so at configure, sets
    COM_OF_LOSS_T and flies rates."""
    config = DEFAULT.with_overrides(output=replace(DEFAULT.output, mode="rates"))
    with caplog.at_level("INFO"):
        with running_sitl(extra_args=["--px4-version", "1.15"], truth_log=False) as vehicle:
            flight = fly(config, vehicle.companion_url, timeout=30,
                         until=lambda s: engaged_for(s) > 1.0)
    assert flight.reason == "condition met", flight.service.machine.history
    text = caplog.text
    assert "px4 v1.15.4" in text
    assert "offboard-loss action is Position (COM_OBL_RC_ACT = 0)" in text and "descends" in text
    assert "COM_OF_LOSS_T = 0.1 s read back" in text
    assert "body rates clipped to 100/100/100 deg/s" in text

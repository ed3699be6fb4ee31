"""Failsafes against the real SITL: attitude stall, autopilot reboot, and a killed service."""

from __future__ import annotations

import asyncio
import math
import os
import signal
import subprocess
import sys
import threading
import time
from dataclasses import replace

import numpy as np
import pytest
from pymavlink import mavutil

from ni_mav.config import default_config_path, load_config
from ni_mav.modes import PX4_HOLD, PX4_OFFBOARD, Px4AutoSubMode, Px4MainMode, px4_custom_mode
from ni_mav.records import read_loop_csv
from ni_mav.service.service import NiMavService
from ni_mav.service.states import State
from ni_mav.service.testing import engaged_for, fly
from sitl.testing import running_sitl

pytestmark = pytest.mark.integration

CONFIG = load_config(default_config_path())
PX4_LAND = px4_custom_mode(Px4MainMode.AUTO, Px4AutoSubMode.LAND)
#: A vehicle whose offboard-loss action is Hold (COM_OBL_ACT 1), so a failover is easy to see.
HOLD_ON_LOSS = {"COM_RCL_EXCEPT": 4, "COM_OBL_ACT": 1}


def states(service) -> list[State]:
    return [t.new for t in service.machine.history]


def reengaged(service) -> bool:
    return states(service).count(State.ACTIVE) >= 2 and engaged_for(service) > 0.5


def transition_time(flight, old: State, new: State, after: float = -math.inf) -> float:
    """Service-clock time [s since start] of the first old -> new transition after ``after``."""
    for t in flight.service.machine.history:
        moment = t.time - flight.service.t0
        if t.old is old and t.new is new and moment > after:
            return moment
    raise AssertionError(f"no {old.value} -> {new.value} in {flight.service.machine.history}")


def truth_mode_at(truth, boot_s: float) -> int:
    """SITL custom_mode at autopilot boot time ``boot_s`` [s] (first boot only)."""
    boot = truth["time_boot_ms"].ravel() / 1000.0
    index = int(np.searchsorted(boot, boot_s))
    return int(truth["custom_mode"].ravel()[index])


def test_attitude_stall_fails_safe_to_hold_then_reengages(tmp_path):
    stall_at, stall_for = 9.0, 1.0
    with running_sitl(faults=[f"attitude_stall@{stall_at}+{stall_for}"],
                      truth_log=tmp_path / "truth.npz") as vehicle:
        flight = fly(CONFIG, vehicle.companion_url, log_dir=tmp_path, until=reengaged, timeout=45)
    assert flight.reason == "condition met", flight.service.machine.history
    sequence = states(flight.service)
    first_active = sequence.index(State.ACTIVE)
    assert sequence[first_active:first_active + 4] == [State.ACTIVE, State.FAILSAFE, State.STANDBY,
                                                       State.ACTIVE]
    failsafe = next(t for t in flight.service.machine.history if t.new is State.FAILSAFE)
    assert "stale" in failsafe.reason

    columns = read_loop_csv(next(tmp_path.glob("ni-mav-*.csv")))
    state = np.array(columns["state"])
    first = int(np.flatnonzero(state == "FAILSAFE")[0])
    # Detected within one loop period of the 50 ms timeout (the latency column is the sample age).
    age = columns["latency"][first]
    period = CONFIG.loop.period
    assert CONFIG.safety.attitude_timeout < age < CONFIG.safety.attitude_timeout + period + 0.02

    # The hand-back was our HOLD request, not the autopilot's own 0.5 s stream-loss failover: we kept
    # streaming, and the SITL was in HOLD 0.3 s into the stall.
    truth = np.load(tmp_path / "truth.npz")
    assert truth_mode_at(truth, stall_at - 0.5) == PX4_OFFBOARD
    assert truth_mode_at(truth, stall_at + 0.3) == PX4_HOLD
    assert np.all(np.isfinite(np.array(columns["thrust"])[state == "FAILSAFE"]))

    # Re-engagement only after the attitude has been fresh again for reengage_delay_s.
    boot = np.array(columns["boot_ms"])
    resumed = first + int(np.flatnonzero(boot[first:] > boot[first])[0])
    back = transition_time(flight, State.FAILSAFE, State.STANDBY)
    assert back - columns["t"][resumed] >= CONFIG.safety.reengage_delay - 2 * period


def test_autopilot_reboot_fails_safe_and_reconfigures(tmp_path):
    with running_sitl(faults=["reboot@9+1"], truth_log=tmp_path / "truth.npz") as vehicle:
        flight = fly(CONFIG, vehicle.companion_url, until=reengaged, timeout=45)
    assert flight.reason == "condition met", flight.service.machine.history
    sequence = states(flight.service)
    first_active = sequence.index(State.ACTIVE)
    assert sequence[first_active:first_active + 5] == [
        State.ACTIVE, State.FAILSAFE, State.CONFIGURING, State.STANDBY, State.ACTIVE]
    assert flight.report.loop["reboots"] == 1
    reconfigure = next(t for t in flight.service.machine.history if t.old is State.FAILSAFE)
    assert "rebooted" in reconfigure.reason
    assert flight.report.attitude_rate_hz > 0.9 * CONFIG.loop.rate_hz  # asked again after the reboot
    truth = np.load(tmp_path / "truth.npz")
    boot = truth["time_boot_ms"].ravel()
    assert np.any(np.diff(boot) < -1000)  # the SITL really rebooted


class GroundStation:
    """Listens on the SITL's ground-station link: HEARTBEAT modes and STATUSTEXT, with wall times."""

    def __init__(self, url: str) -> None:
        self.connection = mavutil.mavlink_connection(url, source_system=255)
        self.events: list[tuple[float, str, object]] = []
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._listen, daemon=True)
        self._thread.start()

    def _listen(self) -> None:
        while not self._stop.is_set():
            message = self.connection.recv_match(type=["HEARTBEAT", "STATUSTEXT"], blocking=True,
                                                 timeout=0.1)
            if message is not None and message.get_srcComponent() == 1:
                value = message.custom_mode if message.get_type() == "HEARTBEAT" else message.text
                self.events.append((time.monotonic(), message.get_type(), value))

    def close(self) -> None:
        self._stop.set()
        self._thread.join(2.0)
        self.connection.close()


def test_killed_service_lets_the_autopilot_fail_over_to_land():
    """SIGKILL in OFFBOARD: PX4 v1.13 flies the frozen outputs for COM_OF_LOSS_T (which the
    service set to [safety] max_autopilot_hold_s, 0.1 s), then COM_OBL_ACT (default 0, Land),
    with PX4's own texts."""
    with running_sitl() as vehicle:
        gcs = GroundStation(vehicle.gcs_url)
        process = subprocess.Popen(
            [sys.executable, "-m", "ni_mav", "run", str(default_config_path()),
             "--connect", vehicle.companion_url],
            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
            env=dict(os.environ, PYTHONUNBUFFERED="1"))
        try:
            deadline = time.monotonic() + 30
            for line in process.stdout:
                if "-> ACTIVE" in line or time.monotonic() > deadline:
                    break
            assert "-> ACTIVE" in line, "the service never engaged"
            time.sleep(1.0)
            assert any(kind == "HEARTBEAT" and mode == PX4_OFFBOARD for _, kind, mode in gcs.events)
            killed = time.monotonic()
            process.send_signal(signal.SIGKILL)
            process.wait(5)
            time.sleep(2.5)
        finally:
            if process.poll() is None:
                process.kill()
            gcs.close()
    after = [(t - killed, kind, value) for t, kind, value in gcs.events if t > killed]
    warnings = [(dt, text) for dt, kind, text in after
                if kind == "STATUSTEXT" and "no offboard" in str(text)]
    assert warnings and warnings[0][1] == "Failsafe enabled: no RC and no offboard", after
    # COM_OF_LOSS_T = 0.1 s (simulated; generous for a loaded machine)
    assert 0.05 < warnings[0][0] < 0.6
    modes = [value for _, kind, value in after if kind == "HEARTBEAT"]
    assert modes and modes[-1] == PX4_LAND


@pytest.mark.parametrize("handoff, offboard_until, hold_from, max_tilt_deg", [
    # "level": level SET_ATTITUDE_TARGET for level_duration (1 s), then the HOLD request.
    ("level", 0.8, 1.3, 5.0),
    # "stop": one zero-torque set-point, then silence; the autopilot's own stream-loss failover
    # takes over after COM_OF_LOSS_T (0.1 s, as the service set it; open loop until then).
    ("stop", 0.05, 0.4, 15.0),
])
def test_handoff_modes(tmp_path, handoff, offboard_until, hold_from, max_tilt_deg):
    stall_at = 9.0
    config = CONFIG.with_overrides(safety=replace(CONFIG.safety, handoff=handoff, level_duration=1.0))
    with running_sitl(faults=[f"attitude_stall@{stall_at}+3"], params=HOLD_ON_LOSS,
                      truth_log=tmp_path / "truth.npz") as vehicle:
        flight = fly(config, vehicle.companion_url, log_dir=tmp_path, timeout=40,
                     until=lambda s: s.state is State.FAILSAFE and s.machine.time_in_state() > 2.0)
    assert State.FAILSAFE in states(flight.service), flight.service.machine.history
    truth = np.load(tmp_path / "truth.npz")
    assert truth_mode_at(truth, stall_at + offboard_until) == PX4_OFFBOARD
    assert truth_mode_at(truth, stall_at + hold_from) == PX4_HOLD
    boot = truth["time_boot_ms"].ravel() / 1000.0
    during = (boot > stall_at) & (boot < stall_at + 2.0)
    tilt = np.degrees(np.arccos(np.cos(truth["euler"][during, 0]) * np.cos(truth["euler"][during, 1])))
    assert tilt.max() < max_tilt_deg
    columns = read_loop_csv(next(tmp_path.glob("ni-mav-*.csv")))
    failsafe = np.array(columns["state"]) == "FAILSAFE"
    sent = np.isfinite(np.array(columns["latency"]))[failsafe]
    assert sent.all() if handoff == "level" else (sent[0] and not sent[1:].any())


class StallingService(NiMavService):
    """A service whose control loop stops ticking one second after engaging (a hung loop)."""

    stalled_at_boot_ms = None

    def _tick(self, tick):
        if self.counters.engagements == 0 or engaged_for(self) < 1.0:
            super()._tick(tick)
        elif self.stalled_at_boot_ms is None:
            self.stalled_at_boot_ms = self.vehicle.attitude.boot_ms


def test_a_stalled_control_loop_is_caught_by_the_watchdog(tmp_path):
    with running_sitl(params=HOLD_ON_LOSS, truth_log=tmp_path / "truth.npz") as vehicle:
        service = StallingService(CONFIG, connect=vehicle.companion_url)
        flight = fly(CONFIG, vehicle.companion_url, service=service, timeout=40,
                     until=lambda s: s.state is State.FAILSAFE and s.machine.time_in_state() > 1.5)
    assert flight.reason == "condition met", flight.service.machine.history
    failsafe = next(t for t in flight.service.machine.history if t.new is State.FAILSAFE)
    assert "control loop stalled" in failsafe.reason
    assert flight.report.loop["loop_stalls"] == 1
    # With COM_OF_LOSS_T at 0.1 s the autopilot's own failover (Hold here) acts even before the
    # watchdog (stall after 0.25 s) asks for HOLD: the vehicle is held either way.
    truth = np.load(tmp_path / "truth.npz")
    stalled = service.stalled_at_boot_ms / 1000.0
    assert truth_mode_at(truth, stalled - 0.1) == PX4_OFFBOARD
    assert truth_mode_at(truth, stalled + 0.45) == PX4_HOLD


class FailingLawService(NiMavService):
    """A service whose law raises one second after engaging: inside the datagram callback that
    the sample clock runs the tick in."""

    failed_at_boot_ms = None

    def _run_law(self, sample, reference):
        if self.counters.engagements and engaged_for(self) > 1.0:
            self.failed_at_boot_ms = sample.boot_ms
            raise RuntimeError("law failed")
        return super()._run_law(sample, reference)


def test_an_error_inside_the_sample_callback_stops_the_service_and_hands_back(tmp_path):
    """asyncio only logs what a callback raises; the service must stop on it and ask for HOLD,
    as for any failed task. PX4's own offboard-loss action here is Land (COM_OBL_ACT 0), so Hold
    is the service's request."""
    with running_sitl(truth_log=tmp_path / "truth.npz") as vehicle:
        service = FailingLawService(CONFIG, connect=vehicle.companion_url, log_dir=tmp_path)

        async def main():
            run = asyncio.create_task(service.run())
            done, _ = await asyncio.wait([run], timeout=40)
            assert done, "the service kept running after its law raised"
            return run.exception()
        error = asyncio.run(main())
        time.sleep(0.5)
    assert isinstance(error, ExceptionGroup)
    assert any(isinstance(e, RuntimeError) and str(e) == "law failed" for e in error.exceptions)
    assert service.state is State.STOPPED
    truth = np.load(tmp_path / "truth.npz")
    failed = service.failed_at_boot_ms / 1000.0
    assert truth_mode_at(truth, failed - 0.05) == PX4_OFFBOARD
    assert truth_mode_at(truth, failed + 0.3) == PX4_HOLD

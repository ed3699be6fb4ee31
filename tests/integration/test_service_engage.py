"""Engagement rules against the real SITL: pilot mode, auto re-engagement, an upstream reference
over MAVLink, and the velocity-free altitude hold."""

from __future__ import annotations

import math
import socket
from dataclasses import replace

import numpy as np
import pytest
from pymavlink import mavutil
from pymavlink.dialects.v20 import common as mavlink

from ni_mav.config import default_config_path, load_config, rates_config_path
from ni_mav.control.angles import euler_to_quaternion
from ni_mav.modes import Px4AutoSubMode, Px4MainMode
from ni_mav.records import read_loop_csv
from ni_mav.service.states import State
from ni_mav.service.testing import engaged_for, fly
from sitl.testing import running_sitl

pytestmark = pytest.mark.integration

CONFIG = load_config(default_config_path())


class GroundStation:
    """Switches the SITL's mode over its ground-station link, like a pilot with QGroundControl."""

    def __init__(self, url: str) -> None:
        self.connection = mavutil.mavlink_connection(url, source_system=255, source_component=190)
        self.connection.wait_heartbeat(timeout=10)

    def set_mode(self, main: int, sub: int = 0) -> None:
        self.connection.mav.command_long_send(1, 1, mavlink.MAV_CMD_DO_SET_MODE, 0,
                                              1, main, sub, 0, 0, 0, 0)

    def close(self) -> None:
        self.connection.close()


def states(service) -> list[State]:
    return [t.new for t in service.machine.history]


def transition_times(service, new: State) -> list[float]:
    return [t.time for t in service.machine.history if t.new is new]


def test_auto_mode_reengages_only_after_the_delay():
    with running_sitl() as vehicle:
        gcs = GroundStation(vehicle.gcs_url)
        switched = []

        def pilot_takes_over(service):
            if service.state is State.ACTIVE and engaged_for(service) > 1.0 and not switched:
                gcs.set_mode(Px4MainMode.AUTO, Px4AutoSubMode.LOITER)
                switched.append(service.clock())

        flight = fly(CONFIG, vehicle.companion_url, on_poll=pilot_takes_over, timeout=40,
                     until=lambda s: states(s).count(State.ACTIVE) >= 2 and engaged_for(s) > 0.5)
        gcs.close()
    assert flight.reason == "condition met", flight.service.machine.history
    left = next(t for t in flight.service.machine.history if t.old is State.ACTIVE)
    assert left.new is State.STANDBY and "left OFFBOARD" in left.reason
    back = transition_times(flight.service, State.ACTIVE)[1]
    delay = CONFIG.safety.reengage_delay
    assert delay <= back - left.time < delay + CONFIG.engage.request_timeout
    assert flight.report.loop["failsafes"] == 0


def test_pilot_mode_upstream_reference_and_altitude_hold(tmp_path):
    """Pilot engages; an upstream program steers through the companion; altitude held on z alone.

    The plant is 5 % heavier than the airframe file says: hover thrust alone would sink metres in
    these seconds; the NI altitude loop holds with its DC offset -dF / (k_z - 1/phi_z).
    """
    config = CONFIG.with_overrides(
        engage=replace(CONFIG.engage, mode="pilot"),
        reference=replace(CONFIG.reference, mode="mavlink"),
        thrust=replace(CONFIG.thrust, mode="altitude"))
    roll_target = math.radians(10.0)
    upstream = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    program = mavlink.MAVLink(None, srcSystem=1, srcComponent=195)
    timeline = {}

    mass_error = 0.05
    with running_sitl(truth_log=tmp_path / "truth.npz", faults=[f"mass_scale@0={1 + mass_error}"]) as vehicle:
        gcs = GroundStation(vehicle.gcs_url)
        port = int(vehicle.companion_url.rsplit(":", 1)[1])

        def script(service):
            now = service.clock()
            if service.state is State.STANDBY and "standby" not in timeline:
                timeline["standby"] = now
            if "standby" in timeline and now - timeline["standby"] > 3.0 and "pilot" not in timeline:
                assert service.counters.requests == 0  # pilot mode never asks for OFFBOARD
                gcs.set_mode(Px4MainMode.OFFBOARD)
                timeline["pilot"] = now
            if service.state is State.ACTIVE and 0.5 < engaged_for(service) < 3.0:
                q = euler_to_quaternion((roll_target, 0.0, service.vehicle.attitude.euler[2]))
                upstream.sendto(program.set_attitude_target_encode(
                    0, 1, 191, 7, list(q), 0, 0, 0, 0.9).pack(program), ("127.0.0.1", port))
            if service.state is State.ACTIVE and engaged_for(service) > 5.0 and "hold" not in timeline:
                gcs.set_mode(Px4MainMode.AUTO, Px4AutoSubMode.LOITER)
                timeline["hold"] = now

        flight = fly(config, vehicle.companion_url, log_dir=tmp_path, on_poll=script, timeout=45,
                     until=lambda s: "hold" in timeline and s.clock() - timeline["hold"] > 3.5)
        gcs.close()
    sequence = states(flight.service)
    assert sequence.count(State.ACTIVE) == 1 and sequence[-2:] == [State.STANDBY, State.STOPPED]
    assert flight.report.loop["requests"] == 0
    assert flight.report.loop["failsafes"] == 0

    columns = read_loop_csv(next(tmp_path.glob("ni-mav-*.csv")))
    active = np.array(columns["state"]) == "ACTIVE"
    t = np.array(columns["t"])
    t_active = t - t[np.flatnonzero(active)[0]]
    ref_roll = np.array(columns["ref_roll"])
    steering = active & (t_active > 1.5) & (t_active < 3.0)
    assert np.allclose(ref_roll[steering], roll_target, atol=1e-4)
    roll = np.array(columns["roll"])
    assert abs(np.mean(roll[active & (t_active > 2.0) & (t_active < 3.0)]) - roll_target) < math.radians(1.5)
    silent = active & (t_active > 3.0 + config.reference.mavlink_timeout + 0.1) & (t_active < 5.0)
    assert np.allclose(ref_roll[silent], 0.0) and np.allclose(np.array(columns["ref_pitch"])[silent], 0.0)

    truth = np.load(tmp_path / "truth.npz")
    boot = truth["time_boot_ms"].ravel()
    flown = (boot >= np.array(columns["boot_ms"])[active][0]) & (boot <= np.array(columns["boot_ms"])[active][-1])
    height = -truth["position"][flown, 2] + truth["position"][flown, 2][0]
    thrust = config.thrust
    offset = -mass_error * config.airframe.hover_thrust / (thrust.altitude_kp - 1 / thrust.altitude_phi)
    assert np.max(np.abs(height)) < 2.5 * abs(offset), "the altitude hold let the height wander"
    assert np.mean(height[-250:]) == pytest.approx(offset, rel=0.5)


def test_ardupilot_engages_in_guided_nogps_and_hands_back_to_brake(tmp_path):
    """ArduCopter ignores SET_ACTUATOR_CONTROL_TARGET: fly body rates, in GUIDED_NOGPS. With the
    SITL's throttle low (as ArduPilot's own SITL) and a position estimate, "auto" hands back to
    BRAKE, which holds without a pilot."""
    config = load_config(rates_config_path("ardupilot"))
    with running_sitl(autopilot="ardupilot", truth_log=tmp_path / "truth.npz") as vehicle:
        flight = fly(config, vehicle.companion_url, timeout=40, until=lambda s: engaged_for(s) > 2.0)
    assert flight.reason == "condition met", flight.service.machine.history
    assert flight.service.profile.name == "ardupilot"
    engaged = next(t for t in flight.service.machine.history if t.new is State.ACTIVE)
    assert "GUIDED_NOGPS" in engaged.reason
    left = next(t for t in flight.service.machine.history if t.old is State.ACTIVE)
    assert "BRAKE" in left.reason
    assert flight.report.attitude_rate_hz > 0.9 * config.loop.rate_hz  # ArduPilot streams on request
    assert int(np.load(tmp_path / "truth.npz")["custom_mode"].ravel()[-1]) == 17  # BRAKE

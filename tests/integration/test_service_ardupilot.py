"""The service flies the SITL's ArduCopter flavour over real loopback UDP: GUIDED_NOGPS with
SET_ATTITUDE_TARGET, both thrust semantics, pilot take-over and the watchdog's hand-back.

Tracking is measured on the SITL's ground truth (its truth log, lined up with the service's loop
CSV through ATTITUDE.time_boot_ms). A second MAVLink client on the SITL's ground-station port
plays the pilot / ground station: it sets GUID_OPTIONS, switches modes and reads SYS_STATUS,
whose ``errors_count1`` counts the SET_ATTITUDE_TARGET messages ArduCopter would reject
(``errors_count4`` the ones ignored outside the guided modes).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace

import numpy as np
import pytest
from pymavlink import mavutil
from pymavlink.dialects.v20 import common as mavlink

from ni_mav.bench.metrics import centred_mean, overshoot, rise_time, settling_time
from ni_mav.config import ScriptStep, default_config_path, load_config
from ni_mav.records import read_loop_csv
from ni_mav.service.ardupilot.target import message_problems
from ni_mav.service.ardupilot.thrust import ThrustSemantics
from ni_mav.service.safety import Fault
from ni_mav.service.states import State
from ni_mav.service.testing import engaged_for, fly
from sitl.testing import mavlink_client, running_sitl, send_command, wait_message

pytestmark = pytest.mark.integration

DEFAULT = load_config(default_config_path())
#: Gains for body-rate set-points (the autopilot's gyro rate loop adds damping), as for PX4.
#: The body-rate gains certified on ArduCopter's default rate loop (configs/ni-f450-ardupilot.toml;
#: PX4's certifies them too). Yaw is soft there: a stiffer yaw law limit-cycles on ArduCopter.
ARDUPILOT_CONTROLLER = load_config(default_config_path().parent / "ni-f450-ardupilot.toml").controller
RATES_GAINS = dict(kp=ARDUPILOT_CONTROLLER.kp, gamma=tuple(np.diag(ARDUPILOT_CONTROLLER.gamma_matrix)),
                   phi=ARDUPILOT_CONTROLLER.phi)
STEP = math.radians(20.0)
STEP_AT = 1.0          # s after engagement
HOLD_FOR = 4.0         # s of the step measured
GUIDED_NOGPS, ALT_HOLD, LOITER = 20, 2, 5


def step_config(thrust_mode: str = "hover", **sections):
    """Rates output, a 20 deg roll step 1 s after engagement."""
    controller = replace(DEFAULT.controller, kp=RATES_GAINS["kp"], phi=RATES_GAINS["phi"],
                         gamma=tuple(tuple(row) for row in np.diag(RATES_GAINS["gamma"])))
    reference = replace(DEFAULT.reference, mode="script",
                        script=(ScriptStep(0.0, (0.0, 0.0, 0.0)), ScriptStep(STEP_AT, (STEP, 0.0, 0.0))))
    values = dict(controller=controller, output=replace(DEFAULT.output, mode="rates"),
                  reference=reference, thrust=replace(DEFAULT.thrust, mode=thrust_mode))
    values.update(sections)
    return DEFAULT.with_overrides(**values)


@dataclass
class Gcs:
    """The second client: drained without blocking from the service's poll callback."""

    conn: object
    modes: list = field(default_factory=list)   # (service clock [s], custom_mode) per HEARTBEAT

    def drain(self, now: float) -> None:
        while (message := self.conn.recv_match(blocking=False)) is not None:
            if message.get_type() == "HEARTBEAT" and message.get_srcComponent() == 1:
                self.modes.append((now, int(message.custom_mode)))

    def set_mode(self, custom_mode: int) -> None:
        self.conn.mav.command_long_send(1, 1, mavlink.MAV_CMD_DO_SET_MODE, 0,
                                        mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, custom_mode,
                                        0, 0, 0, 0, 0)

    @property
    def mode(self) -> int | None:
        return self.modes[-1][1] if self.modes else None


def gcs_for(vehicle) -> Gcs:
    conn = mavlink_client(vehicle.gcs_url)
    assert conn.wait_heartbeat(timeout=10) is not None
    return Gcs(conn)


def set_guid_options(gcs: Gcs, value: int) -> None:
    gcs.conn.mav.param_set_send(1, 1, b"GUID_OPTIONS", float(value), mavlink.MAV_PARAM_TYPE_INT32)
    echo = wait_message(gcs.conn, "PARAM_VALUE", 3.0, lambda m: m.param_id == "GUID_OPTIONS")
    assert echo is not None and echo.param_value == value


def sys_status(gcs: Gcs):
    ack = send_command(gcs.conn, mavlink.MAV_CMD_REQUEST_MESSAGE, mavlink.MAVLINK_MSG_ID_SYS_STATUS)
    assert ack is not None and ack.result == mavlink.MAV_RESULT_ACCEPTED
    return wait_message(gcs.conn, "SYS_STATUS", 3.0)


def records(flight, suffix: str):
    return next(p for p in flight.report.records if p.suffix == suffix)


def sent_attitude_targets(flight) -> list:
    """Every SET_ATTITUDE_TARGET the service sent, read back from its tlog."""
    log = mavutil.mavlink_connection(str(records(flight, ".tlog")))
    sent = []
    while (message := log.recv_match(type="SET_ATTITUDE_TARGET")) is not None:
        if message.get_srcComponent() == DEFAULT.link.component_id:
            sent.append(message)
    return sent


def assert_every_target_acceptable(flight) -> list:
    sent = sent_attitude_targets(flight)
    assert len(sent) > 500
    for message in sent:
        assert message.type_mask & 7 in (0, 7), f"partial rate mask {message.type_mask}"
        assert not message.type_mask & 64, "throttle ignored"
        assert message_problems(message) == []
    return sent


@dataclass(frozen=True)
class StepMetrics:
    rise: float
    settling: float | None
    overshoot: float
    final_error_deg: float
    height_change: float

    def line(self) -> str:
        settling = "never" if self.settling is None else f"{self.settling:.2f} s"
        return (f"rise {self.rise:.3f} s, 2% settling {settling}, overshoot {100 * self.overshoot:.1f}%, "
                f"final error {self.final_error_deg:+.2f} deg, height change {self.height_change:+.3f} m")


#: The vehicle's true roll carries about +-0.4 deg of jitter (the loop answering the SITL's 0.1 deg
#: attitude noise), as wide as the 2 % band of a 20 deg step (0.4 deg): settling is measured on
#: the roll's centred 0.1 s mean, so that one sample at the noise floor (seen: 0.409 deg, 3.95 s
#: after the step, in an otherwise 0.45 s settling) does not decide it. Rise and overshoot use
#: the raw roll.
SETTLING_SMOOTHING_S = 0.1


def step_metrics(flight, truth) -> StepMetrics:
    """The 20 deg roll step on the true attitude, over HOLD_FOR s from the reference change."""
    columns = read_loop_csv(records(flight, ".csv"))
    reference = np.nan_to_num(np.asarray(columns["ref_roll"], dtype=float))
    boot = np.asarray(columns["boot_ms"], dtype=float) / 1000.0
    t_step = boot[np.flatnonzero(reference > STEP / 2)[0]]
    t_truth = truth["time_boot_ms"].ravel() / 1000.0
    window = (t_truth >= t_step) & (t_truth <= t_step + HOLD_FOR)
    t, roll = t_truth[window], truth["euler"][window, 0]
    target = np.full_like(t, STEP)
    height = -truth["position"][:, 2]
    engaged = (t_truth >= t_step - STEP_AT) & (t_truth <= t_step + HOLD_FOR)
    smoothed = centred_mean(t, roll, SETTLING_SMOOTHING_S)
    return StepMetrics(rise_time(t, roll, target), settling_time(t, smoothed, target),
                       overshoot(t, roll, target),
                       math.degrees(float(np.mean(roll[t > t[-1] - 0.5])) - STEP),
                       float(np.max(np.abs(height[engaged] - height[engaged][0]))))


def fly_step(vehicle, gcs: Gcs, config, tmp_path):
    flight = fly(config, vehicle.companion_url, log_dir=tmp_path, timeout=40,
                 on_poll=lambda s: gcs.drain(s.clock()),
                 until=lambda s: engaged_for(s) > STEP_AT + HOLD_FOR + 0.2)
    assert flight.reason == "condition met", flight.service.machine.history
    assert flight.report.loop["failsafes"] == 0
    assert flight.service.profile.name == "ardupilot"
    return flight


def assert_tracked(metrics: StepMetrics) -> None:
    report = metrics.line()
    print(report)
    assert metrics.settling is not None and metrics.settling < 2.0, report
    assert metrics.overshoot < 0.10, report
    assert abs(metrics.final_error_deg) < 0.5, report


def test_roll_step_in_rates_mode_climb_rate_semantics_altitude_held(tmp_path):
    """GUID_OPTIONS = 0: thrust is a climb rate; the velocity-free altitude hold sends ~0.5."""
    config = step_config(thrust_mode="altitude")
    with running_sitl(autopilot="ardupilot", truth_log=tmp_path / "truth.npz") as vehicle:
        gcs = gcs_for(vehicle)
        set_guid_options(gcs, 0)
        flight = fly_step(vehicle, gcs, config, tmp_path)
        status = sys_status(gcs)
    assert flight.service.configurator.thrust_semantics is ThrustSemantics.CLIMB_RATE
    metrics = step_metrics(flight, np.load(tmp_path / "truth.npz"))
    assert_tracked(metrics)
    assert metrics.height_change < 0.15, metrics.line()
    assert status.errors_count1 == 0, "ArduCopter rejected set-points"
    sent = assert_every_target_acceptable(flight)
    assert {m.type_mask for m in sent} == {128}          # rates only, never a partial mask
    columns = read_loop_csv(records(flight, ".csv"))
    active = np.array(columns["state"]) == "ACTIVE"
    thrust = np.asarray(columns["thrust"], dtype=float)[active]
    assert np.all(np.abs(thrust - 0.5) < 0.1), "a climb-rate demand above 0.2 m/s was sent"
    engaged = next(t for t in flight.service.machine.history if t.new is State.ACTIVE)
    assert "GUIDED_NOGPS" in engaged.reason


def test_roll_step_in_rates_mode_thrust_semantics(tmp_path):
    """GUID_OPTIONS = 8: thrust is thrust, from the service's NI altitude hold, *not*
    tilt-compensated: ArduPilot's angle boost does that. Compensating twice would hold the
    height m g (1/cos 20 deg - 1) / (k_z - 1/phi_z) = 0.44 m high while rolled (no integrator)."""
    config = step_config(thrust_mode="altitude")
    with running_sitl(autopilot="ardupilot", truth_log=tmp_path / "truth.npz") as vehicle:
        gcs = gcs_for(vehicle)
        set_guid_options(gcs, 8)
        flight = fly_step(vehicle, gcs, config, tmp_path)
        status = sys_status(gcs)
    assert flight.service.configurator.thrust_semantics is ThrustSemantics.THRUST
    metrics = step_metrics(flight, np.load(tmp_path / "truth.npz"))
    assert_tracked(metrics)
    assert status.errors_count1 == 0
    assert_every_target_acceptable(flight)
    columns = read_loop_csv(records(flight, ".csv"))
    active = np.array(columns["state"]) == "ACTIVE"
    tilted = active & (np.abs(np.asarray(columns["roll"], dtype=float)) > math.radians(15))
    thrust = np.asarray(columns["thrust"], dtype=float)
    assert tilted.sum() > 100
    # Near the level hover thrust even at 20 deg (1/cos 20 deg = 1.064 would be 0.232).
    assert np.mean(thrust[tilted]) == pytest.approx(DEFAULT.airframe.hover_throttle, abs=0.008)
    assert metrics.height_change < 0.15, metrics.line()


def test_px4_rates_step_measured_the_same_way(tmp_path):
    """The same config and measurement on the PX4 flavour (rates through MC_*RATE_P), for the
    side-by-side table in docs/service.md."""
    config = step_config(thrust_mode="hover")
    with running_sitl(autopilot="px4", truth_log=tmp_path / "truth.npz") as vehicle:
        gcs = gcs_for(vehicle)
        flight = fly(config, vehicle.companion_url, log_dir=tmp_path, timeout=40,
                     on_poll=lambda s: gcs.drain(s.clock()),
                     until=lambda s: engaged_for(s) > STEP_AT + HOLD_FOR + 0.2)
    assert flight.reason == "condition met", flight.service.machine.history
    assert flight.service.profile.name == "px4" and flight.report.loop["failsafes"] == 0
    assert_tracked(step_metrics(flight, np.load(tmp_path / "truth.npz")))
    # Read from the vehicle (MC_*RATE_P, float32 on the wire): PX4's defaults, the config's fallback.
    assert flight.service.encoder.rate_p.tolist() == pytest.approx(list(DEFAULT.output.rate_loop_p),
                                                                   abs=1e-6)


def test_leaving_guided_nogps_stops_the_ni_output(tmp_path):
    """The pilot switches to LOITER from a second client: ACTIVE ends; no re-engagement while
    the re-engage delay runs."""
    config = step_config(safety=replace(DEFAULT.safety, reengage_delay=30.0))
    switched = {}

    def on_poll(service):
        gcs.drain(service.clock())
        if engaged_for(service) > 1.5 and "at" not in switched:
            switched["at"] = service.clock()
            gcs.set_mode(LOITER)

    with running_sitl(autopilot="ardupilot", truth_log=False) as vehicle:
        gcs = gcs_for(vehicle)
        flight = fly(config, vehicle.companion_url, log_dir=tmp_path, timeout=40, on_poll=on_poll,
                     until=lambda s: "at" in switched and s.clock() - switched["at"] > 2.5)
    history = flight.service.machine.history
    left = next(t for t in history if t.old is State.ACTIVE)
    assert left.new is State.STANDBY and "now LOITER" in left.reason, history
    assert left.time - switched["at"] < 1.5
    assert [t.new for t in history].count(State.ACTIVE) == 1
    assert gcs.mode == LOITER
    columns = read_loop_csv(records(flight, ".csv"))
    states = np.array(columns["state"])
    assert np.all(states[np.flatnonzero(states == "ACTIVE")[-1] + 1:] != "ACTIVE")


def test_attitude_stall_hands_back_to_the_configured_mode(tmp_path):
    """The watchdog: ATTITUDE stops for 1 s -> FAILSAFE -> ALT_HOLD (a fixed
    ardupilot_handoff_mode), reported by the SITL."""
    config = step_config(safety=replace(DEFAULT.safety, ardupilot_handoff_mode=ALT_HOLD))
    with running_sitl(autopilot="ardupilot", faults=["attitude_stall@9+1"],
                      truth_log=tmp_path / "truth.npz") as vehicle:
        gcs = gcs_for(vehicle)
        flight = fly(config, vehicle.companion_url, log_dir=tmp_path, timeout=40,
                     on_poll=lambda s: gcs.drain(s.clock()),
                     until=lambda s: s.counters.failsafes > 0 and gcs.mode == ALT_HOLD)
    assert flight.reason == "condition met", flight.service.machine.history
    failsafe = next(t for t in flight.service.machine.history if t.new is State.FAILSAFE)
    assert failsafe.old is State.ACTIVE and Fault.STALE_ATTITUDE.value in failsafe.reason
    assert [mode for _, mode in gcs.modes].count(GUIDED_NOGPS) > 0
    assert int(np.load(tmp_path / "truth.npz")["custom_mode"].ravel()[-1]) == ALT_HOLD


def test_actuator_output_is_refused_on_ardupilot(tmp_path):
    """[output] mode = "actuator" with autopilot "auto": refused when the HEARTBEAT says ArduPilot."""
    config = DEFAULT.with_overrides(output=replace(DEFAULT.output, mode="actuator"))
    with running_sitl(autopilot="ardupilot", truth_log=False) as vehicle:
        flight = fly(config, vehicle.companion_url, log_dir=tmp_path, timeout=20,
                     until=lambda s: s.error is not None)
    assert flight.reason == "condition met"
    assert "[output] mode" in str(flight.service.error) and "actuator" in str(flight.service.error)
    assert flight.service.machine.history[-1].new is State.STOPPED
    assert State.ACTIVE not in [t.new for t in flight.service.machine.history]
    assert flight.report.loop["requests"] == 0

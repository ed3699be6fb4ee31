"""The offline closed loop: timing (ZOH, compute delay), the gyro rule, and real flights."""

from __future__ import annotations

import math

import numpy as np
import pytest

from ni_mav.config import load_config
from ni_mav.control.angles import wrap_pi
from ni_mav.control.ni import NIAttitudeController
from ni_mav.control.px4_cascade import Px4Cascade
from sitl.vehicle.faults import FaultEvent, FaultSchedule
from sitl.harness.harness import RateSetpointAdapter, run_batch, run_closed_loop
from sitl.vehicle.plants import make_plant
from sitl.harness.scenarios import Hold, Scenario, get_scenario
from sitl.vehicle.sensors import SensorConfig

RATE_HZ = 250.0


@pytest.fixture(scope="module")
def config(default_config_path):
    return load_config(default_config_path)


@pytest.fixture(scope="module")
def airframe(config):
    return config.airframe


def ni_controller(config, rate_hz=RATE_HZ):
    return NIAttitudeController.from_config(config.controller, rate_hz)


class RecordingPlant:
    """A real plant that also records every command it is stepped with (a spy, not a mock)."""

    def __init__(self, plant):
        self.plant = plant
        self.name = plant.name
        self.steps = []            # (start time, motors, torque disturbance)

    def initial_state(self, **kwargs):
        return self.plant.initial_state(**kwargs)

    def step(self, state, command, dt):
        self.steps.append((state.time, np.array(command.motors),
                           np.array(command.torque_disturbance)))
        return self.plant.step(state, command, dt)


class ScriptedController:
    """Torque depends only on the sample count (distinct every sample), so delays are visible."""

    rate_hz = RATE_HZ

    def __init__(self):
        self.calls = 0
        self.seen = []

    def reset(self):
        self.calls = 0
        self.seen = []

    def update(self, attitude, reference):
        self.seen.append(np.array(attitude))
        self.calls += 1
        return np.array([0.02 * math.sin(0.3 * self.calls), 0.01 * math.cos(0.2 * self.calls), 0.0])


class SpyNI(NIAttitudeController):
    """The real NI law, recording how the harness calls it."""

    def reset(self, filter_state=None):
        super().reset(filter_state)
        self.calls = []

    def update(self, *args, **kwargs):
        self.calls.append((len(args), dict(kwargs)))
        return super().update(*args, **kwargs)


def spy_ni(config):
    c = config.controller
    return SpyNI(c.kp, c.gamma, c.phi, RATE_HZ, torque_limit=c.torque_limit,
                 discretisation=c.discretisation)


# ------------------------------------------------------------------------- timing
def test_run_is_in_simulated_time_with_one_row_per_sample(config, airframe):
    scenario = get_scenario("roll-step")
    trace = run_closed_loop(ni_controller(config), "builtin", airframe, scenario)
    assert trace.t.size == round(scenario.duration * RATE_HZ)
    np.testing.assert_allclose(np.diff(trace.t), 1.0 / RATE_HZ)
    assert not trace.diverged
    for name in trace.ARRAYS:
        assert getattr(trace, name).shape[0] == trace.t.size


@pytest.mark.parametrize("delay", [0, 1, 2])
def test_torque_takes_effect_delay_samples_after_it_is_computed(config, airframe, delay):
    controller = ScriptedController()
    scenario = Scenario("hold", "level hold", 0.2, Hold(), axis=0)
    trace = run_closed_loop(controller, "builtin", airframe, scenario, compute_delay_samples=delay)
    cmd, applied = trace.torque_cmd, trace.torque_applied
    np.testing.assert_allclose(applied[delay:], cmd[:cmd.shape[0] - delay], atol=1e-9)
    np.testing.assert_allclose(applied[:delay], 0.0, atol=1e-9)
    assert np.all(np.abs(np.diff(cmd[:, 0])) > 1e-6)       # a distinct torque every sample


def test_motor_commands_change_only_at_sample_instants(config, airframe):
    plant = RecordingPlant(make_plant("builtin", airframe))
    scenario = Scenario("hold", "level hold", 0.2, Hold(), axis=0)
    trace = run_closed_loop(ScriptedController(), plant, airframe, scenario, physics_rate_hz=1000.0)
    assert trace.physics_rate_hz == pytest.approx(1000.0)
    times = np.array([step[0] for step in plant.steps])
    motors = np.array([step[1] for step in plant.steps])
    assert len(plant.steps) == 4 * trace.t.size
    changes = np.flatnonzero(np.any(motors[1:] != motors[:-1], axis=1)) + 1
    assert changes.size > 10
    phase = (times[changes] * RATE_HZ) % 1.0
    assert np.all(np.minimum(phase, 1.0 - phase) < 1e-6)   # every change at some t_k
    np.testing.assert_allclose(motors[::4], trace.motors)


def test_the_controller_sees_the_estimate_and_the_latency(config, airframe):
    controller = ScriptedController()
    sensors = SensorConfig(attitude_source="external", attitude_noise=0.0, attitude_latency=0.020)
    scenario = get_scenario("roll-step").with_(duration=1.0)
    trace = run_closed_loop(controller, "builtin", airframe, scenario, sensors=sensors)
    lag = round(0.020 * RATE_HZ)
    np.testing.assert_allclose(np.array(controller.seen), trace.attitude_measured)
    np.testing.assert_allclose(trace.attitude_measured[lag:], trace.attitude_true[:-lag], atol=1e-9)


def test_a_stalled_attitude_stream_repeats_the_last_estimate(config, airframe):
    stall = FaultEvent(at=0.4, kind="attitude_stall", duration=0.1)
    scenario = get_scenario("roll-step").with_(duration=0.8)
    trace = run_closed_loop(ni_controller(config), "builtin", airframe, scenario,
                            faults=FaultSchedule([stall]))
    k0, k1 = round(0.4 * RATE_HZ), round(0.5 * RATE_HZ)
    held = trace.attitude_measured[k0:k1]
    np.testing.assert_allclose(held, np.broadcast_to(trace.attitude_measured[k0 - 1], held.shape))
    assert np.ptp(trace.attitude_true[k0:k1, 0]) > math.radians(1.0)   # the vehicle still moved
    assert not np.allclose(trace.attitude_measured[k1], trace.attitude_measured[k0 - 1])


# ------------------------------------------------------------------------- the gyro rule
def test_the_ni_law_never_receives_gyro_data(config, airframe):
    controller = spy_ni(config)
    run_closed_loop(controller, "builtin", airframe, get_scenario("roll-step").with_(duration=0.5),
                    sensors=SensorConfig())
    assert len(controller.calls) == round(0.5 * RATE_HZ)
    assert all(args == 2 and kwargs == {} for args, kwargs in controller.calls)


def test_rates_path_keeps_the_gyro_in_the_autopilot_rate_loop(config, airframe):
    ni = spy_ni(config)
    adapter = RateSetpointAdapter.px4(ni, airframe, rate_loop_hz=1000.0)
    gyro_reads = []
    original = adapter.rate_control.update

    def spying_update(rate_setpoint, rate, landed=False):
        gyro_reads.append(np.array(rate))
        return original(rate_setpoint, rate, landed)

    adapter.rate_control.update = spying_update
    trace = run_closed_loop(adapter, "builtin", airframe, get_scenario("roll-step"))
    assert all(args == 2 and kwargs == {} for args, kwargs in ni.calls)
    assert len(gyro_reads) == 4 * trace.t.size                # the rate loop at 1 kHz
    assert not trace.diverged
    error = trace.error[:, 0]
    # PX4's quad_x unit is sqrt(2) x the one-side-full torque, so MC_ROLLRATE_P damps the loop
    # sqrt(2) x harder than the project's old unit did: the default (actuator-mode) gains crawl
    # in on this path (2.5 deg left at 2.0 s, 1.5 deg at 2.5 s). Rates-mode gains are the
    # control-quality issue's; here the loop must converge.
    assert np.max(np.abs(error[trace.t >= 2.5])) < math.radians(2.0)


# ------------------------------------------------------------------------- flights
def test_default_config_settles_a_20_deg_roll_step(config, airframe):
    scenario = get_scenario("roll-step")
    trace = run_closed_loop(ni_controller(config), "builtin", airframe, scenario,
                            sensors=SensorConfig())
    after = trace.t >= scenario.event_time + 1.5
    assert not trace.diverged and not trace.metrics().diverged
    assert np.max(np.abs(trace.error[after, 0])) < math.radians(2.0)


def test_step_metrics_match_the_trace(config, airframe):
    scenario = get_scenario("roll-step")
    trace = run_closed_loop(ni_controller(config), "builtin", airframe, scenario,
                            sensors=SensorConfig.ideal())
    metrics = trace.metrics()
    target = math.radians(20.0)
    roll = trace.attitude_true[:, 0]
    assert metrics.kind == "step" and metrics.axis == "roll" and not metrics.diverged
    assert metrics.settling_time is not None and metrics.settling_time <= 1.5
    band = np.abs(roll - target) > 0.02 * target
    last_outside = trace.t[np.flatnonzero(band)[-1]] - scenario.event_time
    assert last_outside <= metrics.settling_time <= last_outside + 1.0 / RATE_HZ
    assert metrics.overshoot == pytest.approx((roll.max() - target) / target, rel=1e-6)
    assert metrics.rise_time is not None and 0.0 < metrics.rise_time < metrics.settling_time
    assert metrics.peak_error == pytest.approx(target, rel=1e-3)
    assert metrics.peak_torque == pytest.approx(np.max(np.abs(trace.torque_cmd[:, 0])))
    at_limit = np.abs(trace.torque_cmd[:, 0]) >= trace.torque_limit[0] * (1 - 1e-9)
    assert at_limit.any() and np.all(trace.saturated[at_limit, 0])   # the step saturates briefly
    assert metrics.time_in_saturation == pytest.approx(at_limit.sum() / RATE_HZ, abs=1.5 / RATE_HZ)
    others = trace.metrics(1)
    assert others.kind == "hold" and others.settling_time is None
    assert others.peak_error < math.radians(1.0)          # pitch barely moved


def test_disturbance_step_leaves_the_error_the_stiffness_predicts(config, airframe):
    scenario = get_scenario("disturbance-step")
    trace = run_closed_loop(ni_controller(config), "builtin", airframe, scenario,
                            sensors=SensorConfig())
    c = config.controller
    stiffness = c.kp[0] - 1.0 / c.phi[0]          # DC: tau = -(kp - 1/phi) e
    predicted = 0.2 / stiffness
    metrics = trace.metrics()
    assert not metrics.diverged
    assert metrics.steady_state_error == pytest.approx(predicted, rel=0.3)
    assert np.all(trace.disturbance[trace.t >= scenario.event_time, 0] == pytest.approx(0.2))


def test_yaw_wrap_turns_the_short_way(config, airframe):
    scenario = get_scenario("yaw-wrap")
    trace = run_closed_loop(ni_controller(config), "builtin", airframe, scenario,
                            sensors=SensorConfig())
    yaw = trace.attitude_true[:, 2]
    to_target = np.abs(wrap_pi(yaw - math.radians(-170.0)))
    assert np.max(to_target) < math.radians(25.0)
    assert np.min(np.abs(yaw)) > math.radians(150.0)          # never swings through 0
    assert to_target[-1] < math.radians(1.0)
    metrics = trace.metrics()
    assert metrics.settling_time is not None and not metrics.diverged


def test_px4_cascade_flies_the_step_through_the_same_harness(config, airframe):
    limit = config.controller.torque_limit
    controller = Px4Cascade.from_airframe(airframe, RATE_HZ, torque_limit=limit)
    gyros = []
    original = controller.update

    def recording_update(attitude, reference, gyro=None):
        gyros.append(gyro)
        return original(attitude, reference, gyro)

    controller.update = recording_update
    trace = run_closed_loop(controller, "builtin", airframe, get_scenario("roll-step"),
                            sensors=SensorConfig())
    metrics = trace.metrics()
    assert not metrics.diverged and metrics.settling_time is not None
    assert np.max(np.abs(trace.error[trace.t >= 2.5, 0])) < math.radians(2.0)
    assert len(gyros) == trace.t.size and all(g is not None and g.shape == (3,) for g in gyros)


def test_uncertified_gains_diverge_and_stop_early(config, airframe):
    c = config.controller
    unstable = NIAttitudeController(c.kp, c.gamma, 0.5 / np.asarray(c.kp), RATE_HZ,
                                    torque_limit=c.torque_limit)       # phi kp = 0.5 < 1
    scenario = get_scenario("roll-step").with_(duration=10.0)
    trace = run_closed_loop(unstable, "builtin", airframe, scenario)
    assert trace.diverged and trace.metrics().diverged
    assert trace.t[-1] < scenario.duration - 1.0


def test_rate_must_match_the_controller(config, airframe):
    with pytest.raises(ValueError, match="250"):
        run_closed_loop(ni_controller(config), "builtin", airframe,
                        get_scenario("roll-step").with_(rate_hz=100.0))


def test_scenario_plant_overrides_reach_the_plant(config, airframe):
    heavy = get_scenario("roll-step").with_(plant={"inertia_scale": 2.0}, duration=1.0)
    light = get_scenario("roll-step").with_(duration=1.0)
    slow = run_closed_loop(ni_controller(config), "builtin", airframe, heavy)
    fast = run_closed_loop(ni_controller(config), "builtin", airframe, light)
    k = round((light.event_time + 0.05) * RATE_HZ)          # 50 ms into the step
    assert 0.0 < slow.attitude_true[k, 0] < 0.8 * fast.attitude_true[k, 0]
    with pytest.raises(ValueError, match="inertia_scale"):
        run_closed_loop(ni_controller(config), make_plant("builtin", airframe), airframe, heavy)


def test_trace_round_trips_through_npz(config, airframe, tmp_path):
    trace = run_closed_loop(ni_controller(config), "builtin", airframe,
                            get_scenario("roll-step").with_(duration=0.4))
    path = trace.to_npz(tmp_path / "run.npz")
    with np.load(path) as data:
        for name in trace.ARRAYS:
            np.testing.assert_array_equal(data[name], getattr(trace, name))
        assert str(data["scenario"]) == trace.scenario.name
        assert float(data["rate_hz"]) == RATE_HZ


def test_progress_reports_up_to_one(config, airframe):
    seen = []
    run_closed_loop(ni_controller(config), "builtin", airframe,
                    get_scenario("roll-step").with_(duration=0.4), progress=seen.append)
    assert seen == sorted(seen) and seen[-1] == pytest.approx(1.0) and len(seen) >= 10


def test_batch_runs_match_single_runs(config, airframe):
    scenario = get_scenario("roll-step").with_(duration=0.4)
    jobs = [dict(controller=ni_controller(config), plant="builtin", airframe=airframe,
                 scenario=scenario, sensors=SensorConfig(), seed=seed) for seed in (1, 2)]
    batch = run_batch(jobs, processes=2)
    single = run_closed_loop(**jobs[1])
    np.testing.assert_array_equal(batch[1].attitude_true, single.attitude_true)
    assert not np.array_equal(batch[0].attitude_measured, batch[1].attitude_measured)  # 2 seeds

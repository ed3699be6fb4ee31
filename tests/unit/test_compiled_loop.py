"""sitl.harness.compiled: one compiled vehicle flies the scalar harness's run.

The NI law's run agrees to 1e-9 rad. PX4's cascade agrees to 2e-5 rad: its laws alone are
bit-identical (``test_compiled_laws.py``), but the scalar harness mixes and converts with numpy's
BLAS products, whose rounding differs from the kernel's in the last bit, and the cascade's rate
integrators and the yaw-weighted ``acos`` carry that difference to at most 1e-5 rad over a step
(measured: roll 1e-9, pitch 1.4e-7, yaw 8.7e-6).
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

pytest.importorskip("numba", reason="the compiled kernels need numba (the [cluster] extra)")

from ni_mav.bench.control import build_controller, load_configs  # noqa: E402
from sitl.harness.compiled.engine import fly_batch, scenario_rows  # noqa: E402
from sitl.harness.compiled.plant import vehicle_params  # noqa: E402
from sitl.harness.harness import run_closed_loop  # noqa: E402
from sitl.harness.scenarios import get_scenario  # noqa: E402
from sitl.vehicle.sensors import SensorConfig  # noqa: E402


#: Largest difference from the scalar harness's true attitude [rad] (module docstring).
TOLERANCE = {"ni": 1e-9, "px4": 2e-5}


@pytest.fixture(scope="module")
def config(repo_root):
    return load_configs(repo_root / "configs" / "ni-f450.toml",
                        repo_root / "configs" / "sitl-f450.toml")[0]


def _controller(config, name):
    return build_controller(name, config, config.loop.rate_hz, 1000.0)


def _scalar(config, name, scenario, sensors=None):
    return run_closed_loop(_controller(config, name), "builtin", config.airframe, scenario,
                           sensors=sensors or SensorConfig.ideal())


@pytest.mark.parametrize("name", ["ni", "px4"])
@pytest.mark.parametrize("case", ["roll-step", "pitch-step", "yaw-step"])
def test_one_vehicle_equals_the_scalar_harness(config, name, case):
    scenario = get_scenario(case)
    trace = _scalar(config, name, scenario)
    step = np.asarray(scenario.reference(10.0), dtype=float)
    run = fly_batch(_controller(config, name), config.airframe, 1, scenario.duration,
                    scenarios=scenario_rows(1, step_at=0.2, step=step))
    np.testing.assert_allclose(run.attitude[0], trace.attitude_true, rtol=0, atol=TOLERANCE[name])
    np.testing.assert_array_equal(run.saturated[0], trace.saturated.any(axis=1))
    np.testing.assert_allclose(run.reference[0], trace.reference, rtol=0, atol=0)
    assert not run.diverged[0] and not trace.diverged


def test_latency_in_whole_physics_steps_equals_the_harness_latency(config):
    scenario = get_scenario("roll-step")
    sensors = dataclasses.replace(SensorConfig.ideal(), attitude_latency=0.012)
    trace = _scalar(config, "ni", scenario, sensors)
    run = fly_batch(_controller(config, "ni"), config.airframe, 1, scenario.duration,
                    scenarios=scenario_rows(1, step_at=0.2, step=(math.radians(20), 0, 0),
                                            latency_steps=12))
    np.testing.assert_allclose(run.attitude[0], trace.attitude_true, rtol=0, atol=1e-9)


def test_a_heavier_vehicle_equals_the_harness_with_its_plant_scales(config):
    scenario = get_scenario("roll-step").with_(plant={"mass_scale": 1.2, "inertia_scale": 1.5,
                                                      "motor_lag_scale": 2.0})
    trace = _scalar(config, "px4", scenario)
    vehicles = vehicle_params(config.airframe, 1, mass_scale=1.2, inertia_scale=1.5,
                              motor_lag_scale=2.0)
    run = fly_batch(_controller(config, "px4"), config.airframe, 1, scenario.duration,
                    vehicles=vehicles,
                    scenarios=scenario_rows(1, step_at=0.2, step=(math.radians(20), 0, 0)))
    np.testing.assert_allclose(run.attitude[0], trace.attitude_true, rtol=0, atol=TOLERANCE["px4"])


def test_a_dead_gyro_loses_the_cascade_and_not_the_ni_law(config):
    rows = scenario_rows(4, gyro_fault=["dead", "dead", "stuck", "none"], gyro_fault_at=1.0,
                         step_at=0.5, step=(math.radians(10), 0, 0))
    px4 = fly_batch(_controller(config, "px4"), config.airframe, 4, 6.0, scenarios=rows)
    ni = fly_batch(_controller(config, "ni"), config.airframe, 4, 6.0, scenarios=rows)
    assert px4.diverged.tolist() == [True, True, True, False]
    assert np.all(px4.diverged_at[:3] > 1.0)
    assert not ni.diverged.any()
    np.testing.assert_allclose(ni.attitude[0], ni.attitude[3], rtol=0, atol=0)


def test_noise_is_reproducible_by_seed_and_differs_between_seeds(config):
    rows = scenario_rows(3, att_noise=(math.radians(0.5),) * 3, step_at=0.2,
                         step=(math.radians(10), 0, 0))
    run = fly_batch(_controller(config, "ni"), config.airframe, 3, 2.0, scenarios=rows,
                    seeds=[5, 5, 6])
    np.testing.assert_array_equal(run.attitude[0], run.attitude[1])
    assert np.abs(run.attitude[0] - run.attitude[2]).max() > 1e-4


def test_a_vehicle_that_diverges_stops_and_the_others_fly_on(config):
    """A 20 N m roll torque from 1 s is far beyond the authority: that vehicle flips."""
    rows = scenario_rows(2, dist_on=[1.0, math.inf], dist_off=math.inf, dist=(20.0, 0.0, 0.0))
    run = fly_batch(_controller(config, "ni"), config.airframe, 2, 3.0, scenarios=rows)
    assert run.diverged.tolist() == [True, False]
    assert 1.0 < run.diverged_at[0] < 2.0
    k = int(run.diverged_at[0] * config.loop.rate_hz)
    assert np.isnan(run.attitude[0, k + 1:]).all() and np.isfinite(run.attitude[1]).all()


def test_a_gust_is_a_one_cosine_torque_pulse(config):
    rows = scenario_rows(1, gust_at=1.0, gust_s=0.4, gust=(0.3, 0.0, 0.0))
    run = fly_batch(_controller(config, "ni"), config.airframe, 1, 3.0, scenarios=rows)
    roll = np.degrees(run.attitude[0, :, 0])
    before, during = np.abs(roll[run.t < 1.0]).max(), np.abs(roll[(run.t > 1.0) & (run.t < 2.0)]).max()
    assert before < 1e-9 and during > 0.5


def test_unsupported_controllers_are_refused(config):
    with pytest.raises(ValueError, match="compiled loop flies"):
        fly_batch(_controller(config, "lead-pd"), config.airframe, 1, 1.0)


@pytest.mark.parametrize("integral", [False, True])
def test_a_torque_step_equals_the_harness_with_and_without_the_integral(repo_root, integral):
    """The scenario the integral exists for: 0.2 N m on roll from 0.5 s. The paper's law keeps
    a standing error, the integral removes it; the kernel flies both as the harness does."""
    name = "ni-f450-integral.toml" if integral else "ni-f450.toml"
    config = load_configs(repo_root / "configs" / name, repo_root / "configs" / "sitl-f450.toml")[0]
    scenario = get_scenario("disturbance-step")
    trace = _scalar(config, "ni", scenario)
    run = fly_batch(_controller(config, "ni"), config.airframe, 1, scenario.duration,
                    scenarios=scenario_rows(1, dist_on=0.5, dist=(0.2, 0.0, 0.0)))
    np.testing.assert_allclose(run.attitude[0], trace.attitude_true, rtol=0, atol=1e-9)
    final_roll = abs(math.degrees(run.attitude[0, -1, 0]))
    assert (final_roll < 1.0) if integral else (final_roll > 5.0)

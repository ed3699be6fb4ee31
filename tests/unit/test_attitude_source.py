"""sitl.vehicle.attitude_source in the SITL's Simulation and the offline harness: the estimator on
the simulated IMU against an external source, in simulated time."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from ni_mav.control.angles import wrap_pi
from sitl.config import default_sitl_config_path, load_sitl_config
from sitl.simulation import Simulation
from sitl.vehicle.attitude_source import EstimatedAttitude, make_attitude_source
from sitl.vehicle.faults import FaultSchedule
from sitl.vehicle.sensors import AttitudeSensor, SensorConfig


def simulation(attitude_source: str = "estimator", faults=(), **sensors) -> Simulation:
    config = load_sitl_config(default_sitl_config_path())
    config = dataclasses.replace(
        config, sensors=dataclasses.replace(config.sensors, attitude_source=attitude_source,
                                            **sensors),
        faults=FaultSchedule.from_strings(list(faults)))
    return Simulation(config, seed=0)


def hover(sim: Simulation, seconds: float) -> np.ndarray:
    """Step in PX4 HOLD; the estimate's error against the truth at every step [deg]."""
    errors = []
    for _ in range(int(round(seconds * sim.physics_rate_hz))):
        sim.step()
        errors.append(np.degrees(wrap_pi(sim.attitude_estimate - sim.state.euler)))
    return np.array(errors)


def test_the_source_is_what_the_config_asks_for():
    assert isinstance(make_attitude_source(SensorConfig(), 0), EstimatedAttitude)
    assert isinstance(make_attitude_source(SensorConfig(attitude_source="external"), 0),
                      AttitudeSensor)
    with pytest.raises(ValueError, match="attitude_source"):
        SensorConfig(attitude_source="mocap")


def test_the_sitl_default_is_the_estimator_and_it_follows_the_hovering_vehicle():
    sim = simulation()
    assert sim.config.sensors.attitude_source == "estimator"
    errors = hover(sim, 3.0)
    assert np.abs(errors[:, :2]).max() < 1.5
    assert 0.02 < np.sqrt(np.mean(errors[:, :2] ** 2)) < 0.8      # an estimate, not the truth
    gyro, accel, mag = sim.imu
    assert np.linalg.norm(accel) == pytest.approx(9.81, abs=6.0)   # noisy: SIH's 1.7 m/s^2
    assert not np.allclose(accel, [0.0, 0.0, -9.80665], atol=0.05)


def test_a_gyro_dying_in_flight_corrupts_the_estimate_only_from_the_estimator():
    """PX4's HOLD flies its rate loop on the dead gyro either way and the vehicle tumbles; only
    the estimator's attitude integrates that gyro and leaves the truth by degrees. (The external
    source here has no latency or noise, so it is the truth itself, dead gyro or not.)"""
    estimated = hover(simulation(faults=["gyro_dead@1"]), 4.0)
    external = hover(simulation("external", faults=["gyro_dead@1"], attitude_latency=0.0,
                                attitude_noise=0.0), 4.0)
    before, after = slice(500, 1000), slice(1500, None)
    assert np.abs(estimated[before, :2]).max() < 1.5
    assert np.abs(estimated[after, :2]).max() > 3.0
    assert np.abs(external[:, :2]).max() < 1e-6


def test_an_external_source_samples_and_holds_at_its_rate():
    sensor = AttitudeSensor(SensorConfig(attitude_source="external", attitude_rate_hz=120.0,
                                         attitude_latency=0.0, seed=1))
    sensor.push(0.0, (0.0, 0.0, 0.0))
    sensor.push(1.0, (0.0, 0.0, 0.0))
    first = sensor.read(1.0 / 120.0 + 0.001)
    assert np.array_equal(sensor.read(1.0 / 120.0 + 0.007), first)      # the same sample
    assert not np.array_equal(sensor.read(2.0 / 120.0 + 0.001), first)  # the next one


def test_the_harness_flies_the_same_estimator(repo_root):
    """ni-mav sim and the SITL share the estimator: the NI law on a dead gyro in the harness is
    lost with it and untouched without it."""
    from ni_mav.config import load_config
    from ni_mav.control.ni import NIAttitudeController
    from sitl.harness.harness import run_closed_loop
    from sitl.harness.scenarios import get_scenario

    config = load_config(repo_root / "configs" / "ni-f450.toml")
    scenario = get_scenario("roll-step").with_(duration=3.0)
    runs = {}
    for source in ("estimator", "external"):
        law = NIAttitudeController.from_config(config.controller, config.loop.rate_hz)
        sensors = dataclasses.replace(SensorConfig(), attitude_source=source, gyro_fault="dead")
        runs[source] = run_closed_loop(law, "builtin", config.airframe, scenario, sensors=sensors)
    assert runs["estimator"].diverged
    assert not runs["external"].diverged
    late = runs["external"].t > 2.0
    assert abs(math.degrees(runs["external"].attitude_true[late, 0].mean()) - 20.0) < 0.5

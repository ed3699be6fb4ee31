"""sitl.vehicle.batched_dynamics: N vehicles stepped at once equal N scalar plants."""

from __future__ import annotations

import numpy as np
import pytest

from ni_mav.airframe import Airframe
from sitl.vehicle.batched_dynamics import BatchedQuadrotor, euler_of
from sitl.vehicle.dynamics import RigidBodyQuadrotor, _pack
from sitl.vehicle.plant import PlantInput

DT = 0.001


@pytest.fixture(scope="module")
def airframe(repo_root) -> Airframe:
    return Airframe.from_toml(repo_root / "configs" / "airframes" / "f450.toml")


def test_each_batched_vehicle_equals_the_scalar_plant_to_1e_9(airframe):
    """Five vehicles with their own mass, inertia, motor lag and wind, under changing motor
    commands and disturbances, for 2 s of 1 kHz steps."""
    rng = np.random.default_rng(7)
    n = 5
    scales = {"mass_scale": rng.uniform(0.8, 1.2, n), "inertia_scale": rng.uniform(0.5, 2.0, n),
              "motor_lag_scale": rng.uniform(0.5, 2.0, n)}
    wind = rng.normal(0.0, 2.0, (n, 3))
    euler = rng.normal(0.0, 0.3, (n, 3))
    batch = BatchedQuadrotor(airframe, n, wind_ned=wind, **scales)
    y = batch.hover_state(altitude=100.0, euler=euler)
    scalars = [RigidBodyQuadrotor(airframe, wind_ned=wind[i],
                                  **{k: v[i] for k, v in scales.items()}) for i in range(n)]
    states = [plant.hover_state(altitude=100.0, euler=euler[i]) for i, plant in enumerate(scalars)]
    for i, state in enumerate(states):
        np.testing.assert_allclose(y[i], _pack(state), rtol=0, atol=1e-12)
    for k in range(2000):
        motors = np.clip(0.45 + 0.2 * np.sin(0.01 * k + np.arange(4)[None, :]
                                             + np.arange(n)[:, None]), 0.0, 1.0)
        torque = 0.05 * np.cos(0.003 * k + np.arange(n))[:, None] * np.array([1.0, -0.5, 0.2])
        force = np.zeros((n, 3))
        force[:, 0] = 0.3
        y = batch.step(y, motors, DT, torque_disturbance=torque, force_disturbance=force)
        states = [plant.step(state, PlantInput(motors[i], torque[i], force[i]), DT)
                  for i, (plant, state) in enumerate(zip(scalars, states))]
    for i, state in enumerate(states):
        np.testing.assert_allclose(y[i], _pack(state), rtol=0, atol=1e-9)
    assert np.ptp(euler_of(y)[:, 0]) > 0.1          # the vehicles really went their own ways


def test_below_ground_flags_the_lost(airframe):
    batch = BatchedQuadrotor(airframe, 2)
    y = batch.hover_state(altitude=1.0)
    y[1, 2] = 0.2
    assert batch.below_ground(y).tolist() == [False, True]


@pytest.mark.parametrize("changes", [{"n": 0}, {"mass_scale": -1.0},
                                     {"inertia_scale": [1.0, np.nan]}])
def test_bad_batches_are_refused(airframe, changes):
    arguments = {"n": 2, **changes}
    with pytest.raises(ValueError):
        BatchedQuadrotor(airframe, **arguments)

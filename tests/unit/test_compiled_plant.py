"""sitl.harness.compiled.plant: the compiled RK4 plant equals the scalar plant to 1e-9."""

from __future__ import annotations

import numpy as np
import pytest

pytest.importorskip("numba", reason="the compiled kernels need numba (the [cluster] extra)")

from ni_mav.airframe import Airframe  # noqa: E402
from sitl.harness.compiled import plant as compiled  # noqa: E402
from sitl.vehicle.dynamics import RigidBodyQuadrotor, _pack  # noqa: E402
from sitl.vehicle.plant import PlantInput  # noqa: E402

DT = 0.001


@pytest.fixture(scope="module")
def airframe(repo_root) -> Airframe:
    return Airframe.from_toml(repo_root / "configs" / "airframes" / "f450.toml")


def test_each_compiled_vehicle_equals_the_scalar_plant_to_1e_9(airframe):
    """Five vehicles with their own mass, inertia, motor lag and wind, under changing motor
    commands and torque disturbances, for 2 s of 1 kHz steps."""
    rng = np.random.default_rng(7)
    n = 5
    scales = {"mass_scale": rng.uniform(0.8, 1.2, n), "inertia_scale": rng.uniform(0.5, 2.0, n),
              "motor_lag_scale": rng.uniform(0.5, 2.0, n)}
    wind = rng.normal(0.0, 2.0, (n, 3))
    euler = rng.normal(0.0, 0.3, (n, 3))
    vp = compiled.vehicle_params(airframe, n, wind_ned=wind, **scales)
    ac = compiled.airframe_constants(airframe)
    scalars = [RigidBodyQuadrotor(airframe, wind_ned=wind[i],
                                  **{k: v[i] for k, v in scales.items()}) for i in range(n)]
    states = [plant.hover_state(altitude=100.0, euler=euler[i]) for i, plant in enumerate(scalars)]
    y = np.array([_pack(state) for state in states])
    for k in range(2000):
        motors = np.clip(0.45 + 0.2 * np.sin(0.01 * k + np.arange(4)[None, :]
                                             + np.arange(n)[:, None]), 0.0, 1.0)
        torque = 0.05 * np.cos(0.003 * k + np.arange(n))[:, None] * np.array([1.0, -0.5, 0.2])
        compiled.step_many(y, motors, torque, DT, vp, ac, 1)
        states = [plant.step(state, PlantInput(motors[i], torque[i]), DT)
                  for i, (plant, state) in enumerate(zip(scalars, states))]
    for i, state in enumerate(states):
        np.testing.assert_allclose(y[i], _pack(state), rtol=0, atol=1e-9)
    assert np.ptp(y[:, 7]) > 0.05                   # the vehicles really went their own ways


def _torque_after_one_step(airframe, **draws):
    vp = compiled.vehicle_params(airframe, 1, **draws)
    ac = compiled.airframe_constants(airframe)
    y = RigidBodyQuadrotor(airframe).hover_state(altitude=100.0)
    y = np.array([_pack(y)])
    motors = np.full((1, 4), airframe.hover_throttle)
    compiled.step_many(y, motors, np.zeros((1, 3)), DT, vp, ac, 1)
    return y[0, 10:13] * np.asarray(airframe.inertia) / DT       # ~ torque [N m]


def test_a_centre_of_gravity_forward_pitches_the_nose_down(airframe):
    """The rotor arms are measured from the true centre of gravity: moved 2 cm forward (+x),
    equal thrusts pitch the nose down by m g 0.02 N m; moved right (+y) they roll right (the
    heavy side goes down)."""
    level = _torque_after_one_step(airframe)
    forward = _torque_after_one_step(airframe, cg_offset=(0.02, 0.0))
    right = _torque_after_one_step(airframe, cg_offset=(0.0, 0.02))
    thrust = airframe.mass * airframe.gravity
    assert np.allclose(level, 0.0, atol=1e-6)
    assert forward[1] == pytest.approx(-0.02 * thrust, rel=0.05) and abs(forward[0]) < 1e-6
    assert right[0] == pytest.approx(0.02 * thrust, rel=0.05) and abs(right[1]) < 1e-6


def test_a_weak_motor_rolls_towards_it(airframe):
    """Motor 1 at 90 % thrust: the vehicle rolls and pitches towards that motor's corner."""
    scales = np.ones(4)
    scales[0] = 0.9
    torque = _torque_after_one_step(airframe, motor_thrust_scale=scales)
    x1, y1 = airframe.rotor_positions[0]
    assert np.sign(torque[0]) == np.sign(y1) and np.sign(torque[1]) == -np.sign(x1)


@pytest.mark.parametrize("draws", [{"mass_scale": -1.0}, {"inertia_scale": np.nan},
                                   {"motor_thrust_scale": 0.0}])
def test_bad_vehicle_parameters_are_refused(airframe, draws):
    with pytest.raises(ValueError):
        compiled.vehicle_params(airframe, 2, **draws)

"""Physics invariants and conventions of the built-in rigid-body plant (sitl.vehicle.dynamics)."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from ni_mav.airframe import Airframe
from ni_mav.config import default_airframe_path
from ni_mav.control.angles import quaternion_to_rotation
from sitl.vehicle.dynamics import RigidBodyQuadrotor
from sitl.vehicle.plant import PlantInput, VehicleState

DT = 0.001


@pytest.fixture(scope="module")
def airframe() -> Airframe:
    return Airframe.from_toml(default_airframe_path())


def run(plant, state: VehicleState, command: PlantInput, duration: float, dt: float = DT):
    for _ in range(int(round(duration / dt))):
        state = plant.step(state, command, dt)
    return state


def torque_command(airframe: Airframe, torque) -> PlantInput:
    """Hover thrust plus a body torque, through the airframe's allocation."""
    thrusts = airframe.allocate(airframe.hover_thrust, np.asarray(torque, dtype=float))
    return PlantInput(motors=airframe.thrusts_to_motor_commands(thrusts))


def spinning(plant, omega, altitude=1000.0) -> VehicleState:
    state = plant.initial_state(altitude=altitude, euler=(0.2, -0.1, 0.4))
    return state.evolve(angular_velocity=np.asarray(omega, float), rotor_speeds=np.zeros(4))


def world_momentum(plant, state: VehicleState, rotors: bool = False) -> np.ndarray:
    """Angular momentum in the world frame, R (I omega + h_r) [kg m^2/s]."""
    body = np.asarray(plant.inertia) * state.angular_velocity
    if rotors:
        spin = np.asarray(plant.airframe.rotor_spin, float)
        body = body + np.array([0.0, 0.0, -plant.airframe.rotor_inertia * spin @ state.rotor_speeds])
    return quaternion_to_rotation(state.quaternion) @ body


# ------------------------------------------------------------------------------ invariants
def test_torque_free_tumble_conserves_energy_and_world_momentum(airframe):
    """Rotors off, no damping, triaxial body spinning near its intermediate axis (it tumbles)."""
    body = dataclasses.replace(airframe, inertia=(0.019, 0.025, 0.035), drag_angular=0.0, drag_linear=0.0)
    plant = RigidBodyQuadrotor(body)
    state = spinning(plant, (0.3, 2.0, 0.4))
    energy0 = 0.5 * np.sum(np.asarray(plant.inertia) * state.angular_velocity**2)
    momentum0 = world_momentum(plant, state)
    off = PlantInput(motors=np.zeros(4))
    after = run(plant, state, off, 3.0)
    energy = 0.5 * np.sum(np.asarray(plant.inertia) * after.angular_velocity**2)
    assert abs(energy / energy0 - 1.0) < 1e-8
    assert np.linalg.norm(world_momentum(plant, after) - momentum0) < 1e-8 * np.linalg.norm(momentum0)
    # It really tumbled (the body rates changed a lot), and gravity only made it fall.
    assert np.linalg.norm(after.angular_velocity - state.angular_velocity) > 0.5
    assert after.velocity[2] == pytest.approx(3.0 * airframe.gravity, rel=1e-9)
    assert np.linalg.norm(after.quaternion) == pytest.approx(1.0, abs=1e-12)


@pytest.mark.parametrize("rotor_reaction, conserved", [(True, True), (False, False)])
def test_rotor_gyroscopic_and_reaction_terms_conserve_total_momentum(airframe, rotor_reaction, conserved):
    """Rotors spinning up unequally with no aerodynamic torque: R (I omega + h_r) is conserved.

    This pins the signs of the gyroscopic torque J_r Omega_s (q, -p, 0) and of the spin-up
    reaction J_r Omega_s' e_z; without the reaction term the momentum is visibly not conserved.
    """
    bare = dataclasses.replace(airframe, kf=1e-18, km=1e-20, drag_angular=0.0, drag_linear=0.0)
    plant = RigidBodyQuadrotor(bare, rig="gimbal", rotor_reaction=rotor_reaction)
    state = spinning(plant, (1.0, -0.5, 0.3))
    momentum0 = world_momentum(plant, state, rotors=True)
    after = run(plant, state, PlantInput(motors=np.array([1.0, 0.2, 0.5, 0.0])), 0.5)
    assert after.rotor_speeds[0] > 800.0          # the rotors did spin up
    drift = np.linalg.norm(world_momentum(plant, after, rotors=True) - momentum0)
    if conserved:
        assert drift < 1e-8
    else:
        assert drift > 1e-3


def test_hover_equilibrium_holds_within_a_millimetre(airframe):
    plant = RigidBodyQuadrotor(airframe)
    state = plant.initial_state(altitude=10.0)
    after = run(plant, state, PlantInput(motors=plant.hover_command()), 2.0)
    assert np.linalg.norm(after.position - state.position) < 1e-3
    assert np.linalg.norm(after.euler - state.euler) < 1e-6
    assert not after.landed and not after.crashed
    assert after.time == pytest.approx(2.0)


# ------------------------------------------------------------------------------ conventions
@pytest.mark.parametrize("axis, name", [(0, "roll: right side down"), (1, "pitch: nose up"),
                                        (2, "yaw: nose right")])
@pytest.mark.parametrize("source", ["rotors", "disturbance"])
def test_positive_torque_raises_the_angle(airframe, axis, name, source):
    plant = RigidBodyQuadrotor(airframe)
    torque = np.zeros(3)
    torque[axis] = 0.05
    if source == "rotors":
        command = torque_command(airframe, torque)
    else:
        command = PlantInput(motors=plant.hover_command(), torque_disturbance=torque)
    after = run(plant, plant.initial_state(altitude=10.0), command, 0.2)
    others = [i for i in range(3) if i != axis]
    assert after.euler[axis] > 1e-3, name
    assert after.angular_velocity[axis] > 0.0, name
    assert np.all(np.abs(after.euler[others]) < 0.05 * after.euler[axis])


def test_rotor_positions_give_the_expected_torque_directions(airframe):
    """Front-right rotor alone faster: nose up and left side up (negative roll), CCW: nose right."""
    plant = RigidBodyQuadrotor(airframe, rig="gimbal")
    motors = plant.hover_command().copy()
    motors[0] += 0.05                       # PX4 motor 1: front right, counter-clockwise
    after = run(plant, plant.initial_state(), PlantInput(motors=motors), 0.2)
    roll, pitch, yaw = after.euler
    assert roll < 0 < pitch and yaw > 0


# ------------------------------------------------------------------------------ integration
def _manoeuvre(plant, dt, duration):
    state = plant.initial_state(altitude=50.0, euler=(0.1, -0.2, 0.3))
    state = state.evolve(angular_velocity=np.array([1.0, -0.8, 0.5]), velocity=np.array([1.0, 0.5, -0.3]))
    after = run(plant, state, PlantInput(motors=np.array([0.35, 0.15, 0.3, 0.2])), duration, dt)
    return np.concatenate([after.position, after.velocity, after.quaternion, after.angular_velocity,
                           after.rotor_speeds / 100.0])


def test_rk4_error_falls_sixteen_fold_when_dt_halves(airframe):
    plant = RigidBodyQuadrotor(airframe)
    reference = _manoeuvre(plant, 0.02 / 64, 0.4)
    coarse = np.linalg.norm(_manoeuvre(plant, 0.02, 0.4) - reference)
    fine = np.linalg.norm(_manoeuvre(plant, 0.01, 0.4) - reference)
    assert 10.0 <= coarse / fine <= 22.0


def test_default_1khz_step_matches_10khz(airframe):
    plant = RigidBodyQuadrotor(airframe)
    error = _manoeuvre(plant, 0.001, 1.0) - _manoeuvre(plant, 0.0001, 1.0)
    assert np.max(np.abs(error)) < 1e-7


def test_substeps_split_dt(airframe):
    one = _manoeuvre(RigidBodyQuadrotor(airframe, physics_substeps=4), 0.004, 0.2)
    four = _manoeuvre(RigidBodyQuadrotor(airframe), 0.001, 0.2)
    assert np.allclose(one, four, atol=1e-12)


# ------------------------------------------------------------------------------ ground contact
def _drop(plant, height):
    state = plant.initial_state(altitude=height).evolve(rotor_speeds=np.zeros(4))
    off = PlantInput(motors=np.zeros(4))
    deepest = -np.inf
    for _ in range(int(round(2.0 / DT))):
        state = plant.step(state, off, DT)
        deepest = max(deepest, state.position[2])
    return state, deepest


def test_drop_lands_without_penetrating_and_crashes_only_from_high_enough(airframe):
    plant = RigidBodyQuadrotor(airframe)
    crash_height = plant.crash_speed**2 / (2.0 * airframe.gravity)   # drag only softens the impact
    for height, crashed in ((0.5 * crash_height, False), (1.0, True), (2.0 * crash_height, True)):
        state, deepest = _drop(plant, height)
        assert state.landed and deepest <= 0.0, height
        assert state.position[2] == 0.0 and np.all(state.velocity == 0.0)
        assert state.crashed is crashed, height
    assert 1.0 > crash_height             # the 1 m drop is above the 3 m/s threshold


def test_crash_is_latched_and_takeoff_clears_landed(airframe):
    plant = RigidBodyQuadrotor(airframe)
    state, _ = _drop(plant, 1.0)
    up = PlantInput(motors=np.full(4, 0.5))
    flown = run(plant, state, up, 1.0)
    assert flown.crashed and not flown.landed and flown.altitude > 0.5


def test_on_ground_start_stays_landed_and_level(airframe):
    plant = RigidBodyQuadrotor(airframe)
    state = plant.initial_state(on_ground=True, euler=(0.3, 0.2, 1.0))
    assert state.landed and np.allclose(state.euler, [0.0, 0.0, 1.0])
    after = run(plant, state, PlantInput(motors=np.array([0.1, 0.0, 0.2, 0.0])), 0.5)
    assert after.landed and not after.crashed
    assert after.position[2] == 0.0 and np.allclose(after.euler, [0.0, 0.0, 1.0])


# ------------------------------------------------------------------------------ rig, scales, wind
def test_gimbal_rig_locks_position_but_not_attitude(airframe):
    plant = RigidBodyQuadrotor(airframe, rig="gimbal")
    state = plant.initial_state(altitude=2.0)
    after = run(plant, state, PlantInput(motors=np.array([0.0, 0.3, 0.0, 0.1])), 0.5)
    assert np.array_equal(after.position, state.position)
    assert np.array_equal(after.velocity, np.zeros(3))
    assert np.linalg.norm(after.euler) > 0.1 and not after.landed


def test_model_scales_change_the_physics(airframe):
    nominal = RigidBodyQuadrotor(airframe)
    heavy = RigidBodyQuadrotor(airframe, mass_scale=1.2)
    sunk = run(heavy, heavy.initial_state(10.0), PlantInput(motors=nominal.hover_command()), 0.5)
    assert sunk.velocity[2] > 0.1                                   # nominal thrust: it sinks
    assert heavy.hover_command()[0] == pytest.approx(1.2 * nominal.hover_command()[0])

    torque = torque_command(airframe, [0.05, 0.0, 0.0])
    roll = run(nominal, nominal.initial_state(), torque, 0.2).euler[0]
    stiff = RigidBodyQuadrotor(airframe, inertia_scale=2.0)
    assert run(stiff, stiff.initial_state(), torque, 0.2).euler[0] == pytest.approx(roll / 2, rel=0.02)

    slow = RigidBodyQuadrotor(airframe, motor_lag_scale=2.0)
    step = PlantInput(motors=np.full(4, 0.5))
    tau = airframe.motor_time_constant
    fast_speed = run(nominal, nominal.initial_state(), step, tau).rotor_speeds[0]
    slow_speed = run(slow, slow.initial_state(), step, 2 * tau).rotor_speeds[0]
    assert slow_speed == pytest.approx(fast_speed, rel=1e-3)        # same curve, twice as slow


def test_set_model_scales_at_run_time(airframe):
    plant = RigidBodyQuadrotor(airframe)
    plant.set_model_scales(mass_scale=2.0)
    assert plant.mass == pytest.approx(2.0 * airframe.mass)
    with pytest.raises(ValueError):
        plant.set_model_scales(inertia_scale=0.0)


def test_wind_drags_a_level_vehicle_downwind(airframe):
    plant = RigidBodyQuadrotor(airframe, wind_ned=(3.0, 0.0, 0.0))
    after = run(plant, plant.initial_state(10.0), PlantInput(motors=plant.hover_command()), 20.0, dt=0.002)
    time_constant = plant.mass / airframe.drag_linear
    expected = 3.0 * (1.0 - math.exp(-20.0 / time_constant))
    assert after.velocity[0] == pytest.approx(expected, rel=0.02)


def test_rejects_bad_arguments(airframe):
    with pytest.raises(ValueError):
        RigidBodyQuadrotor(airframe, rig="table")
    with pytest.raises(ValueError):
        RigidBodyQuadrotor(airframe, mass_scale=-1.0)
    plant = RigidBodyQuadrotor(airframe)
    with pytest.raises(ValueError):
        plant.step(plant.initial_state(), PlantInput(motors=np.zeros(4)), 0.0)
    with pytest.raises(ValueError):
        plant.step(plant.initial_state(), PlantInput(motors=np.zeros(3)), DT)

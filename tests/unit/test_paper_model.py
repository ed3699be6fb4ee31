"""The paper's 12-state model (sitl.vehicle.paper_model) against its equations and the rigid body."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from ni_mav.airframe import Airframe
from ni_mav.config import default_airframe_path
from sitl.vehicle.dynamics import RigidBodyQuadrotor
from sitl.vehicle.paper_model import PaperModel
from sitl.vehicle.plant import PlantInput

DT = 0.001


@pytest.fixture(scope="module")
def airframe() -> Airframe:
    return Airframe.from_toml(default_airframe_path())


def run(plant, state, command, duration, dt=DT):
    for _ in range(int(round(duration / dt))):
        state = plant.step(state, command, dt)
    return state


def torque_command(airframe, torque) -> PlantInput:
    thrusts = airframe.allocate(airframe.hover_thrust, np.asarray(torque, float))
    return PlantInput(motors=airframe.thrusts_to_motor_commands(thrusts))


def test_coefficients_follow_the_paper(airframe):
    model = PaperModel(airframe)
    jx, jy, jz = airframe.inertia
    c = model.coefficients
    assert c["a1"] == pytest.approx((jy - jz) / jx) and c["a3"] == pytest.approx((jz - jx) / jy)
    assert c["a5"] == pytest.approx((jx - jy) / jz) and c["b3"] == pytest.approx(1.0 / jz)
    assert c["a2"] == pytest.approx(airframe.rotor_inertia / jx)
    assert c["b1"] * model.arm_length == pytest.approx(model.arm_length**2 / jx)


def test_inputs_carry_the_x_frame_torques_unchanged(airframe):
    """u1 = thrust, l u2 = tau_x, l u3 = tau_y, u4 = tau_z for the airframe's allocation."""
    model = PaperModel(airframe)
    torque = np.array([0.1, -0.05, 0.02])
    thrusts = airframe.allocate(airframe.hover_thrust, torque)
    u, _ = model.inputs(airframe.thrusts_to_rotor_speeds(thrusts))
    assert u[0] == pytest.approx(airframe.hover_thrust)
    assert np.allclose([u[1] * model.arm_length, u[2] * model.arm_length, u[3]], torque)


def test_residual_rotor_speed_sign(airframe):
    """g(u) = -sum(spin_i w_i): counter-clockwise rotors (PX4 1, 2) faster makes it negative."""
    model = PaperModel(airframe)
    _, g = model.inputs([600.0, 600.0, 500.0, 500.0])
    assert g == pytest.approx(-200.0)


def test_hover_equilibrium(airframe):
    model = PaperModel(airframe)
    state = model.initial_state(altitude=10.0)
    after = run(model, state, PlantInput(motors=model.hover_command()), 2.0)
    assert np.linalg.norm(after.position - state.position) < 1e-3
    assert np.linalg.norm(after.euler) < 1e-9


def test_state_conversion_round_trip(airframe):
    model = PaperModel(airframe)
    state = model.initial_state(altitude=5.0, euler=(0.3, -0.2, 2.5)).evolve(
        angular_velocity=np.array([0.4, -0.7, 1.1]), velocity=np.array([1.0, -2.0, 0.5]))
    back = model.from_paper_state(model.to_paper_state(state), state.evolve(time=0.0), 0.0)
    assert np.allclose(back.quaternion, state.quaternion) and np.allclose(back.angular_velocity,
                                                                         state.angular_velocity)
    assert np.allclose(back.position, state.position) and np.allclose(back.velocity, state.velocity)


@pytest.mark.parametrize("axis, magnitude", [(0, 0.1), (1, 0.1), (2, 0.03)])
def test_small_torque_pulses_match_the_rigid_body(airframe, axis, magnitude):
    """A 0.1 s pulse, then 0.5 s of coasting: angles and rates agree within 2 %.

    The paper's model has no rotor spin-up reaction, so it is compared with the rigid body
    without that term; once the rotors are back at hover speed (0.5 s = 9 motor time constants)
    the *rate* agrees with the full rigid body as well.
    """
    torque = np.zeros(3)
    torque[axis] = magnitude
    on, off = torque_command(airframe, torque), torque_command(airframe, np.zeros(3))
    results = {}
    for name, plant in (("paper", PaperModel(airframe)),
                        ("rigid", RigidBodyQuadrotor(airframe, rotor_reaction=False)),
                        ("rigid_reaction", RigidBodyQuadrotor(airframe))):
        state = run(plant, plant.initial_state(altitude=10.0), on, 0.1)
        state = run(plant, state, off, 0.5)
        results[name] = (state.euler[axis], state.angular_velocity[axis])
    paper, rigid = results["paper"], results["rigid"]
    assert paper[0] > 0.01
    assert paper[0] == pytest.approx(rigid[0], rel=0.02)
    assert paper[1] == pytest.approx(rigid[1], rel=0.02)
    assert paper[1] == pytest.approx(results["rigid_reaction"][1], rel=0.02)


def test_gyroscopic_terms_match_the_rigid_body(airframe):
    """Pitching with unequal rotor pairs: the rotor gyroscopic torque turns q into p alike.

    Diagonal rotor pairs at equal speeds make no thrust torque and ``km`` ~ 0 removes the yaw
    torque, so the gyroscopic terms (paper: -a2 theta' g(u), +a4 phi' g(u)) are all that act.
    """
    bare = dataclasses.replace(airframe, km=1e-15, drag_angular=0.0, drag_linear=0.0)
    speeds = np.array([700.0, 700.0, 300.0, 300.0])                 # CCW pair faster: Omega_s > 0
    command = PlantInput(motors=(speeds / airframe.rotor_speed_max) ** 2)
    ends = []
    for plant in (PaperModel(bare, rig="gimbal"), RigidBodyQuadrotor(bare, rig="gimbal")):
        state = plant.initial_state(altitude=10.0).evolve(angular_velocity=np.array([0.0, 0.5, 0.0]),
                                                          rotor_speeds=speeds)
        ends.append(run(plant, state, command, 0.2))
    paper, rigid = ends
    omega_s = 800.0
    expected_p = 0.5 * np.sin(airframe.rotor_inertia * omega_s / airframe.inertia[0] * 0.2)
    assert rigid.angular_velocity[0] == pytest.approx(expected_p, rel=0.01)   # a precession
    assert paper.angular_velocity[0] == pytest.approx(rigid.angular_velocity[0], rel=0.02)
    assert paper.angular_velocity[1] == pytest.approx(rigid.angular_velocity[1], rel=0.02)


def test_tilted_thrust_accelerates_like_the_rigid_body(airframe):
    """Positive roll tilts the thrust to the right: both plants accelerate east equally."""
    velocities = []
    for plant in (PaperModel(airframe, rig="free"), RigidBodyQuadrotor(
            dataclasses.replace(airframe, drag_linear=0.0))):
        state = plant.initial_state(altitude=10.0, euler=(0.1, 0.0, 0.0))
        velocities.append(run(plant, state, PlantInput(motors=plant.hover_command()), 0.1).velocity)
    assert velocities[0][1] > 0.05
    assert np.allclose(velocities[0], velocities[1], rtol=1e-3, atol=1e-4)


def test_ground_contact_and_gimbal(airframe):
    model = PaperModel(airframe)
    state = model.initial_state(altitude=0.3).evolve(rotor_speeds=np.zeros(4))
    landed = run(model, state, PlantInput(motors=np.zeros(4)), 1.0)
    assert landed.landed and not landed.crashed and landed.position[2] == 0.0
    crashed = run(model, model.initial_state(altitude=2.0).evolve(rotor_speeds=np.zeros(4)),
                  PlantInput(motors=np.zeros(4)), 1.5)
    assert crashed.crashed

    gimbal = PaperModel(airframe, rig="gimbal")
    start = gimbal.initial_state(altitude=2.0)
    after = run(gimbal, start, PlantInput(motors=np.zeros(4)), 0.5)
    assert np.array_equal(after.position, start.position)

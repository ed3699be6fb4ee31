"""JSBSim's F450 behind the Plant contract, and its agreement with the built-in plant."""

from __future__ import annotations

import numpy as np
import pytest

# jsbsim publishes no wheel for linux/aarch64 (a Raspberry Pi), where pyproject does not install it.
pytest.importorskip("jsbsim", reason="jsbsim is not installed on this platform")

from ni_mav.airframe import Airframe  # noqa: E402
from ni_mav.config import default_airframe_path
from sitl.vehicle.dynamics import RigidBodyQuadrotor
from sitl.vehicle.jsbsim_plant import (ESC_CURVE_EXT, ESC_CURVE_SPEED, JSBSIM_KF, JSBSIM_MAX_SPEED, JsbsimF450,
                               esc_to_rotor_speed, measure_esc_curve, motor_command_to_esc)
from sitl.vehicle.plant import PlantInput

DT = 0.001


@pytest.fixture(scope="module")
def airframe() -> Airframe:
    return Airframe.from_toml(default_airframe_path())


@pytest.fixture(scope="module")
def jsbsim(airframe):
    plant = JsbsimF450(airframe)
    yield plant
    plant.close()


def run(plant, state, command, duration, dt=DT):
    for _ in range(int(round(duration / dt))):
        state = plant.step(state, command, dt)
    return state


def torque_command(airframe, torque) -> PlantInput:
    thrusts = airframe.allocate(airframe.hover_thrust, np.asarray(torque, float))
    return PlantInput(motors=airframe.thrusts_to_motor_commands(thrusts))


# ------------------------------------------------------------------------------ calibration
def test_esc_mapping_is_monotonic_and_spans_the_range():
    u = np.linspace(0.0, 1.0, 101)
    esc = motor_command_to_esc(u)
    assert esc[0] == 0.0 and esc[-1] == pytest.approx(1.0)
    assert np.all(np.diff(esc) > 0)
    assert np.allclose(esc_to_rotor_speed(esc), JSBSIM_MAX_SPEED * np.sqrt(u), atol=1e-6)


def test_stored_esc_curve_matches_a_fresh_measurement():
    ext = np.array([0.1, 0.41, 0.77])
    _, speeds, thrusts = measure_esc_curve(ext, settle_time=1.0)
    assert np.allclose(np.interp(ext, ESC_CURVE_EXT, ESC_CURVE_SPEED), speeds, atol=0.2)
    assert np.allclose(thrusts, JSBSIM_KF * speeds**2, rtol=1e-3)


def test_airframe_file_is_calibrated_to_jsbsim(airframe):
    assert airframe.rotor_speed_max == pytest.approx(JSBSIM_MAX_SPEED, rel=1e-3)
    assert airframe.kf == pytest.approx(JSBSIM_KF, rel=1e-3)
    assert airframe.max_rotor_thrust == pytest.approx(JSBSIM_KF * JSBSIM_MAX_SPEED**2, rel=2e-3)


# ------------------------------------------------------------------------------ behaviour
def test_hover_holds(jsbsim):
    state = jsbsim.initial_state(altitude=10.0)
    assert not state.landed and state.altitude == pytest.approx(10.0, abs=1e-3)
    after = run(jsbsim, state, PlantInput(motors=jsbsim.hover_command()), 2.0)
    assert abs(after.altitude - 10.0) < 0.02
    assert np.linalg.norm(after.euler) < 1e-6 and np.linalg.norm(after.position[:2]) < 0.01
    assert after.time == pytest.approx(2.0)


def _climb_rate(plant, throttle, duration=0.5):
    state = plant.initial_state(altitude=10.0)
    return -run(plant, state, PlantInput(motors=np.full(4, throttle)), duration).velocity[2]


def test_hover_throttle_agrees_with_builtin_within_10_percent(jsbsim, airframe):
    """Bisect JSBSim's throttle for zero climb; compare with the built-in plant's hover throttle."""
    low, high = 0.1, 0.4
    assert _climb_rate(jsbsim, low) < 0 < _climb_rate(jsbsim, high)
    for _ in range(12):
        middle = 0.5 * (low + high)
        low, high = (middle, high) if _climb_rate(jsbsim, middle) < 0 else (low, middle)
    jsbsim_hover = 0.5 * (low + high)
    builtin = RigidBodyQuadrotor(airframe)
    assert builtin.hover_command()[0] == pytest.approx(airframe.hover_throttle)
    assert jsbsim_hover == pytest.approx(airframe.hover_throttle, rel=0.10)
    assert jsbsim_hover == pytest.approx(airframe.hover_throttle, rel=0.01)   # in fact within 1 %


@pytest.mark.parametrize("axis, magnitude", [(0, 0.2), (1, 0.2), (2, 0.05)])
def test_torque_pulse_response_agrees_with_builtin(jsbsim, airframe, axis, magnitude):
    """0.2 s torque pulse through the allocation, read at 0.5 s: same sign, within 25 %."""
    torque = np.zeros(3)
    torque[axis] = magnitude
    on, off = torque_command(airframe, torque), torque_command(airframe, np.zeros(3))
    responses = []
    for plant in (jsbsim, RigidBodyQuadrotor(airframe)):
        state = run(plant, plant.initial_state(altitude=20.0), on, 0.2)
        state = run(plant, state, off, 0.3)
        responses.append((state.euler[axis], state.angular_velocity[axis]))
    (angle_j, rate_j), (angle_b, rate_b) = responses
    assert angle_j > 0 and rate_j > 0 and angle_b > 0 and rate_b > 0
    assert angle_j == pytest.approx(angle_b, rel=0.25)
    assert rate_j == pytest.approx(rate_b, rel=0.25)


def test_rotor_order_and_spin_match_the_airframe(jsbsim):
    """PX4 motor 1 (front right, CCW) alone faster: pitch up, roll left, yaw right."""
    motors = jsbsim.hover_command().copy()
    motors[0] += 0.05
    roll, pitch, yaw = run(jsbsim, jsbsim.initial_state(altitude=20.0), PlantInput(motors=motors), 0.2).euler
    assert roll < 0 < pitch and yaw > 0


def test_disturbances_reach_jsbsim(jsbsim, airframe):
    hover = jsbsim.hover_command()
    pushed = run(jsbsim, jsbsim.initial_state(altitude=20.0),
                 PlantInput(motors=hover, torque_disturbance=np.array([0.0, 0.05, 0.0])), 0.2)
    assert pushed.angular_velocity[1] == pytest.approx(0.05 * 0.2 / airframe.inertia[1], rel=0.05)
    assert abs(pushed.angular_velocity[0]) < 1e-3
    dropped = run(jsbsim, jsbsim.initial_state(altitude=20.0),
                  PlantInput(motors=hover, force_disturbance=np.array([0.0, 0.0, 2.0])), 0.5)
    assert dropped.velocity[2] == pytest.approx(2.0 / jsbsim.mass * 0.5, rel=0.05)


def test_reseating_from_an_earlier_state_reproduces_the_run(jsbsim, airframe):
    """Stepping from a state other than the last one re-seats JSBSim there.

    Two re-seated runs agree to round-off. The first run differs slightly: JSBSim's motor model
    rounds its rpm error to whole rpm, so the rotors settle anywhere within +-0.5 rpm
    (0.05 rad/s) of equilibrium, depending on the side they came from.
    """
    start = jsbsim.initial_state(altitude=10.0)
    command = torque_command(airframe, [0.05, -0.03, 0.01])
    first = run(jsbsim, start, command, 0.2)
    second = run(jsbsim, start, command, 0.2)         # `start` is not the last state: re-seated
    third = run(jsbsim, start, command, 0.2)
    assert np.linalg.norm(second.euler) > 0.01
    assert np.allclose(second.quaternion, third.quaternion, atol=1e-9)
    assert np.allclose(second.position, third.position, atol=1e-7)
    assert np.allclose(second.rotor_speeds, third.rotor_speeds, atol=1e-6)
    assert np.allclose(first.quaternion, second.quaternion, atol=1e-4)
    assert np.allclose(first.rotor_speeds, second.rotor_speeds, atol=0.1)


def test_ground_start_takeoff_and_crash(jsbsim):
    ground = jsbsim.initial_state(on_ground=True)
    assert ground.landed and abs(ground.altitude) < 0.01
    resting = run(jsbsim, ground, PlantInput(motors=np.zeros(4)), 0.5)
    assert resting.landed and not resting.crashed and abs(resting.altitude) < 0.01
    flying = run(jsbsim, resting, PlantInput(motors=np.full(4, 0.5)), 1.0)
    assert not flying.landed and flying.altitude > 0.5

    soft = run(jsbsim, jsbsim.initial_state(altitude=0.2).evolve(rotor_speeds=np.zeros(4)),
               PlantInput(motors=np.zeros(4)), 1.5)
    assert soft.landed and not soft.crashed
    hard = run(jsbsim, jsbsim.initial_state(altitude=2.0).evolve(rotor_speeds=np.zeros(4)),
               PlantInput(motors=np.zeros(4)), 1.5)
    assert hard.crashed


def test_model_scales_can_change_mid_flight(airframe):
    plant = JsbsimF450(airframe)
    try:
        state = run(plant, plant.initial_state(altitude=10.0), PlantInput(motors=plant.hover_command()), 0.2)
        hover = plant.hover_command()
        plant.set_model_scales(mass_scale=1.5)
        assert plant.mass == pytest.approx(1.5 * airframe.mass, rel=1e-3)
        after = run(plant, state, PlantInput(motors=hover), 0.5)         # continues from `state`
        assert after.time == pytest.approx(0.7)
        assert after.velocity[2] == pytest.approx(airframe.gravity / 3.0 * 0.5, rel=0.05)  # sinks
        assert abs(after.altitude - 10.0) < 0.7
    finally:
        plant.close()


def test_wind_pushes_the_vehicle_downwind(airframe):
    """JSBSim's F450 drag is quadratic, CD = 1 on 0.0161 m^2: about 0.064 m/s^2 in a 3 m/s wind."""
    plant = JsbsimF450(airframe, wind_ned=(3.0, 0.0, 0.0))
    try:
        after = run(plant, plant.initial_state(altitude=10.0), PlantInput(motors=plant.hover_command()), 2.0)
        assert 0.10 < after.velocity[0] < 0.14 and abs(after.velocity[1]) < 1e-3
    finally:
        plant.close()


def test_gimbal_rig_locks_position(airframe):
    plant = JsbsimF450(airframe, rig="gimbal")
    try:
        start = plant.initial_state(altitude=5.0)
        after = run(plant, start, PlantInput(motors=np.array([0.0, 0.3, 0.0, 0.1])), 0.3)
        assert np.allclose(after.position, start.position, atol=1e-6)
        assert np.linalg.norm(after.euler) > 0.05
    finally:
        plant.close()


def test_model_scales_reach_jsbsim(airframe, jsbsim):
    heavy = JsbsimF450(airframe, mass_scale=1.2, motor_lag_scale=2.0)
    try:
        assert heavy.mass == pytest.approx(1.2 * jsbsim.mass)
        assert heavy.hover_command()[0] == pytest.approx(1.2 * jsbsim.hover_command()[0])
        speeds = []
        for plant in (jsbsim, heavy):
            state = plant.initial_state(altitude=20.0)
            hover = state.rotor_speeds[0]
            final = esc_to_rotor_speed(motor_command_to_esc(0.5))
            state = run(plant, state, PlantInput(motors=np.full(4, 0.5)), 0.054)
            speeds.append((state.rotor_speeds[0] - hover) / (final - hover))
        nominal, slow = speeds
        assert 0.55 < nominal < 0.7                   # about one time constant: 63 %
        assert slow == pytest.approx(1.0 - np.exp(-0.5), abs=0.08)   # half a time constant
    finally:
        heavy.close()

"""The airframe model (ni_mav.airframe): allocation, saturation priority, scales, file errors."""

from __future__ import annotations

import math
import tomllib

import numpy as np
import pytest

from ni_mav.airframe import Airframe
from ni_mav.config import default_airframe_path
from ni_mav.errors import ConfigError

F450_PATH = default_airframe_path()


@pytest.fixture(scope="module")
def f450() -> Airframe:
    return Airframe.from_toml(F450_PATH)


def raw_f450() -> dict:
    with open(F450_PATH, "rb") as handle:
        return tomllib.load(handle)


# --------------------------------------------------------------------------------- geometry
def test_effectiveness_follows_frd_and_spin_conventions(f450):
    """Rotors on the left (y < 0) roll right-down (+x torque), front rotors pitch up (+y),
    counter-clockwise rotors (spin +1) push the body clockwise from above (+z, nose right)."""
    b = f450.effectiveness
    for i, ((x, y), spin) in enumerate(zip(f450.rotor_positions, f450.rotor_spin)):
        assert b[0, i] == 1.0
        assert math.copysign(1.0, b[1, i]) == -math.copysign(1.0, y)
        assert math.copysign(1.0, b[2, i]) == math.copysign(1.0, x)
        assert b[3, i] == pytest.approx(spin * f450.km / f450.kf)


@pytest.mark.parametrize("thrust_factor, torque", [
    (1.0, [0.0, 0.0, 0.0]), (1.0, [0.8, -0.5, 0.1]), (1.3, [-1.0, 0.5, -0.1]),
    (0.8, [0.3, 0.3, 0.05]), (1.0, [0.0, 0.0, 0.26]), (2.5, [1.5, 1.5, 0.0]),
])
def test_allocation_round_trip_inside_the_envelope(f450, thrust_factor, torque):
    thrust = thrust_factor * f450.hover_thrust
    exact = np.linalg.solve(f450.effectiveness, [thrust, *torque])
    assert np.all(exact >= 0) and np.all(exact <= f450.max_rotor_thrust)   # inside, by construction
    rotors = f450.allocate(thrust, torque)
    assert np.all(rotors >= 0.0) and np.all(rotors <= f450.max_rotor_thrust)
    np.testing.assert_allclose(f450.rotor_thrusts_to_wrench(rotors), [thrust, *torque],
                               rtol=1e-12, atol=1e-12)


@pytest.mark.parametrize("yaw", [2.0, -2.0, 0.5])
def test_yaw_is_sacrificed_first_when_the_rotors_run_out(f450, yaw):
    thrust = f450.hover_thrust
    request = np.array([1.0, -0.5, yaw])            # roll/pitch fit at hover, this yaw does not
    assert np.any(np.linalg.solve(f450.effectiveness, [thrust, *request]) < 0)
    rotors = f450.allocate(thrust, request)
    wrench = f450.rotor_thrusts_to_wrench(rotors)
    np.testing.assert_allclose(wrench[:3], [thrust, 1.0, -0.5], rtol=1e-9)
    assert 0.0 < wrench[3] / yaw < 1.0
    at_a_bound = (rotors.min() == pytest.approx(0.0, abs=1e-12)
                  or rotors.max() == pytest.approx(f450.max_rotor_thrust))
    assert at_a_bound


def test_collective_shifts_before_roll_pitch_give_way_at_low_thrust(f450):
    thrust = 0.3 * f450.hover_thrust
    wrench = f450.rotor_thrusts_to_wrench(f450.allocate(thrust, [1.5, 0.0, 0.0]))
    assert wrench[1] == pytest.approx(1.5, rel=1e-9)
    assert wrench[0] > thrust


def test_roll_pitch_kept_by_shifting_the_collective(f450):
    """Near full thrust a big roll torque needs headroom: the collective drops, roll is kept."""
    thrust = 3.6 * f450.max_rotor_thrust
    request = np.array([2.0, 0.0, 0.0])
    rotors = f450.allocate(thrust, request)
    wrench = f450.rotor_thrusts_to_wrench(rotors)
    assert wrench[1] == pytest.approx(2.0, rel=1e-9)
    assert wrench[0] < thrust
    assert rotors.max() == pytest.approx(f450.max_rotor_thrust)


def test_roll_pitch_scaled_only_when_they_alone_exceed_the_rotor_range(f450):
    request = np.array([20.0, 10.0, 0.0])
    wrench = f450.rotor_thrusts_to_wrench(f450.allocate(f450.hover_thrust, request))
    ratio = wrench[1:3] / request[:2]
    assert ratio[0] == pytest.approx(ratio[1], rel=1e-9)          # direction kept
    assert 0.0 < ratio[0] < 1.0


# ------------------------------------------------------------------------------------ scales
def test_torque_scale_is_px4_quad_x_units(f450):
    """PX4's quad_x unit is sqrt(2) x (roll, pitch) and 2 x (yaw) the torque with the rotors on
    one side of the axis at full thrust and the others off (issue: real PX4 v1.13 and v1.15)."""
    for axis, factor in zip(range(3), (math.sqrt(2.0), math.sqrt(2.0), 2.0)):
        row = f450.effectiveness[axis + 1]
        rotors = np.where(row > 0, f450.max_rotor_thrust, 0.0)
        one_side_full = f450.rotor_thrusts_to_wrench(rotors)[axis + 1]
        assert f450.torque_scale[axis] == pytest.approx(factor * one_side_full, rel=1e-6)
    np.testing.assert_allclose(f450.denormalise_torque(f450.normalise_torque([0.3, -0.2, 0.1])),
                               [0.3, -0.2, 0.1])
    np.testing.assert_allclose(f450.normalise_torque(f450.torque_scale), [1.0, 1.0, 1.0])


def test_unit_roll_command_drives_the_motors_by_the_quad_x_table(f450):
    hover = f450.hover_throttle
    commands = f450.allocate_normalised([0.1, 0.0, 0.0, hover])
    np.testing.assert_allclose(commands, hover + 0.1 * np.array([-0.707107, 0.707107, 0.707107,
                                                                  -0.707107]), atol=1e-6)


def test_iris_on_the_quad_w_mixer_couples_yaw_into_roll():
    """jMAVSim's square iris flown by PX4's quad_w table: 0.99/1.41/1.77 x the one-side-full
    torque, and 0.219 N m of roll per unit of yaw; the service's conversion undoes the coupling."""
    iris = Airframe.from_toml(F450_PATH.parent / "iris.toml")
    effectiveness = iris.control_effectiveness
    one_side_full = 0.5 * np.abs(iris.effectiveness[1:]).sum(axis=1) * iris.max_rotor_thrust
    np.testing.assert_allclose(np.diag(effectiveness) / one_side_full, [0.9908, 1.4142, 1.7653],
                               atol=1e-4)
    assert effectiveness[0, 2] == pytest.approx(0.2191, abs=1e-4)
    pure_yaw = np.array([0.0, 0.0, 0.05])
    wrench = iris.rotor_thrusts_to_wrench(iris.allocate(iris.hover_thrust, pure_yaw))
    np.testing.assert_allclose(wrench[1:], pure_yaw, atol=1e-12)
    np.testing.assert_allclose(iris.hover_torque_authority[:2], [0.9153, 0.9153], atol=1e-4)


def test_ardupilot_quad_plus_unit_is_one_side_full():
    quad = Airframe.from_toml(F450_PATH.parent / "ardupilot-quad.toml").for_autopilot("ardupilot")
    np.testing.assert_allclose(quad.torque_scale[:2], [18.859 * 0.35] * 2, rtol=1e-9)
    assert quad.hover_throttle == pytest.approx(3.0 * 9.80665 / (4 * 18.859), rel=1e-9)


def test_hover_throttle_balances_gravity(f450):
    assert f450.hover_throttle == pytest.approx(f450.mass * f450.gravity / (4 * f450.max_rotor_thrust))
    commands = f450.allocate_normalised([0.0, 0.0, 0.0, f450.hover_throttle])
    np.testing.assert_allclose(commands, f450.hover_throttle, rtol=1e-12)
    thrusts = f450.rotor_speeds_to_thrusts(f450.motor_commands_to_speeds(commands))
    assert thrusts.sum() == pytest.approx(f450.mass * f450.gravity, rel=1e-12)


def test_hover_torque_authority_is_reachable_without_losing_thrust(f450):
    for axis in range(3):
        torque = np.zeros(3)
        torque[axis] = f450.hover_torque_authority[axis]
        rotors = f450.allocate(f450.hover_thrust, torque)
        wrench = f450.rotor_thrusts_to_wrench(rotors)
        assert wrench[axis + 1] == pytest.approx(torque[axis], rel=1e-9)
        assert wrench[0] == pytest.approx(f450.hover_thrust, rel=1e-9)
        torque[axis] *= 1.05                              # just beyond: something must give
        wrench = f450.rotor_thrusts_to_wrench(f450.allocate(f450.hover_thrust, torque))
        assert not (np.isclose(wrench[axis + 1], torque[axis]) and np.isclose(wrench[0], f450.hover_thrust))


@pytest.mark.parametrize("command", [0.0, 0.04, 0.2184, 0.5, 1.0])
def test_motor_command_is_thrust_linear(f450, command):
    speed = f450.motor_commands_to_speeds([command])[0]
    assert speed == pytest.approx(f450.rotor_speed_max * math.sqrt(command))
    thrust = f450.rotor_speeds_to_thrusts([speed])[0]
    assert thrust == pytest.approx(command * f450.max_rotor_thrust, rel=1e-12, abs=1e-12)
    assert f450.thrusts_to_motor_commands([thrust])[0] == pytest.approx(command, abs=1e-12)
    np.testing.assert_allclose(f450.thrusts_to_rotor_speeds([thrust]), [speed], atol=1e-9)


def test_motor_commands_are_clipped_to_the_unit_range(f450):
    np.testing.assert_allclose(f450.motor_commands_to_speeds([-0.5, 1.5]), [0.0, f450.rotor_speed_max])
    np.testing.assert_allclose(f450.thrusts_to_motor_commands([-1.0, 2 * f450.max_rotor_thrust]), [0.0, 1.0])


def test_normalised_thrust_round_trip(f450):
    assert f450.normalise_thrust(f450.denormalise_thrust(0.37)) == pytest.approx(0.37)
    assert f450.denormalise_thrust(1.0) == pytest.approx(4 * f450.max_rotor_thrust)


# ------------------------------------------------------------------------------- file errors
def test_missing_airframe_file(tmp_path):
    path = tmp_path / "nope.toml"
    with pytest.raises(ConfigError) as caught:
        Airframe.from_toml(path)
    assert str(path) in str(caught.value) and "existing airframe" in caught.value.allowed


def test_airframe_file_with_bad_toml(tmp_path):
    path = tmp_path / "bad.toml"
    path.write_text("mass_kg = = 1\n")
    with pytest.raises(ConfigError) as caught:
        Airframe.from_toml(path)
    assert caught.value.key == "<syntax>" and str(path) in str(caught.value)


@pytest.mark.parametrize("key, value, allowed", [
    ("colour", "red", "one of the airframe keys"),
    ("mass_kg", -1.4, "non-negative"),
    ("mass_kg", 0.0, "positive"),
    ("mass_kg", "heavy", "a number"),
    ("mass_kg", True, "a number"),
    ("inertia_kgm2", [0.019, 0.019], "3 finite positive"),
    ("inertia_kgm2", [0.019, -0.019, 0.025], "3 finite positive"),
    ("inertia_kgm2", 0.019, "a list"),
    ("rotor_spin", [1, 1, 1, -1], "two +1"),
    ("rotor_positions_m", [[0.1, 0.1], [0.1, -0.1], [-0.1, 0.1]], "four [x, y] pairs"),
    ("rotor_speed_min_radps", 2000.0, "less than rotor_speed_max_radps"),
    ("motor_time_constant_s", 0.0, "positive"),
    ("thrust_coeff_N_per_rad2s2", math.nan, "finite"),
    ("mixer", "quad_q", "one of ['quad_x', 'quad_w', 'quad_plus', 'table']"),
    ("mixer_table", [[0.5, 0.5, 0.5, 1.0]] * 4, "absent unless mixer"),
])
def test_bad_airframe_values_name_key_value_and_allowed(key, value, allowed):
    data = raw_f450()
    data[key] = value
    with pytest.raises(ConfigError) as caught:
        Airframe.from_mapping(data, source="test-airframe.toml")
    error = caught.value
    assert error.key == key and error.source == "test-airframe.toml"
    assert allowed in error.allowed
    assert key in str(error) and "test-airframe.toml" in str(error) and repr(value)[:10] in str(error)


def test_missing_airframe_key_is_named():
    data = raw_f450()
    del data["motor_time_constant_s"]
    with pytest.raises(ConfigError) as caught:
        Airframe.from_mapping(data, source="x.toml")
    assert caught.value.key == "motor_time_constant_s" and caught.value.value == "<missing>"


def test_a_table_mixer_that_cannot_make_yaw_is_refused():
    data = raw_f450()
    data["mixer"] = "table"
    data["mixer_table"] = [[-0.7, 0.7, 0.0, 1.0], [0.7, -0.7, 0.0, 1.0],
                           [0.7, 0.7, 0.0, 1.0], [-0.7, -0.7, 0.0, 1.0]]
    with pytest.raises(ConfigError) as caught:
        Airframe.from_mapping(data, source="x.toml")
    assert caught.value.key == "mixer" and "singular" in caught.value.allowed


def test_an_explicit_table_equal_to_quad_x_gives_the_same_airframe(f450):
    data = raw_f450()
    data["mixer"] = "table"
    data["mixer_table"] = f450.mixer.table.tolist()
    same = Airframe.from_mapping(data, source="x.toml")
    np.testing.assert_allclose(same.control_effectiveness, f450.control_effectiveness)


def test_a_table_mixer_without_its_table_names_mixer_table():
    data = raw_f450()
    data["mixer"] = "table"
    with pytest.raises(ConfigError) as caught:
        Airframe.from_mapping(data, source="x.toml")
    assert caught.value.key == "mixer_table" and caught.value.value == "<missing>"
    assert "four rows [roll, pitch, yaw, thrust]" in caught.value.allowed


def test_one_frame_two_autopilots_two_units(f450):
    """ArduPilot's unit on the same square X is 1/sqrt(2) (roll, pitch) and 1/2 (yaw) of PX4's."""
    ardupilot = f450.for_autopilot("ardupilot")
    np.testing.assert_allclose(f450.torque_scale / ardupilot.torque_scale,
                               [math.sqrt(2.0), math.sqrt(2.0), 2.0], rtol=1e-6)
    np.testing.assert_allclose(ardupilot.for_autopilot("px4").control_effectiveness,
                               f450.control_effectiveness)


def test_ardupilot_cannot_fly_a_wide_quad_table():
    iris = Airframe.from_toml(F450_PATH.parent / "iris.toml")
    with pytest.raises(ConfigError) as caught:
        iris.for_autopilot("ardupilot")
    assert caught.value.key == "mixer" and "quad_x (FRAME_TYPE 1)" in caught.value.allowed

"""The SITL's ArduCopter flavour without sockets: SET_ATTITUDE_TARGET rules, modes, GUID_TIMEOUT,
climb-rate vs thrust semantics, parameters, and the wire-level flavour (heartbeat, streams)."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from pymavlink.dialects.v20 import common as mavlink

from ni_mav.control.angles import euler_to_quaternion
from ni_mav.modes import ArduCopterMode as Mode
from sitl.ardupilot.autopilot import ArduCopterAutopilot
from sitl.ardupilot.parameters import INT16, INT32, REAL32, ArduPilotParameterTable
from sitl.ardupilot.rules import (IGNORE_ATTITUDE, IGNORE_PITCH_RATE, IGNORE_ROLL_RATE,
                                  IGNORE_THRUST, IGNORE_YAW_RATE, THRUST_AS_THRUST, AngleTarget,
                                  Rejection, interpret_attitude_target, thrust_to_climb_rate)
from sitl.ardupilot.climb_rate import angle_boost
from sitl.server.commands import MessageHandler, arducopter_mode_from_command
from sitl.config import FLAVOURS, default_sitl_config_path, load_sitl_config
from sitl.server.flavour import ARDUPILOT, PX4, flavour_for
from sitl.simulation import Simulation
from sitl.server.telemetry import ServerCounters, Telemetry

ROLL_20 = euler_to_quaternion([np.radians(20.0), 0.0, 0.0])
LEVEL = euler_to_quaternion([0.0, 0.0, 0.0])
ALL_RATES = IGNORE_ROLL_RATE | IGNORE_PITCH_RATE | IGNORE_YAW_RATE
UP, DOWN = 2.5, 1.5          # WPNAV_SPEED_UP / _DN defaults [m/s]


@pytest.fixture(scope="module")
def base_config():
    config = load_sitl_config(default_sitl_config_path())
    return dataclasses.replace(config, autopilot=dataclasses.replace(config.autopilot,
                                                                      flavour="ardupilot"))


def make_sim(base_config, **autopilot) -> Simulation:
    config = dataclasses.replace(base_config,
                                 autopilot=dataclasses.replace(base_config.autopilot, **autopilot))
    return Simulation(config, seed=1)


def fly(sim: Simulation, seconds: float, send=None, every: float = 0.02) -> None:
    """Step ``seconds`` of simulated time, calling ``send()`` every ``every`` s."""
    period = int(round(every / sim.dt))
    for k in range(int(round(seconds / sim.dt))):
        if send is not None and k % period == 0:
            send()
        sim.step()


def texts(autopilot) -> list[str]:
    return [event.text for event in autopilot.pop_events()]


# ------------------------------------------------------------------------------ the rules
@pytest.mark.parametrize("type_mask", [IGNORE_ROLL_RATE, IGNORE_PITCH_RATE, IGNORE_YAW_RATE,
                                       IGNORE_ROLL_RATE | IGNORE_PITCH_RATE,
                                       IGNORE_ROLL_RATE | IGNORE_YAW_RATE,
                                       IGNORE_PITCH_RATE | IGNORE_YAW_RATE,
                                       IGNORE_ATTITUDE | IGNORE_YAW_RATE,
                                       IGNORE_ATTITUDE | IGNORE_ROLL_RATE | IGNORE_PITCH_RATE])
def test_partial_rate_masks_are_ill_formed(type_mask):
    result = interpret_attitude_target(type_mask, ROLL_20, (0.1, 0.2, 0.3), 0.5, 0, UP, DOWN)
    assert result is Rejection.PARTIAL_RATES


@pytest.mark.parametrize("type_mask, q, expected", [
    (IGNORE_THRUST | ALL_RATES, ROLL_20, Rejection.THROTTLE_IGNORED),
    (IGNORE_THRUST | IGNORE_ATTITUDE, LEVEL, Rejection.THROTTLE_IGNORED),
    (ALL_RATES, 1.011 * ROLL_20, Rejection.NOT_UNIT_QUATERNION),       # |q|^2 - 1 = 0.022
    (ALL_RATES, 0.99 * ROLL_20, Rejection.NOT_UNIT_QUATERNION),
    (ALL_RATES, np.zeros(4), Rejection.NOT_UNIT_QUATERNION),
    (ALL_RATES, [np.nan, 0, 0, 0], Rejection.NOT_UNIT_QUATERNION),
    (ALL_RATES, 1.0004 * ROLL_20, None),                               # within 1e-3: accepted
    (IGNORE_ATTITUDE, np.zeros(4), None),                              # q not looked at
    (0, ROLL_20, None),
])
def test_throttle_and_quaternion_rules(type_mask, q, expected):
    result = interpret_attitude_target(type_mask, q, (0.0, 0.0, 0.0), 0.5, 0, UP, DOWN)
    if expected is None:
        assert isinstance(result, AngleTarget)
    else:
        assert result is expected


def test_non_finite_rates_or_thrust_are_ill_formed():
    assert interpret_attitude_target(0, LEVEL, (np.nan, 0, 0), 0.5, 0, UP, DOWN) is Rejection.NON_FINITE
    assert interpret_attitude_target(ALL_RATES, LEVEL, (0, 0, 0), np.inf, 8, UP, DOWN) \
        is Rejection.NON_FINITE
    # ignored rates may be anything
    assert isinstance(interpret_attitude_target(ALL_RATES, LEVEL, (np.nan,) * 3, 0.5, 0, UP, DOWN),
                      AngleTarget)


def test_accepted_target_carries_attitude_rates_or_neither():
    with_rates = interpret_attitude_target(0, ROLL_20, (0.1, -0.2, 0.3), 0.5, 0, UP, DOWN)
    np.testing.assert_allclose(with_rates.quaternion, ROLL_20)
    np.testing.assert_allclose(with_rates.rates, [0.1, -0.2, 0.3])
    attitude_only = interpret_attitude_target(ALL_RATES, ROLL_20, (0.1, -0.2, 0.3), 0.5, 0, UP, DOWN)
    np.testing.assert_allclose(attitude_only.rates, 0.0)
    rates_only = interpret_attitude_target(IGNORE_ATTITUDE, ROLL_20, (0.0, 0.0, 0.4), 0.5, 0, UP,
                                           DOWN)
    assert rates_only.quaternion is None
    np.testing.assert_allclose(rates_only.rates, [0.0, 0.0, 0.4])


@pytest.mark.parametrize("thrust, climb", [(0.5, 0.0), (1.0, UP), (0.0, -DOWN), (0.75, UP / 2),
                                           (0.25, -DOWN / 2), (1.7, UP), (-3.0, -DOWN),
                                           (0.6, 0.2 * UP)])
def test_thrust_to_climb_rate(thrust, climb):
    assert thrust_to_climb_rate(thrust, UP, DOWN) == pytest.approx(climb)


@pytest.mark.parametrize("options, thrust, use_thrust, value", [
    (0, 0.8, False, 0.6 * UP), (THRUST_AS_THRUST, 0.8, True, 0.8),
    (THRUST_AS_THRUST | 1 | 4, 0.3, True, 0.3),           # other option bits do not matter
    (THRUST_AS_THRUST, 1.5, True, 1.0), (THRUST_AS_THRUST, -2.0, True, -1.0),
    (7, 0.3, False, -0.4 * DOWN),                        # bit 3 clear
])
def test_guid_options_bit_3_selects_thrust_or_climb_rate(options, thrust, use_thrust, value):
    target = interpret_attitude_target(ALL_RATES, LEVEL, (0, 0, 0), thrust, options, UP, DOWN)
    assert target.use_thrust is use_thrust
    assert (target.thrust if use_thrust else target.climb_rate) == pytest.approx(value)
    assert (target.climb_rate if use_thrust else target.thrust) == 0.0


def test_angle_boost_keeps_vertical_thrust_and_fades_out_inverted():
    assert angle_boost(0.3, 0.0, 0.0) == pytest.approx(0.3)
    roll = np.radians(20.0)
    assert angle_boost(0.3, roll, 0.0) * np.cos(roll) == pytest.approx(0.3)
    assert angle_boost(0.3, np.radians(30), np.radians(20)) == pytest.approx(
        0.3 / (np.cos(np.radians(30)) * np.cos(np.radians(20))))
    assert angle_boost(0.3, np.radians(89.0), 0.0) < 0.3 * 10       # boost capped and faded
    assert angle_boost(0.3, np.pi, 0.0) == 0.0                       # upside down: nothing


# ------------------------------------------------------------------------------ modes
def test_hover_start_is_armed_in_guided_and_ground_start_disarmed_in_stabilize(base_config):
    sim = make_sim(base_config)
    assert sim.autopilot.armed and sim.autopilot.custom_mode == Mode.GUIDED
    assert sim.autopilot.system_status == mavlink.MAV_STATE_ACTIVE
    assert texts(sim.autopilot)[0].startswith("ArduCopter V4.5.7")
    ground = make_sim(base_config, start="ground")
    assert not ground.autopilot.armed and ground.autopilot.custom_mode == Mode.STABILIZE
    assert ground.autopilot.system_status == mavlink.MAV_STATE_STANDBY
    fly(ground, 0.1)
    assert np.all(ground.autopilot.motors == 0.0)


@pytest.mark.parametrize("mode", [Mode.STABILIZE, Mode.ALT_HOLD, Mode.GUIDED, Mode.LAND,
                                  Mode.BRAKE, Mode.GUIDED_NOGPS])
def test_flown_modes_are_entered_directly(base_config, mode):
    sim = make_sim(base_config)
    assert sim.autopilot.handle_set_mode(sim.time, int(mode), sim.state) == mavlink.MAV_RESULT_ACCEPTED
    assert sim.autopilot.custom_mode == mode and sim.autopilot.mode_name == mode.name


@pytest.mark.parametrize("number, text", [(int(Mode.AUTO), "Mode change to AUTO failed"),
                                          (int(Mode.ACRO), "Mode change to ACRO failed"),
                                          (99, "No such mode 99")])
def test_other_modes_fail_with_arducopter_statustext(base_config, number, text):
    sim = make_sim(base_config)
    texts(sim.autopilot)
    assert sim.autopilot.handle_set_mode(sim.time, number, sim.state) == mavlink.MAV_RESULT_FAILED
    assert sim.autopilot.custom_mode == Mode.GUIDED
    assert any(t.startswith(text) for t in texts(sim.autopilot))


def test_arming_rules(base_config):
    sim = make_sim(base_config)
    ap = sim.autopilot
    fly(sim, 0.05)
    assert ap.handle_arm(sim.time, False) == mavlink.MAV_RESULT_FAILED and ap.armed  # flying
    assert ap.handle_arm(sim.time, False, force=True) == mavlink.MAV_RESULT_ACCEPTED
    assert not ap.armed and "Disarming motors" in texts(ap)
    ground = make_sim(base_config, start="ground")
    ground.autopilot.handle_set_mode(0.0, int(Mode.LAND), ground.state)
    assert ground.autopilot.handle_arm(0.0, True) == mavlink.MAV_RESULT_FAILED
    assert "Arm: Mode not armable" in texts(ground.autopilot)
    ground.autopilot.handle_set_mode(0.0, int(Mode.GUIDED_NOGPS), ground.state)
    assert ground.autopilot.handle_arm(0.0, True) == mavlink.MAV_RESULT_ACCEPTED
    assert "Arming motors" in texts(ground.autopilot)


def test_guided_nogps_on_the_ground_idles_until_a_climb_is_asked_for(base_config):
    sim = make_sim(base_config, start="ground")
    ap = sim.autopilot
    ap.handle_set_mode(0.0, int(Mode.GUIDED_NOGPS), sim.state)
    ap.handle_arm(0.0, True)
    fly(sim, 0.5, lambda: ap.handle_attitude_target(sim.time, ALL_RATES, LEVEL, (0, 0, 0), 0.5))
    assert sim.state.landed and np.all(ap.motors < 0.1)
    fly(sim, 2.0, lambda: ap.handle_attitude_target(sim.time, ALL_RATES, LEVEL, (0, 0, 0), 0.7))
    assert not sim.state.landed
    assert -sim.state.velocity[2] == pytest.approx(0.4 * UP, abs=0.15)   # climbing at 1 m/s


# ------------------------------------------------------------------------------ set-point rules
def test_set_attitude_target_is_ignored_outside_guided(base_config):
    sim = make_sim(base_config)
    ap = sim.autopilot
    for mode in (Mode.LOITER, Mode.ALT_HOLD, Mode.STABILIZE):
        ap.handle_set_mode(sim.time, int(mode), sim.state)
        before = ap.ignored_setpoints
        fly(sim, 0.5, lambda: ap.handle_attitude_target(sim.time, ALL_RATES, ROLL_20, (0, 0, 0), 0.5))
        assert ap.ignored_setpoints == before + 25 and ap.rejected_setpoints == 0
        assert abs(np.degrees(sim.state.euler[0])) < 2.0


def test_actuator_controls_are_ignored_and_counted(base_config):
    sim = make_sim(base_config)
    ap = sim.autopilot
    ap.handle_set_mode(sim.time, int(Mode.GUIDED_NOGPS), sim.state)
    fly(sim, 0.3, lambda: ap.handle_actuator_controls(sim.time, (0.5, 0.0, 0.0, 0.9)))
    assert ap.ignored_setpoints == 15
    assert abs(np.degrees(sim.state.euler[0])) < 2.0


def roll_step(sim: Simulation, seconds: float, type_mask: int, thrust: float, q=ROLL_20) -> None:
    ap = sim.autopilot
    fly(sim, seconds, lambda: ap.handle_attitude_target(sim.time, type_mask, q, (0, 0, 0), thrust))


@pytest.mark.parametrize("options, thrust", [(THRUST_AS_THRUST, None), (0, 0.5)])
def test_roll_step_in_guided_nogps_with_either_thrust_semantic(base_config, options, thrust):
    sim = make_sim(base_config, guided_options=options)
    ap = sim.autopilot
    thrust = sim.airframe.hover_throttle if thrust is None else thrust
    assert ap.handle_set_mode(sim.time, int(Mode.GUIDED_NOGPS), sim.state) == 0
    z0 = sim.state.position[2]
    roll_step(sim, 2.0, ALL_RATES, thrust)
    assert np.degrees(sim.state.euler[0]) == pytest.approx(20.0, abs=1.0)
    assert abs(np.degrees(sim.state.euler[1])) < 1.0
    assert abs(sim.state.position[2] - z0) < (0.6 if options else 0.1)   # climb-rate: held
    assert ap.rejected_setpoints == 0 and ap.ignored_setpoints == 0


def test_climb_rate_semantic_climbs_and_descends_at_the_mapped_rate(base_config):
    sim = make_sim(base_config)
    sim.autopilot.handle_set_mode(sim.time, int(Mode.GUIDED_NOGPS), sim.state)
    for thrust, seconds in ((0.9, 3.0), (0.1, 4.5)):     # WPNAV_ACCEL_Z: 1 m/s^2 of shaping
        roll_step(sim, seconds, ALL_RATES, thrust, LEVEL)
        assert -sim.state.velocity[2] == pytest.approx(thrust_to_climb_rate(thrust, UP, DOWN),
                                                       abs=0.1)


def test_thrust_semantic_below_hover_descends(base_config):
    sim = make_sim(base_config, guided_options=THRUST_AS_THRUST)
    sim.autopilot.handle_set_mode(sim.time, int(Mode.GUIDED_NOGPS), sim.state)
    roll_step(sim, 1.0, ALL_RATES, 0.5 * sim.airframe.hover_throttle, LEVEL)
    assert sim.state.velocity[2] > 2.0                     # falling: thrust is thrust
    roll_step(sim, 2.0, ALL_RATES, 0.5, LEVEL)             # 0.5 is not "hold" here
    assert sim.state.velocity[2] < -1.0


def test_partial_mask_in_guided_nogps_keeps_the_previous_target(base_config):
    sim = make_sim(base_config)
    ap = sim.autopilot
    ap.handle_set_mode(sim.time, int(Mode.GUIDED_NOGPS), sim.state)
    roll_step(sim, 1.0, IGNORE_ROLL_RATE | IGNORE_PITCH_RATE, 0.5)     # never accepted
    assert abs(np.degrees(sim.state.euler[0])) < 1.0 and ap.rejected_setpoints == 50
    roll_step(sim, 1.0, ALL_RATES, 0.5)                                 # accepted
    roll_step(sim, 1.0, IGNORE_YAW_RATE, 0.5, LEVEL)                    # ill-formed "level"
    assert np.degrees(sim.state.euler[0]) == pytest.approx(20.0, abs=1.0)
    assert ap.custom_mode == Mode.GUIDED_NOGPS


def test_ill_formed_target_in_guided_stops_and_holds_position(base_config):
    sim = make_sim(base_config)
    ap = sim.autopilot
    ap.handle_set_mode(sim.time, int(Mode.GUIDED), sim.state)
    assert ap.position_control_active                     # GUIDED starts by holding position
    roll_step(sim, 1.5, ALL_RATES, 0.5)
    assert not ap.position_control_active and np.degrees(sim.state.euler[0]) > 15.0
    moving = sim.state.velocity[1]
    assert moving > 2.0                                                 # rolled right: east
    roll_step(sim, 0.02, ALL_RATES | IGNORE_THRUST, 0.5)                # throttle ignored
    assert ap.position_control_active and ap.rejected_setpoints == 1
    stopping_point = ap.hold_target.position.copy()
    assert stopping_point[1] > sim.state.position[1] + 1.0              # ahead: it brakes
    fly(sim, 4.0)
    assert np.linalg.norm(sim.state.velocity) < 0.35
    assert np.linalg.norm(sim.state.position[:2] - stopping_point[:2]) < 1.5
    assert abs(np.degrees(sim.state.euler[0])) < 3.0


def test_rates_only_target_turns_the_vehicle_at_that_rate(base_config):
    sim = make_sim(base_config)
    ap = sim.autopilot
    ap.handle_set_mode(sim.time, int(Mode.GUIDED_NOGPS), sim.state)
    yaw0 = sim.state.euler[2]
    fly(sim, 2.0, lambda: ap.handle_attitude_target(sim.time, IGNORE_ATTITUDE, LEVEL,
                                                     (0.0, 0.0, 0.5), 0.5))
    turned = np.unwrap([yaw0, sim.state.euler[2]])[1] - yaw0
    assert turned == pytest.approx(1.0, abs=0.15)
    assert np.max(np.abs(np.degrees(sim.state.euler[:2]))) < 3.0


# ------------------------------------------------------------------------------ GUID_TIMEOUT
@pytest.mark.parametrize("options", [0, THRUST_AS_THRUST])
def test_guid_timeout_levels_holds_altitude_and_says_nothing(base_config, options):
    sim = make_sim(base_config, guided_options=options, guided_timeout=0.5)
    ap = sim.autopilot
    ap.handle_set_mode(sim.time, int(Mode.GUIDED_NOGPS), sim.state)
    texts(ap)
    thrust = sim.airframe.hover_throttle if options else 0.5
    roll_step(sim, 1.0, ALL_RATES, thrust)
    last = sim.time
    fly(sim, 0.45)
    assert np.degrees(sim.state.euler[0]) == pytest.approx(20.0, abs=1.5) and not ap.angle.timed_out
    fly(sim, 0.1)
    assert ap.angle.timed_out and not texts(ap)       # ArduCopter sends no STATUSTEXT
    z_timeout = sim.state.position[2]
    fly(sim, 2.0)
    assert abs(np.degrees(sim.state.euler[0])) < 1.5 and not texts(ap)
    assert abs(sim.state.position[2] - z_timeout) < 0.4                 # climb rate 0 now
    assert not ap.angle.use_thrust and ap.custom_mode == Mode.GUIDED_NOGPS
    assert sim.time - last > 0.5
    roll_step(sim, 1.0, ALL_RATES, thrust)                               # following again
    assert np.degrees(sim.state.euler[0]) == pytest.approx(20.0, abs=1.5)
    assert ap.angle.use_thrust is bool(options)


def test_guid_timeout_parameter_is_live_and_has_arducopters_floor(base_config):
    sim = make_sim(base_config)
    ap = sim.autopilot
    ap.handle_set_mode(sim.time, int(Mode.GUIDED_NOGPS), sim.state)
    ap.params.set("GUID_TIMEOUT", 0.0)                      # stored, but 0.1 s is the floor
    assert ap.params["GUID_TIMEOUT"] == 0.0
    roll_step(sim, 0.2, ALL_RATES, 0.5)
    assert ap.handle_attitude_target(sim.time, ALL_RATES, ROLL_20, (0, 0, 0), 0.5)
    fly(sim, 0.09)
    assert not ap.angle.timed_out
    fly(sim, 0.03)
    assert ap.angle.timed_out


def test_land_descends_touches_down_and_disarms(base_config):
    sim = make_sim(base_config, start_altitude=1.5)
    ap = sim.autopilot
    ap.handle_set_mode(sim.time, int(Mode.LAND), sim.state)
    fly(sim, 1.5)
    assert -sim.state.velocity[2] == pytest.approx(-0.5, abs=0.1)      # LAND_SPEED 50 cm/s
    fly(sim, 4.0)
    assert sim.state.landed and not ap.armed and "Disarming motors" in texts(ap)


# ------------------------------------------------------------------------------ parameters
@pytest.fixture()
def table(base_config):
    sim = make_sim(base_config)
    return sim, ArduPilotParameterTable(sim.autopilot, 1)


def test_parameters_are_read_by_name_and_index_as_c_cast_floats(table):
    _, params = table
    index = params.find("GUID_OPTIONS")
    message = params.message(index)
    assert (message.param_id, message.param_value, message.param_type) == ("GUID_OPTIONS", 0.0, INT32)
    assert params.find("", index) == index and params.find("NOPE") is None
    assert params.message(params.find("GUID_TIMEOUT")).param_value == pytest.approx(3.0)
    assert params.message(params.find("GUID_TIMEOUT")).param_type == REAL32
    assert params.message(params.find("LAND_SPEED")).param_type == INT16
    assert params.message(params.find("ATC_RAT_RLL_P")).param_value == pytest.approx(0.135)
    assert params.message(params.find("ATC_ANG_PIT_P")).param_value == pytest.approx(4.5)
    assert params.message(params.find("ATC_RAT_YAW_I")).param_value == pytest.approx(0.018)
    assert all(params.message(i).param_count == len(params) for i in range(len(params)))
    assert all(len(params.message(i).param_id) <= 16 for i in range(len(params)))


@pytest.mark.parametrize("name, wire, stored", [
    ("GUID_OPTIONS", 8.0, 8.0), ("GUID_OPTIONS", 7.6, 8.0), ("GUID_OPTIONS", -2.5, -3.0),
    ("LAND_SPEED", 40000.0, 32767.0), ("GUID_TIMEOUT", 1.25, 1.25),
    ("ATC_RAT_PIT_D", 0.004, np.float32(0.004)),
])
def test_param_set_coerces_like_ap_param(table, name, wire, stored):
    _, params = table
    index = params.set(name, wire)
    assert index == params.find(name)
    assert params.message(index).param_value == pytest.approx(float(stored))


@pytest.mark.parametrize("name, wire", [("GUID_OPTIONS", float("nan")), ("GUID_TIMEOUT", float("inf")),
                                        ("NOT_A_PARAM", 1.0)])
def test_param_set_of_unknown_or_non_finite_is_ignored(table, name, wire):
    sim, params = table
    assert params.set(name, wire) is None and params.reply_when_refused is False
    assert sim.autopilot.params["GUID_OPTIONS"] == 0.0


def test_attitude_and_climb_parameters_are_live(table):
    sim, params = table
    params.set("ATC_RAT_RLL_P", 0.2)
    params.set("ATC_ANG_YAW_P", 3.0)
    assert sim.autopilot.cascade.rate_control.gain_p[0] == pytest.approx(0.2)
    assert sim.autopilot.cascade.angle_control.angle_p[2] == pytest.approx(3.0)
    params.set("WPNAV_SPEED_UP", 100.0)
    params.set("PSC_VELZ_P", 4.0)
    assert sim.autopilot.vertical.speed_up == pytest.approx(1.0)
    assert sim.autopilot.vertical.gains.kp_vel == pytest.approx(4.0)
    params.set("GUID_OPTIONS", 8)
    sim.autopilot.handle_set_mode(sim.time, int(Mode.GUIDED_NOGPS), sim.state)
    assert sim.autopilot.handle_attitude_target(sim.time, ALL_RATES, LEVEL, (0, 0, 0), 0.3)
    assert sim.autopilot.angle.use_thrust


# ------------------------------------------------------------------------------ the wire flavour
def test_flavours_are_known_to_the_config():
    assert set(FLAVOURS) == {"px4", "ardupilot"}
    assert flavour_for("px4") is PX4 and flavour_for("ardupilot") is ARDUPILOT
    with pytest.raises(ValueError, match="ardupilot"):
        flavour_for("inav")


def test_heartbeat_and_version_say_arducopter(base_config):
    sim = make_sim(base_config)
    telemetry = Telemetry(sim, ServerCounters)
    hb = telemetry.heartbeat()
    assert hb.autopilot == mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA and hb.type == mavlink.MAV_TYPE_QUADROTOR
    assert hb.custom_mode == Mode.GUIDED
    flags = (mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | mavlink.MAV_MODE_FLAG_STABILIZE_ENABLED
             | mavlink.MAV_MODE_FLAG_MANUAL_INPUT_ENABLED | mavlink.MAV_MODE_FLAG_GUIDED_ENABLED
             | mavlink.MAV_MODE_FLAG_SAFETY_ARMED)
    assert hb.base_mode == flags
    sim.autopilot.handle_set_mode(sim.time, int(Mode.GUIDED_NOGPS), sim.state)
    hb = telemetry.heartbeat()
    assert hb.custom_mode == 20 and not hb.base_mode & mavlink.MAV_MODE_FLAG_GUIDED_ENABLED
    version = telemetry.autopilot_version()
    assert version.capabilities & mavlink.MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_C_CAST
    assert not version.capabilities & mavlink.MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_BYTEWISE
    assert version.capabilities & mavlink.MAV_PROTOCOL_CAPABILITY_SET_ATTITUDE_TARGET
    assert version.flight_sw_version >> 16 == (4 << 8) | 5
    sim.autopilot.handle_actuator_controls(sim.time, (0, 0, 0, 0.5))
    assert telemetry.sys_status().errors_count4 == 1


def test_a_new_link_streams_only_the_heartbeat_until_asked():
    schedule = ARDUPILOT.stream_schedule()
    due = set()
    for k in range(2000):
        due.update(schedule.due(k * 0.001))
    assert due == {mavlink.MAVLINK_MSG_ID_HEARTBEAT}
    assert schedule.set_interval(mavlink.MAVLINK_MSG_ID_ATTITUDE, 20_000, 2.0)
    attitude = sum(mavlink.MAVLINK_MSG_ID_ATTITUDE in schedule.due(2.0 + k * 0.001)
                   for k in range(1000))
    assert attitude == 50
    assert schedule.set_interval(mavlink.MAVLINK_MSG_ID_ATTITUDE, 0, 3.0)     # 0: default = off
    assert schedule.interval_us(mavlink.MAVLINK_MSG_ID_ATTITUDE) == -1
    px4 = PX4.stream_schedule()
    assert mavlink.MAVLINK_MSG_ID_ATTITUDE in px4.due(0.0)                    # PX4 streams at once


def command_long(command: int, *params: float):
    """A COMMAND_LONG as received: packed and parsed by pymavlink (source 255/190)."""
    sender = mavlink.MAVLink(None, 255, 190)
    values = list(params) + [0.0] * (7 - len(params))
    data = mavlink.MAVLink_command_long_message(1, 1, command, 0, *values).pack(sender)
    return mavlink.MAVLink(None, 1, 1).parse_buffer(data)[0]


def test_do_set_mode_takes_the_mode_number_in_param2(base_config):
    sim = make_sim(base_config)
    handler = MessageHandler(sim, Telemetry(sim, ServerCounters), None, 1, 1,
                             reboot=lambda: None, setup_signing=lambda key: None)
    assert arducopter_mode_from_command([1, 20, 0, 0, 0, 0, 0]) == 20
    replies = handler.handle(command_long(mavlink.MAV_CMD_DO_SET_MODE, 1, 20), None).messages
    assert [r.get_type() for r in replies] == ["COMMAND_ACK"]   # the server adds the HEARTBEAT
    assert replies[0].result == mavlink.MAV_RESULT_ACCEPTED and sim.autopilot.custom_mode == 20
    replies = handler.handle(command_long(mavlink.MAV_CMD_DO_SET_MODE, 1, 3), None).messages
    assert [r.get_type() for r in replies] == ["COMMAND_ACK"]
    assert replies[0].result == mavlink.MAV_RESULT_FAILED
    replies = handler.handle(command_long(mavlink.MAV_CMD_DO_SET_MODE, 0, 4), None).messages
    assert replies[0].result == mavlink.MAV_RESULT_DENIED and sim.autopilot.custom_mode == 20


def test_autopilot_class_matches_the_px4_interface():
    from sitl.px4.autopilot import Autopilot

    public = {name for name in dir(Autopilot) if not name.startswith("_")}
    assert public <= set(dir(ArduCopterAutopilot)) | {"stream"}


def test_command_line_and_config_select_the_flavour(tmp_path):
    from ni_mav.config import default_airframe_path
    from sitl.cli import build_parser, load_config
    from sitl.testing import sitl_command

    config = load_config(build_parser().parse_args(["--autopilot", "ardupilot"]))
    assert config.autopilot.flavour == "ardupilot"
    assert Simulation(config).autopilot.mode_name == "GUIDED"
    assert load_config(build_parser().parse_args([])).autopilot.flavour == "px4"
    path = tmp_path / "sitl.toml"
    path.write_text(f'[airframe]\nfile = "{default_airframe_path()}"\n[autopilot]\n'
                    'flavour = "ardupilot"\nguided_timeout_s = 1.5\nguided_options = 8\n')
    sim = Simulation(load_sitl_config(path))
    assert isinstance(sim.autopilot, ArduCopterAutopilot) and sim.flavour is ARDUPILOT
    assert sim.autopilot.params["GUID_TIMEOUT"] == 1.5 and sim.autopilot.params["GUID_OPTIONS"] == 8
    command = sitl_command(1, 2, autopilot="ardupilot")
    assert command[command.index("--autopilot") + 1] == "ardupilot"
    assert "--autopilot" not in sitl_command(1, 2)


def test_the_rate_loop_filters_and_feed_forward_are_live(base_config):
    """``ATC_RAT_*_FF/FLTT/FLTE/FLTD`` and ``INS_GYRO_FILTER`` rebuild the rate loop, as the gains."""
    sim = make_sim(base_config)
    params, before = sim.autopilot.params, sim.autopilot.cascade
    assert params["INS_GYRO_FILTER"] == 20 and params["ATC_RAT_YAW_FLTE"] == pytest.approx(2.5)
    assert params.set("ATC_RAT_YAW_FF", 0.1) and params.set("ATC_RAT_RLL_FLTE", 5.0)
    rate = sim.autopilot.cascade.rate_control
    assert sim.autopilot.cascade is not before
    assert rate.gain_ff.tolist() == pytest.approx([0.0, 0.0, 0.1])
    dt = rate.period
    assert rate.alpha_error[0] == pytest.approx(dt / (dt + 1.0 / (2.0 * np.pi * 5.0)))
    assert params.set("INS_GYRO_FILTER", 40)
    assert sim.autopilot.cascade.gyro_filter.b is not None

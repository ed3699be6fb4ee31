"""The emulated PX4 autopilot without sockets: modes, OFFBOARD rules, set-point paths, reboot."""

from __future__ import annotations

import numpy as np
import pytest
from pymavlink.dialects.v20 import common as mavlink

from ni_mav.airframe import Airframe
from ni_mav.control.angles import euler_to_quaternion
from ni_mav.control.px4_cascade import Px4Cascade
from ni_mav.modes import (PX4_HOLD, PX4_MANUAL, PX4_OFFBOARD, PX4_STABILIZED, Px4MainMode,
                          px4_custom_mode)
from sitl.px4.autopilot import (IGNORE_ATTITUDE, IGNORE_PITCH_RATE, IGNORE_ROLL_RATE, IGNORE_THRUST,
                            IGNORE_YAW_RATE, Autopilot)
from sitl.px4 import failsafe as fs
from sitl.config import AutopilotConfig
from sitl.vehicle.plant import VehicleState

RATE_HZ = 1000.0
ALL_RATES_IGNORED = IGNORE_ROLL_RATE | IGNORE_PITCH_RATE | IGNORE_YAW_RATE


@pytest.fixture(scope="module")
def airframe(repo_root) -> Airframe:
    return Airframe.from_toml(repo_root / "configs" / "airframes" / "f450.toml")


def hover_state(altitude: float = 10.0, landed: bool = False) -> VehicleState:
    return VehicleState(time=0.0, position=np.array([0.0, 0.0, -altitude]), velocity=np.zeros(3),
                        quaternion=np.array([1.0, 0.0, 0.0, 0.0]), angular_velocity=np.zeros(3),
                        rotor_speeds=np.zeros(4), landed=landed)


#: What a companion without RC needs on PX4 (docs/deploy.md): no RC-loss failsafe in OFFBOARD.
COMPANION_SETUP = {"COM_RCL_EXCEPT": 4}


def make_autopilot(airframe, start: str = "hover", params=None, **overrides) -> Autopilot:
    """A booted autopilot; ``params`` set after boot (default: :data:`COMPANION_SETUP`; ``{}``
    leaves PX4's own defaults)."""
    config = AutopilotConfig(start=start, start_altitude=10.0, **overrides)
    autopilot = Autopilot(airframe, config, RATE_HZ)
    ground = start == "ground"
    autopilot.boot(0.0, hover_state(0.0 if ground else 10.0, landed=ground))
    for name, value in (COMPANION_SETUP if params is None else params).items():
        assert autopilot.params.set(name, value)
    return autopilot


def stream_actuators(autopilot: Autopilot, t0: float, t1: float, rate_hz: float,
                     controls=(0.0, 0.0, 0.0, 0.5)) -> float:
    """Send actuator set-points at ``rate_hz`` from t0 (inclusive) to t1 (exclusive); last time."""
    t = t0
    for t in np.arange(t0, t1, 1.0 / rate_hz):
        assert autopilot.handle_actuator_controls(float(t), controls)
    return float(t)


def event_texts(autopilot: Autopilot) -> list[str]:
    return [event.text for event in autopilot.pop_events()]


# ------------------------------------------------------------------------------ boot and arming
def test_boot_hover_is_armed_in_hold(airframe):
    autopilot = make_autopilot(airframe, "hover")
    assert autopilot.armed and autopilot.custom_mode == PX4_HOLD
    assert autopilot.system_status == mavlink.MAV_STATE_ACTIVE


def test_boot_ground_is_disarmed_and_motors_stay_off(airframe):
    autopilot = make_autopilot(airframe, "ground")
    assert not autopilot.armed
    assert autopilot.system_status == mavlink.MAV_STATE_STANDBY
    motors = autopilot.step(0.001, hover_state(0.0, landed=True), np.zeros(3), np.zeros(3))
    assert np.all(motors == 0.0)


def test_disarm_in_air_needs_force(airframe):
    autopilot = make_autopilot(airframe, "hover")
    autopilot.step(0.001, hover_state(), np.zeros(3), np.zeros(3))
    assert autopilot.handle_arm(0.01, arm=False) == mavlink.MAV_RESULT_DENIED
    assert autopilot.armed
    assert autopilot.handle_arm(0.02, arm=False, force=True) == mavlink.MAV_RESULT_ACCEPTED
    assert not autopilot.armed
    assert np.all(autopilot.step(0.03, hover_state(), np.zeros(3), np.zeros(3)) == 0.0)


def test_ground_boot_is_manual_and_unarmable_until_the_preflight_checks_pass(airframe):
    """PX4's SITL boots in MANUAL, denies arming for ~12 s, then (no RC) goes to AUTO.LOITER."""
    autopilot = make_autopilot(airframe, "ground")
    ground = hover_state(0.0, landed=True)
    assert autopilot.custom_mode == PX4_MANUAL
    assert autopilot.handle_arm(0.1, arm=True) == mavlink.MAV_RESULT_DENIED
    assert "Preflight: GPS fix too low" in event_texts(autopilot)
    autopilot.step(11.9, ground, np.zeros(3), np.zeros(3))
    assert autopilot.custom_mode == PX4_MANUAL
    autopilot.step(12.1, ground, np.zeros(3), np.zeros(3))
    assert autopilot.custom_mode == PX4_HOLD
    assert autopilot.handle_arm(12.2, arm=True) == mavlink.MAV_RESULT_ACCEPTED
    idle = autopilot.step(12.201, ground, np.zeros(3), np.zeros(3))
    assert np.all(idle > 0.0) and np.all(idle < airframe.hover_throttle)
    assert autopilot.handle_arm(12.3, arm=False) == mavlink.MAV_RESULT_ACCEPTED
    assert "Armed" in event_texts(autopilot)


def test_manual_without_sticks_cannot_arm(airframe):
    autopilot = make_autopilot(airframe, "ground", params={"SITL_PREFLIGHT_S": 0.0,
                                                          "SITL_RC_PRESENT": 1})
    autopilot.step(0.01, hover_state(0.0, landed=True), np.zeros(3), np.zeros(3))
    assert autopilot.custom_mode == PX4_MANUAL                      # with RC it stays MANUAL
    assert autopilot.params.set("SITL_RC_PRESENT", 0)
    assert autopilot.handle_arm(0.1, arm=True) == mavlink.MAV_RESULT_DENIED
    assert "Arming denied! manual control lost" in event_texts(autopilot)


def test_mission_computer_loss_and_return_are_announced(airframe):
    autopilot = make_autopilot(airframe)
    state = hover_state()
    autopilot.note_onboard_heartbeat(1.0)
    autopilot.step(5.9, state, np.zeros(3), np.zeros(3))
    assert "Connection to mission computer lost" not in event_texts(autopilot)
    autopilot.step(6.1, state, np.zeros(3), np.zeros(3))
    assert "Connection to mission computer lost" in event_texts(autopilot)
    autopilot.step(7.0, state, np.zeros(3), np.zeros(3))
    assert event_texts(autopilot) == []                             # said once
    autopilot.note_onboard_heartbeat(7.5)
    assert "Onboard controller regained" in event_texts(autopilot)


# ------------------------------------------------------------------------------ OFFBOARD entry
def test_offboard_denied_without_setpoints(airframe):
    autopilot = make_autopilot(airframe)
    result = autopilot.handle_set_mode(1.0, PX4_OFFBOARD, hover_state())
    assert result == mavlink.MAV_RESULT_TEMPORARILY_REJECTED
    assert autopilot.custom_mode == PX4_HOLD
    assert any("Offboard" in text for text in event_texts(autopilot))


def test_offboard_is_accepted_on_the_first_setpoint_as_real_px4(airframe):
    autopilot = make_autopilot(airframe)
    assert autopilot.handle_actuator_controls(5.0, (0.0, 0.0, 0.0, 0.5))
    assert autopilot.handle_set_mode(5.0005, PX4_OFFBOARD, hover_state()) == mavlink.MAV_RESULT_ACCEPTED
    assert autopilot.custom_mode == PX4_OFFBOARD


def test_offboard_needs_a_setpoint_younger_than_com_of_loss_t(airframe):
    autopilot = make_autopilot(airframe)
    assert autopilot.params["COM_OF_LOSS_T"] == 1.0                 # PX4's default
    autopilot.handle_actuator_controls(5.0, (0.0, 0.0, 0.0, 0.5))
    assert autopilot.handle_set_mode(6.01, PX4_OFFBOARD, hover_state()) \
        == mavlink.MAV_RESULT_TEMPORARILY_REJECTED


def test_a_configured_warmup_still_demands_a_steady_stream(airframe):
    autopilot = make_autopilot(airframe, offboard_warmup=1.0)
    last = stream_actuators(autopilot, 5.0, 5.9, rate_hz=10.0)
    assert autopilot.handle_set_mode(last + 0.01, PX4_OFFBOARD, hover_state()) \
        == mavlink.MAV_RESULT_TEMPORARILY_REJECTED
    slow = make_autopilot(airframe, offboard_warmup=1.0)
    last = stream_actuators(slow, 0.0, 3.0, rate_hz=1.5)             # below the 2 Hz minimum
    assert slow.handle_set_mode(last + 0.1, PX4_OFFBOARD, hover_state()) \
        == mavlink.MAV_RESULT_TEMPORARILY_REJECTED
    warm = make_autopilot(airframe, offboard_warmup=1.0)
    last = stream_actuators(warm, 5.0, 6.1, rate_hz=10.0)
    assert warm.handle_set_mode(last + 0.01, PX4_OFFBOARD, hover_state()) == mavlink.MAV_RESULT_ACCEPTED


def test_unsupported_mode_is_denied(airframe):
    autopilot = make_autopilot(airframe)
    acro = px4_custom_mode(Px4MainMode.ACRO)
    assert autopilot.handle_set_mode(0.5, acro, hover_state()) == mavlink.MAV_RESULT_DENIED
    assert autopilot.handle_set_mode(0.5, PX4_STABILIZED, hover_state()) == mavlink.MAV_RESULT_ACCEPTED
    assert autopilot.custom_mode == PX4_STABILIZED


def test_without_rc_offboard_is_acknowledged_but_not_entered(airframe):
    """PX4 v1.13 defaults, no RC: ACCEPTED, "Failsafe enabled: No manual control stick input",
    the navigation state stays AUTO.LOITER; COM_RCL_EXCEPT = 4 lets it in."""
    autopilot = make_autopilot(airframe, params={})
    assert autopilot.params["COM_RCL_EXCEPT"] == 0
    autopilot.pop_events()
    last = stream_actuators(autopilot, 0.0, 0.2, rate_hz=50.0)
    assert autopilot.handle_set_mode(last, PX4_OFFBOARD, hover_state()) == mavlink.MAV_RESULT_ACCEPTED
    assert autopilot.custom_mode == PX4_HOLD and autopilot.main_mode == PX4_OFFBOARD
    assert event_texts(autopilot) == [fs.TEXT_NO_STICKS]
    autopilot.params.set("COM_RCL_EXCEPT", 4)
    autopilot.handle_actuator_controls(last + 0.01, (0.0, 0.0, 0.0, 0.5))
    autopilot.step(last + 0.02, hover_state(), np.zeros(3), np.zeros(3))
    assert autopilot.custom_mode == PX4_OFFBOARD


def test_a_pilot_on_the_sticks_lets_offboard_in_without_the_exception(airframe):
    autopilot = make_autopilot(airframe, params={"SITL_RC_PRESENT": 1})
    last = stream_actuators(autopilot, 0.0, 0.2, rate_hz=50.0)
    assert autopilot.handle_set_mode(last, PX4_OFFBOARD, hover_state()) == mavlink.MAV_RESULT_ACCEPTED
    assert autopilot.custom_mode == PX4_OFFBOARD


# ------------------------------------------------------------------------------ stream loss
def enter_offboard(autopilot: Autopilot, controls=(0.0, 0.0, 0.0, 0.5)) -> float:
    last = stream_actuators(autopilot, 0.0, 1.5, rate_hz=50.0, controls=controls)
    assert autopilot.handle_set_mode(last, PX4_OFFBOARD, hover_state()) == mavlink.MAV_RESULT_ACCEPTED
    assert autopilot.custom_mode == PX4_OFFBOARD
    autopilot.pop_events()
    return last


def test_outputs_stay_frozen_until_com_of_loss_t_then_px4_lands(airframe):
    autopilot = make_autopilot(airframe)
    last = enter_offboard(autopilot, controls=(0.1, 0.0, 0.0, 0.5))
    frozen = autopilot.step(last + 0.01, hover_state(), np.zeros(3), np.zeros(3)).copy()
    late = autopilot.step(last + 0.99, hover_state(), np.array([1.0, 0.0, 0.0]), np.zeros(3))
    assert np.array_equal(late, frozen)                  # the last torque, open loop
    assert autopilot.custom_mode == PX4_OFFBOARD and event_texts(autopilot) == []
    autopilot.step(last + 1.001, hover_state(), np.zeros(3), np.zeros(3))
    assert autopilot.custom_mode == fs.LAND              # COM_OBL_ACT 0 = Land (no RC)
    assert event_texts(autopilot) == [fs.TEXT_LOSS_NO_RC, fs.TEXT_ACTIVATED]
    assert autopilot.main_mode == PX4_OFFBOARD and autopilot.armed


@pytest.mark.parametrize("params, expected", [
    ({"COM_OBL_ACT": 1}, PX4_HOLD),
    ({"COM_OBL_ACT": 2}, fs.RTL),
    ({"SITL_RC_PRESENT": 1}, fs.POSCTL),                 # with RC: COM_OBL_RC_ACT 0 = Position
    ({"SITL_RC_PRESENT": 1, "COM_OBL_RC_ACT": 5}, PX4_HOLD),
])
def test_loss_action_follows_the_px4_v113_parameters(airframe, params, expected):
    autopilot = make_autopilot(airframe, params={**COMPANION_SETUP, **params})
    last = enter_offboard(autopilot)
    autopilot.step(last + 1.01, hover_state(), np.zeros(3), np.zeros(3))
    assert autopilot.custom_mode == expected


def test_loss_timeout_is_a_parameter(airframe):
    autopilot = make_autopilot(airframe, params={**COMPANION_SETUP, "COM_OF_LOSS_T": 2.0})
    last = enter_offboard(autopilot)
    autopilot.step(last + 1.5, hover_state(), np.zeros(3), np.zeros(3))
    assert autopilot.custom_mode == PX4_OFFBOARD
    autopilot.step(last + 2.01, hover_state(), np.zeros(3), np.zeros(3))
    assert autopilot.custom_mode == fs.LAND


def test_px4_returns_to_offboard_by_itself_when_setpoints_resume(airframe):
    autopilot = make_autopilot(airframe, params={**COMPANION_SETUP, "COM_OBL_ACT": 1})
    last = enter_offboard(autopilot)
    autopilot.step(last + 1.5, hover_state(), np.zeros(3), np.zeros(3))
    assert autopilot.custom_mode == PX4_HOLD
    autopilot.pop_events()
    autopilot.handle_actuator_controls(last + 3.0, (0.0, 0.0, 0.0, 0.5))
    autopilot.step(last + 3.004, hover_state(), np.zeros(3), np.zeros(3))
    assert autopilot.custom_mode == PX4_OFFBOARD
    assert event_texts(autopilot) == [fs.TEXT_DEACTIVATED]


def test_a_mode_request_ends_the_offboard_main_state(airframe):
    autopilot = make_autopilot(airframe, params={**COMPANION_SETUP, "COM_OBL_ACT": 1})
    last = enter_offboard(autopilot)
    assert autopilot.handle_set_mode(last + 0.1, PX4_HOLD, hover_state()) == mavlink.MAV_RESULT_ACCEPTED
    autopilot.handle_actuator_controls(last + 0.2, (0.0, 0.0, 0.0, 0.5))
    autopilot.step(last + 0.3, hover_state(), np.zeros(3), np.zeros(3))
    assert autopilot.custom_mode == PX4_HOLD and autopilot.main_mode == PX4_HOLD


def test_land_descends_and_disarms_on_the_ground(airframe):
    autopilot = make_autopilot(airframe)
    assert autopilot.handle_set_mode(0.1, fs.LAND, hover_state()) == mavlink.MAV_RESULT_ACCEPTED
    height = [autopilot.hold_target.position[2]]
    for t in np.arange(0.104, 1.104, 0.004):
        autopilot.step(float(t), hover_state(), np.zeros(3), np.zeros(3))
    height.append(autopilot.hold_target.position[2])
    assert height[1] - height[0] == pytest.approx(0.7, abs=0.01)      # MPC_LAND_SPEED, NED down
    for t in np.arange(2.0, 4.2, 0.004):
        autopilot.step(float(t), hover_state(0.0, landed=True), np.zeros(3), np.zeros(3))
    assert not autopilot.armed


# ------------------------------------------------------------------------------ PX4 v1.15
def test_v115_has_no_actuator_input_and_refuses_offboard_on_it(airframe):
    autopilot = make_autopilot(airframe, px4_version="1.15")
    assert "COM_OBL_ACT" not in autopilot.params
    assert not autopilot.handle_actuator_controls(0.0, (0.0, 0.0, 0.0, 0.5))
    assert autopilot.ignored_setpoints == 1
    assert autopilot.handle_set_mode(0.01, PX4_OFFBOARD, hover_state()) \
        == mavlink.MAV_RESULT_TEMPORARILY_REJECTED
    assert autopilot.flight_sw_version >> 16 == (1 << 8) | 15 and autopilot.statustext_to_gcs_only


def test_v115_loss_without_rc_goes_to_position_mode_which_descends(airframe):
    autopilot = make_autopilot(airframe, px4_version="1.15")
    autopilot.handle_attitude_target(0.0, ALL_RATES_IGNORED, euler_to_quaternion([0, 0, 0]),
                                     (0, 0, 0), 0.5)
    assert autopilot.handle_set_mode(0.01, PX4_OFFBOARD, hover_state()) == mavlink.MAV_RESULT_ACCEPTED
    autopilot.step(1.01, hover_state(), np.zeros(3), np.zeros(3))
    assert autopilot.custom_mode == fs.POSCTL
    start = autopilot.hold_target.position[2]
    for t in np.arange(1.014, 2.014, 0.004):
        autopilot.step(float(t), hover_state(), np.zeros(3), np.zeros(3))
    assert autopilot.hold_target.position[2] - start == pytest.approx(1.0, abs=0.02)  # MPC_Z_VEL_MAX_DN


# ------------------------------------------------------------------------------ set-point paths
def test_actuator_setpoints_reach_the_allocation(airframe):
    autopilot = make_autopilot(airframe)
    controls = np.array([0.05, -0.03, 0.02, 0.45])
    last = stream_actuators(autopilot, 0.0, 1.5, rate_hz=50.0, controls=controls)
    autopilot.handle_set_mode(last, PX4_OFFBOARD, hover_state())
    motors = autopilot.step(last + 0.001, hover_state(), np.array([0.3, -0.2, 0.1]), np.zeros(3))
    np.testing.assert_allclose(motors, airframe.allocate_normalised(controls), atol=1e-12)


def test_actuator_setpoints_are_clipped_and_non_finite_rejected(airframe):
    autopilot = make_autopilot(airframe)
    assert not autopilot.handle_actuator_controls(0.0, [np.nan, 0.0, 0.0, 0.5])
    assert not autopilot.handle_actuator_controls(0.0, [0.0, np.inf, 0.0, 0.5])
    assert autopilot.rejected_setpoints == 2
    assert autopilot.handle_actuator_controls(0.0, [3.0, 0.0, 0.0, 1.5])
    np.testing.assert_allclose(autopilot.setpoint.controls, [1.0, 0.0, 0.0, 1.0])


def test_attitude_setpoint_goes_through_the_px4_cascade(airframe):
    autopilot = make_autopilot(airframe)
    reference = np.array([0.2, -0.1, 0.3])
    q = euler_to_quaternion(reference)
    for t in np.arange(0.0, 1.5, 0.02):
        assert autopilot.handle_attitude_target(float(t), ALL_RATES_IGNORED, q, (0, 0, 0), 0.55)
    assert autopilot.handle_set_mode(1.5, PX4_OFFBOARD, hover_state()) == mavlink.MAV_RESULT_ACCEPTED
    attitude, gyro = np.array([0.05, 0.02, 0.25]), np.array([0.1, -0.2, 0.05])
    motors = autopilot.step(1.501, hover_state(), gyro, attitude)

    cascade = Px4Cascade.from_airframe(airframe, RATE_HZ)
    torque = cascade.update(attitude, reference, gyro)
    expected = airframe.thrusts_to_motor_commands(
        airframe.allocate(airframe.denormalise_thrust(0.55), torque))
    np.testing.assert_allclose(motors, expected, atol=1e-9)
    assert np.any(np.abs(torque) > 1e-3)            # the cascade really acted
    np.testing.assert_allclose(autopilot.target.euler, reference, atol=1e-9)


def test_body_rate_setpoint_uses_the_rate_loop_alone(airframe):
    autopilot = make_autopilot(airframe)
    rates = np.array([0.5, 0.0, -0.2])
    mask = IGNORE_ATTITUDE | IGNORE_PITCH_RATE             # pitch rate ignored -> 0
    for t in np.arange(0.0, 1.5, 0.02):
        assert autopilot.handle_attitude_target(float(t), mask, (1, 0, 0, 0), rates + 9.0 * np.eye(3)[1], 0.5)
    autopilot.handle_set_mode(1.5, PX4_OFFBOARD, hover_state())
    gyro = np.array([0.1, 0.05, 0.0])
    motors = autopilot.step(1.501, hover_state(), gyro, np.array([0.4, 0.1, 0.0]))

    cascade = Px4Cascade.from_airframe(airframe, RATE_HZ)
    torque = cascade.update_rates(rates, gyro)
    expected = airframe.thrusts_to_motor_commands(
        airframe.allocate(airframe.denormalise_thrust(0.5), torque))
    np.testing.assert_allclose(motors, expected, atol=1e-9)
    np.testing.assert_allclose(autopilot.target.rates, rates)


def test_type_mask_thrust_ignored_keeps_the_last_thrust(airframe):
    autopilot = make_autopilot(airframe)
    q = euler_to_quaternion((0.0, 0.0, 0.0))
    assert autopilot.handle_attitude_target(0.0, ALL_RATES_IGNORED | IGNORE_THRUST, q, (0, 0, 0), 0.9)
    assert autopilot.setpoint.thrust == pytest.approx(airframe.hover_throttle)
    assert autopilot.handle_attitude_target(0.1, ALL_RATES_IGNORED, q, (0, 0, 0), 0.7)
    assert autopilot.handle_attitude_target(0.2, ALL_RATES_IGNORED | IGNORE_THRUST, q, (0, 0, 0), 0.1)
    assert autopilot.setpoint.thrust == pytest.approx(0.7)


def test_type_mask_that_commands_nothing_is_rejected(airframe):
    autopilot = make_autopilot(airframe)
    assert not autopilot.handle_attitude_target(0.0, IGNORE_ATTITUDE | ALL_RATES_IGNORED,
                                                (1, 0, 0, 0), (0, 0, 0), 0.5)
    assert not autopilot.handle_attitude_target(0.0, ALL_RATES_IGNORED, (np.nan, 0, 0, 0), (0, 0, 0), 0.5)
    assert not autopilot.handle_attitude_target(0.0, ALL_RATES_IGNORED, (0, 0, 0, 0), (0, 0, 0), 0.5)
    assert autopilot.rejected_setpoints == 3
    assert autopilot.stream.count == 0


# ------------------------------------------------------------------------------ reboot
def test_reboot_resets_clock_mode_and_setpoints_but_stays_armed_in_the_air(airframe):
    autopilot = make_autopilot(airframe)
    last = enter_offboard(autopilot)
    assert autopilot.time_boot_ms(last) == pytest.approx(1000 * last, abs=1)
    autopilot.reboot(last + 0.01, hover_state())
    assert autopilot.time_boot_ms(last + 0.02) == 10
    assert autopilot.custom_mode == PX4_HOLD and autopilot.armed
    assert autopilot.setpoint is None
    assert autopilot.handle_set_mode(last + 0.03, PX4_OFFBOARD, hover_state()) != mavlink.MAV_RESULT_ACCEPTED
    assert "Rebooted" in event_texts(autopilot)


def test_reboot_on_the_ground_boots_disarmed(airframe):
    autopilot = make_autopilot(airframe, "ground")
    ground = hover_state(0.0, landed=True)
    autopilot.handle_arm(0.0, arm=True)
    autopilot.reboot(1.0, ground)
    assert not autopilot.armed


def test_actuator_setpoints_are_mixed_on_arrival_in_offboard(airframe):
    autopilot = make_autopilot(airframe)
    enter_offboard(autopilot)
    controls = np.array([0.0, 0.1, 0.0, 0.4])
    autopilot.handle_actuator_controls(1.6, controls)               # no step() in between
    np.testing.assert_allclose(autopilot.motors, airframe.allocate_normalised(controls))


# ------------------------------------------------------------------------------ HOLD, closed loop
def test_hold_brings_the_vehicle_back_to_where_it_was_left():
    """The autopilot's own HOLD loop on the built-in plant (no sockets, simulated time)."""
    from sitl.config import default_sitl_config_path, load_sitl_config
    from sitl.simulation import Simulation

    sim = Simulation(load_sitl_config(default_sitl_config_path()), seed=3)
    target = sim.autopilot.hold_target.position.copy()
    sim.state = sim.state.evolve(position=target + np.array([1.0, -1.0, 1.0]))  # 1 m low, off
    for _ in range(int(6.0 / sim.dt)):
        sim.step()
    error = sim.state.position - target
    assert abs(error[2]) < 0.05
    assert np.linalg.norm(error[:2]) < 0.35
    assert np.degrees(np.max(np.abs(sim.state.euler[:2]))) < 2.0
    assert sim.autopilot.custom_mode == PX4_HOLD and sim.autopilot.armed


def test_reboot_fault_with_down_time_silences_the_vehicle_then_restarts_its_clock():
    import dataclasses

    from sitl.config import default_sitl_config_path, load_sitl_config
    from sitl.vehicle.faults import FaultSchedule, parse_fault
    from sitl.simulation import Simulation

    config = load_sitl_config(default_sitl_config_path())
    config = dataclasses.replace(config, faults=FaultSchedule([parse_fault("reboot@0.5+0.3")]))
    sim = Simulation(config, seed=0)
    offline = []
    for _ in range(int(1.0 / sim.dt)):
        sim.step()
        offline.append(sim.offline)
    first, last = offline.index(True), len(offline) - 1 - offline[::-1].index(True)
    assert (first + 1) * sim.dt == pytest.approx(0.5, abs=2 * sim.dt)
    assert (last + 1) * sim.dt == pytest.approx(0.8, abs=2 * sim.dt)
    assert sim.reboots == 1
    assert sim.autopilot.time_boot_ms(sim.time) == pytest.approx(200, abs=2)
    assert sim.autopilot.armed and abs(sim.state.position[2] + 10.0) < 0.2   # held meanwhile


def test_the_rate_loop_parameters_are_live_and_k_scales_p_i_d(airframe):
    """``MC_*RATE_P/I/D/K/FF`` rebuild the rate loop (PX4's ``parameters_updated``); the
    IMU parameters say what the SITL's loop is (unfiltered gyro, 30 Hz D filter, 250 Hz)."""
    autopilot = make_autopilot(airframe)
    assert autopilot.params["IMU_GYRO_CUTOFF"] == 0.0 and autopilot.params["IMU_DGYRO_CUTOFF"] == 30.0
    assert autopilot.params["IMU_GYRO_RATEMAX"] == 250
    assert autopilot.params.set("MC_ROLLRATE_K", 0.5) and autopilot.params.set("MC_YAWRATE_FF", 0.05)
    rate = autopilot.cascade.rate_control
    assert rate.gain_p[0] == pytest.approx(0.075) and rate.gain_i[0] == pytest.approx(0.1)
    assert rate.gain_d[0] == pytest.approx(0.0015) and rate.gain_p[1] == pytest.approx(0.15)
    assert rate.gain_ff.tolist() == pytest.approx([0.0, 0.0, 0.05])

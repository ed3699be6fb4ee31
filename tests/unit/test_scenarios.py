"""The named scenarios: references, faults, composable overrides, registry errors."""

from __future__ import annotations

import math
import pickle

import numpy as np
import pytest

from sitl.vehicle.faults import FaultEvent, FaultSchedule
from sitl.harness.scenarios import SCENARIOS, Scenario, Step, get_scenario
from sitl.vehicle.sensors import SensorConfig

REQUIRED = ("roll-step", "pitch-step", "yaw-step", "yaw-wrap", "sine", "disturbance-step",
            "disturbance-impulse")


def test_registry_has_the_required_scenarios():
    for name in REQUIRED:
        assert get_scenario(name) is SCENARIOS[name]
        assert SCENARIOS[name].name == name


def test_unknown_scenario_error_lists_every_name():
    with pytest.raises(KeyError) as info:
        get_scenario("barrel-roll")
    message = str(info.value)
    assert "barrel-roll" in message
    for name in SCENARIOS:
        assert name in message


@pytest.mark.parametrize("name, axis, angle_deg", [("roll-step", 0, 20.0), ("pitch-step", 1, 20.0),
                                                   ("yaw-step", 2, 90.0)])
def test_steps_move_only_their_axis(name, axis, angle_deg):
    scenario = get_scenario(name)
    before = scenario.reference(scenario.event_time - 1e-3)
    after = scenario.reference(scenario.event_time)
    expected = np.zeros(3)
    expected[axis] = math.radians(angle_deg)
    np.testing.assert_allclose(before, np.zeros(3))
    np.testing.assert_allclose(after, expected)
    assert scenario.axis == axis and scenario.kind == "step"
    assert scenario.duration > scenario.event_time


def test_yaw_wrap_starts_at_170_and_asks_for_minus_170():
    scenario = get_scenario("yaw-wrap")
    np.testing.assert_allclose(scenario.initial_euler, np.radians([0, 0, 170]))
    np.testing.assert_allclose(scenario.reference(0.0), np.radians([0, 0, 170]))
    np.testing.assert_allclose(scenario.reference(scenario.duration), np.radians([0, 0, -170]))


def test_sine_is_15_deg_at_half_hertz_on_roll():
    scenario = get_scenario("sine")
    start = scenario.event_time
    quarter = start + 0.25 / 0.5
    np.testing.assert_allclose(scenario.reference(quarter), np.radians([15, 0, 0]), atol=1e-12)
    np.testing.assert_allclose(scenario.reference(start + 2.0), np.zeros(3), atol=1e-12)  # one period
    assert scenario.kind == "tracking" and scenario.axis == 0


def test_disturbance_step_is_a_lasting_0_2_nm_roll_torque():
    scenario = get_scenario("disturbance-step")
    schedule = FaultSchedule(scenario.faults)
    np.testing.assert_allclose(schedule.state(scenario.event_time - 0.01).torque_disturbance, 0.0)
    np.testing.assert_allclose(schedule.state(scenario.event_time + 0.01).torque_disturbance,
                               [0.2, 0.0, 0.0])
    np.testing.assert_allclose(schedule.state(scenario.duration).torque_disturbance, [0.2, 0.0, 0.0])
    np.testing.assert_allclose(scenario.reference(1.0), np.zeros(3))


def test_disturbance_impulse_ends():
    scenario = get_scenario("disturbance-impulse")
    schedule = FaultSchedule(scenario.faults)
    during = schedule.state(scenario.event_time + 0.005).torque_disturbance
    assert during[0] > 0 and np.all(during[1:] == 0)
    np.testing.assert_allclose(schedule.state(scenario.event_time + 0.5).torque_disturbance, 0.0)


def test_with_merges_overrides_and_adds_faults():
    base = get_scenario("roll-step")
    noisy = base.with_(sensors={"attitude_noise": math.radians(0.5)}, plant={"inertia_scale": 2.0})
    slow = noisy.with_(sensors={"attitude_latency": 0.02}, rate_hz=100.0,
                       faults=[FaultEvent(at=1.0, kind="torque_impulse", duration=0.1, value=(0.1, 0, 0))])
    assert slow.sensors == {"attitude_noise": math.radians(0.5), "attitude_latency": 0.02}
    assert slow.plant == {"inertia_scale": 2.0}
    assert slow.rate_hz == 100.0 and len(slow.faults) == 1
    assert slow.name != base.name and "attitude_latency" in slow.name
    assert base.sensors == {} and base.rate_hz is None and base.faults == ()   # base untouched
    assert slow.with_(name="custom").name == "custom"


def test_apply_sensors_overrides_only_the_named_fields():
    base = SensorConfig()
    scenario = get_scenario("roll-step").with_(sensors={"attitude_latency": 0.04})
    applied = scenario.apply_sensors(base)
    assert applied.attitude_latency == 0.04
    assert applied.attitude_noise == base.attitude_noise and applied.gyro_noise == base.gyro_noise
    assert get_scenario("roll-step").apply_sensors(base) == base


def test_bad_overrides_are_rejected_with_the_allowed_names():
    with pytest.raises(ValueError, match="attitude_latency"):
        get_scenario("roll-step").with_(sensors={"latency": 0.01}).apply_sensors(SensorConfig())
    with pytest.raises(ValueError, match="inertia_scale"):
        get_scenario("roll-step").with_(plant={"inertia": 2.0})
    with pytest.raises(ValueError, match="kind"):
        Scenario("x", "x", 1.0, Step(0.1, (0.1, 0, 0)), axis=0, kind="wobble")
    with pytest.raises(ValueError, match="duration"):
        Scenario("x", "x", 1.0, Step(0.1, (0.1, 0, 0)), axis=0, event_time=2.0)


def test_scenarios_pickle_for_process_pools():
    for scenario in SCENARIOS.values():
        copy = pickle.loads(pickle.dumps(scenario))
        assert copy.name == scenario.name
        np.testing.assert_allclose(copy.reference(1.0), scenario.reference(1.0))

"""Sample checks and failsafe decisions, table-driven."""

import math

import pytest

from ni_mav.config import SafetyConfig
from ni_mav.service.safety import Fault, FaultMonitor, SafetyInputs, Stream, angles_valid, \
    failsafe_plan, faults, is_fresh, may_leave_failsafe, rebooted, shutdown_plan, tilt_within

PI = math.pi
F32_PI = 3.1415927410125732  # float32(pi), what ATTITUDE carries at +-180 deg


@pytest.mark.parametrize("roll, pitch, yaw, valid", [
    (0.0, 0.0, 0.0, True),
    (PI, PI / 2, -PI, True),
    (F32_PI, -1.5707963705062866, -F32_PI, True),   # float32 rounding of the limits
    (PI + 0.01, 0.0, 0.0, False),
    (0.0, PI / 2 + 0.01, 0.0, False),
    (0.0, 0.0, -PI - 0.01, False),
    (math.nan, 0.0, 0.0, False),
    (0.0, math.inf, 0.0, False),
    (0.0, 0.0, -math.inf, False),
    (1e30, 0.0, 0.0, False),
])
def test_angles_valid(roll, pitch, yaw, valid):
    assert angles_valid(roll, pitch, yaw) is valid


@pytest.mark.parametrize("arrival, now, timeout, fresh", [
    (None, 1.0, 0.05, False),
    (1.0, 1.0, 0.05, True),
    (1.0, 1.049, 0.05, True),
    (1.0, 1.0501, 0.05, False),
])
def test_is_fresh(arrival, now, timeout, fresh):
    assert is_fresh(arrival, now, timeout) is fresh


@pytest.mark.parametrize("roll_deg, pitch_deg, ok", [
    (0, 0, True), (44.9, 0, True), (45.1, 0, False), (0, -45.1, False), (32, 32, True), (35, 35, False),
])
def test_tilt_within_45_deg(roll_deg, pitch_deg, ok):
    assert tilt_within(math.radians(roll_deg), math.radians(pitch_deg), math.radians(45.0)) is ok


@pytest.mark.parametrize("previous, now, seen", [
    (None, 0, False), (5000, 5004, False), (5000, 4500, False), (5000, 3999, True), (60000, 100, True),
])
def test_reboot_is_a_jump_back_of_more_than_a_second(previous, now, seen):
    assert rebooted(previous, now) is seen


LIMITS = SafetyConfig(attitude_timeout=0.05, max_tilt=math.radians(45), heartbeat_timeout=3.0,
                      position_timeout=0.5)


def inputs(**overrides):
    values = dict(now=10.0, attitude=(0.0, 0.0, 0.0), attitude_arrival=9.99, heartbeat_arrival=9.5)
    values.update(overrides)
    return SafetyInputs(**values)


@pytest.mark.parametrize("overrides, expected", [
    ({}, set()),
    ({"attitude": None, "attitude_arrival": None}, {Fault.NO_ATTITUDE}),
    ({"attitude_arrival": 9.9}, {Fault.STALE_ATTITUDE}),
    ({"attitude": (math.radians(50), 0.0, 0.0)}, {Fault.TILT}),
    ({"heartbeat_arrival": 6.9}, {Fault.HEARTBEAT_LOST}),
    ({"heartbeat_arrival": None}, {Fault.HEARTBEAT_LOST}),
    ({"reboot_seen": True}, {Fault.REBOOT}),
    ({"device_lost": True}, {Fault.DEVICE_LOST}),
    ({"twin_arrival": 8.0}, {Fault.TWIN}),
    ({"twin_arrival": 6.9}, set()),                     # not heard for a heartbeat timeout
    ({"need_position": True, "position_arrival": 9.0}, {Fault.STALE_POSITION}),
    ({"need_position": True, "position_arrival": 9.8}, set()),
    ({"position_arrival": None}, set()),  # position not needed
    ({"attitude_arrival": 9.0, "heartbeat_arrival": 1.0}, {Fault.STALE_ATTITUDE, Fault.HEARTBEAT_LOST}),
])
def test_faults(overrides, expected):
    assert faults(inputs(**overrides), LIMITS) == expected


def test_fault_monitor_clear_time_starts_when_the_last_fault_goes():
    monitor = FaultMonitor()
    assert monitor.clear_for(0.0) == math.inf
    monitor.update(1.0, frozenset({Fault.REBOOT}))
    assert monitor.clear_for(1.0) == 0.0
    monitor.update(1.1, frozenset())
    assert monitor.clear_for(3.0) == pytest.approx(2.0)
    assert monitor.since_failsafe == {Fault.REBOOT}


@pytest.mark.parametrize("handoff, stream, hold_after", [
    # "hold" streams level while it asks: the switch may take seconds (failsafe_plan docstring).
    ("hold", Stream.LEVEL, 0.0), ("level", Stream.LEVEL, 2.5), ("stop", Stream.NONE, None),
])
def test_failsafe_plans(handoff, stream, hold_after):
    plan = failsafe_plan(handoff, 2.5)
    assert (plan.stream_before_hold, plan.hold_after) == (stream, hold_after)


@pytest.mark.parametrize("handoff, hold_after", [("hold", 0.0), ("level", 0.0), ("stop", None)])
def test_shutdown_requests_hold_at_once_unless_stop(handoff, hold_after):
    assert shutdown_plan(handoff).hold_after == hold_after


def test_unknown_handoff_is_an_error():
    with pytest.raises(ValueError):
        failsafe_plan("land", 1.0)


@pytest.mark.parametrize("clear_for, offboard, leave", [
    (0.0, False, False), (1.9, False, False), (2.0, False, True), (10.0, True, False),
])
def test_leaving_failsafe_needs_clear_faults_and_control_handed_back(clear_for, offboard, leave):
    assert may_leave_failsafe(clear_for, 2.0, offboard) is leave

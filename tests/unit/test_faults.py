"""Fault schedule (sitl.vehicle.faults): timing, combination, one-shots and both parsers."""

from __future__ import annotations

import math

import numpy as np
import pytest

from ni_mav.errors import ConfigError
from sitl.vehicle.faults import (DEFAULT_IMPULSE_DURATION, FaultEvent, FaultSchedule, FaultState, parse_fault,
                         parse_fault_spec)


def test_active_interval_is_half_open_and_zero_duration_is_for_ever():
    schedule = FaultSchedule([FaultEvent(at=2.0, kind="attitude_stall", duration=0.5),
                              FaultEvent(at=1.0, kind="gyro_dead")])
    stalled = [t for t in np.arange(0.0, 4.0, 0.001) if schedule.state(t).attitude_stalled]
    assert stalled[0] == pytest.approx(2.0) and stalled[-1] == pytest.approx(2.499)
    assert schedule.state(0.999).gyro_fault == "none"
    assert schedule.state(1.0).gyro_fault == "dead" and schedule.state(1e6).gyro_fault == "dead"


def test_quiet_schedule_gives_the_default_state():
    state = FaultSchedule().state(3.0)
    assert state == FaultState() and not state.attitude_stalled and state.gyro_fault == "none"
    assert FaultSchedule.from_strings(["torque_step@0=1,0,0"]).state(1.0) != FaultState()
    assert np.array_equal(state.torque_disturbance, np.zeros(3)) and state.extra_latency == 0.0
    assert state.loss_probability("gcs") == 0.0 and state.latency_for("gcs") == 0.0


def test_overlapping_events_combine():
    schedule = FaultSchedule([
        FaultEvent(at=0.0, kind="packet_loss", value=0.5),
        FaultEvent(at=0.0, kind="packet_loss", value=0.2, link="gcs"),
        FaultEvent(at=0.0, kind="latency", value=0.01),
        FaultEvent(at=0.0, kind="latency", value=0.02),
        FaultEvent(at=0.0, kind="latency", value=0.03, link="companion"),
        FaultEvent(at=0.0, kind="torque_step", value=(0.1, 0.0, 0.0)),
        FaultEvent(at=0.0, kind="torque_step", value=(0.0, 0.2, 0.0), duration=1.0),
        FaultEvent(at=0.0, kind="mass_scale", value=1.2),
        FaultEvent(at=0.0, kind="mass_scale", value=1.5),
        FaultEvent(at=0.0, kind="gyro_stuck"),
        FaultEvent(at=0.5, kind="gyro_dead", duration=0.1),
    ])
    state = schedule.state(0.55)
    assert state.loss_probability("gcs") == pytest.approx(1 - 0.5 * 0.8)
    assert state.loss_probability("companion") == pytest.approx(0.5)
    assert state.extra_latency == pytest.approx(0.03)
    assert state.latency_for("companion") == pytest.approx(0.03) and state.latency_for("gcs") == 0.0
    assert np.allclose(state.torque_disturbance, [0.1, 0.2, 0.0])
    assert state.mass_scale == pytest.approx(1.8) and state.inertia_scale == 1.0
    assert state.gyro_fault == "dead"                       # dead wins over stuck
    later = schedule.state(2.0)
    assert later.gyro_fault == "stuck" and np.allclose(later.torque_disturbance, [0.1, 0.0, 0.0])
    assert schedule.initial_scales() == {"mass_scale": pytest.approx(1.8), "inertia_scale": 1.0,
                                         "motor_lag_scale": 1.0}


def test_torque_impulse_has_a_short_default_duration():
    event = FaultEvent(at=1.0, kind="torque_impulse", value=[0.5, 0.0, 0.0])
    assert event.duration == DEFAULT_IMPULSE_DURATION and event.value == (0.5, 0.0, 0.0)
    schedule = FaultSchedule([event])
    assert schedule.state(1.0 + 0.5 * DEFAULT_IMPULSE_DURATION).torque_disturbance[0] == 0.5
    assert schedule.state(1.0 + DEFAULT_IMPULSE_DURATION).torque_disturbance[0] == 0.0


def test_oneshots_are_delivered_once_in_order():
    schedule = FaultSchedule.from_strings(["reboot@5", "reboot@2+3", "attitude_stall@1+1"])
    assert schedule.pop_oneshots(1.9) == []
    assert [e.at for e in schedule.pop_oneshots(2.0)] == [2.0]
    assert schedule.pop_oneshots(4.0) == []
    assert [e.duration for e in schedule.pop_oneshots(10.0)] == [0.0]
    assert schedule.pop_oneshots(11.0) == []
    assert not schedule.state(5.0).attitude_stalled           # reboots are not states
    assert [e.at for e in schedule.pop_oneshots(6.0)] == [2.0, 5.0]   # time went back: a new run
    fresh = schedule.fresh()
    assert [e.at for e in fresh.pop_oneshots(100.0)] == [2.0, 5.0]


@pytest.mark.parametrize("text, expected", [
    ("reboot@5", FaultEvent(at=5.0, kind="reboot")),
    ("attitude_stall@3+0.5", FaultEvent(at=3.0, kind="attitude_stall", duration=0.5)),
    ("torque_step@2=0,0.2,0", FaultEvent(at=2.0, kind="torque_step", value=(0.0, 0.2, 0.0))),
    ("packet_loss@1+2=0.3:gcs", FaultEvent(at=1.0, kind="packet_loss", duration=2.0, value=0.3, link="gcs")),
    ("latency@0=0.02", FaultEvent(at=0.0, kind="latency", value=0.02)),
    ("motor_lag_scale@0=1.5", FaultEvent(at=0.0, kind="motor_lag_scale", value=1.5)),
    ("gyro_dead@1.5e1", FaultEvent(at=15.0, kind="gyro_dead")),
    ("latency@5+10=0.04:*/up", FaultEvent(at=5.0, kind="latency", duration=10.0, value=0.04,
                                          link="*", direction="up")),
    ("packet_loss@4+0.2=1/down", FaultEvent(at=4.0, kind="packet_loss", duration=0.2, value=1.0,
                                            direction="down")),
    ("jitter@0=0.01:companion", FaultEvent(at=0.0, kind="jitter", value=0.01, link="companion")),
    ("duplicate@1=0.2/up", FaultEvent(at=1.0, kind="duplicate", value=0.2, direction="up")),
    ("unplug@9+2:serial", FaultEvent(at=9.0, kind="unplug", duration=2.0, link="serial")),
])
def test_compact_strings(text, expected):
    assert parse_fault(text) == expected
    assert parse_fault_spec(text) == expected


@pytest.mark.parametrize("text", ["reboot", "reboot@", "@5", "torque_step@2=1", "torque_step@2=1,2",
                                  "packet_loss@1=1.5", "latency@1=-1", "attitude_stall@3", "warp@1",
                                  "gyro_dead@1=2", "reboot@1:gcs", "mass_scale@0=0", "reboot@-1",
                                  "torque_step@2=a,b,c", "latency@1=0.1/up", "reboot@1/down",
                                  "duplicate@1=1.5", "jitter@1=-0.1", "packet_loss@1=0.1/sideways",
                                  "reorder@1", "unplug@1", "unplug@1+2=1", "unplug@1+2/up"])
def test_compact_string_errors_name_the_option(text):
    with pytest.raises(ConfigError) as info:
        parse_fault(text)
    assert info.value.source == "--fault" and info.value.value == text


def test_toml_tables():
    tables = [{"at_s": 2.0, "kind": "torque_step", "duration_s": 1.0, "value": [0.0, 0.2, 0.0]},
              {"at_s": 1, "kind": "packet_loss", "value": 0.1, "link": "gcs"},
              {"at_s": 0.0, "kind": "reboot"}]
    schedule = FaultSchedule.from_tables(tables, "sitl.toml")
    assert len(schedule) == 3 and [e.at for e in schedule.events] == [0.0, 1.0, 2.0]
    assert schedule.events[1].link == "gcs" and schedule.events[2].value == (0.0, 0.2, 0.0)
    merged = schedule.merged(FaultSchedule.from_strings(["gyro_dead@9"]))
    assert len(merged) == 4 and len(schedule.with_events([parse_fault("reboot@1")])) == 4


@pytest.mark.parametrize("tables, key", [
    ([{"at_s": 1.0, "kind": "reboot", "when": 3}], "faults[0].when"),
    ([{"kind": "reboot"}], "faults[0].at_s"),
    ([{"at_s": 1.0, "kind": "reboot"}, {"at_s": 1.0, "kind": "explode"}], "faults[1].kind"),
    ([{"at_s": 1.0, "kind": "packet_loss", "value": 2.0}], "faults[0].value"),
    ([{"at_s": 1.0, "kind": "attitude_stall"}], "faults[0].value"),
    ([{"at_s": -1.0, "kind": "reboot"}], "faults[0].at_s"),
    ({"at_s": 1.0}, "faults"),
    ([{"at_s": 1.0, "kind": "packet_loss", "value": 0.1, "direction": "left"}], "faults[0].direction"),
    ([{"at_s": 1.0, "kind": "gyro_dead", "direction": "up"}], "faults[0].direction"),
])
def test_toml_errors_name_file_and_key(tables, key):
    with pytest.raises(ConfigError) as info:
        FaultSchedule.from_tables(tables, "sitl.toml")
    assert info.value.source == "sitl.toml" and info.value.key == key


def test_event_validation():
    with pytest.raises(ValueError):
        FaultEvent(at=1.0, kind="latency")                 # needs a value
    with pytest.raises(ValueError):
        FaultEvent(at=math.inf, kind="reboot")
    with pytest.raises(ValueError):
        FaultEvent(at=1.0, kind="torque_step", value=(1.0, math.nan, 0.0))


def test_link_faults_act_per_link_and_direction():
    schedule = FaultSchedule.from_strings([
        "packet_loss@0=0.5/down", "packet_loss@0=0.2:gcs/up", "latency@0=0.04:*/up",
        "latency@0=0.01:companion", "jitter@0=0.005:companion/down", "duplicate@0=0.1:gcs",
        "reorder@0+1=0.3/up", "latency@0=0.02"])
    state = schedule.state(0.5)
    assert state.loss_probability("companion", "down") == pytest.approx(0.5)
    assert state.loss_probability("companion", "up") == 0.0
    assert state.loss_probability("gcs", "up") == pytest.approx(0.2)
    assert state.loss_probability("gcs") == pytest.approx(0.5)         # "down" by default
    assert state.latency_for("companion", "up") == pytest.approx(0.05)
    assert state.latency_for("companion", "down") == pytest.approx(0.01)
    assert state.latency_for("gcs", "up") == pytest.approx(0.04) and state.latency_for("gcs") == 0.0
    assert state.extra_latency == pytest.approx(0.02)                 # no link: the estimator's
    assert state.jitter_for("companion") == pytest.approx(0.005) and state.jitter_for("gcs") == 0.0
    assert state.duplicate_probability("gcs", "up") == pytest.approx(0.1)
    assert state.duplicate_probability("companion", "up") == 0.0
    assert state.reorder_probability("gcs", "up") == pytest.approx(0.3)
    assert schedule.state(1.5).reorder_probability("gcs", "up") == 0.0


def test_unplug_cuts_one_link_both_ways_while_it_lasts():
    schedule = FaultSchedule.from_strings(["unplug@9+2:serial"])
    assert not schedule.state(8.9).unplugged("serial")
    assert schedule.state(9.5).unplugged("serial") and not schedule.state(9.5).unplugged("companion")
    assert not schedule.state(11.0).unplugged("serial")

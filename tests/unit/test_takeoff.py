"""The take-off climb: a ramped height reference, only after the service's own ARM."""

import logging

import pytest

from ni_mav.airframe import Airframe
from ni_mav.config import default_airframe_path
from ni_mav.service.ardupilot.thrust import (HOLD_ALTITUDE, ClimbRateAltitudeHold, ClimbRateLimits,
                                             LevelAttitudeThrust)
from ni_mav.service.takeoff import TakeoffClimb, height_hold
from ni_mav.service.thrust import AltitudeThrust, HoverThrust

AIRFRAME = Airframe.from_toml(default_airframe_path())
PERIOD = 0.004


def altitude_hold():
    return AltitudeThrust(AIRFRAME, 6.0, 20.0, 0.25, PERIOD, 0.7)


def test_the_height_reference_ramps_at_the_climb_rate_after_an_expected_take_off():
    climb = TakeoffClimb(altitude_hold(), height=2.0, climb_rate=0.5)
    climb.expect()
    climb.engage(-0.1)                             # NED z: 0.1 m up
    assert climb.climbing and climb.source.target == pytest.approx(0.1)
    climb.advance(100.0)                           # the ramp's clock starts here
    climb.advance(101.0)                           # 1 s, however many ticks came between
    assert climb.source.target == pytest.approx(0.6)
    climb.advance(105.0)
    assert not climb.climbing and climb.source.target == pytest.approx(2.1)


def test_the_ramp_gives_no_thrust_step():
    climb = TakeoffClimb(altitude_hold(), height=2.0, climb_rate=0.5)
    climb.expect()
    climb.engage(0.0)
    thrusts = []
    for k in range(5):
        climb.advance(k * PERIOD)
        thrusts.append(climb.value((0.0, 0.0, 0.0), 0.0))
    assert abs(thrusts[0] - AIRFRAME.hover_throttle) < 0.01
    assert max(b - a for a, b in zip(thrusts, thrusts[1:])) < 0.005


def test_without_the_service_s_arm_an_engagement_holds_its_height():
    climb = TakeoffClimb(altitude_hold(), height=2.0, climb_rate=0.5)
    climb.engage(-5.0)
    assert not climb.climbing
    climb.advance(10.0)
    climb.value((0.0, 0.0, 0.0), -5.0)
    assert climb.source.target == 5.0


def test_an_expected_take_off_is_used_once():
    climb = TakeoffClimb(altitude_hold(), height=1.0, climb_rate=1.0)
    climb.expect()
    climb.engage(0.0)
    climb.engage(-3.0)                             # re-engaged in the air: hold 3 m
    assert not climb.climbing and climb.source.target == 3.0


def test_zero_height_never_climbs():
    climb = TakeoffClimb(altitude_hold(), height=0.0, climb_rate=0.5)
    climb.expect()
    climb.engage(0.0)
    assert not climb.climbing


def test_no_height_estimate_at_engagement_skips_the_climb_and_says_so(caplog):
    climb = TakeoffClimb(altitude_hold(), height=2.0, climb_rate=0.5)
    climb.expect()
    with caplog.at_level(logging.WARNING):
        climb.engage(None)
    assert not climb.climbing
    assert "take-off skipped: no height estimate" in caplog.text


def test_ardupilot_climb_rate_hold_climbs_through_the_wrappers():
    limits = ClimbRateLimits(2.5, 1.5)
    climb = TakeoffClimb(ClimbRateAltitudeHold(1.0, limits), height=2.0, climb_rate=0.5)
    climb.expect()
    climb.engage(0.0)
    climb.advance(0.0)
    climb.advance(1.0)
    thrust = climb.value((0.0, 0.0, 0.0), 0.0)
    assert thrust == pytest.approx(HOLD_ALTITUDE + 0.5 / (2.0 * 2.5), abs=1e-3)   # 0.5 m/s asked
    wrapped = LevelAttitudeThrust(altitude_hold())
    assert height_hold(wrapped) is wrapped.inner
    assert height_hold(HoverThrust(AIRFRAME)) is None

"""The SITL's RC model and the throttle-stick climb rate (ArduCopter's shape)."""

from __future__ import annotations

import pytest

from sitl.shared.rc import RcInput, rc_channels_message, stick_climb_rate


@pytest.mark.parametrize("throttle, expected", [
    (0.0, -2.5), (0.2, -2.5 * 0.2 / 0.4), (0.45, 0.0), (0.5, 0.0), (0.6, 0.0), (1.0, 2.5),
])
def test_stick_climb_rate_has_a_dead_zone_and_full_scale(throttle, expected):
    assert stick_climb_rate(throttle, 2.5, 2.5) == pytest.approx(expected)


def test_rc_channels_per_autopilot():
    absent = RcInput(False, 0.0)
    assert rc_channels_message(absent, 10, ardupilot=False) is None           # PX4 sends none
    ardupilot = rc_channels_message(absent, 10, ardupilot=True)
    assert ardupilot.chancount == 0 and ardupilot.chan3_raw == 0
    low = rc_channels_message(RcInput(True, 0.0), 10, ardupilot=True)
    assert low.chancount == 8 and low.chan3_raw == 1000 and low.chan1_raw == 1500
    assert rc_channels_message(RcInput(True, 0.5), 10, ardupilot=False).chan3_raw == 1500

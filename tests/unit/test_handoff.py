"""ArduPilot hand-back mode chosen by pilot and position (pure)."""

from __future__ import annotations

import pytest

from ni_mav.modes import ArduCopterMode as Mode
from ni_mav.service.ardupilot.handoff import ardupilot_handoff


@pytest.mark.parametrize("rc_centred, position, mode", [
    (True, True, Mode.LOITER),
    (True, False, Mode.ALT_HOLD),
    (False, True, Mode.BRAKE),           # throttle low: ALT_HOLD and LOITER would sink
    (None, True, Mode.BRAKE),
    (False, False, Mode.LAND),
    (None, False, Mode.LAND),
])
def test_a_mode_that_holds_without_a_pilot(rc_centred, position, mode):
    chosen, reason = ardupilot_handoff(rc_centred, position)
    assert chosen == mode and mode.name in reason

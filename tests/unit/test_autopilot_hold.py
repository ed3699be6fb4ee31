"""The hold-time policy of a dead companion's last set-point (pure)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from ni_mav.errors import ConfigError
from ni_mav.service.autopilot_hold import (loss_action_warning, plan_hold, px4_loss_action,
                                           rate_ceiling)


def test_a_short_hold_is_left_alone():
    plan = plan_hold("px4", 0.1, 0.1, "set")
    assert plan.write is None and plan.effective == 0.1 and "COM_OF_LOSS_T" in plan.message
    float32 = 0.10000000149011612                  # 0.1 as it comes back in PARAM_VALUE
    assert plan_hold("px4", float32, 0.1, "set").write is None


def test_set_writes_the_limit_and_ardupilot_has_its_floor():
    plan = plan_hold("ardupilot", 3.0, 0.1, "set")
    assert plan.parameter == "GUID_TIMEOUT" and plan.write == 0.1 and plan.effective == 0.1
    assert plan_hold("ardupilot", 0.0, 0.5, "set").effective == 0.1     # MAX(GUID_TIMEOUT, 0.1)


def test_refuse_names_the_file_key_value_and_parameter():
    with pytest.raises(ConfigError) as error:
        plan_hold("px4", 1.0, 0.1, "refuse", source="ni.toml")
    text = str(error.value)
    assert "ni.toml" in text and "autopilot_hold" in text and "COM_OF_LOSS_T" in text
    with pytest.raises(ConfigError):
        plan_hold("px4", None, 0.1, "refuse")                           # unreadable: unknown


def test_warn_keeps_the_long_hold_and_says_so():
    plan = plan_hold("ardupilot", 3.0, 0.1, "warn")
    assert plan.write is None and plan.effective == 3.0 and "warn" in plan.message


def test_rate_ceiling_bounds_the_turn_of_a_held_rate():
    max_rate = np.radians([220.0, 220.0, 200.0])
    ceiling = rate_ceiling(max_rate, 0.1, math.radians(10.0))
    assert np.allclose(np.degrees(ceiling), 100.0)
    assert np.allclose(rate_ceiling(max_rate, 0.01, math.radians(10.0)), max_rate)
    assert np.allclose(np.degrees(rate_ceiling(max_rate, 3.0, math.radians(10.0))), 10.0 / 3.0)


@pytest.mark.parametrize("version, params, rc, described, action", [
    (113, {"COM_OBL_ACT": 0, "COM_OBL_RC_ACT": 0}, False, "COM_OBL_ACT = 0", "Land"),
    (113, {"COM_OBL_ACT": 0, "COM_OBL_RC_ACT": 5}, True, "COM_OBL_RC_ACT = 5", "Hold"),
    (115, {"COM_OBL_RC_ACT": 0}, False, "COM_OBL_RC_ACT = 0", "Position"),
    (None, {}, False, "COM_OBL_RC_ACT unreadable", "unknown"),
])
def test_px4_loss_action_follows_the_version(version, params, rc, described, action):
    assert px4_loss_action(version, params, rc) == (described, action)


def test_only_actions_that_do_not_hold_without_rc_are_warned_about():
    assert loss_action_warning("COM_OBL_ACT = 0", "Land", False) is None
    assert loss_action_warning("COM_OBL_RC_ACT = 0", "Position", True) is None
    warning = loss_action_warning("COM_OBL_RC_ACT = 0", "Position", False)
    assert "descends" in warning and "COM_OBL_RC_ACT = 5" in warning

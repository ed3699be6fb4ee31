"""Rates mode at configure: the gains certified through the vehicle's rate loop, or refused."""

from __future__ import annotations

from dataclasses import replace

import pytest

from ni_mav.analysis.rate_loop_params import rate_loop_from_params
from ni_mav.config import default_config_path, load_config, rates_config_path
from ni_mav.errors import ConfigError
from ni_mav.service.rate_loop_check import check_rates_gains, describe_reading, encoder_rate_p

ARDUPILOT_LOOP = rate_loop_from_params("ardupilot", {"ATC_RAT_RLL_P": 0.135})


def _flown(config, flavour: str):
    return config.airframe.for_autopilot(flavour)


def test_the_ardupilot_config_is_certified_on_arducopters_loop(caplog):
    config = load_config(rates_config_path("ardupilot"))
    with caplog.at_level("INFO"):
        check_rates_gains(config, _flown(config, "ardupilot"), ARDUPILOT_LOOP, ARDUPILOT_LOOP.p)
    assert "certified through the vehicle's rate loop (sampled max |z| = 0.9996" in caplog.text


def test_gains_that_fail_are_refused_with_the_config_to_use():
    config = load_config(rates_config_path("px4"))
    with pytest.raises(ConfigError) as caught:
        check_rates_gains(config, _flown(config, "ardupilot"), ARDUPILOT_LOOP, ARDUPILOT_LOOP.p)
    text = str(caught.value)
    assert text.startswith(f"{config.source}: [controller] kp/gamma/phi = ")
    assert "yaw: the sampled closed loop" in text and "configs/ni-f450-ardupilot.toml" in text


def test_allow_uncertified_flies_them_and_says_so_loudly(caplog):
    config = load_config(default_config_path())
    config = config.with_overrides(controller=replace(config.controller, allow_uncertified=True))
    check_rates_gains(config, _flown(config, "ardupilot"), ARDUPILOT_LOOP, ARDUPILOT_LOOP.p)
    assert "!!! rates mode: the gains are NOT certified" in caplog.text


def test_the_encoder_divides_by_k_p_unless_the_file_sets_p():
    loop = rate_loop_from_params("px4", {"MC_ROLLRATE_K": 0.5})
    assert encoder_rate_p(loop, (0.15, 0.15, 0.2), False) == pytest.approx((0.075, 0.15, 0.2))
    assert encoder_rate_p(loop, (0.2, 0.2, 0.25), True) == (0.2, 0.2, 0.25)


def test_the_reading_says_what_fell_back():
    text = describe_reading(ARDUPILOT_LOOP)
    assert "(1 of 26 read; the autopilot's defaults for ATC_ANG_PIT_P" in text

"""ni_mav.analysis.robustness: the margins mean what they say on the sampled loop, and agree with
each other (the phase margin at crossover predicts the delay margin)."""

from __future__ import annotations

import math

import pytest

from ni_mav.analysis.robustness import UncertaintyBox, _Loop, robustness
from ni_mav.config import default_config_path, load_config

CONFIG = load_config(default_config_path())


@pytest.fixture(scope="module")
def margins():
    return {m.loop: m for m in robustness(CONFIG)}


def test_the_gain_margin_is_where_the_loop_turns_unstable(margins):
    loop = _Loop(CONFIG, [0])
    gm = margins["roll"].gain_margin_up
    assert 1.5 < gm < 20.0
    assert loop.stable(torque_scale=0.98 * gm) and not loop.stable(torque_scale=1.02 * gm)


def test_the_delay_margin_is_where_the_loop_turns_unstable(margins):
    loop = _Loop(CONFIG, [0])
    dm = margins["roll"].delay_margin_s
    assert 0.005 < dm < 0.2
    assert loop.stable(extra_latency_s=0.97 * dm) and not loop.stable(extra_latency_s=1.03 * dm)


def test_phase_margin_over_crossover_predicts_the_delay_margin(margins):
    for axis in ("roll", "yaw"):
        m = margins[axis]
        assert 10.0 < m.phase_margin_deg < 90.0
        predicted = math.radians(m.phase_margin_deg) / m.crossover_rad_s
        assert m.delay_margin_s == pytest.approx(predicted, rel=0.1)


def test_a_box_of_one_point_is_the_nominal_loop(margins):
    nominal = UncertaintyBox(inertia_scale=(1.0, 1.0), motor_lag_scale=(1.0, 1.0),
                             extra_latency_s=(0.0, 0.0), torque_scale=(1.0, 1.0), grid=1)
    (roll, *_rest) = robustness(CONFIG, nominal)
    assert roll.box_points == 1 and roll.box_stable == 1
    assert roll.box_worst_radius == pytest.approx(_Loop(CONFIG, [0]).build().spectral_radius())
    default = margins["roll"]
    assert default.box_points == 81 and 0 < default.box_stable <= 81
    worst = _Loop(CONFIG, [0]).build(**default.box_worst_point).spectral_radius()
    assert worst == pytest.approx(default.box_worst_radius)


def test_symmetric_roll_and_pitch_are_analysed_once_and_reported_twice(margins):
    roll, pitch = margins["roll"].to_dict(), margins["pitch"].to_dict()
    assert roll.pop("loop") == "roll" and pitch.pop("loop") == "pitch" and roll == pitch

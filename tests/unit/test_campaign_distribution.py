"""ni_mav.campaign.distribution: the campaign file, its errors, and draws fixed by a seed."""

from __future__ import annotations

import math

import numpy as np
import pytest

from ni_mav.campaign.distribution import (QUANTITIES, draw_run, load_campaign, parameter_columns,
                                          run_seed)
from ni_mav.errors import ConfigError


@pytest.fixture(scope="module")
def shipped(repo_root):
    return load_campaign(repo_root / "configs" / "campaign-f450.toml")


def test_the_shipped_campaign_gives_a_reason_for_every_range(shipped):
    assert shipped.controllers == ("ni", "ni-integral", "px4", "px4-tuned")
    assert shipped.integral_config_path.name == "ni-f450-integral.toml"
    assert set(shipped.uncertain) == set(QUANTITIES)
    for name, uncertain in shipped.uncertain.items():
        assert len(uncertain.reason) > 20, name
    assert shipped.config_path.name == "ni-f450.toml" and shipped.config_path.is_file()


def test_draws_are_fixed_by_the_seed_and_stay_in_their_bounds(shipped):
    first = [draw_run(shipped, run_seed(shipped.seed, i)) for i in range(2000)]
    again = [draw_run(shipped, run_seed(shipped.seed, i)) for i in range(5)]
    assert first[:5] == again
    assert list(first[0]) == parameter_columns()
    mass = np.array([d["mass_scale"] for d in first])
    assert 0.85 <= mass.min() and mass.max() <= 1.25 and np.ptp(mass) > 0.3
    spread = np.array([[d[f"motor_thrust_spread_{k}"] for k in "1234"] for d in first])
    assert np.abs(spread).max() <= 0.08 and 0.02 < spread.std() < 0.04
    faults = sum(d["gyro_fault"] == "dead" for d in first)
    assert 15 <= faults <= 70                                   # 2 % of 2000, loosely
    onsets = [d["gyro_fault_at_s"] for d in first if d["gyro_fault"] == "dead"]
    assert all(1.0 <= t <= 5.0 for t in onsets)
    assert all(math.isinf(d["gyro_fault_at_s"]) for d in first if d["gyro_fault"] == "none")


def test_run_seeds_are_distinct_and_reproducible():
    seeds = [run_seed(1, i) for i in range(10000)]
    assert len(set(seeds)) == 10000 and seeds[:3] == [run_seed(1, i) for i in range(3)]
    assert run_seed(2, 0) != run_seed(1, 0) and all(0 <= s < 2**31 for s in seeds)


def _write(tmp_path, text):
    path = tmp_path / "c.toml"
    path.write_text(text)
    return path


@pytest.mark.parametrize("text, key", [
    ('[uncertain.mass]\ndistribution = "uniform"\nlow = 1\nhigh = 2\n', "uncertain.mass"),
    ('[uncertain.mass_scale]\ndistribution = "beta"\n', "uncertain.mass_scale.distribution"),
    ('[uncertain.mass_scale]\ndistribution = "uniform"\nlow = 0.0\nhigh = 2\n', "uncertain.mass_scale.low"),
    ('[uncertain.latency_ms]\ndistribution = "uniform"\nlow = 5\nhigh = 1\n', "uncertain.latency_ms.high"),
    ('[uncertain.gust_nm]\ndistribution = "normal"\nmean = 0\n', "uncertain.gust_nm.std"),
    ('[campaign]\ncontrollers = ["ni", "lqr"]\n', "campaign.controllers"),
    ('[campaign]\nduration_s = 0.1\n', "campaign.duration_s"),
    ('[campaign]\nconfig = "nowhere.toml"\n', "campaign.config"),
    ('[scenario]\ngyro_fault = "melted"\n', "scenario.gyro_fault"),
    ('[scenario]\nstep_deg = [10, 0]\n', "scenario.step_deg"),
    ('[sucess]\n', "sucess"),
    ('[campaign\n', "<syntax>"),
])
def test_a_bad_file_names_the_file_the_key_and_the_value(tmp_path, text, key):
    path = _write(tmp_path, text)
    with pytest.raises(ConfigError) as caught:
        load_campaign(path)
    assert caught.value.key == key and str(path) in str(caught.value)


def test_an_unlisted_quantity_stays_nominal(tmp_path):
    spec = load_campaign(_write(tmp_path, '[uncertain.mass_scale]\ndistribution = "fixed"\nvalue = 1.1\n'))
    draw = draw_run(spec, 7)
    assert draw["mass_scale"] == 1.1 and draw["inertia_scale"] == 1.0
    assert draw["latency_ms"] == 0.0 and draw["gyro_fault"] == "none"

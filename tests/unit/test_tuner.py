"""``ni-mav tune``: certified by construction, constraints enforced, a poor config improved.

The tuning runs fly the real harness and plant with a small budget; ``ni-mav check`` runs as a
real process on the written file.
"""

from __future__ import annotations

import json
import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from ni_mav.bench import tuner
from ni_mav.bench.design import AxisDesign
from ni_mav.cli import main
from ni_mav.commands.tune import write_tuned_config
from ni_mav.config import default_config_path, load_config
from sitl.config import default_sitl_config_path

DEFAULT = Path(default_config_path())
SITL = Path(default_sitl_config_path())


def _plant(noise_deg: float = 0.1) -> tuner.Plant:
    return tuner.Plant(rate_hz=250.0, inertia=(0.019, 0.019, 0.0252), motor_lag=0.03,
                       latency=0.01, noise=(math.radians(noise_deg),) * 3,
                       torque_limit=(2.27, 2.27, 0.27), discretisation="zoh")


def _problem(**changes) -> tuner.TuneProblem:
    paths = {"config_path": str(DEFAULT), "sitl_config_path": str(SITL)}
    return tuner.TuneProblem(**{**paths, **changes})


# ------------------------------------------------------------------------------ pure parts
def test_every_point_of_the_search_space_is_certified_and_stiff_enough():
    coordinates = tuner.Coordinates.for_axis(1.5, math.radians(0.1), 0.227)
    for x in np.random.default_rng(0).random((500, 3)):
        design = coordinates.design(x)
        assert design.g <= tuner.G_MAX + 1e-12
        assert design.stiffness >= 1.5 * (1 - 1e-9)
        assert coordinates.kp_lo <= design.kp <= coordinates.kp_hi
    x = np.array([0.3, 0.6, 0.7])
    assert coordinates.point(coordinates.design(x)) == pytest.approx(x)


def test_incompatible_stiffness_floor_and_noise_budget_are_refused():
    with pytest.raises(ValueError, match="stiffness floor"):
        tuner.Coordinates.for_axis(10.0, math.radians(1.0), 0.05)


def test_a_group_without_any_stable_feasible_gains_is_reported_not_guessed(tmp_path):
    noisy = tmp_path / "sitl-noisy.toml"
    noisy.write_text(SITL.read_text().replace('file = "airframes/f450.toml"',
                                              f'file = "{SITL.parent / "airframes" / "f450.toml"}"')
                     .replace("attitude_noise_deg = 0.1", "attitude_noise_deg = 0.5"))
    problem = _problem(sitl_config_path=str(noisy), budget=2, linear_iterations=2)
    # Yaw: kp <= 0.027 / 1.25 / 0.0087 = 2.5 N m/rad and kp (1 - g) >= 1 leave no stable loop.
    with pytest.raises(tuner.InfeasibleError, match="yaw"):
        tuner.tune_group(problem, tuner.AxisGroup("yaw", (2,)), 2)


def test_constraint_violations_name_the_broken_constraint():
    problem, plant = _problem(min_stiffness=(1.0, 1.0, 1.0)), _plant()
    assert tuner.constraint_violations(AxisDesign(30.0, 0.95, 100.0), 0, problem, plant) == []
    soft = tuner.constraint_violations(AxisDesign(30.0, 0.95, 100.0), 0,
                                       _problem(min_stiffness=(2.0, 2.0, 1.0)), plant)
    assert len(soft) == 1 and "stiffness" in soft[0]            # 30 * 0.05 = 1.5 < 2
    noisy = tuner.constraint_violations(AxisDesign(200.0, 0.9, 100.0), 0, problem, plant)
    assert any("torque noise" in v for v in noisy)              # 200 * 0.00175 > 0.227 / 1.25
    over = tuner.constraint_violations(AxisDesign(40.0, 0.96, 100.0), 0, problem, plant)
    assert any("gamma" in v for v in over)
    ringing = tuner.constraint_violations(AxisDesign(40.0, 0.9, 100.0), 0, problem, plant)
    assert len(ringing) == 1 and "phase margin" in ringing[0]    # about 3 deg with the delays
    relaxed = _problem(min_phase_margin_deg=2.0)
    assert tuner.constraint_violations(AxisDesign(40.0, 0.9, 100.0), 0, relaxed, plant) == []


def test_step_cost_prices_divergence_overshoot_and_not_settling():
    amplitude = math.radians(20)
    assert tuner.step_cost("settling", 0.5, 0.2, 0.0, amplitude, 2.0, True) == tuner.DIVERGED_COST
    assert tuner.step_cost("settling", 0.5, 0.04, 0.0, amplitude, 2.0, False) == 0.5
    assert tuner.step_cost("settling", 0.5, 0.10, 0.0, amplitude, 2.0, False) == pytest.approx(1.5)
    assert tuner.step_cost("settling", None, 0.0, 0.0, amplitude, 2.0, False) > tuner.WINDOW_S
    stiff = tuner.step_cost("balanced", 0.5, 0.0, 0.0, amplitude, 1.0, False)   # 1 deg left
    assert stiff < tuner.step_cost("balanced", 0.5, 0.0, 0.0, amplitude, 3.0, False)


def test_the_integral_search_prices_the_error_left_after_the_torque_step():
    plant = _plant()
    coordinates = tuner.Coordinates.for_axis(1.0, math.radians(0.1), 0.227, integral=True)
    assert coordinates.dimensions == 4
    for x in np.random.default_rng(1).random((200, 4)):
        design = coordinates.design(x)
        assert 0.0 <= design.ki <= tuner.KI_MAX_RATIO * design.kp + 1e-12
        assert coordinates.point(design) == pytest.approx(x)
    paper = AxisDesign(30.0, 0.9, 100.0)                  # stiffness 3 N m/rad: 3.8 deg left
    assert tuner.predicted_disturbance_deg(paper, 0, plant) == pytest.approx(
        math.degrees(0.2 / 3.0))
    integrating = AxisDesign(30.0, 0.9, 100.0, ki=3.0)    # exp(-2 s x 1/s) of it
    assert tuner.predicted_disturbance_deg(integrating, 0, plant) == pytest.approx(
        math.degrees(0.2 / 3.0) * math.exp(-2.0))
    with_integral, without = _problem(integral=True), _problem()
    assert tuner.integral_cost(without, 3.8) == 0.0
    assert tuner.integral_cost(with_integral, 0.2) == 0.0
    assert tuner.integral_cost(with_integral, 1.3) == pytest.approx(1.0)


def test_roll_and_pitch_share_gains_only_with_equal_inertia():
    assert [g.name for g in tuner.axis_groups((0.019, 0.019, 0.025))] == ["roll+pitch", "yaw"]
    assert [g.name for g in tuner.axis_groups((0.019, 0.022, 0.025))] == ["roll", "pitch", "yaw"]


def test_written_config_replaces_only_the_gains_and_keeps_the_rest(tmp_path):
    source = tmp_path / "src" / "my.toml"
    source.parent.mkdir()
    text = DEFAULT.read_text().replace(
        "gamma = [5766.0, 5766.0, 600.0]", "gamma = [[5766.0, 0.0, 0.0],\n   [0.0, 5766.0, 0.0],\n"
        "   [0.0, 0.0, 600.0]]") if "gamma = [5766.0, 5766.0, 600.0]" in DEFAULT.read_text() \
        else DEFAULT.read_text()
    source.write_text(text.replace('file = "airframes/f450.toml"',
                                   f'file = "{DEFAULT.parent / "airframes" / "f450.toml"}"'))
    designs = [AxisDesign(30.0, 0.9, 100.0)] * 2 + [AxisDesign(10.0, 0.85, 40.0)]
    out = write_tuned_config(source, tmp_path / "elsewhere" / "tuned.toml", designs, "# header\n")
    config = load_config(out, certify=False)
    assert config.controller.kp == pytest.approx((30.0, 30.0, 10.0), rel=1e-5)
    assert np.diag(config.controller.gamma_matrix) == pytest.approx(
        [d.gamma for d in designs], rel=1e-5)
    assert config.controller.phi == pytest.approx([d.phi for d in designs], rel=1e-5)
    original = load_config(source, certify=False)
    assert config.loop == original.loop and config.safety == original.safety
    assert config.controller.torque_limit == original.controller.torque_limit
    assert out.read_text().startswith("# header\n")


# ------------------------------------------------------------------------ tuning runs
def _poor_config(tmp_path: Path) -> Path:
    """The default config with kp five times too low (still certified: g = 0.9)."""
    config = load_config(DEFAULT, certify=False)
    designs = [AxisDesign(kp / 5.0, 0.9, 120.0) for kp in config.controller.kp]
    return write_tuned_config(DEFAULT, tmp_path / "poor.toml", designs, "# deliberately poor\n")


def test_tuner_improves_a_poor_config_and_the_result_is_certified(tmp_path):
    poor = _poor_config(tmp_path)
    assert subprocess.run([sys.executable, "-m", "ni_mav", "check", str(poor)],
                          capture_output=True).returncode == 0
    out, report = tmp_path / "tuned.toml", tmp_path / "tune.json"
    code = main(["tune", str(poor), "--budget", "6", "--min-stiffness", "1.2", "--out", str(out),
                 "--json", str(report)])
    assert code == 0
    check = subprocess.run([sys.executable, "-m", "ni_mav", "check", str(out)],
                           capture_output=True, text=True)
    assert check.returncode == 0, check.stdout + check.stderr
    tuned = load_config(out)                                   # certifies on load too
    gamma = np.diag(tuned.controller.gamma_matrix)
    for axis in range(3):
        design = AxisDesign.from_gains(tuned.controller.kp[axis], gamma[axis],
                                       tuned.controller.phi[axis])
        assert design.g <= 0.95 + 1e-6
        assert design.stiffness >= 1.2 * (1 - 1e-6)
    for row in (r for r in json.loads(report.read_text())["rows"] if r["when"] == "after"):
        assert row["phase_margin_deg"] >= 15.0
    data = json.loads(report.read_text())
    for group in data["groups"]:
        assert group["best_cost"] < group["start_cost"]
        assert group["harness_runs"] <= 3
    rows = {(r["group"], r["when"]): r for r in data["rows"]}
    before, after = rows[("roll+pitch", "before")], rows[("roll+pitch", "after")]
    assert after["settling_time"] is not None
    assert before["settling_time"] is None or after["settling_time"] < before["settling_time"]
    assert all(not r["violations"] for r in data["rows"] if r["when"] == "after")


def test_noise_budget_caps_kp_under_large_attitude_noise(tmp_path):
    noisy = tmp_path / "sitl-noisy.toml"
    noisy.write_text(SITL.read_text().replace('file = "airframes/f450.toml"',
                                              f'file = "{SITL.parent / "airframes" / "f450.toml"}"')
                     .replace("attitude_noise_deg = 0.1", "attitude_noise_deg = 0.5"))
    problem = _problem(sitl_config_path=str(noisy), budget=4, linear_iterations=4,
                       min_stiffness=(1.0, 1.0, 0.3))
    result = tuner.tune(problem, workers=2)
    sigma = math.radians(0.5)
    limits = load_config(DEFAULT, certify=False).controller.torque_limit
    measured = tuner.evaluate_hold_noise(result.tuned, problem)
    for axis in range(3):
        budget = 0.10 * limits[axis]
        design = result.tuned[axis]
        assert tuner.predicted_noise(design, axis, result.plant) <= budget / tuner.NOISE_MARGIN * 1.001
        assert design.kp * sigma < budget                  # the open-loop floor of the noise
        assert measured[axis] <= budget


def test_the_scheduler_is_refused_where_it_is_not_used(default_config_path, capsys):
    """--scheduler runs the gain tuning's groups on Dask; the front and the peer tuning stay
    local, and say so rather than ignoring it (tests/integration/test_campaign.py flies it)."""
    code = main(["tune", str(default_config_path), "--scheduler", "tcp://127.0.0.1:1", "--pareto"])
    assert code == 2 and "--scheduler runs the gain tuning only" in capsys.readouterr().err

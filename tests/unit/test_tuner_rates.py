"""``ni-mav tune --output-mode rates``: the NI law tuned through the autopilot's rate loop.

The tuning runs fly the real harness through the emulated PX4 and ArduCopter rate controllers
with a small budget; the written file is checked with ``ni-mav check`` through the same loop.
"""

from __future__ import annotations

import json
import math

import pytest

from ni_mav.analysis.certificate import certify
from ni_mav.analysis.rate_loop_params import rate_loop_from_params, read_param_file
from ni_mav.bench import tuner
from ni_mav.bench.design import AxisDesign
from ni_mav.cli import main
from ni_mav.config import load_config, rates_config_path
from sitl.config import default_sitl_config_path

SITL = str(default_sitl_config_path())
#: A yaw law certified on PX4's default rate loop that limit-cycles on ArduCopter's (1.008).
CYCLING_YAW = AxisDesign.from_gains(1.2, 10.0, 5.0)


def _designs(flavour: str) -> list[AxisDesign]:
    return tuner.config_designs(load_config(rates_config_path(flavour), certify=False))


def _problem(flavour: str, **changes) -> tuner.TuneProblem:
    return tuner.TuneProblem(str(rates_config_path(flavour)), SITL, output_mode="rates",
                             autopilot=flavour, **changes)


def test_a_rate_loop_needs_rates_mode():
    with pytest.raises(ValueError, match="need --output-mode rates"):
        tuner.TuneProblem(str(rates_config_path("px4")), SITL, autopilot="px4")


def test_the_rates_plant_models_the_autopilots_loop_and_refuses_what_the_certificate_refuses():
    config, _, plant = tuner.problem_plant(_problem("ardupilot"))
    assert plant.rate_loop.flavour == "ardupilot"
    yaw_px4 = CYCLING_YAW                        # certified on PX4, 1.008 on ArduCopter's loop
    violations = tuner.constraint_violations(yaw_px4, 2, _problem("ardupilot"), plant)
    assert any("max |z| = 1.008" in v and "not certified" in v for v in violations), violations
    assert tuner.constraint_violations(_designs("ardupilot")[2], 2,
                                       _problem("ardupilot", min_stiffness=(1.0, 1.0, 0.1)),
                                       plant) == []


def test_the_saturation_check_turns_down_a_yaw_that_limit_cycles_and_keeps_the_next():
    problem = _problem("ardupilot")
    group = tuner.AxisGroup("yaw", (2,))
    config, _, plant = tuner.problem_plant(problem)
    base = _designs("ardupilot")
    objective = tuner._HarnessObjective(problem, plant, group, None, base, 10, lambda runs: None)
    cycling, calm = CYCLING_YAW, base[2]
    objective.remember(cycling, 0.5, None)       # the cheaper one limit-cycles on ArduCopter
    objective.remember(calm, 3.0, None)
    refused = objective.accept()
    assert objective.best[1] == calm
    assert len(refused) == 1 and "limit cycle" in refused[0] and "yaw" in refused[0]
    assert objective.check_runs == 2


def test_tuning_through_a_saved_px4_parameter_file_is_certified_through_that_loop(tmp_path):
    params = tmp_path / "vehicle.params"          # a vehicle with a halved roll/pitch rate loop
    params.write_text("1\t1\tMC_ROLLRATE_K\t0.5\t9\n1\t1\tMC_PITCHRATE_K\t0.5\t9\n")
    out, report = tmp_path / "tuned.toml", tmp_path / "tune.json"
    code = main(["tune", str(rates_config_path("px4")), "--output-mode", "rates",
                 "--autopilot-params", str(params), "--budget", "6", "--out", str(out),
                 "--json", str(report)])
    assert code == 0
    # What `ni-mav check --autopilot-params` certifies, without its robustness report.
    tuned = load_config(out, certify=False)
    loop = rate_loop_from_params(*read_param_file(params), source="file")
    assert certify(tuned, loop).certified
    assert tuned.output.mode == "rates"
    data = json.loads(report.read_text())
    assert data["plant"]["rate_loop"]["k"] == [0.5, 0.5, 1.0]
    for group in data["groups"]:
        assert group["harness_runs"] <= 3 and group["check_runs"] >= 1
        assert group["best_cost"] <= group["start_cost"]
    after = {r["group"]: r for r in data["rows"] if r["when"] == "after"}
    assert all(not r["violations"] for r in after.values())
    assert after["roll+pitch"]["settling_time"] is not None
    assert math.isfinite(after["yaw"]["phase_margin_deg"])

"""Case list, run planning (de-duplication) and report cells of ``ni-mav bench control``."""

from __future__ import annotations

import math
from dataclasses import replace

import pytest

from ni_mav.bench import control, control_report
from ni_mav.config import default_config_path
from sitl.config import default_sitl_config_path, load_sitl_config

SETTINGS = control.BenchSettings(str(default_config_path()), str(default_sitl_config_path()))


def test_every_required_case_exists_with_the_asked_for_change():
    cases = {case.name: case for case in control.bench_scenarios()}
    for name in ("roll-step", "pitch-step", "yaw-step", "yaw-wrap", "sine", "disturbance-step",
                 "disturbance-impulse", "noise-0.1deg", "noise-0.5deg", "latency-10ms",
                 "latency-20ms", "latency-40ms", "rate-100hz", "rate-250hz", "rate-500hz",
                 "inertia-x0.5", "inertia-x2", "motor-lag-x2", "gyro-noise-sih", "gyro-bias-5dps",
                 "gyro-dead"):
        assert name in cases
    assert cases["latency-40ms"].scenario.sensors["attitude_latency"] == pytest.approx(0.040)
    assert cases["noise-0.5deg"].scenario.sensors["attitude_noise"][0] == pytest.approx(
        math.radians(0.5))
    assert cases["rate-100hz"].scenario.rate_hz == 100.0
    assert cases["inertia-x2"].scenario.plant == {"inertia_scale": 2.0}
    assert cases["gyro-dead"].scenario.sensors == {"gyro_fault": "dead"}
    assert cases["gyro-bias-5dps"].scenario.sensors["gyro_bias"][0] == pytest.approx(
        math.radians(5.0))


def test_unknown_names_are_refused_with_the_known_ones_listed():
    with pytest.raises(KeyError, match="roll-step"):
        control.select_scenarios(["no-such-case"])
    with pytest.raises(KeyError, match="lead-pd"):
        control.select_controllers(["pid"])
    assert [c.name for c in control.select_scenarios(quick=True)] == list(control.QUICK_SCENARIOS)


def test_sweep_points_equal_to_the_nominal_run_are_flown_once():
    sensors = load_sitl_config(SETTINGS.sitl_config_path).sensors
    assert sensors.attitude_latency == pytest.approx(0.010)    # the shipped default sensor model
    cases = control.select_scenarios(["roll-step", "latency-10ms", "rate-250hz", "latency-40ms"])
    jobs = control.plan_jobs(["ni"], cases, SETTINGS)
    assert len(jobs) == 2
    nominal = next(j for j in jobs if j.case.name == "roll-step")
    assert set(nominal.aliases) == {"latency-10ms", "rate-250hz"}


def test_gyro_cases_are_aliases_only_for_controllers_that_never_read_a_gyro():
    cases = control.select_scenarios(["roll-step", "gyro-bias-5dps", "gyro-dead"])
    by_controller = {}
    for job in control.plan_jobs(["ni", "lead-pd", "px4", "ni-rates"], cases, SETTINGS):
        by_controller.setdefault(job.controller, []).append(job)
    for name in ("ni", "lead-pd"):
        assert len(by_controller[name]) == 1
        assert set(by_controller[name][0].aliases) == {"gyro-bias-5dps", "gyro-dead"}
    for name in ("px4", "ni-rates"):
        assert len(by_controller[name]) == 3


def _record(kind, diverged=False, **metrics):
    return {"diverged": diverged, "metrics": {"kind": kind, **metrics}}


def test_headline_cells_by_kind():
    step = _record("step", settling_time=0.4321, overshoot=0.034)
    assert control_report.headline(step) == "0.43 s / 3%"
    assert control_report.headline(_record("step", settling_time=None, overshoot=0.2)) == \
        "unsettled / 20%"
    assert control_report.headline(_record("tracking", rms_error=math.radians(1.5))) == \
        "RMS 1.50 deg"
    assert control_report.headline(_record("disturbance", steady_state_error=math.radians(-2),
                                           peak_error=math.radians(4))) == "-2.00 / 4.00 deg"
    assert control_report.headline(_record("step", diverged=True)) == "DIVERGED"


def test_target_checks_pass_and_fail_on_the_numbers_beside_the_tuned_peer():
    cases = control.select_scenarios(["roll-step", "disturbance-step"])
    result = control.ControlBenchResult(SETTINGS, ["ni", "ni-rates", "px4-tuned"], cases)
    result.records = [
        {"scenario": "roll-step", "controller": "ni",
         **_record("step", settling_time=0.34, overshoot=0.08)},
        {"scenario": "disturbance-step", "controller": "ni",
         **_record("disturbance", late_error=math.radians(0.25))},
        {"scenario": "roll-step", "controller": "ni-rates",
         **_record("step", settling_time=None, overshoot=0.0)},
        {"scenario": "disturbance-step", "controller": "ni-rates", **_record("disturbance")},
        {"scenario": "roll-step", "controller": "px4-tuned",
         **_record("step", settling_time=2.02, overshoot=0.01)},
        {"scenario": "disturbance-step", "controller": "px4-tuned",
         **_record("disturbance", late_error=math.radians(0.01))}]
    checks = {c["target"]: c for c in control_report.target_checks(result)}
    assert checks["ni: 20 deg roll step: 2% settling"]["passed"] is True       # <= 0.35 s
    assert checks["ni: 20 deg roll step: 2% settling"]["peer"] == "2.020 s"
    assert checks["ni: 20 deg roll step: overshoot"]["passed"] is False        # > 5 %
    assert checks["ni: 0.2 N m torque step: largest |error| from 2 s after it"]["passed"] is True
    assert checks["ni: settles in every case run (2)"]["passed"] is True
    assert checks["ni-rates: 20 deg roll step: 2% settling"]["passed"] is False
    assert checks["ni-rates: settles in every case run (2)"]["value"] == "not: roll-step"
    assert not any(c.startswith("px4-tuned") for c in checks)
    result.records[1] = {**result.records[1], "diverged": True}
    assert control_report.target_checks(result)[3]["passed"] is False


def test_build_plant_composes_scenario_scales_with_the_sitl_config():
    config, sitl_config = control.load_configs(SETTINGS.config_path, SETTINGS.sitl_config_path)
    scenario = control.select_scenarios(["inertia-x2"])[0].scenario
    settings = replace(sitl_config.plant, inertia_scale=1.5)
    plant = control.build_plant("builtin", config.airframe, settings, scenario)
    assert plant.inertia_scale == pytest.approx(3.0)


def test_the_new_robustness_cases_exist_and_differ_in_their_physics():
    from ni_mav.bench.control import bench_scenarios, physics_key
    from sitl.vehicle.sensors import SensorConfig

    cases = {case.name: case for case in bench_scenarios()}
    for name in ("cg-offset", "latency-30ms", "torque-scale-x0.7", "torque-scale-x1.4", "worst-box"):
        assert name in cases, name
    keys = {name: physics_key("ni", cases[name], SensorConfig(), 250.0)
            for name in ("roll-step", "torque-scale-x0.7", "torque-scale-x1.4")}
    assert len(set(keys.values())) == 3          # torque scale is physics: never deduplicated
    assert cases["cg-offset"].scenario.faults[0].value == (0.14, 0.0, 0.0)
    worst = cases["worst-box"].scenario
    assert worst.plant == {"inertia_scale": 0.5, "motor_lag_scale": 2.0}
    assert worst.sensors["attitude_latency"] == 0.030

"""ni_mav.bench.sensors: the cases, one real run per outcome, and the table's cells."""

from __future__ import annotations

import math

import pytest

from ni_mav.bench import sensors
from ni_mav.config import default_config_path
from sitl.config import default_sitl_config_path


def job(controller, case_name, source):
    case = next(c for c in sensors.cases() if c.name == case_name)
    return sensors.Job(controller, case, source, str(default_config_path()),
                       str(default_sitl_config_path()))


def test_every_case_runs_under_every_source_for_every_controller():
    jobs = sensors.plan(sensors.CONTROLLERS, sensors.SOURCES, "c.toml", "s.toml")
    assert len(jobs) == len(sensors.cases()) * len(sensors.SOURCES) * len(sensors.CONTROLLERS)
    assert {c.name for c in sensors.cases()} >= {"gyro-bias-5dps", "gyro-dead", "gyro-dies",
                                                  "gyro-sticks", "gyro-noise-10x", "vibration"}
    mocap = sensors.SOURCES["mocap"]
    assert mocap["attitude_source"] == "external" and mocap["attitude_rate_hz"] == 120.0
    assert mocap["attitude_noise"][0] == pytest.approx(math.radians(0.05))


def test_a_gyro_dying_in_flight_loses_the_ni_law_only_through_the_estimator():
    lost = sensors.run_job(job("ni", "gyro-dies", "estimator"))
    assert not lost["kept_flying"]
    assert 0.0 < lost["lost_after_fault_s"] < sensors.DURATION_S - sensors.FAULT_AT_S
    assert sensors.cell(lost).startswith("lost +")
    kept = sensors.run_job(job("ni", "gyro-dies", "mocap"))
    assert kept["kept_flying"] and kept["rms_error_deg"] < 0.2 and kept["peak_error_deg"] < 0.5
    assert sensors.cell(kept) == f"{kept['rms_error_deg']:.2f} / {kept['peak_error_deg']:.1f}"


def test_the_report_has_a_row_per_case_and_source():
    records = [{"case": "clean", "source": "estimator", "controller": "ni", "kept_flying": True,
                "rms_error_deg": 0.16, "peak_error_deg": 0.52},
               {"case": "clean", "source": "estimator", "controller": "px4", "kept_flying": False,
                "lost_after_fault_s": 1.25}]
    table = sensors.report(records, ["ni", "px4"], ["estimator"])
    assert "| clean" in table and "0.16 / 0.5" in table and "lost +1.25 s" in table

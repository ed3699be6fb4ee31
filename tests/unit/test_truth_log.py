"""The ground-truth log written by the SITL: npz and csv, from a real simulation."""

from __future__ import annotations

import csv

import numpy as np
import pytest

from ni_mav.modes import PX4_HOLD
from sitl.config import default_sitl_config_path, load_sitl_config
from sitl.harness.truth_log import COLUMNS, TruthLog, load_truth_log


@pytest.fixture(scope="module")
def simulation_steps():
    from sitl.simulation import Simulation

    return Simulation(load_sitl_config(default_sitl_config_path()), seed=1)


def record(sim, path, steps: int, decimation: int) -> TruthLog:
    log = TruthLog(path, decimation)
    for _ in range(steps):
        sim.step()
        log.record(sim)
    return log


def test_npz_round_trip_with_decimation(simulation_steps, tmp_path):
    sim = simulation_steps
    log = record(sim, tmp_path / "truth.npz", steps=101, decimation=4)   # rows at calls 1, 5 .. 101
    log.save({"note": "test"})
    data = load_truth_log(tmp_path / "truth.npz")
    assert data["summary"] == {"note": "test"}
    assert data["time"].shape == (26,)
    np.testing.assert_allclose(np.diff(data["time"]), 4 * sim.dt)
    assert data["position"].shape == (26, 3) and data["quaternion"].shape == (26, 4)
    np.testing.assert_allclose(np.linalg.norm(data["quaternion"], axis=1), 1.0, atol=1e-9)
    assert np.all(data["custom_mode"] == PX4_HOLD) and np.all(data["armed"] == 1)
    np.testing.assert_allclose(data["position"][-1], sim.state.position)
    assert data["time_boot_ms"][-1] == round(1000 * data["time"][-1])


def test_csv_has_one_column_per_component(simulation_steps, tmp_path):
    log = record(simulation_steps, tmp_path / "truth.csv", steps=10, decimation=1)
    log.save()
    with (tmp_path / "truth.csv").open() as handle:
        rows = list(csv.reader(handle))
    assert len(rows) == 11
    assert len(rows[0]) == sum(COLUMNS.values())
    assert rows[0][:4] == ["time", "time_boot_ms", "position_0", "position_1"]


def test_other_suffixes_are_refused(tmp_path):
    with pytest.raises(ValueError):
        TruthLog(tmp_path / "truth.json")

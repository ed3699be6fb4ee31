"""Take-off from the ground over real UDP: ``[engage] arm = true`` on a vehicle that boots
landed and disarmed (``ni-mav-sitl --start ground``), ``[thrust] mode = "altitude"`` with
``takeoff_height_m = 2``: the service arms, engages, climbs on a ramped height reference with the
attitude held level, and starts its script at the top of the climb."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

from ni_mav.config import ScriptStep, default_config_path, load_config
from ni_mav.records import read_loop_csv
from ni_mav.service.testing import engaged_for, fly
from sitl.testing import PX4_COMPANION_SETUP, running_sitl

pytestmark = pytest.mark.integration

DEFAULT = load_config(default_config_path())
HEIGHT, CLIMB_RATE = 2.0, 0.5
ROLL_STEP = math.radians(10.0)


def takeoff_config(output_mode: str):
    script = (ScriptStep(0.0, (0.0, 0.0, 0.0)), ScriptStep(1.0, (ROLL_STEP, 0.0, 0.0)))
    return DEFAULT.with_overrides(
        engage=replace(DEFAULT.engage, arm=True),
        thrust=replace(DEFAULT.thrust, mode="altitude", takeoff_height=HEIGHT,
                       takeoff_climb_rate=CLIMB_RATE),
        reference=replace(DEFAULT.reference, mode="script", script=script),
        output=replace(DEFAULT.output, mode=output_mode))


@pytest.mark.parametrize("autopilot, output_mode, params", [
    ("px4", "actuator", {**PX4_COMPANION_SETUP, "SITL_PREFLIGHT_S": 1.0}),
    ("ardupilot", "attitude", {}),
])
def test_arm_and_take_off_then_fly_the_script(tmp_path, autopilot, output_mode, params, caplog):
    with caplog.at_level("INFO"):
        with running_sitl(start="ground", autopilot=autopilot, params=params,
                          truth_log=tmp_path / "truth.npz") as vehicle:
            flight = fly(takeoff_config(output_mode), vehicle.companion_url, log_dir=tmp_path,
                         timeout=45, until=lambda s: engaged_for(s) > 7.5)
    assert flight.reason == "condition met", flight.service.machine.history
    assert "arming the vehicle" in caplog.text and "take-off: climbing 2.00 m" in caplog.text
    truth = np.load(tmp_path / "truth.npz")
    t = truth["time_boot_ms"].ravel() / 1000.0
    height, roll = -truth["position"][:, 2], truth["euler"][:, 0]
    columns = read_loop_csv(next(p for p in flight.report.records if p.suffix == ".csv"))
    boot = np.asarray(columns["boot_ms"], dtype=float) / 1000.0
    active = np.asarray(columns["state"]) == "ACTIVE"
    engaged = boot[active][0]
    ref_roll = np.nan_to_num(np.asarray(columns["ref_roll"], dtype=float))
    stepped = boot[np.flatnonzero(ref_roll > ROLL_STEP / 2)[0]]
    climb_s = HEIGHT / CLIMB_RATE
    at_engagement = height[np.searchsorted(t, engaged)]
    assert abs(at_engagement) < 0.05                         # engaged on the ground
    # the script's clock starts at the top of the climb: its 1 s step comes climb + 1 s in
    assert stepped - engaged == pytest.approx(climb_s + 1.0, abs=0.1)
    climbing = (t >= engaged) & (t < engaged + climb_s)
    assert np.max(np.abs(np.degrees(roll[climbing]))) < 2.0  # level while climbing
    after = (t >= stepped + 1.0) & (t <= engaged + 7.5)
    print(f"measured: {autopilot} take-off, {output_mode}: height at the step "
          f"{height[np.searchsorted(t, stepped)]:.2f} m, peak {np.max(height):.2f} m, from step+1 s "
          f"{np.min(height[after]):.2f}-{np.max(height[after]):.2f} m, roll "
          f"{np.degrees(np.mean(roll[after])):.2f} deg")
    assert np.max(height) < HEIGHT + 0.5
    assert np.all(np.abs(height[after] - HEIGHT) < 0.3)
    assert np.all(np.abs(roll[after] - ROLL_STEP) < math.radians(1.0))

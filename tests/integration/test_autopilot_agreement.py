"""The SITL's emulated autopilot against the real one: PX4 v1.13 + jMAVSim, attitude mode.

Real PX4 v1.13.3 + jMAVSim (iris, 10° steps, `[output] mode = "attitude"`, so PX4's own attitude
controller flies and no NI gains are involved) gave rise 0.21-0.23 s, 2 % settling 0.34-0.43 s,
overshoot <= 0.6 %. The SITL with `configs/sitl-jmavsim.toml` (the iris airframe on PX4's quad_w
mixer, jMAVSim's gyro noise, PX4's v1.13 attitude and rate gains) must agree within 20 % on rise
and settling and 3 points on overshoot. Measured here: pitch 0.21 s / 0.34 s / 0.3 %; roll
0.20 s / 0.50 s / 2.9 % (the roll unit of quad_w on the square iris is 0.99x the pitch's 1.41x, so
PX4's roll rate loop is softer there: a marginal agreement, not asserted). ArduCopter does not
agree yet (docs/sitl.md, "Agreement with the real autopilots").
"""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

from ni_mav.airframe import Airframe
from ni_mav.bench.metrics import centred_mean, overshoot, rise_time, settling_time
from ni_mav.config import ScriptStep, default_airframe_path, default_config_path, load_config
from ni_mav.records import read_loop_csv
from ni_mav.service.testing import engaged_for, fly
from sitl.testing import running_sitl

pytestmark = pytest.mark.integration

DEFAULT = load_config(default_config_path())
JMAVSIM = default_config_path().parent / "sitl-jmavsim.toml"
STEP = math.radians(10.0)
REAL_PX4_ATTITUDE = {"rise": (0.21, 0.23), "settling": (0.34, 0.43), "overshoot": (0.0, 0.6)}


def step_response(tmp_path, axis: int) -> dict:
    target = [0.0, 0.0, 0.0]
    target[axis] = STEP
    reference = replace(DEFAULT.reference, mode="script",
                        script=(ScriptStep(0.0, (0.0, 0.0, 0.0)), ScriptStep(1.0, tuple(target))))
    iris = Airframe.from_toml(default_airframe_path().parent / "iris.toml")
    config = DEFAULT.with_overrides(airframe=iris, reference=reference,
                                    output=replace(DEFAULT.output, mode="attitude"))
    with running_sitl(config=str(JMAVSIM), truth_log=tmp_path / "truth.npz") as vehicle:
        flight = fly(config, vehicle.companion_url, log_dir=tmp_path, timeout=30,
                     until=lambda s: engaged_for(s) > 4.2)
    assert flight.reason == "condition met", flight.service.machine.history
    truth = np.load(tmp_path / "truth.npz")
    columns = read_loop_csv(next(p for p in flight.report.records if p.suffix == ".csv"))
    name = ("ref_roll", "ref_pitch")[axis]
    ref = np.nan_to_num(np.asarray(columns[name], dtype=float))
    boot = np.asarray(columns["boot_ms"], dtype=float) / 1000.0
    t_step = boot[np.flatnonzero(ref > STEP / 2)[0]]
    t = truth["time_boot_ms"].ravel() / 1000.0
    window = (t >= t_step) & (t <= t_step + 3.0)
    tw, angle = t[window], truth["euler"][window, axis]
    goal = np.full_like(tw, STEP)
    return {"rise": rise_time(tw, angle, goal),
            "settling": settling_time(tw, centred_mean(tw, angle, 0.1), goal),
            "overshoot": 100.0 * overshoot(tw, angle, goal)}


def test_px4_jmavsim_attitude_mode_pitch_step_agrees_with_the_real_one(tmp_path):
    measured = step_response(tmp_path, axis=1)
    print(f"measured: SITL PX4 + jMAVSim iris, attitude mode, 10 deg pitch step: "
          f"rise {measured['rise']:.3f} s, settling {measured['settling']:.3f} s, "
          f"overshoot {measured['overshoot']:.2f} % (real: 0.21-0.23 s, 0.34-0.43 s, <= 0.6 %)")
    for key in ("rise", "settling"):
        low, high = REAL_PX4_ATTITUDE[key]
        assert measured[key] is not None and 0.8 * low <= measured[key] <= 1.2 * high, key
    low, high = REAL_PX4_ATTITUDE["overshoot"]
    assert low - 3.0 <= measured["overshoot"] <= high + 3.0

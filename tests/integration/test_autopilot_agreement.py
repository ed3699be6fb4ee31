"""The SITL's emulated autopilots against the real ones: 10 deg steps, measured the same way.

* PX4 v1.13.3 + jMAVSim (iris, `[output] mode = "attitude"`, so PX4's own attitude controller
  flies and no NI gains are involved): real rise 0.21-0.23 s, 2 % settling 0.34-0.43 s, overshoot
  <= 0.6 %. The SITL with `configs/sitl-jmavsim.toml` (the iris airframe on PX4's quad_w mixer,
  jMAVSim's gyro noise, PX4's v1.13 attitude and rate gains). Measured here: pitch 0.21 s /
  0.34 s / 0.3 %; roll 0.20 s / 0.50 s / 2.9 % (the roll unit of quad_w on the square iris is
  0.99x the pitch's 1.41x, so PX4's roll rate loop is softer there: a marginal agreement, not
  asserted).
* ArduCopter 4.8.0-dev SITL (its default + quad, GUIDED_NOGPS): `attitude` output, real rise
  0.47-0.48 s, settling 0.83-0.86 s, overshoot 0.2-0.8 %; `rates` output with the rates gains of
  docs/service.md (kp 6/6/1.2, gamma 65/65/10, phi 0.77/0.77/5), real rise 0.30-0.31 s, settling
  0.62-0.66 s, overshoot <= 0.1 %. The SITL with `configs/sitl-ardupilot.toml` (ArduPilot SITL's
  quad, ArduCopter 4.8's jerk-limited `attitude_command_model` shaping, its quiet sensors).

Agreement means within 20 % on rise and settling and 3 points on overshoot.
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
CONFIGS = default_config_path().parent
AIRFRAMES = default_airframe_path().parent
STEP = math.radians(10.0)
REAL_PX4_ATTITUDE = {"rise": (0.21, 0.23), "settling": (0.34, 0.43), "overshoot": (0.0, 0.6)}
REAL_ARDUCOPTER = {
    "attitude": {"rise": (0.47, 0.48), "settling": (0.83, 0.86), "overshoot": (0.2, 0.8)},
    "rates": {"rise": (0.30, 0.31), "settling": (0.62, 0.66), "overshoot": (0.0, 0.1)},
}
#: The rates gains of docs/service.md, flown on the real ArduCopter (not certified).
RATES_GAINS = dict(kp=(6.0, 6.0, 1.2), gamma=((65.0, 0, 0), (0, 65.0, 0), (0, 0, 10.0)),
                   phi=(0.77, 0.77, 5.0), allow_uncertified=True)


def step_response(tmp_path, axis: int, sitl_config: str, airframe: str, output_mode: str,
                  autopilot: str | None = None, controller: dict | None = None) -> dict:
    target = [0.0, 0.0, 0.0]
    target[axis] = STEP
    reference = replace(DEFAULT.reference, mode="script",
                        script=(ScriptStep(0.0, (0.0, 0.0, 0.0)), ScriptStep(1.0, tuple(target))))
    sections = dict(airframe=Airframe.from_toml(AIRFRAMES / airframe), reference=reference,
                    output=replace(DEFAULT.output, mode=output_mode))
    if controller is not None:
        sections["controller"] = replace(DEFAULT.controller, **controller)
    config = DEFAULT.with_overrides(**sections)
    with running_sitl(config=str(CONFIGS / sitl_config), autopilot=autopilot,
                      truth_log=tmp_path / "truth.npz") as vehicle:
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


def assert_agrees(measured: dict, real: dict) -> None:
    for key in ("rise", "settling"):
        low, high = real[key]
        assert measured[key] is not None and 0.8 * low <= measured[key] <= 1.2 * high, key
    low, high = real["overshoot"]
    assert low - 3.0 <= measured["overshoot"] <= high + 3.0


def describe(measured: dict) -> str:
    settling = "none" if measured["settling"] is None else f"{measured['settling']:.3f} s"
    return (f"rise {measured['rise']:.3f} s, settling {settling}, "
            f"overshoot {measured['overshoot']:.2f} %")


def test_px4_jmavsim_attitude_mode_pitch_step_agrees_with_the_real_one(tmp_path):
    measured = step_response(tmp_path, 1, "sitl-jmavsim.toml", "iris.toml", "attitude")
    print(f"measured: SITL PX4 + jMAVSim iris, attitude mode, 10 deg pitch step: "
          f"{describe(measured)} (real: 0.21-0.23 s, 0.34-0.43 s, <= 0.6 %)")
    assert_agrees(measured, REAL_PX4_ATTITUDE)


@pytest.mark.parametrize("output_mode", ["attitude", "rates"])
def test_arducopter_roll_steps_agree_with_the_real_one(tmp_path, output_mode):
    """Roll only: on the + quad (equal roll and pitch inertia and factors) pitch is the same
    loop (measured 0.459 s / 0.828 s / 0 % and 0.280 s / 0.712 s / 0.11 %, docs/sitl.md)."""
    axis = 0
    measured = step_response(tmp_path, axis, "sitl-ardupilot.toml", "ardupilot-quad.toml",
                             output_mode, autopilot="ardupilot",
                             controller=RATES_GAINS if output_mode == "rates" else None)
    real = REAL_ARDUCOPTER[output_mode]
    print(f"measured: SITL ArduCopter 4.8 quad, {output_mode} mode, 10 deg "
          f"{('roll', 'pitch')[axis]} step: {describe(measured)} (real: {real})")
    assert_agrees(measured, real)

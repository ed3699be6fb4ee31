"""The service flies the SITL over real loopback UDP: steps tracked, disturbance held.

Tracking is measured on the SITL's ground truth (its truth log), lined up with the service's loop
CSV through ATTITUDE.time_boot_ms: the attitude the vehicle really had, not the noisy estimate.
Actuator mode flies the installed default config (what `ni-mav demo` flies on a fresh install);
rates mode needs gains of its own (the autopilot's rate loop already damps).
"""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

from ni_mav.config import default_config_path, load_config
from ni_mav.control.angles import wrap_pi
from ni_mav.demo import DEMO_END, DEMO_STEPS, analyse_steps, demo_config, run_demo
from ni_mav.records import read_loop_csv
from ni_mav.service.testing import engaged_for, fly
from sitl.testing import running_sitl

pytestmark = pytest.mark.integration

DEFAULT = load_config(default_config_path())
#: Gains for body-rate set-points (the autopilot's gyro rate loop adds damping).
RATES_GAINS = dict(kp=(6.0, 6.0, 1.2), gamma=(65.0, 65.0, 10.0), phi=(0.77, 0.77, 5.0))


def config_with(gains, **sections):
    controller = replace(DEFAULT.controller, kp=gains["kp"], phi=gains["phi"],
                         gamma=tuple(tuple(row) for row in np.diag(gains["gamma"])))
    return DEFAULT.with_overrides(controller=controller, **sections)


def truth_columns(columns: dict, truth) -> dict:
    """The loop CSV with its attitude replaced by the true attitude at each sample's boot time."""
    boot = np.asarray(columns["boot_ms"], dtype=float)
    truth_boot = truth["time_boot_ms"].ravel().astype(float)
    euler = truth["euler"]
    replaced = dict(columns)
    for index, name in enumerate(("roll", "pitch", "yaw")):
        series = np.unwrap(euler[:, index]) if name == "yaw" else euler[:, index]
        value = np.interp(boot, truth_boot, series)
        replaced[name] = list(wrap_pi(value) if name == "yaw" else value)
    return replaced


def assert_every_step_tracked(columns, truth):
    results = analyse_steps(truth_columns(columns, truth))
    assert len(results) == len(DEMO_STEPS)
    report = {r.label: round(math.degrees(r.max_error_after), 2) for r in results}
    assert all(r.tracked for r in results), f"max |error| [deg] from 1 s after each step: {report}"
    yaw_steps = [r for r in results if "across" in r.label]
    assert all(abs(math.degrees(r.amplitude)) == pytest.approx(20.0, abs=0.1) for r in yaw_steps)
    return results


def test_demo_in_actuator_mode_tracks_every_step(tmp_path):
    """`ni-mav demo` with the default config: exit 0, plot and records, and the truth confirms it."""
    lines = []
    code = run_demo(DEFAULT, tmp_path, progress=lines.append)
    text = "\n".join(lines)
    assert code == 0, text
    assert "every step tracked" in text and "roll +20 deg" in text
    for name in ("ni-mav-demo.png", "ni-mav-demo.tlog", "ni-mav-demo.csv", "sitl-truth.npz"):
        assert (tmp_path / name).stat().st_size > 1000, name
    columns = read_loop_csv(tmp_path / "ni-mav-demo.csv")
    truth = np.load(tmp_path / "sitl-truth.npz")
    assert_every_step_tracked(columns, truth)
    crossing = wrap_pi(np.array(columns["ref_yaw"], dtype=float))
    finite = crossing[np.isfinite(crossing)]
    assert finite.max() > math.radians(165) and finite.min() < math.radians(-165)  # both sides of 180


def test_rates_mode_tracks_the_same_steps(tmp_path):
    config = demo_config(config_with(RATES_GAINS, output=replace(DEFAULT.output, mode="rates")),
                         tmp_path)
    with running_sitl(truth_log=tmp_path / "truth.npz") as vehicle:
        flight = fly(config, vehicle.companion_url, timeout=60,
                     until=lambda s: engaged_for(s) > DEMO_END)
    assert flight.reason == "condition met", flight.service.machine.history
    assert flight.report.loop["failsafes"] == 0
    csv_path = next(p for p in flight.report.records if p.suffix == ".csv")
    assert_every_step_tracked(read_loop_csv(csv_path), np.load(vehicle.truth_log_path))
    tlog = next(p for p in flight.report.records if p.suffix == ".tlog").read_bytes()
    assert b"\x52\x00\x00" in tlog  # SET_ATTITUDE_TARGET (id 82) packets were sent


def test_hover_under_a_torque_step_holds_with_the_ni_dc_offset(tmp_path):
    """A constant roll torque d leaves the NI loop's steady error d / (kp - 1/phi): no integrator."""
    disturbance = 0.1  # N m about roll, from 9 s for 4 s of SITL time
    config = DEFAULT
    with running_sitl(faults=[f"torque_step@9+4={disturbance},0,0"],
                      truth_log=tmp_path / "truth.npz") as vehicle:
        flight = fly(config, vehicle.companion_url, log_dir=tmp_path, timeout=40,
                     until=lambda s: engaged_for(s) > 1.0 and s.vehicle.attitude.boot_ms > 15000)
    assert flight.report.loop["failsafes"] == 0, flight.service.machine.history
    columns = truth_columns(read_loop_csv(next(tmp_path.glob("ni-mav-*.csv"))),
                            np.load(vehicle.truth_log_path))
    boot = np.asarray(columns["boot_ms"], dtype=float) / 1000.0
    roll = np.asarray(columns["roll"], dtype=float)
    active = np.array(columns["state"]) == "ACTIVE"
    assert active[(boot > 8.0) & (boot < 15.0)].all(), "not flying through the disturbance"
    k_dc = config.controller.kp[0] - 1.0 / config.controller.phi[0]
    held = roll[(boot > 11.5) & (boot < 13.0)]
    # The torque pushes roll positive; the NI law holds it at the DC offset.
    assert np.mean(held) == pytest.approx(disturbance / k_dc, rel=0.3)
    assert np.max(np.abs(roll[(boot > 9.0) & (boot < 13.0)])) < 1.5 * disturbance / k_dc
    after = roll[(boot > 14.5) & (boot < 15.0)]
    assert np.max(np.abs(after)) < math.radians(1.0), "did not return to level"



def test_the_integral_term_removes_the_standing_error_of_a_torque_step(tmp_path):
    """``[controller] ki`` = 0.1 kp: the same kind of roll torque step, and the roll error goes to
    zero instead of d / (kp - 1/phi). The integral starts from 0 at engagement (bumpless) and is
    in the CSV (``i_x``), where it ends up balancing the disturbance."""
    disturbance = 0.1  # N m about roll, from 4 s for 5 s of SITL time
    kp = DEFAULT.controller.kp
    config = DEFAULT.with_overrides(controller=replace(DEFAULT.controller,
                                                       ki=tuple(0.1 * k for k in kp)))
    with running_sitl(faults=[f"torque_step@4+5={disturbance},0,0"],
                      truth_log=tmp_path / "truth.npz") as vehicle:
        flight = fly(config, vehicle.companion_url, log_dir=tmp_path, timeout=40,
                     until=lambda s: engaged_for(s) > 1.0 and s.vehicle.attitude.boot_ms > 9000)
    assert flight.report.loop["failsafes"] == 0, flight.service.machine.history
    columns = read_loop_csv(next(tmp_path.glob("ni-mav-*.csv")))
    boot = np.asarray(columns["boot_ms"], dtype=float) / 1000.0
    roll = np.asarray(columns["roll"], dtype=float)
    active = np.array(columns["state"]) == "ACTIVE"
    assert active[(boot > 3.5) & (boot < 9.0)].all(), "not flying through the disturbance"
    first = np.flatnonzero(active)[0]
    assert columns["i_x"][first] == 0.0                      # bumpless: starts from 0 N m
    k_dc = kp[0] - 1.0 / DEFAULT.controller.phi[0]
    held = roll[(boot > 7.5) & (boot < 9.0)]
    # Without the integral the roll would sit at d / k_dc (3.7 deg); with it, within 0.3 deg.
    assert abs(math.degrees(np.mean(held))) < 0.3 < math.degrees(disturbance / k_dc)
    integral = np.asarray(columns["i_x"], dtype=float)[(boot > 7.5) & (boot < 9.0)]
    assert np.mean(integral) == pytest.approx(-disturbance, rel=0.25)
    print(f"measured: ki = 0.1 kp, 0.1 N m roll step: mean roll {math.degrees(np.mean(held)):+.3f} deg "
          f"(without: {math.degrees(disturbance / k_dc):.2f} deg), integral {np.mean(integral):+.3f} N m")
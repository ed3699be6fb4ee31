"""The harness's autopilot rate loops (``rates`` mode) from a :class:`RateLoop`.

They must be the loop the certificate models: a small step flown on the harness (no noise, no
clip) follows the linearised rates loop of :mod:`ni_mav.analysis.rate_loop`; and through
ArduCopter's default yaw loop the harness shows the limit cycle the SITL showed (yaw kp 1.2) and
none with the ArduPilot config's gains.
"""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

from ni_mav.analysis.rate_loop import default_rate_loop, flown_effectiveness, rates_sampled_loop
from ni_mav.analysis.response import simulate_step
from ni_mav.config import load_config, rates_config_path
from ni_mav.control.ni import NIAttitudeController
from sitl.harness.autopilot_rate_loop import AutopilotRateLoop, harness_rate_hz
from sitl.harness.harness import RateSetpointAdapter, run_closed_loop
from sitl.harness.scenarios import Step, get_scenario
from sitl.vehicle.sensors import SensorConfig

PHYSICS_HZ = 1000.0
DURATION = 6.0


def _adapter(config, flavour):
    ni = NIAttitudeController.from_config(config.controller, config.loop.rate_hz)
    return RateSetpointAdapter.through(ni, config.airframe, default_rate_loop(flavour),
                                       config.output.max_rate, PHYSICS_HZ)


def test_the_loop_runs_at_a_whole_number_of_physics_steps():
    assert harness_rate_hz(250.0, 1000.0) == 250.0
    assert harness_rate_hz(400.0, 1000.0) == 500.0         # as the linear model rounds it


@pytest.mark.parametrize("flavour, tolerance", [("px4", 0.01), ("ardupilot", 0.06)])
def test_a_small_step_follows_the_certified_linear_model(flavour, tolerance):
    config = load_config(rates_config_path(flavour), certify=False)
    loop = default_rate_loop(flavour)
    amplitude, axis, duration = math.radians(2.0), 0, 1.5
    scenario = get_scenario("roll-step").with_(
        duration=duration, reference=Step(0.0, (amplitude, 0.0, 0.0)))
    trace = run_closed_loop(_adapter(config, flavour), "builtin", config.airframe, scenario,
                            sensors=SensorConfig.ideal(), rate_hz=config.loop.rate_hz,
                            physics_rate_hz=PHYSICS_HZ, compute_delay_samples=1)
    c = config.controller
    model = rates_sampled_loop([c.kp[axis]], [c.gamma_matrix[axis, axis]], [c.phi[axis]],
                               config.loop.rate_hz, [config.airframe.inertia[axis]],
                               config.airframe.motor_time_constant, loop.axis([axis]),
                               flown_effectiveness(config.airframe, loop)[[axis]])
    t, theta, _ = simulate_step(model, 0, amplitude, duration)
    flown = np.interp(t, trace.t, trace.attitude_true[:, axis])
    # The harness is nonlinear (rigid body, mixer); at 2 deg PX4's loop is the linear model to
    # 0.5 % of the step with the shipped gains. ArduPilot's input shaping limits the target's acceleration
    # (ATC_ACCEL_*_MAX), which the linear model leaves out: 4 % at 0.1 s, gone by 0.5 s.
    assert np.max(np.abs(flown - theta)) < tolerance * amplitude


def _yaw_swing_deg(config) -> float:
    scenario = get_scenario("yaw-step").with_(duration=DURATION)
    trace = run_closed_loop(_adapter(config, "ardupilot"), "builtin", config.airframe, scenario,
                            sensors=SensorConfig(), rate_hz=config.loop.rate_hz,
                            physics_rate_hz=PHYSICS_HZ)
    late = trace.t >= DURATION - 1.5
    yaw = np.degrees(trace.attitude_true[late, 2])
    return float(np.ptp(yaw - np.polyval(np.polyfit(trace.t[late], yaw, 1), trace.t[late])))


def test_arducopters_yaw_loop_limit_cycles_with_uncertified_gains_as_in_the_sitl():
    certified = load_config(rates_config_path("ardupilot"), certify=False)
    c = certified.controller                     # yaw kp 1.2, Gamma 10, phi 5: 1.008 there
    uncertified = certified.with_overrides(controller=replace(
        c, kp=(*c.kp[:2], 1.2), phi=(*c.phi[:2], 5.0),
        gamma=tuple(tuple((10.0 if i == 2 else c.gamma_matrix[i, i]) if i == j else 0.0
                          for j in range(3)) for i in range(3))))
    # Peak to peak over the last 1.5 s of 6 s, the slow approach's trend removed.
    assert _yaw_swing_deg(uncertified) > 20.0        # the SITL: 44 deg peak to peak
    assert _yaw_swing_deg(certified) < 1.0           # the SITL: 0.14-0.23 deg


def test_the_output_is_the_harness_airframes_normalised_torque():
    config = load_config(rates_config_path("ardupilot"), certify=False)
    loop = AutopilotRateLoop(default_rate_loop("ardupilot"), config.airframe, PHYSICS_HZ)
    level = np.array([1.0, 0.0, 0.0, 0.0])
    for _ in range(3):
        normalised = loop.update([0.5, 0.0, 0.0], np.zeros(3), level)
    asked = loop.status()["torque"]                               # [N m], ArduPilot's mixer
    assert config.airframe.control_effectiveness @ normalised == pytest.approx(asked, rel=1e-12)
    assert asked[0] > 0.0

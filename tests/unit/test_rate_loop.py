"""The linear rate-loop models agree with the emulated autopilots' own controllers (the code the
SITL flies), and the rates-mode sampled loop behaves as a closed loop should."""

from __future__ import annotations

import numpy as np

from ni_mav.analysis.rate_loop import (RateLoop, _AutopilotModel, default_rate_loop,
                                       rates_sampled_loop, substeps)
from ni_mav.control.angles import euler_to_quaternion
from ni_mav.control.ardupilot_cascade import ArduPilotCascade
from ni_mav.control.px4_cascade import Px4Cascade

RATE_HZ = 250.0
EFFECTIVENESS = np.array([1.9, 1.9, 0.45])
#: Small signals: the emulations are linear there (PX4's integrator attenuation, ArduPilot's
#: quaternion algebra and square-root controller are exact to second order).
SMALL = 1e-5


def _inputs(steps: int, seed: int = 1):
    """Random small set-points, attitudes and rates, from rest (the emulations start their
    derivative and attitude target on their first call; the linear model starts at zero)."""
    rng = np.random.default_rng(seed)
    rest = [(np.zeros(3), np.zeros(3), np.zeros(3))]
    return rest + [(SMALL * rng.standard_normal(3), SMALL * rng.standard_normal(3),
                    SMALL * rng.standard_normal(3)) for _ in range(steps)]


def _model_outputs(loop: RateLoop, inputs):
    model = _AutopilotModel(loop, 1.0 / loop.rate_hz)
    state, outputs = np.zeros(model.size), []
    for rate_sp, theta, omega in inputs:
        state, u = model.step(state, rate_sp, theta, omega)
        outputs.append(u)
    return np.array(outputs)


def test_the_px4_model_is_the_emulated_px4_rate_controller():
    loop = default_rate_loop("px4")
    cascade = Px4Cascade(RATE_HZ, np.ones(3))
    inputs = _inputs(400)
    emulated = np.array([cascade.update_rates(rate_sp, omega) for rate_sp, _, omega in inputs])
    model = _model_outputs(loop, inputs)
    assert np.max(np.abs(model - emulated)) < 1e-10 * np.max(np.abs(emulated))   # 5e-13 measured


def test_the_px4_gain_k_scales_p_i_and_d_and_the_feed_forward_adds():
    base = default_rate_loop("px4")
    doubled = RateLoop("px4", RATE_HZ, tuple(2 * np.array(base.p)), tuple(2 * np.array(base.i)),
                       tuple(2 * np.array(base.d)), dgyro_cutoff_hz=base.dgyro_cutoff_hz)
    with_k = RateLoop("px4", RATE_HZ, base.p, base.i, base.d, k=(2.0, 2.0, 2.0),
                      dgyro_cutoff_hz=base.dgyro_cutoff_hz)
    inputs = _inputs(100)
    assert np.allclose(_model_outputs(doubled, inputs), _model_outputs(with_k, inputs), atol=1e-18)
    fed = RateLoop("px4", RATE_HZ, base.p, base.i, base.d, ff=(0.1, 0.1, 0.1),
                   dgyro_cutoff_hz=base.dgyro_cutoff_hz)
    added = _model_outputs(fed, inputs) - _model_outputs(base, inputs)
    assert np.allclose(added, 0.1 * np.array([rate_sp for rate_sp, _, _ in inputs]), atol=1e-18)


def test_the_ardupilot_model_is_the_emulated_input_rate_bf_path():
    """``input_rate_bf_roll_pitch_yaw`` + angle P + AC_PID with its filters, as the SITL's
    ArduCopter 4.5 flies body rates (sitl/ardupilot/autopilot.py ``_fly_rates``)."""
    loop = default_rate_loop("ardupilot")
    cascade = ArduPilotCascade(RATE_HZ, np.ones(3))
    inputs = _inputs(400, seed=2)
    emulated = []
    for rate_sp, theta, omega in inputs:
        q = euler_to_quaternion(theta)
        rates = cascade.shaped_rate_target_from_rates(q, rate_sp, omega)
        emulated.append(cascade.update_rates(rates, omega))
    emulated = np.array(emulated)
    model = _model_outputs(loop, inputs)
    # 3.6e-6 measured: the quaternion algebra is exact to second order in the 1e-5 rad signals
    assert np.max(np.abs(model - emulated)) < 2e-5 * np.max(np.abs(emulated))


def test_substeps_are_the_nearest_whole_number_of_autopilot_ticks():
    assert substeps(250.0, 250.0) == 1 and substeps(250.0, 1000.0) == 4
    assert substeps(250.0, 400.0) == 2 and substeps(500.0, 250.0) == 1


def _shipped_rates_gains():
    return dict(kp=[6.0], gamma=[65.0], phi=[0.77], rate_hz=RATE_HZ, inertia=[0.0082],
                motor_time_constant=0.025)


def test_the_shipped_rates_gains_close_a_stable_loop_on_both_autopilots():
    for flavour in ("px4", "ardupilot"):
        loop = rates_sampled_loop(**_shipped_rates_gains(), rate_loop=default_rate_loop(flavour).axis([0]),
                                  effectiveness=[1.9])
        assert loop.spectral_radius() < 1.0, flavour


def test_a_far_stiffer_law_is_unstable_through_the_rate_loop():
    gains = {**_shipped_rates_gains(), "kp": [96.6], "gamma": [65.0], "phi": [0.77]}
    loop = rates_sampled_loop(**gains, rate_loop=default_rate_loop("ardupilot").axis([0]),
                              effectiveness=[1.9])
    assert loop.spectral_radius() > 1.0


def test_the_loop_matrices_reproduce_the_methods():
    loop = rates_sampled_loop(**_shipped_rates_gains(), rate_loop=default_rate_loop("px4").axis([0]),
                              effectiveness=[1.9], extra_latency_s=0.006)
    mats = loop.matrices()
    rng = np.random.default_rng(3)
    x, r, tau = rng.standard_normal(loop.states), rng.standard_normal(1), rng.standard_normal(1)
    assert np.allclose(loop.advance(x, r, tau), mats["P"] @ x + mats["R"] @ r + mats["E"] @ tau,
                       atol=1e-9)
    assert np.allclose(loop.torque(x, r), mats["F"] @ x + mats["G"] @ r, atol=1e-12)

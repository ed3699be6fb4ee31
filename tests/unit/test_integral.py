"""ni_mav.control.integral and the integral term in the NI law: the integrator, its anti-windup,
its limit, the exact resampling, and the standing error it removes (simulated time)."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

from ni_mav.analysis.certificate import certify
from ni_mav.config import default_config_path, load_config
from ni_mav.control.integral import AttitudeIntegral
from ni_mav.control.ni import NIAttitudeController
from ni_mav.control.prefilter import build_attitude_controller
from ni_mav.errors import ConfigError

CONFIG = load_config(default_config_path(), certify=False)
C = CONFIG.controller
T = 1.0 / 250.0


def test_the_integrator_integrates_the_error_and_axes_without_ki_stay_empty():
    integral = AttitudeIntegral((2.0, 0.0, 1.0), (10.0, 10.0, 10.0), T)
    for _ in range(10):
        integral.torque()
        integral.advance((0.1, 0.1, -0.2), (0.0, 0.0, 0.0), (False, False, False))
    assert integral.z == pytest.approx([10 * T * 0.1, 0.0, 10 * T * -0.2])
    assert integral.torque() == pytest.approx((-2.0 * 10 * T * 0.1, 0.0, 1.0 * 10 * T * 0.2))


def test_the_limit_bounds_the_integral_torque():
    integral = AttitudeIntegral((5.0, 5.0, 5.0), (0.2, 0.2, 0.2), T)
    for _ in range(10_000):
        integral.advance((1.0, -1.0, 0.0), (0.0, 0.0, 0.0), (False, False, False))
    assert integral.torque() == pytest.approx((-0.2, 0.2, 0.0))


def test_no_integration_deeper_into_the_clip_but_unwinding_is_allowed():
    integral = AttitudeIntegral((5.0, 5.0, 5.0), (1.0, 1.0, 1.0), T)
    # Torque clipped at +limit on roll; e < 0 would push it further up (-Ki * T * e > 0): held.
    integral.advance((-0.1, 0.0, 0.0), (0.5, 0.0, 0.0), (True, False, False))
    assert integral.z[0] == 0.0
    # e > 0 brings it back down: integrated even while clipped.
    integral.advance((0.1, 0.0, 0.0), (0.5, 0.0, 0.0), (True, False, False))
    assert integral.z[0] == pytest.approx(T * 0.1)


def test_redo_steps_over_the_true_spacing():
    integral = AttitudeIntegral((1.0, 1.0, 1.0), (9.0, 9.0, 9.0), T)
    integral.advance((0.2, 0.0, 0.0), (0.0, 0.0, 0.0), (False, False, False))
    integral.redo(2.5 * T)
    assert integral.z[0] == pytest.approx(2.5 * T * 0.2)
    integral.reset()
    assert integral.z == [0.0, 0.0, 0.0] and integral.torque() == (0.0, 0.0, 0.0)


def test_bad_gains_are_refused():
    with pytest.raises(ValueError, match="ki must be"):
        AttitudeIntegral((-1.0, 0.0, 0.0), (1.0, 1.0, 1.0), T)
    with pytest.raises(ValueError, match="integral limit"):
        AttitudeIntegral((1.0, 0.0, 0.0), (0.0, 1.0, 1.0), T)


def _laws(ki, gamma=None):
    return NIAttitudeController(C.kp, C.gamma if gamma is None else gamma, C.phi, 250.0,
                                torque_limit=C.torque_limit, ki=ki)


def test_float_and_matrix_paths_agree_with_the_integral_through_clips_and_jitter():
    ki = tuple(0.1 * k for k in C.kp)
    scalar = _laws(ki)
    gamma = np.array(C.gamma)
    gamma[0, 1] = gamma[1, 0] = 0.0
    matrix = NIAttitudeController(C.kp, gamma.tolist(), C.phi, 250.0, torque_limit=C.torque_limit,
                                  ki=ki, discretisation="zoh")
    matrix.scalar_path = False
    rng = np.random.default_rng(3)
    for k in range(400):
        attitude = rng.uniform(-0.6, 0.6, 3)
        reference = rng.uniform(-0.6, 0.6, 3) if k % 50 < 25 else attitude   # clips, then holds
        dt = None if k % 7 else float(rng.uniform(0.5, 2.0) * T)
        a, b = scalar.update(attitude, reference, dt=dt), matrix.update(attitude, reference, dt=dt)
        np.testing.assert_allclose(a, b, rtol=0, atol=1e-12)
        np.testing.assert_allclose(scalar.integral_torque, matrix.integral_torque, rtol=0, atol=1e-12)


def _hold_under_a_disturbance(ki, seconds: float = 6.0, disturbance: float = 0.2) -> np.ndarray:
    """Roll of a rigid body (the airframe's Ixx) under a constant torque, the law at 250 Hz with
    one sample of delay, physics at 1 kHz (semi-implicit Euler; simulated time only)."""
    law = build_attitude_controller(replace(C, ki=ki), 250.0, prefilter=False)
    inertia = CONFIG.airframe.inertia[0]
    roll = rate = 0.0
    applied = next_torque = 0.0
    out = []
    for step in range(int(seconds * 1000)):
        if step % 4 == 0:
            applied = next_torque
            next_torque = float(law.update((roll, 0.0, 0.0), (0.0, 0.0, 0.0))[0])
        rate += 1e-3 * (applied + disturbance) / inertia
        roll += 1e-3 * rate
        out.append(roll)
    return np.array(out)


def test_the_integral_removes_the_standing_error_of_a_constant_torque():
    k_dc = C.kp[0] - 1.0 / C.phi[0]
    without = _hold_under_a_disturbance((0.0, 0.0, 0.0))
    with_integral = _hold_under_a_disturbance(tuple(0.1 * k for k in C.kp))
    assert np.mean(without[-500:]) == pytest.approx(0.2 / k_dc, rel=0.02)      # d / (kp - 1/phi)
    assert abs(math.degrees(np.mean(with_integral[-500:]))) < 0.05
    assert abs(math.degrees(with_integral[2000])) < 0.3        # within 2 s, as issue 12 asks


def test_engagement_resets_the_integral_through_the_prefilter_wrapper():
    law = build_attitude_controller(replace(C, ki=(3.0, 3.0, 1.0)), 250.0, prefilter=True)
    for _ in range(100):
        law.update((0.1, 0.0, 0.0), (0.0, 0.0, 0.0))
    assert law.integral_torque[0] < 0.0
    law.reset_integral()
    assert law.integral_torque == (0.0, 0.0, 0.0) and law.integral.z == [0.0, 0.0, 0.0]


def test_the_config_reads_ki_and_names_a_bad_value(tmp_path):
    text = default_config_path().read_text()
    good = tmp_path / "good.toml"
    good.write_text(text.replace("ki = [0.0, 0.0, 0.0]", "ki = 2.5\nintegral_limit_nm = [0.3, 0.3, 0.1]")
                    .replace('file = "airframes/', f'file = "{default_config_path().parent}/airframes/'))
    config = load_config(good, certify=False)
    assert config.controller.ki == (2.5, 2.5, 2.5)
    assert config.controller.integral_limit == (0.3, 0.3, 0.1)
    bad = tmp_path / "bad.toml"
    bad.write_text(good.read_text().replace("ki = 2.5", "ki = [1.0, -1.0, 0.0]"))
    with pytest.raises(ConfigError, match=r"bad\.toml: controller\.ki = \[1\.0, -1\.0, 0\.0\]: "
                                          r"expected one or 3 finite numbers >= 0"):
        load_config(bad, certify=False)


def test_the_certificate_puts_the_integrator_in_the_sampled_loop():
    plain = certify(CONFIG)
    gentle = certify(CONFIG.with_overrides(controller=replace(C, ki=tuple(0.1 * k for k in C.kp))))
    harsh = certify(CONFIG.with_overrides(controller=replace(C, ki=tuple(0.5 * k for k in C.kp))))
    radius = lambda report: max(loop.sampled_radius for loop in report.loops)   # noqa: E731
    assert plain.certified and gentle.certified and not harsh.certified
    assert radius(plain) < radius(gentle) < 1.0 <= radius(harsh)
    assert gentle.ki == pytest.approx([0.1 * k for k in C.kp])
    assert any("unstable" in failure for failure in harsh.failures)

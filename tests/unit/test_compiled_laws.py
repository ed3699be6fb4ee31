"""sitl.harness.compiled.laws: the compiled NI law and PX4 cascade equal the scalar classes."""

from __future__ import annotations

import math

import numpy as np
import pytest

pytest.importorskip("numba", reason="the compiled kernels need numba (the [cluster] extra)")

from ni_mav.bench.control import build_controller, load_configs  # noqa: E402
from ni_mav.control.angles import wrap_pi_scalar  # noqa: E402
from sitl.harness.compiled import laws  # noqa: E402
from sitl.harness.compiled.engine import controller_rows  # noqa: E402


@pytest.fixture(scope="module")
def config(repo_root):
    return load_configs(repo_root / "configs" / "ni-f450.toml",
                        repo_root / "configs" / "sitl-f450.toml")[0]


@pytest.mark.parametrize("name", ["ni", "ni-raw", "px4", "px4-tuned"])
def test_two_thousand_random_samples_agree_to_1e_12(config, name):
    controller = build_controller(name, config, config.loop.rate_hz, 1000.0)
    controller.reset()
    kind, cp = controller_rows(controller, 1)
    state = np.zeros(laws.NI_STATE if kind == 0 else laws.PX_STATE)
    torque, scratch = np.empty(3), np.empty(laws.PX_SCRATCH)
    rng = np.random.default_rng(1)
    for _ in range(2000):
        attitude, reference = rng.normal(0.0, 0.4, 3), rng.normal(0.0, 0.4, 3)
        reference[2] = rng.uniform(-math.pi, math.pi)
        gyro = rng.normal(0.0, 1.0, 3)
        if kind == 0:
            expected = controller.update(attitude, reference)
            laws.ni_update(attitude, reference, cp[0], state, torque)
        else:
            expected = controller.update(attitude, reference, gyro=gyro)
            laws.px4_update(attitude, reference, gyro, cp[0], state, torque, scratch)
        np.testing.assert_allclose(torque, expected, rtol=0, atol=1e-12)


@pytest.mark.parametrize("angle", [0.0, 1.0, -1.0, math.pi, -math.pi, 3 * math.pi, -3 * math.pi,
                                   7.5, -7.5, 1e6, 2 * math.pi + 1e-12])
def test_wrap_equals_the_service_wrap(angle):
    assert laws.wrap_pi(angle) == pytest.approx(wrap_pi_scalar(angle), abs=1e-12)


@pytest.mark.parametrize("name", ["ni", "ni-raw"])
def test_the_integral_law_agrees_to_1e_12_through_its_clip(repo_root, name):
    """ni-f450-integral.toml (ki > 0), with references large enough to clip the torque, so that
    the anti-windup's hold is exercised."""
    config = load_configs(repo_root / "configs" / "ni-f450-integral.toml",
                          repo_root / "configs" / "sitl-f450.toml")[0]
    controller = build_controller(name, config, config.loop.rate_hz, 1000.0)
    controller.reset()
    _, cp = controller_rows(controller, 1)
    assert cp[0, laws.NI_KI] > 0.0
    state, torque = np.zeros(laws.NI_STATE), np.empty(3)
    limit = cp[0, laws.NI_LIMIT:laws.NI_LIMIT + 3]
    rng = np.random.default_rng(2)
    clipped = 0
    for k in range(3000):
        attitude = rng.normal(0.0, 0.05, 3)
        reference = np.array([0.6 if (k // 300) % 2 else -0.6, 0.1, 0.0])
        expected = controller.update(attitude, reference)
        laws.ni_update(attitude, reference, cp[0], state, torque)
        np.testing.assert_allclose(torque, expected, rtol=0, atol=1e-12)
        clipped += bool(np.any(np.abs(torque) >= limit - 1e-12))
    assert clipped > 100                        # the clip and its anti-windup were in play

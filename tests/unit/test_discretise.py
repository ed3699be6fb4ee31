"""ni_mav.control.discretise equals scipy.signal.cont2discrete ("zoh", "bilinear")."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.signal import cont2discrete

from ni_mav.control.discretise import tustin, zoh


def _system(n, m):
    rng = np.random.default_rng(n * 10 + m)
    return (rng.normal(size=(n, n)) * 30.0, rng.normal(size=(n, m)), rng.normal(size=(2, n)),
            rng.normal(size=(2, m)))


@pytest.mark.parametrize("n, m, dt", [(1, 1, 0.004), (3, 1, 0.001), (6, 3, 0.02), (9, 3, 0.0013)])
def test_zoh_equals_cont2discrete(n, m, dt):
    a, b, c, d = _system(n, m)
    a_d, b_d = zoh(a, b, dt)
    expected_a, expected_b, *_ = cont2discrete((a, b, c, d), dt, method="zoh")
    assert np.allclose(a_d, expected_a, rtol=1e-12, atol=1e-12)
    assert np.allclose(b_d, expected_b, rtol=1e-12, atol=1e-12)


@pytest.mark.parametrize("n, m, dt", [(1, 1, 0.004), (3, 3, 0.001), (6, 3, 0.02)])
def test_tustin_equals_cont2discrete_bilinear(n, m, dt):
    a, b, c, d = _system(n, m)
    expected = cont2discrete((a, b, c, d), dt, method="bilinear")[:4]
    for mine, theirs in zip(tustin(a, b, c, d, dt), expected):
        assert np.allclose(mine, theirs, rtol=1e-12, atol=1e-12)


def test_zero_time_is_the_identity():
    a_d, b_d = zoh(np.ones((2, 2)), np.ones((2, 1)), 0.0)
    assert np.array_equal(a_d, np.eye(2)) and not b_d.any()

"""ni_mav.control.batched_ni: N laws at once equal N scalar NI laws."""

from __future__ import annotations

import numpy as np
import pytest

from ni_mav.config import default_config_path, load_config
from ni_mav.control.batched_ni import BatchedNIController
from ni_mav.control.ni import NIAttitudeController


def test_each_row_equals_the_scalar_law_to_1e_12():
    rng = np.random.default_rng(3)
    n, rate = 6, 250.0
    kp = rng.uniform(5.0, 40.0, (n, 3))
    gamma = rng.uniform(50.0, 3000.0, (n, 3))
    phi = rng.uniform(0.05, 0.5, (n, 3))
    limit = np.array([0.7, 0.7, 0.3])
    batch = BatchedNIController(n, kp, gamma, phi, rate, torque_limit=limit)
    scalars = [NIAttitudeController(kp[i], gamma[i], phi[i], rate, torque_limit=limit)
               for i in range(n)]
    for _ in range(500):
        attitude = rng.normal(0.0, 0.6, (n, 3))
        attitude[:, 2] = rng.uniform(-np.pi, np.pi, n)
        reference = rng.normal(0.0, 0.4, (n, 3))
        reference[:, 2] = rng.uniform(-np.pi, np.pi, n)
        torques = batch.update(attitude.copy(), reference)
        for i, law in enumerate(scalars):
            np.testing.assert_allclose(torques[i], law.update(attitude[i], reference[i]),
                                       rtol=0, atol=1e-12)
    assert np.any(np.abs(torques) >= limit - 1e-12)          # the clip was exercised


def test_from_config_copies_the_installed_law():
    config = load_config(default_config_path())
    batch = BatchedNIController.from_config(4, config.controller, config.loop.rate_hz)
    assert batch.kp.shape == (4, 3) and np.all(batch.kp == config.controller.kp)


@pytest.mark.parametrize("changes", [{"n": 0}, {"kp": (-1.0, 1.0, 1.0)}, {"rate_hz": 0.0}])
def test_bad_laws_are_refused(changes):
    arguments = {"n": 2, "kp": (1.0, 1.0, 1.0), "gamma": (10.0, 10.0, 10.0),
                 "phi": (0.2, 0.2, 0.2), "rate_hz": 250.0, **changes}
    with pytest.raises(ValueError):
        BatchedNIController(**arguments)

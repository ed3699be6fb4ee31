"""Properties of the NI law (Hypothesis): bounded input gives a bounded filter state, and the
torque clip always holds, on both the float and the matrix paths and with jittered spacing."""

from __future__ import annotations

import math

import numpy as np
from hypothesis import given
from hypothesis import strategies as st

from ni_mav.config import default_config_path, load_config
from ni_mav.control.ni import NIAttitudeController

CONTROLLER = load_config(default_config_path(), certify=False).controller
RATE_HZ = 250.0

ROLL = st.floats(min_value=-math.pi, max_value=math.pi)
PITCH = st.floats(min_value=-math.radians(80.0), max_value=math.radians(80.0))
ATTITUDE = st.tuples(ROLL, PITCH, ROLL)
SAMPLE = st.tuples(ATTITUDE, ATTITUDE, st.one_of(st.none(), st.floats(min_value=1e-4, max_value=0.1)))


def _controllers():
    """The float path (diagonal Gamma, ZOH) and the matrix path (the same Gamma as a full matrix
    with a negligible off-diagonal term, which forces it)."""
    scalar = NIAttitudeController.from_config(CONTROLLER, RATE_HZ)
    gamma = np.array(CONTROLLER.gamma, dtype=float)
    gamma[0, 1] = gamma[1, 0] = 1e-9 * gamma[0, 0]
    matrix = NIAttitudeController(CONTROLLER.kp, gamma, CONTROLLER.phi, RATE_HZ,
                                  torque_limit=CONTROLLER.torque_limit)
    assert scalar.scalar_path and not matrix.scalar_path
    return scalar, matrix


@given(st.lists(SAMPLE, min_size=1, max_size=60))
def test_bounded_errors_give_a_bounded_filter_and_a_clipped_torque(samples):
    phi = np.asarray(CONTROLLER.phi, dtype=float)
    limit = np.asarray(CONTROLLER.torque_limit, dtype=float)
    for law in _controllers():
        largest_error = np.zeros(3)
        for attitude, reference, dt in samples:
            torque = law.update(attitude, reference, dt=dt)
            error = np.subtract(attitude, reference)
            error[2] = math.remainder(error[2], 2.0 * math.pi)
            largest_error = np.maximum(largest_error, np.abs(error))
            assert np.all(np.isfinite(torque))
            assert np.all(np.abs(torque) <= limit * (1 + 1e-12))
            # The ZOH of the first-order lag v' = Gamma (e - Phi v) moves v towards e / Phi: it
            # never leaves the largest |e| / phi seen (diagonal; on the matrix path the 1e-9
            # coupling leaks that fraction of the other axes).
            bound = largest_error / phi
            assert np.all(np.abs(law.filter_state) <= bound * (1 + 1e-6) + 1e-6 * bound.max())

"""Properties of angle wrapping and the attitude error (Hypothesis)."""

from __future__ import annotations

import math

import numpy as np
from hypothesis import given
from hypothesis import strategies as st

from ni_mav.control.angles import attitude_error, wrap_pi, wrap_pi_scalar

ANGLES = st.floats(min_value=-1e6, max_value=1e6, allow_nan=False)


@given(ANGLES)
def test_wrap_lands_in_the_half_open_interval_and_keeps_the_angle(angle):
    for wrapped in (wrap_pi(angle), wrap_pi_scalar(angle)):
        assert -math.pi < wrapped <= math.pi
        turns = (angle - wrapped) / (2.0 * math.pi)
        assert abs(turns - round(turns)) < 1e-6 * max(1.0, abs(angle))


@given(ANGLES)
def test_scalar_and_array_wraps_agree(angle):
    assert math.isclose(wrap_pi(angle), wrap_pi_scalar(angle), abs_tol=1e-9 * max(1.0, abs(angle)))


@given(st.lists(ANGLES, min_size=3, max_size=3), st.lists(ANGLES, min_size=3, max_size=3))
def test_attitude_error_wraps_yaw_only(attitude, reference):
    error = attitude_error(attitude, reference)
    assert -math.pi < error[2] <= math.pi
    np.testing.assert_array_equal(error[:2], np.subtract(attitude[:2], reference[:2]))


@given(st.floats(min_value=-math.pi, max_value=math.pi), st.floats(min_value=-math.pi, max_value=math.pi))
def test_yaw_error_is_the_shortest_turn(yaw, yaw_ref):
    error = attitude_error((0.0, 0.0, yaw), (0.0, 0.0, yaw_ref))[2]
    assert abs(error) <= abs(yaw - yaw_ref) + 1e-12
    assert math.isclose(math.cos(error), math.cos(yaw - yaw_ref), abs_tol=1e-9)

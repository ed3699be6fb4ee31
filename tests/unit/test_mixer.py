"""The autopilots' mixing tables (ni_mav.mixer) against the tables PX4 and ArduPilot publish."""

from __future__ import annotations

import numpy as np
import pytest

from ni_mav.mixer import (PX4_GEOMETRIES, ardupilot_mixer, ardupilot_table, px4_mixer,
                          px4_normalised_table)

# PX4 v1.13 mixer_multirotor_normalized.generated.h (px_generate_mixers.py --normalize), quad_x.
PX4_QUAD_X = [[-0.707107, 0.707107, 1.0, 1.0], [0.707107, -0.707107, 1.0, 1.0],
              [0.707107, 0.707107, -1.0, 1.0], [-0.707107, -0.707107, -1.0, 1.0]]


def test_quad_x_is_px4s_generated_table():
    np.testing.assert_allclose(px4_mixer("quad_x").table, PX4_QUAD_X, atol=1e-6)


def test_quad_plus_v113_puts_full_units_on_the_side_rotors():
    table = px4_mixer("quad_plus").table
    np.testing.assert_allclose(table[:, 0], [-1.0, 1.0, 0.0, 0.0], atol=1e-6)
    np.testing.assert_allclose(table[:, 1], [0.0, 0.0, 1.0, -1.0], atol=1e-6)


def test_v114_allocator_counts_only_the_rotors_acting_on_the_axis():
    """ControlAllocationPseudoInverse: on a + frame two rotors act on roll, so 0.707 each."""
    positions, spins, cm = PX4_GEOMETRIES["quad_plus"]
    table = px4_normalised_table(positions, np.asarray(spins) * cm, count_active_rotors=True)
    np.testing.assert_allclose(table[:, 0], [-0.707107, 0.707107, 0.0, 0.0], atol=1e-6)
    positions, spins, cm = PX4_GEOMETRIES["quad_x"]
    square = px4_normalised_table(positions, np.asarray(spins) * cm, count_active_rotors=True)
    np.testing.assert_allclose(square, PX4_QUAD_X, atol=1e-6)


def test_quad_w_has_unequal_front_and_rear_yaw():
    table = px4_mixer("quad_w").table
    np.testing.assert_allclose(np.abs(table[:, 1]), 0.707107, atol=1e-6)
    np.testing.assert_allclose(table[:, 2], [0.765306, 1.0, -0.765306, -1.0], atol=1e-6)
    np.testing.assert_allclose(table[:, :3].sum(axis=0), 0.0, atol=1e-12)   # no thrust from torque


def test_ardupilot_factors_are_half_units():
    np.testing.assert_allclose(ardupilot_mixer("quad_x").table[:, :3],
                               0.5 * np.sign(np.array(PX4_QUAD_X)[:, :3]), atol=1e-9)
    np.testing.assert_allclose(ardupilot_table((90, -90, 0, 180), (1, 1, -1, -1))[:, 0],
                               [-0.5, 0.5, 0.0, 0.0], atol=1e-9)


@pytest.mark.parametrize("mixer", [px4_mixer("quad_x"), px4_mixer("quad_w"), px4_mixer("quad_plus"),
                                   ardupilot_mixer("quad_x"), ardupilot_mixer("quad_plus")],
                         ids=lambda mixer: mixer.name)
def test_every_mixer_keeps_motors_in_range(mixer):
    rng = np.random.default_rng(3)
    for controls in rng.uniform([-1, -1, -1, 0], [1, 1, 1, 1], size=(200, 4)):
        commands = mixer.motor_commands(controls)
        assert np.all(commands >= 0.0) and np.all(commands <= 1.0)
    hover = np.array([0.0, 0.0, 0.0, 0.4])
    np.testing.assert_allclose(mixer.motor_commands(hover), 0.4)


def test_ardupilot_has_no_wide_quad():
    with pytest.raises(KeyError):
        ardupilot_mixer("quad_w")

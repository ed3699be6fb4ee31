"""The NI attitude law (ni_mav.control.ni): sampled filter, sign conventions, clipping, state."""

from __future__ import annotations

import inspect
import math

import numpy as np
import pytest
from scipy.linalg import expm

from ni_mav.control import ni
from ni_mav.control.ni import NIAttitudeController, as_gamma_matrix, discretise_filter

KP = np.array([31.0, 31.0, 14.6])
GAMMA = np.array([3392.0, 3392.0, 1150.0])
PHI = np.array([0.03396, 0.03396, 0.0721])
LIMIT = np.array([2.27, 2.27, 0.27])
RATE = 250.0


def controller(**overrides) -> NIAttitudeController:
    args = dict(kp=KP, gamma=GAMMA, phi=PHI, rate_hz=RATE, torque_limit=None)
    args.update(overrides)
    return NIAttitudeController(**args)


def filter_step(filt, e0: np.ndarray, samples: int) -> np.ndarray:
    """v_k of the sampled filter for a constant error e0 from k = 0, starting from rest."""
    x = np.zeros(3)
    out = np.empty((samples, 3))
    for k in range(samples):
        out[k] = filt.c @ x + filt.d @ e0
        x = filt.a @ x + filt.b @ e0
    return out


def analytic_step(gamma: np.ndarray, phi: np.ndarray, e0: np.ndarray, t: np.ndarray) -> np.ndarray:
    """v(t) = Phi^-1 (1 - exp(-Gamma phi t)) e0 for diagonal Gamma (paper eq. SNI_controller)."""
    return (1.0 - np.exp(-np.outer(t, gamma * phi))) * (e0 / phi)


# ------------------------------------------------------------------------------ sampled filter
@pytest.mark.parametrize("gamma, phi, rate", [
    (GAMMA, PHI, 250.0),
    ([100.0, 2000.0, 50.0], [0.5, 0.01, 0.2], 250.0),
    ([5766.0, 5766.0, 600.0], [0.0256, 0.0256, 0.14], 1000.0),
    ([10.0, 10.0, 10.0], 0.25, 50.0),
])
def test_zoh_filter_is_exact_at_the_sample_instants(gamma, phi, rate):
    gamma, phi = np.asarray(gamma, float), np.broadcast_to(np.asarray(phi, float), (3,))
    e0 = np.array([0.3, -0.2, 0.1])
    samples = 200
    sampled = filter_step(discretise_filter(gamma, phi, 1 / rate, "zoh"), e0, samples)
    exact = analytic_step(gamma, phi, e0, np.arange(samples) / rate)
    np.testing.assert_allclose(sampled, exact, rtol=1e-9, atol=1e-12 * np.max(np.abs(e0 / phi)))


@pytest.mark.parametrize("gamma, phi, rate", [
    (GAMMA, PHI, 250.0),
    ([100.0, 2000.0, 50.0], [0.5, 0.01, 0.2], 250.0),
    ([5766.0, 5766.0, 600.0], [0.0256, 0.0256, 0.14], 1000.0),
])
def test_tustin_filter_tracks_the_continuous_response_within_half_a_sample(gamma, phi, rate):
    """Tustin sees the step as a ramp over one period, i.e. half a sample early.

    The response moves at most ``a |v_inf|`` per second (``a = Gamma phi``), so half a period of
    shift bounds the error by ``a T / 2 |v_inf|``; the pole warping adds far less at ``a T < 1``.
    """
    gamma, phi = np.asarray(gamma, float), np.asarray(phi, float)
    e0 = np.array([0.3, -0.2, 0.1])
    period, samples = 1 / rate, 400
    filt = discretise_filter(gamma, phi, period, "tustin")
    sampled = filter_step(filt, e0, samples)
    exact = analytic_step(gamma, phi, e0, np.arange(samples) * period)
    bound = 0.5 * gamma * phi * period * np.abs(e0 / phi) * 1.05
    assert np.all(np.max(np.abs(sampled - exact), axis=0) <= bound)
    dc_gain = filt.c @ np.linalg.solve(np.eye(3) - filt.a, filt.b) + filt.d
    np.testing.assert_allclose(dc_gain, np.diag(1 / phi), rtol=1e-9)     # Phi^-1 kept exactly


def test_tustin_error_shrinks_with_the_sample_period():
    e0 = np.array([0.3, -0.2, 0.1])
    errors = []
    for rate in (250.0, 1000.0):
        samples = int(rate)
        sampled = filter_step(discretise_filter(GAMMA, PHI, 1 / rate, "tustin"), e0, samples)
        exact = analytic_step(GAMMA, PHI, e0, np.arange(samples) / rate)
        errors.append(np.max(np.abs(sampled - exact)))
    assert errors[1] < errors[0] / 3.0


def test_zoh_filter_pole_is_exp_minus_gamma_phi_t():
    filt = discretise_filter(GAMMA, PHI, 1 / RATE)
    np.testing.assert_allclose(np.diag(filt.a), np.exp(-GAMMA * PHI / RATE), rtol=1e-12)


def test_full_gamma_filter_has_dc_gain_phi_inverse():
    gamma = np.array([[3000.0, 400.0, 0.0], [400.0, 3000.0, 100.0], [0.0, 100.0, 900.0]])
    filt = discretise_filter(gamma, PHI, 1 / RATE)
    dc = filt.c @ np.linalg.solve(np.eye(3) - filt.a, filt.b) + filt.d
    np.testing.assert_allclose(dc, np.diag(1 / PHI), rtol=1e-9, atol=1e-9)


# ---------------------------------------------------------------------------- sign conventions
@pytest.mark.parametrize("axis", [0, 1, 2])
def test_positive_error_gives_negative_torque_on_that_axis(axis):
    attitude = np.zeros(3)
    attitude[axis] = math.radians(5.0)
    torque = controller().update(attitude, np.zeros(3))
    assert torque[axis] < 0.0
    assert torque[axis] == pytest.approx(-KP[axis] * attitude[axis], rel=1e-9)
    others = [i for i in range(3) if i != axis]
    np.testing.assert_allclose(torque[others], 0.0, atol=1e-12)


def test_outer_filter_feeds_back_positively():
    """v builds up towards +e/phi: the torque shrinks from -kp e towards -(kp - 1/phi) e."""
    law = controller()
    error = np.array([0.05, 0.0, 0.0])
    first = law.update(error, np.zeros(3))[0]
    for _ in range(2000):
        last = law.update(error, np.zeros(3))[0]
    assert first == pytest.approx(-KP[0] * 0.05)
    assert last == pytest.approx(-(KP[0] - 1 / PHI[0]) * 0.05, rel=1e-6)
    assert law.filter_state[0] == pytest.approx(0.05 / PHI[0], rel=1e-6)


@pytest.mark.parametrize("attitude_yaw, reference_yaw, expected", [
    (179.0, -179.0, -2.0), (-179.0, 179.0, 2.0), (10.0, -10.0, 20.0), (180.0, -180.0, 0.0),
    (90.0, -135.0, -135.0), (-170.0, 170.0, 20.0),
])
def test_yaw_error_is_wrapped(attitude_yaw, reference_yaw, expected):
    """``e = wrap(eta - eta_ref)``: at 179 deg with the reference at -179 deg (= 181 deg) the
    vehicle is 2 deg short, e = -2 deg (not +358 deg), and the torque turns it the short way
    (positive yaw torque, +2 deg to go)."""
    law = controller()
    torque = law.update([0.0, 0.0, math.radians(attitude_yaw)], [0.0, 0.0, math.radians(reference_yaw)])
    assert math.degrees(law.status()["error"][2]) == pytest.approx(expected, abs=1e-9)
    assert torque[2] == pytest.approx(-KP[2] * math.radians(expected), abs=1e-9)


def test_body_torque_is_w_inverse_transpose_of_the_euler_torque():
    attitude = np.radians([20.0, -30.0, 45.0])
    reference = np.radians([25.0, -25.0, 40.0])
    torque = controller().update(attitude, reference)
    error = attitude - reference
    roll, pitch = attitude[0], attitude[1]
    w = np.array([[1, 0, -math.sin(pitch)],
                  [0, math.cos(roll), math.sin(roll) * math.cos(pitch)],
                  [0, -math.sin(roll), math.cos(roll) * math.cos(pitch)]])
    np.testing.assert_allclose(w.T @ torque, -KP * error, rtol=1e-12)


# ----------------------------------------------------------------------------------- clipping
@pytest.mark.parametrize("sign", [1.0, -1.0])
def test_torque_clipping_is_symmetric(sign):
    law = controller(torque_limit=LIMIT)
    torque = law.update(sign * np.radians([30.0, 30.0, 30.0]), np.zeros(3))
    np.testing.assert_allclose(torque, -sign * LIMIT, rtol=1e-12)
    assert law.status()["saturated"].all()


def test_clipping_leaves_small_torques_alone_and_flags_only_clipped_axes():
    law = controller(torque_limit=LIMIT)
    torque = law.update(np.radians([1.0, 0.0, 10.0]), np.zeros(3))
    assert torque[0] == pytest.approx(-KP[0] * math.radians(1.0))
    assert torque[2] == pytest.approx(-LIMIT[2])
    np.testing.assert_array_equal(law.status()["saturated"], [False, False, True])


def test_clipping_does_not_wind_up_the_filter():
    """The filter state is the same with and without the clip: nothing integrates the excess."""
    clipped, free = controller(torque_limit=LIMIT), controller()
    error = np.radians([30.0, -20.0, 40.0])
    for _ in range(500):
        clipped.update(error, np.zeros(3))
        free.update(error, np.zeros(3))
    np.testing.assert_allclose(clipped.filter_state, free.filter_state, rtol=1e-12)
    assert np.all(np.abs(clipped.filter_state) <= np.abs(error / PHI) * (1 + 1e-9))


# ------------------------------------------------------------------------------ state, status
def test_reset_gives_zero_torque_when_the_reference_is_the_attitude():
    law = controller()
    for _ in range(100):
        law.update(np.radians([10.0, -5.0, 3.0]), np.zeros(3))
    assert np.any(law.filter_state != 0)
    law.reset()
    attitude = np.radians([7.0, 2.0, -120.0])
    np.testing.assert_array_equal(law.update(attitude, attitude), np.zeros(3))
    np.testing.assert_array_equal(law.filter_state, np.zeros(3))


def test_reset_with_a_filter_state_sets_v():
    law = controller()
    law.reset([0.1, -0.2, 0.05])
    torque = law.update(np.zeros(3), np.zeros(3))
    np.testing.assert_allclose(torque, [0.1, -0.2, 0.05])


def test_status_reports_the_last_update():
    law = controller(torque_limit=LIMIT)
    attitude, reference = np.radians([3.0, -2.0, 1.0]), np.zeros(3)
    for _ in range(3):
        torque = law.update(attitude, reference)
    status = law.status()
    assert set(status) == {"error", "filter_state", "torque", "saturated", "integral", "updates"}
    assert np.all(status["integral"] == 0.0)                    # ki = 0: the paper's law
    np.testing.assert_allclose(status["error"], attitude - reference)
    np.testing.assert_array_equal(status["torque"], torque)
    np.testing.assert_array_equal(status["filter_state"], law.filter_state)
    assert status["updates"] == 3
    status["torque"][0] = 99.0                         # a snapshot, not a view
    assert law.status()["torque"][0] == torque[0]


def test_from_config_uses_the_configs_gains_and_limit():
    from ni_mav.config import default_config_path, load_config

    config = load_config(default_config_path())
    law = NIAttitudeController.from_config(config.controller, config.loop.rate_hz)
    np.testing.assert_array_equal(law.kp, config.controller.kp)
    np.testing.assert_array_equal(law.gamma, config.controller.gamma_matrix)
    np.testing.assert_array_equal(law.torque_limit, config.controller.torque_limit)
    assert law.period == pytest.approx(1 / config.loop.rate_hz)


# ---------------------------------------------------------------------------------- bad input
@pytest.mark.parametrize("overrides", [
    {"kp": [1.0, 2.0]}, {"kp": [1.0, -2.0, 3.0]}, {"kp": [1.0, np.nan, 3.0]},
    {"gamma": [1.0, 0.0, 3.0]}, {"gamma": [[1.0, 2.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]]},
    {"gamma": [[1.0, 2.0, 0.0], [2.0, 1.0, 0.0], [0.0, 0.0, 1.0]]}, {"gamma": np.eye(2)},
    {"phi": 0.0}, {"phi": [0.1, 0.1]}, {"phi": [0.1, -0.1, 0.1]},
    {"rate_hz": 0.0}, {"rate_hz": -250.0}, {"rate_hz": math.inf},
    {"torque_limit": 0.0}, {"torque_limit": [1.0, 1.0]}, {"discretisation": "euler"},
])
def test_bad_parameters_raise_value_error(overrides):
    with pytest.raises(ValueError):
        controller(**overrides)


@pytest.mark.parametrize("attitude, reference", [
    ([0.0, np.nan, 0.0], [0.0, 0.0, 0.0]), ([0.0, 0.0, 0.0], [np.inf, 0.0, 0.0]),
    ([0.0, 0.0], [0.0, 0.0, 0.0]), ([0.0, 0.0, 0.0], [0.0, 0.0, 0.0, 0.0]),
])
def test_bad_samples_raise_value_error_and_leave_the_state_alone(attitude, reference):
    law = controller()
    law.update(np.radians([5.0, 0.0, 0.0]), np.zeros(3))
    before = law.status()
    with pytest.raises(ValueError):
        law.update(attitude, reference)
    np.testing.assert_array_equal(law.filter_state, before["filter_state"])
    assert law.status()["updates"] == before["updates"]


# ------------------------------------------------------- float path and sample-clocked updates
def random_samples(rng, count: int):
    """Attitudes and references spanning the wraps, the pitch guard and the torque clip."""
    attitude = np.column_stack([rng.uniform(-1.2, 1.2, count), rng.uniform(-1.55, 1.55, count),
                                rng.uniform(-np.pi, np.pi, count)])
    reference = np.column_stack([rng.uniform(-0.5, 0.5, count), rng.uniform(-0.5, 0.5, count),
                                 rng.uniform(-np.pi, np.pi, count)])
    spacing = rng.choice([0.002, 0.0025, 0.003, 0.004, 0.005, 0.008], count)
    return attitude, reference, spacing


@pytest.mark.parametrize("limit", [None, LIMIT])
def test_the_float_path_agrees_with_the_matrix_path_to_1e_12(limit):
    rng = np.random.default_rng(7)
    fast, matrix = controller(torque_limit=limit), controller(torque_limit=limit)
    assert fast.scalar_path
    matrix.scalar_path = False
    for attitude, reference, dt in zip(*random_samples(rng, 2000)):
        np.testing.assert_allclose(fast.update(attitude, reference, dt=dt),
                                   matrix.update(attitude, reference, dt=dt), rtol=0, atol=1e-12)
        np.testing.assert_allclose(fast.filter_state, matrix.filter_state, rtol=0, atol=1e-12)
        assert np.array_equal(fast.status()["saturated"], matrix.status()["saturated"])


def test_a_full_gamma_takes_the_matrix_path_and_resamples_it_per_spacing():
    gamma = [[3392.0, 200.0, 0.0], [200.0, 3392.0, 50.0], [0.0, 50.0, 1150.0]]
    law = controller(gamma=gamma)
    assert not law.scalar_path
    error = np.radians([3.0, -2.0, 1.0])
    law.update(np.zeros(3), -error)
    v = law.update(np.zeros(3), -error, dt=0.005) + KP * error      # level attitude: W = I
    np.testing.assert_allclose(v, discretise_filter(gamma, PHI, 0.005).b @ error, rtol=1e-12)


@pytest.mark.parametrize("gamma", [GAMMA, [[3392.0, 200.0, 0.0], [200.0, 3392.0, 50.0],
                                           [0.0, 50.0, 1150.0]]], ids=["diagonal", "full"])
def test_uneven_spacings_are_sampled_exactly(gamma):
    """A constant error over 2.5/5 ms gaps (ArduPilot's loop grid): the v each sample uses is
    the continuous response at that sample's instant (the law is told each spacing)."""
    law = controller(gamma=gamma)
    e0 = np.radians([2.0, -1.0, 0.5])
    spacings = np.tile([0.0025, 0.005], 40)
    instants = np.concatenate([[0.0], np.cumsum(spacings[1:])])
    a_c = -np.asarray(as_gamma_matrix(gamma)) @ np.diag(PHI)
    for k, (dt, t) in enumerate(zip(spacings, instants)):
        torque = law.update(np.zeros(3), -e0, dt=None if k == 0 else dt)
        v = torque + KP * e0                              # level attitude: W = I
        exact = (expm(a_c * t) - np.eye(3)) @ np.linalg.solve(a_c, as_gamma_matrix(gamma) @ e0)
        np.testing.assert_allclose(v, exact, rtol=1e-10, atol=1e-13)


def test_the_nominal_spacing_is_the_fixed_rate_law():
    fixed, told = controller(), controller()
    rng = np.random.default_rng(3)
    for attitude, reference, _ in zip(*random_samples(rng, 200)):
        np.testing.assert_array_equal(fixed.update(attitude, reference),
                                      told.update(attitude, reference, dt=1.0 / RATE))


@pytest.mark.parametrize("dt", [0.0, -0.004, math.nan, math.inf])
def test_a_bad_spacing_raises_and_leaves_the_state_alone(dt):
    law = controller()
    law.update(np.radians([5.0, 0.0, 0.0]), np.zeros(3))
    before = law.filter_state
    with pytest.raises(ValueError, match="dt"):
        law.update(np.radians([5.0, 0.0, 0.0]), np.zeros(3), dt=dt)
    np.testing.assert_array_equal(law.filter_state, before)


# ------------------------------------------------------------------------- velocity-free API
RATE_WORDS = ("omega", "gyro", "angular", "body_rate", "rollspeed", "pitchspeed", "yawspeed",
              "velocity", "eta_dot", "rates")


def test_the_api_takes_no_angular_velocity():
    update = inspect.signature(NIAttitudeController.update)
    assert list(update.parameters) == ["self", "attitude", "reference", "dt"]   # dt: a time [s]
    for function in (NIAttitudeController.__init__, NIAttitudeController.reset,
                     NIAttitudeController.from_config, discretise_filter):
        for name in inspect.signature(function).parameters:
            assert not any(word in name.lower() for word in RATE_WORDS), name


def test_the_module_reads_no_rate_fields():
    source = inspect.getsource(ni).lower()
    for word in ("rollspeed", "pitchspeed", "yawspeed", "gyro", "highres_imu", "omega"):
        assert word not in source

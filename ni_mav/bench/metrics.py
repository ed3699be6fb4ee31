"""Step-response metrics for benchmarks, and the time-optimal bound they are measured against.

All functions take sampled signals: ``t`` [s] strictly increasing, ``y`` the response (e.g. roll
[rad]), ``reference`` the reference signal at the same instants (a constant array for a step at
``t[0]``). The step starts at the first sample where the reference takes its final value; its
amplitude is ``A = reference[-1] - y[start]``. Crossing times are interpolated linearly between
samples. A time that never happens in the window is ``None``.

Errors follow the project's sign convention ``e = y - reference`` (``e = eta - eta_ref``).
Pure numpy/scipy: no I/O, no clock.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np
from scipy.integrate import trapezoid
from scipy.linalg import expm
from scipy.optimize import fsolve

#: Settling band as a fraction of the step amplitude.
SETTLING_BAND = 0.02
#: Rise-time levels as fractions of the step amplitude.
RISE_LOW, RISE_HIGH = 0.1, 0.9
#: Steady-state error window: the last fraction of the record.
STEADY_STATE_FRACTION = 0.1


def _signals(t, y, reference) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    t = np.asarray(t, dtype=float)
    y = np.asarray(y, dtype=float)
    reference = np.broadcast_to(np.asarray(reference, dtype=float), y.shape)
    if t.ndim != 1 or y.shape != t.shape or t.size < 2:
        raise ValueError(f"t and y must be 1-D of equal length >= 2, got {t.shape} and {y.shape}")
    if np.any(np.diff(t) <= 0):
        raise ValueError("t must be strictly increasing")
    return t, y, reference


def step_start(reference) -> int:
    """Index of the first sample at which the reference equals its final value."""
    reference = np.asarray(reference, dtype=float)
    return int(np.flatnonzero(reference == reference[-1])[0]) if reference.ndim else 0


def _step(t, y, reference) -> tuple[np.ndarray, np.ndarray, float, float]:
    """(time since the step, y from the step on, start value, amplitude) from the step sample on."""
    t, y, reference = _signals(t, y, reference)
    k = step_start(reference)
    start, target = y[k], reference[-1]
    return t[k:] - t[k], y[k:], float(start), float(target - start)


def _first_crossing(t: np.ndarray, progress: np.ndarray, level: float) -> float | None:
    """First time ``progress`` reaches ``level`` (interpolated), ``None`` if it never does."""
    above = np.flatnonzero(progress >= level)
    if above.size == 0:
        return None
    k = int(above[0])
    if k == 0:
        return float(t[0])
    frac = (level - progress[k - 1]) / (progress[k] - progress[k - 1])
    return float(t[k - 1] + frac * (t[k] - t[k - 1]))


def _progress(y: np.ndarray, start: float, amplitude: float) -> np.ndarray:
    """Fraction of the step completed (0 at the start value, 1 at the target)."""
    if amplitude == 0.0:
        raise ValueError("the step has zero amplitude: the response starts at the final reference")
    return (y - start) / amplitude


def rise_time(t, y, reference, low: float = RISE_LOW, high: float = RISE_HIGH) -> float | None:
    """10-90 % rise time [s] (levels configurable), ``None`` if ``high`` is never reached."""
    ts, ys, start, amplitude = _step(t, y, reference)
    progress = _progress(ys, start, amplitude)
    t_low = _first_crossing(ts, progress, low)
    t_high = _first_crossing(ts, progress, high)
    return None if t_low is None or t_high is None else t_high - t_low


def settling_time(t, y, reference, band: float = SETTLING_BAND) -> float | None:
    """Time after the step from which ``|y - target| <= band |A|`` for the rest of the record [s].

    The exit from the band is interpolated between the last sample outside and the next one.
    ``None`` if the last sample is still outside the band (not settled within the window).
    """
    ts, ys, start, amplitude = _step(t, y, reference)
    deviation = np.abs(_progress(ys, start, amplitude) - 1.0)
    outside = np.flatnonzero(deviation > band)
    if outside.size == 0:
        return 0.0
    k = int(outside[-1])
    if k == ts.size - 1:
        return None
    frac = (deviation[k] - band) / (deviation[k] - deviation[k + 1])
    return float(ts[k] + frac * (ts[k + 1] - ts[k]))


def centred_mean(t, values, span: float) -> np.ndarray:
    """``values`` averaged over a centred window of ``span`` [s] (edges: the shorter window).

    Used before :func:`settling_time` on a noisy measured angle, so that one sample at the noise
    floor does not decide when the response entered the band.
    """
    count = max(1, int(round(span / float(np.median(np.diff(t))))))
    kernel = np.ones(count)
    return np.convolve(values, kernel, mode="same") / np.convolve(np.ones_like(values), kernel,
                                                                  mode="same")


def overshoot(t, y, reference) -> float:
    """Peak overshoot beyond the target as a fraction of ``|A|`` (0 when there is none)."""
    ts, ys, start, amplitude = _step(t, y, reference)
    return float(max(0.0, np.max(_progress(ys, start, amplitude)) - 1.0))


def _tail(n: int, fraction: float) -> slice:
    return slice(n - max(1, int(round(fraction * n))), n)


def steady_state_error(t, y, reference, fraction: float = STEADY_STATE_FRACTION) -> float:
    """Mean of ``y - reference`` over the last ``fraction`` of the samples (signed)."""
    t, y, reference = _signals(t, y, reference)
    window = _tail(y.size, fraction)
    return float(np.mean(y[window] - reference[window]))


def rms_error(t, y, reference) -> float:
    """Time-weighted RMS of ``y - reference`` over the record (trapezoidal)."""
    t, y, reference = _signals(t, y, reference)
    return float(np.sqrt(trapezoid((y - reference) ** 2, t) / (t[-1] - t[0])))


def peak_abs(signal) -> float:
    """Largest absolute value of a signal of shape (N,) or (N, axes) (e.g. torque [N m])."""
    return float(np.max(np.abs(np.asarray(signal, dtype=float))))


def time_in_saturation(t, torque, limit, tolerance: float = 1e-9) -> float:
    """Time [s] during which any axis of ``torque`` is at its limit.

    Sample ``k`` counts for ``t[k+1] - t[k]`` (the command is held until the next sample).

    Parameters
    ----------
    t : array_like, shape (N,)
    torque : array_like, shape (N,) or (N, axes)
        Commanded torque [N m].
    limit : float or array_like, shape (axes,)
        Symmetric limit [N m]; ``|torque| >= limit (1 - tolerance)`` is saturated.
    """
    t = np.asarray(t, dtype=float)
    torque = np.asarray(torque, dtype=float).reshape(t.size, -1)
    saturated = np.any(np.abs(torque) >= np.asarray(limit, dtype=float) * (1.0 - tolerance), axis=1)
    return float(np.sum(np.diff(t)[saturated[:-1]]))


def control_effort(t, torque) -> float:
    """``integral of |tau|^2 dt`` [N^2 m^2 s], summed over axes (trapezoidal)."""
    t = np.asarray(t, dtype=float)
    torque = np.asarray(torque, dtype=float).reshape(t.size, -1)
    return float(trapezoid(np.sum(torque**2, axis=1), t))


def diverged(t, y, reference, bound: float, growth: float = 1.05) -> bool:
    """Whether the response blew up.

    True when ``y`` has a non-finite sample, ``|y - reference|`` exceeds ``bound`` anywhere, or the
    error envelope is growing: the largest ``|e|`` in the last quarter of the record is more than
    ``growth`` times the largest in the first quarter.
    """
    t = np.asarray(t, dtype=float)
    y = np.asarray(y, dtype=float)
    if not np.all(np.isfinite(y)):
        return True
    _, y, reference = _signals(t, y, reference)
    error = np.abs(y - reference)
    if np.max(error) > bound:
        return True
    quarter = max(1, y.size // 4)
    return bool(np.max(error[-quarter:]) > growth * np.max(error[:quarter]))


def time_optimal_bound(angle: float, inertia: float, torque_limit: float,
                       motor_lag: float = 0.0) -> float:
    """Shortest rest-to-rest time [s] for a rotation ``angle`` with ``|torque| <= torque_limit``.

    Without motor lag this is the bang-bang time ``2 sqrt(angle J / tau_max)`` (full torque for
    half the time, full reverse torque for the other half).

    With a first-order motor lag ``tau_m`` (``tau_m tau' = u - tau``, ``|u| <= tau_max``) the
    plant ``J theta'' = tau`` is third order. Rest-to-rest means ``theta = angle``,
    ``theta' = 0`` and ``tau = 0`` at the end (else it moves on). By Pontryagin's principle the
    optimal ``u`` is bang-bang with at most two switches (real poles), ``+u_max`` for ``t1``,
    ``-u_max`` for ``t2``, ``+u_max`` for ``t3``; the three end conditions fix ``t1, t2, t3``
    exactly, which is what this function solves (``fsolve`` on the exact end state, a matrix
    exponential per arc). Nothing is added by rule of thumb, so the result is a true lower bound
    for any controller driving that actuator.

    What the lag adds, for ``tau_m << T0``: the last arc brings the torque from about
    ``-tau_max`` back to zero, ``tau = tau_max (1 - 2 exp(-t/tau_m))``, which takes
    ``t3 = tau_m ln 2``; the reverse arc is lengthened by the same ``tau_m ln 2`` to take out the
    momentum of that arc, and ``t1`` stays ``T0/2``. So ``T = T0 + 2 ln(2) tau_m + O(tau_m^2/T0)``
    (about ``T0 + 1.39 tau_m``; the exact value is returned for any ``tau_m``).

    A 2 % settling time can undercut this rest-to-rest bound only marginally (reaching 98 % of
    the angle takes at least ``sqrt(0.98) T0`` without lag), so ``settling / bound`` is >= ~0.99.

    Parameters
    ----------
    angle : float
        Rotation [rad], > 0 (the sign is irrelevant by symmetry).
    inertia : float
        Moment of inertia about the axis [kg m^2].
    torque_limit : float
        Largest torque magnitude [N m].
    motor_lag : float
        Motor time constant ``tau_m`` [s], >= 0.
    """
    angle = abs(float(angle))
    if angle == 0.0:
        return 0.0
    if inertia <= 0 or torque_limit <= 0 or motor_lag < 0:
        raise ValueError("inertia and torque_limit must be positive and motor_lag non-negative")
    bang_bang = 2.0 * np.sqrt(angle * inertia / torque_limit)
    if motor_lag == 0.0:
        return float(bang_bang)
    durations = bang_bang_durations(angle, inertia, torque_limit, motor_lag)
    return float(np.sum(durations))


def _lagged_axis(inertia: float, motor_lag: float) -> tuple[np.ndarray, np.ndarray]:
    """State ``[theta, omega, tau]`` of the axis with a first-order motor lag."""
    a = np.array([[0.0, 1.0, 0.0], [0.0, 0.0, 1.0 / inertia], [0.0, 0.0, -1.0 / motor_lag]])
    b = np.array([0.0, 0.0, 1.0 / motor_lag])
    return a, b


def arc_end_state(state, command: float, duration: float, inertia: float,
                  motor_lag: float) -> np.ndarray:
    """Exact state after holding ``command`` [N m] for ``duration`` [s] (augmented ``expm``)."""
    a, b = _lagged_axis(inertia, motor_lag)
    augmented = np.zeros((4, 4))
    augmented[:3, :3], augmented[:3, 3] = a, b * command
    return (expm(augmented * duration) @ np.append(state, 1.0))[:3]


def bang_bang_durations(angle: float, inertia: float, torque_limit: float,
                        motor_lag: float) -> np.ndarray:
    """Durations ``(t1, t2, t3)`` [s] of the ``+, -, +`` time-optimal arcs with motor lag."""
    t0 = 2.0 * np.sqrt(angle * inertia / torque_limit)

    def residual(durations):
        state = np.zeros(3)
        for command, duration in zip((1.0, -1.0, 1.0), np.abs(durations)):
            state = arc_end_state(state, command * torque_limit, duration, inertia, motor_lag)
        return (state - np.array([angle, 0.0, 0.0])) / np.array([angle, angle / t0,
                                                                   torque_limit])

    guess = np.array([0.5 * t0 + motor_lag, 0.5 * t0 + motor_lag, 0.2 * motor_lag])
    solution, info, ok, message = fsolve(residual, guess, full_output=True, xtol=1e-12)
    if ok != 1 or np.max(np.abs(residual(solution))) > 1e-8:
        raise RuntimeError(f"time-optimal arcs did not converge: {message}")
    return np.abs(solution)


@dataclass(frozen=True)
class StepMetrics:
    """Metrics of one step response (times in s, angles in the units of ``y``, torques in N m).

    ``None`` marks a time that did not happen within the window. ``settling_ratio`` is
    ``settling_time / time_optimal_bound`` (how many times slower than physically possible).
    """

    amplitude: float
    rise_time: float | None
    settling_time: float | None
    overshoot: float
    steady_state_error: float
    rms_error: float
    peak_torque: float | None
    time_in_saturation: float | None
    control_effort: float | None
    diverged: bool
    time_optimal_bound: float | None
    settling_ratio: float | None

    def to_dict(self) -> dict:
        """Plain, JSON-ready dictionary (floats, bools and ``None``)."""
        return {key: (float(value) if isinstance(value, (float, np.floating)) else value)
                for key, value in asdict(self).items()}


def step_metrics(t, y, reference, torque=None, torque_limit=None, divergence_bound: float = np.pi,
                 inertia: float | None = None, motor_lag: float = 0.0,
                 axis_torque_limit: float | None = None) -> StepMetrics:
    """All metrics of one step response.

    Parameters
    ----------
    t, y, reference : array_like, shape (N,)
        Time [s], response and reference (same units, e.g. rad).
    torque : array_like, shape (N,) or (N, axes), optional
        Commanded torque [N m] for peak, saturation and effort.
    torque_limit : float or array_like, optional
        Symmetric torque limit [N m], one value or one per torque column: for time in saturation.
    divergence_bound : float
        ``|y - reference|`` beyond this counts as divergence (default pi rad).
    inertia : float, optional
        Inertia of the stepped axis [kg m^2]; with a finite torque limit it enables the
        time-optimal bound (``None`` without a limit: an unlimited actuator has no bound).
    motor_lag : float
        Motor time constant [s] for the bound.
    axis_torque_limit : float, optional
        Torque limit of the stepped axis [N m] for the bound; defaults to ``torque_limit`` when
        that is a single value.
    """
    _, _, _, amplitude = _step(t, y, reference)
    settle = settling_time(t, y, reference)
    bound = None
    if axis_torque_limit is None and torque_limit is not None:
        if np.ndim(torque_limit) != 0 and inertia is not None:
            raise ValueError("the time-optimal bound needs the stepped axis' torque limit "
                             "(axis_torque_limit, or a scalar torque_limit)")
        axis_torque_limit = float(torque_limit) if np.ndim(torque_limit) == 0 else None
    if inertia is not None and axis_torque_limit is not None and np.isfinite(axis_torque_limit):
        bound = time_optimal_bound(amplitude, inertia, axis_torque_limit, motor_lag)
    has_torque = torque is not None
    return StepMetrics(
        amplitude=amplitude,
        rise_time=rise_time(t, y, reference),
        settling_time=settle,
        overshoot=overshoot(t, y, reference),
        steady_state_error=steady_state_error(t, y, reference),
        rms_error=rms_error(t, y, reference),
        peak_torque=peak_abs(torque) if has_torque else None,
        time_in_saturation=(time_in_saturation(t, torque, torque_limit)
                            if has_torque and torque_limit is not None else None),
        control_effort=control_effort(t, torque) if has_torque else None,
        diverged=diverged(t, y, reference, divergence_bound),
        time_optimal_bound=bound,
        settling_ratio=(settle / bound if settle is not None and bound else None),
    )

"""Predicted step responses of the sampled NI loop: rise time, 2% settling and overshoot.

The loop of :class:`ni_mav.analysis.linear.SampledLoop` is stepped sample by sample (a direct state
recursion: exact at the sample instants for the ZOH plant), either linear or with the torque
clipped as the controller clips it. Pure: simulated time only.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ni_mav.analysis.linear import SampledLoop

#: The settling band: |theta - r| <= SETTLING_BAND * |r|.
SETTLING_BAND = 0.02
#: Simulated horizon bounds [s]: long enough to see the slowest pole settle, short enough to stay cheap.
MIN_HORIZON_S, MAX_HORIZON_S = 2.0, 60.0


@dataclass(frozen=True)
class StepMetrics:
    """Step response of one axis to a reference step of ``amplitude`` rad at t = 0.

    Attributes
    ----------
    amplitude : float
        Step size [rad].
    rise_time : float or None
        10% -> 90% rise time [s] (``None`` if 90% is never reached).
    settling_time : float or None
        Time after which ``|theta - r|`` stays within 2% of the step [s] (``None`` if it has not
        settled within the horizon).
    overshoot : float
        Peak overshoot as a fraction of the step (0.05 = 5%), 0 if none.
    peak_time : float
        Time of the peak [s].
    final_error : float
        ``theta - r`` at the end of the horizon [rad].
    horizon : float
        Simulated time [s].
    peak_torque : float
        Largest |torque command| [N m].
    saturated_time : float
        Time spent with the torque at its clip [s] (0 for the linear loop).
    limit_reversals : int
        How often the torque went from one clip to the opposite one. A saturated step needs at most
        one (accelerate, then brake); more is chatter between the limits.
    clipped : bool
        Whether the torque was clipped (the nonlinear response) or not (the linear one).
    """

    amplitude: float
    rise_time: float | None
    settling_time: float | None
    overshoot: float
    peak_time: float
    final_error: float
    horizon: float
    peak_torque: float
    saturated_time: float
    limit_reversals: int
    clipped: bool

    @property
    def settled(self) -> bool:
        """True if the response entered the 2% band for good within the horizon."""
        return self.settling_time is not None


def default_horizon(loop: SampledLoop) -> float:
    """A horizon [s] of 12 time constants of the slowest closed-loop pole, within bounds."""
    radius = loop.spectral_radius()
    if radius >= 1.0:
        return MIN_HORIZON_S
    slowest = -loop.period / np.log(max(radius, 1e-300))
    return float(np.clip(12.0 * slowest, MIN_HORIZON_S, MAX_HORIZON_S))


def simulate_step(loop: SampledLoop, axis: int, amplitude: float, horizon: float,
                  torque_limit=None, reference_pole: float | None = None
                  ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Simulate a reference step on one axis from rest.

    Parameters
    ----------
    loop : SampledLoop
        The sampled loop.
    axis : int
        Which of the loop's axes gets the step.
    amplitude : float
        Step size [rad].
    horizon : float
        Simulated time [s].
    torque_limit : array_like, shape (m,), optional
        Clip the torque like the controller does.
    reference_pole : float, optional
        The step shaped by the service's reference prefilter, sampled with this pole ``p``
        (:class:`ni_mav.control.prefilter.ReferencePrefilter`): ``r_k = amplitude (1 - p^(k+1))``.

    Returns
    -------
    (t, theta, torque) : tuple of numpy.ndarray
        Sample times [s], the stepped axis's angle [rad] and its torque command [N m].
    """
    steps = int(round(horizon / loop.period)) + 1
    reference = np.zeros(loop.axes)
    reference[axis] = amplitude
    limit = None if torque_limit is None else np.asarray(torque_limit, dtype=float)
    mats = loop.matrices()
    f, e, p = mats["F"], mats["E"], mats["P"]
    torque_offset, advance_offset = mats["G"] @ reference, mats["R"] @ reference
    shape = (np.ones(steps) if reference_pole is None
             else 1.0 - float(reference_pole) ** np.arange(1, steps + 1))
    x = np.zeros(loop.states)
    theta, torque = np.empty(steps), np.empty(steps)
    minimum, maximum, negative = np.minimum, np.maximum, None if limit is None else -limit
    for k in range(steps):
        theta[k] = x[axis]
        tau = f @ x + shape[k] * torque_offset
        if limit is not None:
            tau = minimum(maximum(tau, negative), limit)
        x = p @ x + shape[k] * advance_offset + e @ tau
        torque[k] = tau[axis]
    return np.arange(steps) * loop.period, theta, torque


def step_metrics(t: np.ndarray, theta: np.ndarray, torque: np.ndarray, amplitude: float,
                 torque_limit: float | None = None) -> StepMetrics:
    """Rise time, 2% settling, overshoot and torque use of a sampled step response."""
    y = theta / amplitude
    rise = _crossing(t, y, 0.9)
    start = _crossing(t, y, 0.1)
    outside = np.flatnonzero(np.abs(y - 1.0) > SETTLING_BAND)
    settling = _settling(t, y, outside)
    peak = int(np.argmax(y))
    saturated, reversals = 0.0, 0
    if torque_limit is not None:
        at_limit = np.sign(torque) * (np.abs(torque) >= torque_limit * (1 - 1e-12))
        saturated = float(np.count_nonzero(at_limit) * (t[1] - t[0]))
        signs = at_limit[at_limit != 0]
        reversals = int(np.count_nonzero(signs[1:] != signs[:-1]))
    return StepMetrics(
        amplitude=float(amplitude),
        rise_time=None if rise is None or start is None else rise - start,
        settling_time=settling,
        overshoot=max(0.0, float(y[peak] - 1.0)),
        peak_time=float(t[peak]),
        final_error=float(theta[-1] - amplitude),
        horizon=float(t[-1]),
        peak_torque=float(np.max(np.abs(torque))),
        saturated_time=saturated,
        limit_reversals=reversals,
        clipped=torque_limit is not None,
    )


def _crossing(t: np.ndarray, y: np.ndarray, level: float) -> float | None:
    """First time y reaches ``level`` (linear interpolation between samples)."""
    above = np.flatnonzero(y >= level)
    if above.size == 0:
        return None
    k = int(above[0])
    if k == 0:
        return float(t[0])
    return float(t[k - 1] + (level - y[k - 1]) / (y[k] - y[k - 1]) * (t[k] - t[k - 1]))


def _settling(t: np.ndarray, y: np.ndarray, outside: np.ndarray) -> float | None:
    """Time of the last exit from the 2% band (interpolated), ``None`` if still outside at the end."""
    if outside.size == 0:
        return float(t[0])
    k = int(outside[-1])
    if k == t.size - 1:
        return None
    d0, d1 = abs(y[k] - 1.0) - SETTLING_BAND, abs(y[k + 1] - 1.0) - SETTLING_BAND
    return float(t[k] + d0 / (d0 - d1) * (t[k + 1] - t[k]))


def step_response(loop: SampledLoop, axis: int, amplitude: float, torque_limit=None,
                  horizon: float | None = None, reference_pole: float | None = None
                  ) -> StepMetrics:
    """Metrics of a step on ``axis`` (linear if ``torque_limit`` is None, else clipped).

    Parameters
    ----------
    loop : SampledLoop
    axis : int
    amplitude : float
        Step size [rad].
    torque_limit : array_like, shape (m,), optional
        Torque clip per axis [N m].
    horizon : float, optional
        Simulated time [s]; :func:`default_horizon` if omitted.
    reference_pole : float, optional
        The step shaped by the reference prefilter (:func:`simulate_step`).
    """
    horizon = default_horizon(loop) if horizon is None else horizon
    t, theta, torque = simulate_step(loop, axis, amplitude, horizon, torque_limit, reference_pole)
    limit = None if torque_limit is None else float(np.asarray(torque_limit, dtype=float)[axis])
    return step_metrics(t, theta, torque, amplitude, limit)

"""Per-run metrics of a campaign batch, from the true attitude (numpy over the whole batch).

For each run, with ``e = attitude - reference`` (yaw wrapped) and the step axis ``a``:

* ``settling_time_s`` -- from the step to the last sample of the step window outside
  ``settling_band * |step|`` (NaN: not settled by the end of the window). The step window runs
  from the step to the first scheduled disturbance (torque step or gust) or the end; a gyro
  fault does not end it (a controller that does not read the gyro is not disturbed by it).
* ``overshoot_pct`` -- largest excursion past the step in the window, in % of the step.
* ``steady_error_deg`` -- mean ``|e_a|`` over the last 10 % of the step window.
* ``peak_error_deg`` -- largest ``|e|`` of any axis from the first event (disturbance, gust or
  gyro fault) on (NaN: no event).
* ``final_error_deg`` -- largest mean ``|e|`` of any axis over the last 0.5 s.
* ``saturation_s`` -- time the command saturated on some axis.
* ``diverged`` / ``diverged_at_s`` -- tilt past 80 deg, rates past 30 rad/s, or a non-finite
  state (:mod:`sitl.harness.compiled.loop`).
* ``success`` -- not diverged, settled, and ``final_error_deg`` within the campaign's bound.

A diverged run's metrics after its divergence are NaN (its attitude is not recorded).
"""

from __future__ import annotations

import math

import numpy as np

#: Length of the final window [s].
FINAL_WINDOW_S = 0.5
#: Share of the step window whose mean error is the steady error.
STEADY_FRACTION = 0.1


def batch_metrics(t: np.ndarray, attitude: np.ndarray, reference: np.ndarray,
                  saturated: np.ndarray, diverged_at: np.ndarray, step_axis: int, step_at: float,
                  window_end: np.ndarray, event_at: np.ndarray, settling_band: float,
                  final_error: float) -> dict:
    """The module's metrics, one array of N values each.

    Parameters
    ----------
    t : (K,) sample times [s]; attitude, reference : (N, K, 3) [rad]; saturated : (N, K) bool;
    diverged_at : (N,) [s] (NaN: no); step_axis : int; step_at : float [s];
    window_end : (N,) end of each run's step window [s] (inf: the end of the run);
    event_at : (N,) first event of each run [s] (inf: none); settling_band : fraction;
    final_error : bound of the final error [rad].
    """
    error = attitude - reference
    error[..., 2] = (error[..., 2] + math.pi) % (2.0 * math.pi) - math.pi
    n = attitude.shape[0]
    period = float(t[1] - t[0]) if t.size > 1 else 0.0
    step = reference[:, -1, step_axis] if reference.shape[1] else np.zeros(n)
    amplitude = np.abs(step)
    window = (t[None, :] >= step_at) & (t[None, :] < np.minimum(window_end, t[-1] + period)[:, None])
    e_axis = np.abs(error[..., step_axis])
    outside = window & ~(e_axis <= settling_band * amplitude[:, None])      # NaN counts outside
    last_in_window = _last_true(window)
    last_outside = _last_true(outside)
    settled = (last_in_window >= 0) & (last_outside < last_in_window)
    settling = np.where(settled, t[np.clip(last_outside + 1, 0, t.size - 1)] - step_at, np.nan)
    settling = np.where(settled & (last_outside < 0), 0.0, settling)
    progress = np.where(window, attitude[..., step_axis] * np.sign(step)[:, None], -np.inf)
    excursion = np.max(progress, axis=1) - amplitude
    overshoot = np.where(amplitude > 0, 100.0 * np.maximum(excursion, 0.0) / np.where(amplitude > 0, amplitude, 1.0), np.nan)
    steady = _tail_mean(e_axis, window, STEADY_FRACTION)
    after_event = t[None, :] >= event_at[:, None]
    worst_axis = np.max(np.abs(error), axis=2)
    peak = np.where(np.any(after_event, axis=1),
                    np.max(np.where(after_event, np.nan_to_num(worst_axis, nan=np.inf), -np.inf), axis=1),
                    np.nan)
    final_rows = t >= t[-1] - FINAL_WINDOW_S + 0.5 * period
    final = np.max(np.mean(np.abs(error[:, final_rows, :]), axis=1), axis=1)
    diverged = np.isfinite(diverged_at)
    peak = np.where(diverged & ~np.isfinite(peak), np.nan, peak)
    success = ~diverged & settled & (final <= final_error)
    return {"settling_time_s": settling, "overshoot_pct": np.where(diverged & ~settled, np.nan, overshoot),
            "steady_error_deg": np.degrees(steady), "peak_error_deg": np.degrees(peak),
            "final_error_deg": np.degrees(final), "saturation_s": saturated.sum(axis=1) * period,
            "diverged": diverged, "diverged_at_s": diverged_at, "success": success}


def _last_true(mask: np.ndarray) -> np.ndarray:
    """Index of the last True per row (-1: none)."""
    k = mask.shape[1]
    reversed_first = np.argmax(mask[:, ::-1], axis=1)
    return np.where(mask.any(axis=1), k - 1 - reversed_first, -1)


def _tail_mean(values: np.ndarray, window: np.ndarray, fraction: float) -> np.ndarray:
    """Mean of ``values`` over the last ``fraction`` of each row's window (NaN: empty)."""
    counts = window.sum(axis=1)
    last = _last_true(window)
    take = np.maximum(1, np.ceil(fraction * counts).astype(int))
    columns = np.arange(values.shape[1])[None, :]
    rows = window & (columns > (last - take)[:, None])
    total = np.where(rows, values, 0.0).sum(axis=1)
    return np.where(counts > 0, total / np.maximum(rows.sum(axis=1), 1), np.nan)

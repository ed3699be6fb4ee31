"""ni_mav.campaign.metrics on traces whose metrics are known."""

from __future__ import annotations

import math

import numpy as np

from ni_mav.campaign.metrics import batch_metrics

RATE = 250.0
T = np.arange(0, 4.0, 1 / RATE)
STEP = math.radians(10.0)


def _metrics(roll, diverged_at=(math.nan,), window_end=(math.inf,), event_at=(math.inf,),
             saturated=None):
    n = roll.shape[0]
    attitude = np.zeros((n, T.size, 3))
    attitude[..., 0] = roll
    reference = np.zeros_like(attitude)
    reference[:, T >= 0.5, 0] = STEP
    saturated = np.zeros((n, T.size), bool) if saturated is None else saturated
    return batch_metrics(T, attitude, reference, saturated, np.asarray(diverged_at, float), 0, 0.5,
                         np.asarray(window_end, float), np.asarray(event_at, float), 0.05,
                         math.radians(2.0))


def test_a_first_order_step_settles_at_three_time_constants():
    tau = 0.2
    roll = np.where(T >= 0.5, STEP * (1 - np.exp(-(T - 0.5) / tau)), 0.0)[None, :]
    m = _metrics(roll)
    assert abs(m["settling_time_s"][0] - tau * math.log(20.0)) < 2 / RATE
    assert m["overshoot_pct"][0] == 0.0 and m["success"][0] and not m["diverged"][0]
    assert m["steady_error_deg"][0] < 1e-3


def test_overshoot_peak_error_after_an_event_and_saturation():
    roll = np.where(T >= 0.5, STEP * 1.2, 0.0)
    roll = np.where(T >= 1.0, STEP, roll)
    roll = np.where((T >= 3.0) & (T < 3.2), STEP + math.radians(4.0), roll)[None, :]
    saturated = np.zeros((1, T.size), bool)
    saturated[0, :50] = True
    m = _metrics(roll, window_end=[3.0], event_at=[3.0], saturated=saturated)
    assert abs(m["overshoot_pct"][0] - 20.0) < 1e-9
    assert abs(m["settling_time_s"][0] - 0.5) < 1e-9
    assert abs(m["peak_error_deg"][0] - 4.0) < 1e-9
    assert abs(m["saturation_s"][0] - 50 / RATE) < 1e-12 and m["success"][0]


def test_a_run_that_never_settles_or_diverges_fails():
    oscillating = (STEP + math.radians(3.0) * np.sin(20 * T))[None, :]
    lost = np.where(T < 2.0, STEP * (T >= 0.5), np.nan)[None, :]
    m = _metrics(np.vstack([oscillating, lost]), diverged_at=[math.nan, 2.0],
                 window_end=[math.inf, math.inf], event_at=[math.inf, math.inf])
    assert math.isnan(m["settling_time_s"][0]) and not m["success"][0] and not m["diverged"][0]
    assert m["diverged"][1] and not m["success"][1] and m["diverged_at_s"][1] == 2.0

"""``ni-mav tune --tradeoff``: what disturbance stiffness costs in phase margin and settling.

The NI law's stiffness ``kp - 1/phi = kp (1 - g)`` and its lead ratio ``1/(1 - g)`` (capped at 20
by the certificate's ``g <= 0.95``) tie stiffness to the crossover: a stiffer law needs a larger
``kp`` and so crosses over higher, where the motor lag and the delays eat the phase margin
(:mod:`ni_mav.bench.design`). This sweep shows it with numbers, per stiffness. It studies the
feedback loop, so the steps are the law's own, without the reference prefilter (which shapes the
reference, not the loop).
"""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np

from ni_mav.bench.design import AxisDesign, linear_step
from ni_mav.bench.tuner import (
    STEP_DEG, WINDOW_S, Plant, TuneProblem, axis_summary, config_designs, harness_step,
    linear_cost, load,
)
TRADEOFF_STIFFNESS = (0.5, 1.0, 1.5, 2.0, 3.0, 4.0, 6.0)
TRADEOFF_G = (0.8, 0.85, 0.9, 0.95)


def tradeoff(problem: TuneProblem, axis: int = 0, stiffness_values=TRADEOFF_STIFFNESS,
             poles: int = 20, progress=None) -> list[dict]:
    """Best step per disturbance stiffness ``kp - 1/phi``: why stiffness costs phase margin.

    For each stiffness ``s`` the linear search scans ``g`` over :data:`TRADEOFF_G` (so
    ``kp = s / (1 - g)``) and ``poles`` filter poles ``a``, keeps the best ``settling`` cost on the
    sampled linear loop, and flies that design once on the harness. The torque-noise budget is
    reported, not enforced (it caps kp, hence the stiffness reachable at a given lead).
    """
    config, sitl_config = load(problem)
    plant = replace(Plant.of(config, sitl_config), prefilter=(False, False, False))
    amplitude = math.radians(STEP_DEG)
    base = config_designs(config)
    settling_problem = replace(problem, objective="settling")
    rows = []
    for stiffness in stiffness_values:
        best = None
        for g in TRADEOFF_G:
            for a in np.geomspace(10.0, 600.0, poles):
                design = AxisDesign(kp=stiffness / (1.0 - g), g=g, a=float(a))
                cost = linear_cost(design, axis, settling_problem, plant)
                if best is None or cost < best[0]:
                    best = (cost, design)
        design = best[1]
        linear = linear_step(design, plant.rate_hz, plant.inertia[axis], plant.motor_lag,
                             plant.latency, plant.torque_limit[axis], amplitude, WINDOW_S)
        designs = list(base)
        designs[axis] = design
        metrics, _ = harness_step(designs, axis, settling_problem, {}, prefilter=False)
        rows.append({**axis_summary(design, axis, plant, problem), "linear_cost": best[0],
                     "linear_settling": None if linear is None else linear.settling_time,
                     "linear_overshoot": None if linear is None else linear.overshoot,
                     "harness_settling": metrics.settling_time,
                     "harness_overshoot": metrics.overshoot, "harness_diverged": metrics.diverged})
        if progress:
            progress(1)
    return rows

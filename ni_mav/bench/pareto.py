"""``ni-mav tune --pareto``: nominal speed against robustness, the front no gains can cross.

The control-quality targets ask for a fast nominal step *and* settling at every edge of the
certificate's uncertainty box (+40 ms latency, inertia x0.5 and x2, motor lag x2, torque x0.7
and x1.4). When no gains give both, the front shows what each costs. Two costs per design: the
``settling`` cost of the 20 deg step on the nominal sampled linear loop, and the worst of it over
the box's edges (:data:`ni_mav.bench.tuner.ROBUST_VARIANTS`). For each weight ``w`` of
:data:`WEIGHTS`, differential evolution minimises ``(1 - w) nominal + w worst`` over the tuner's
unit cube under the tuner's constraints (certificate, stiffness floor, torque-noise budget,
phase-margin floor; few random gains meet them all, so sampling finds almost none). The
non-dominated results form the front, and each is flown on the harness (nominal and every edge)
to give the real numbers, the other axes at their own most robust linear design (the box's
plants change every axis; the config's own gains are flown with the config's other axes).

Costs are the tuner's (:func:`ni_mav.bench.tuner.step_cost`): the 2 % settling time [s] plus 20 s
per unit of overshoot beyond 5 %; a step that does not settle in the 2.5 s window costs
2.75-5 s, a divergence 100.
"""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
from ni_mav.bench import tuner

#: Weights of the worst-edge cost in the scalarised searches (one front point each at most).
WEIGHTS = (0.0, 0.2, 0.4, 0.6, 0.8, 1.0)
#: Front points flown on the harness.
FLOWN = len(WEIGHTS)


def front(costs: np.ndarray) -> np.ndarray:
    """Indices of the non-dominated rows of ``costs`` (n, 2), both minimised, by the first."""
    order = np.lexsort((costs[:, 1], costs[:, 0]))
    kept, best_second = [], math.inf
    for index in order:
        if costs[index, 1] < best_second:
            kept.append(index)
            best_second = costs[index, 1]
    return np.asarray(kept, dtype=int)


def _linear_costs(design, axis, problem, plant) -> tuple[float, float]:
    nominal = tuner.linear_cost(design, axis, replace(problem, objective="settling"), plant)
    worst = tuner.linear_cost(design, axis, replace(problem, objective="robust"), plant)
    return nominal, worst


def pareto(problem: tuner.TuneProblem, axis: int = 0, weights=WEIGHTS, flown: int = FLOWN,
           progress=None) -> dict:
    """The front on ``axis`` (module docstring): ``{"front": [...], "searched": n}``.

    Each front row has the design, its linear nominal and worst costs and, for the ``flown``
    ones, the harness's nominal step (settling [s], overshoot) and worst cost with its edge.
    """
    config, _, plant = tuner.problem_plant(problem)
    coordinates = tuner.Coordinates.for_axis(problem.min_stiffness[axis], plant.noise[axis],
                                             problem.noise_budget * plant.torque_limit[axis],
                                             problem.integral)
    designs, costs = [], []
    for weight in weights:
        design = _scalarised(weight, coordinates, axis, problem, plant)
        if tuner.violation_measure(design, axis, problem, plant) == 0.0:
            designs.append(design)
            costs.append(_linear_costs(design, axis, problem, plant))
    if not designs:
        raise tuner.InfeasibleError("no gains meet the constraints")
    costs = np.asarray(costs)
    on_front = front(costs)
    rows = [{**designs[i].as_dict(), "linear_nominal": float(costs[i, 0]),
             "linear_worst": float(costs[i, 1])} for i in on_front]
    groups = tuner.axis_groups(plant.inertia)
    group = next(g for g in groups if axis in g.axes)
    robust = replace(problem, objective="robust")
    base = tuner.others_at([tuner.linear_search(robust, g) for g in groups if g != group], config)
    for row_index in _spread(len(rows), flown):
        design = designs[on_front[row_index]]
        rows[row_index].update(_flown(design, group, problem, base))
        if progress:
            progress(1)
    own = tuner.config_designs(config)
    start = dict(zip(("linear_nominal", "linear_worst"),
                     _linear_costs(own[axis], axis, problem, plant)))
    return {"front": rows, "searched": len(weights),
            "start": {**own[axis].as_dict(), **start, **_flown(own[axis], group, problem, own)}}


def _scalarised(weight: float, coordinates, axis, problem, plant):
    """The design minimising ``(1 - weight) nominal + weight worst`` on the linear loop."""
    from scipy.optimize import differential_evolution

    def cost(x) -> float:
        design = coordinates.design(x)
        excess = tuner.violation_measure(design, axis, problem, plant)
        if excess > 0:
            return 2 * tuner.DIVERGED_COST + excess
        nominal, worst = _linear_costs(design, axis, problem, plant)
        return (1.0 - weight) * nominal + weight * worst

    found = differential_evolution(cost, [(0.0, 1.0)] * coordinates.dimensions,
                                   seed=problem.seed, maxiter=problem.linear_iterations,
                                   popsize=8, tol=1e-4, init="latinhypercube", polish=False)
    return coordinates.design(found.x)


def _spread(count: int, wanted: int) -> list[int]:
    """``wanted`` indices spread evenly over ``range(count)`` (both ends included)."""
    return sorted(set(np.linspace(0, count - 1, min(count, wanted)).round().astype(int).tolist()))


def _flown(design, group: tuner.AxisGroup, problem, base) -> dict:
    """The harness's nominal step and worst edge of ``design`` on the group's first axis."""
    designs = list(base)
    for member in group.axes:
        designs[member] = design
    axis = group.axes[0]
    worst, worst_edge, nominal = -math.inf, {}, None
    for variant in tuner.ROBUST_VARIANTS:
        metrics, _ = tuner.harness_step(designs, axis, problem, variant)
        cost = tuner.step_cost("settling", metrics.settling_time, metrics.overshoot or 0.0,
                               metrics.steady_state_error or 0.0, math.radians(tuner.STEP_DEG),
                               0.0, metrics.diverged)
        nominal = nominal or (metrics, cost)
        if cost > worst:
            worst, worst_edge = cost, variant
    return {"harness_settling": nominal[0].settling_time, "harness_overshoot": nominal[0].overshoot,
            "harness_diverged": nominal[0].diverged, "harness_nominal": nominal[1],
            "harness_worst": worst, "harness_worst_edge": describe_edge(worst_edge)}


def describe_edge(variant: dict) -> str:
    """A box edge in words, e.g. ``"+40 ms latency"``, ``"inertia x0.5"``; ``"nominal"``."""
    if not variant:
        return "nominal"
    words = {"latency": lambda v: f"+{v * 1000:g} ms latency",
             "inertia_scale": lambda v: f"inertia x{v:g}",
             "motor_lag_scale": lambda v: f"motor lag x{v:g}",
             "torque_scale": lambda v: f"torque x{v:g}"}
    return ", ".join(words[key](value) for key, value in variant.items())


def plot_front(result: dict, path, title: str) -> None:
    """Nominal against worst cost, log scale: the linear front, its points flown on the harness
    and the config's own gains (PNG; a divergence costs 100)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    rows = result["front"]
    fig, ax = plt.subplots(figsize=(6.4, 4.4), dpi=110)
    ax.plot([r["linear_nominal"] for r in rows], [r["linear_worst"] for r in rows], "o-",
            color="0.6", label="front, sampled linear loop")
    flown = [r for r in rows if "harness_worst" in r]
    ax.plot([r["harness_nominal"] for r in flown], [r["harness_worst"] for r in flown], "s",
            color="tab:blue", label="the same gains flown on the harness")
    start = result["start"]
    ax.plot([start["harness_nominal"]], [start["harness_worst"]], "*", ms=12, color="tab:red",
            label="the config's gains, flown")
    ax.set_yscale("log")
    ax.axhline(tuner.DIVERGED_COST, color="tab:red", lw=0.8, ls=":")
    ax.set_xlabel("nominal cost [s] (2 % settling + 20 s per unit of overshoot over 5 %)")
    ax.set_ylabel("worst cost over the box's edges [s] (100: diverged)")
    ax.set_title(title, fontsize=9)
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)

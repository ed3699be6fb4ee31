"""``ni-mav tune --pareto``: the front of nominal cost against the worst box edge."""

from __future__ import annotations

import numpy as np

from ni_mav.bench import pareto


def test_the_front_keeps_exactly_the_non_dominated_points_in_nominal_order():
    costs = np.array([[1.0, 9.0], [2.0, 5.0], [2.5, 6.0], [3.0, 2.0], [4.0, 2.0], [0.5, 20.0],
                      [3.0, 2.5]])
    kept = pareto.front(costs).tolist()
    assert kept == [5, 0, 1, 3]
    rng = np.random.default_rng(3)
    cloud = rng.random((300, 2))
    kept = set(pareto.front(cloud).tolist())
    for i, point in enumerate(cloud):
        dominated = np.any(np.all(cloud <= point, axis=1) & np.any(cloud < point, axis=1))
        assert (i in kept) == (not dominated)


def test_box_edges_are_named_as_a_person_reads_them():
    assert pareto.describe_edge({}) == "nominal"
    assert pareto.describe_edge({"latency": 0.04}) == "+40 ms latency"
    assert pareto.describe_edge({"inertia_scale": 0.5}) == "inertia x0.5"
    assert pareto.describe_edge({"torque_scale": 1.4}) == "torque x1.4"


def test_front_points_are_spread_over_the_front_ends_included():
    assert pareto._spread(10, 4) == [0, 3, 6, 9]
    assert pareto._spread(3, 6) == [0, 1, 2]

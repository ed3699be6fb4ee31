"""Link impairment (sitl.server.impairment): what the link faults do to each message."""

from __future__ import annotations

import numpy as np
import pytest

from sitl.server.impairment import DOWN, UP, LinkImpairment
from sitl.vehicle.faults import REORDER_HOLD_S, FaultSchedule


def _state(*specs):
    return FaultSchedule.from_strings(specs).state(1.0)


def _impairment(seed=0):
    return LinkImpairment(np.random.default_rng(seed))


def test_no_fault_delivers_at_once():
    impairment = _impairment()
    assert impairment.deliveries(_state(), "companion", DOWN, 10.0) == (0.0,)


def test_loss_drops_about_the_probability_and_only_in_its_direction():
    impairment, state = _impairment(), _state("packet_loss@0=0.2:companion/down")
    lost = sum(not impairment.deliveries(state, "companion", DOWN, k * 0.004) for k in range(20000))
    assert lost / 20000 == pytest.approx(0.2, abs=0.01)
    assert all(impairment.deliveries(state, "companion", UP, 0.0) == (0.0,) for _ in range(100))
    assert all(impairment.deliveries(state, "gcs", DOWN, 0.0) == (0.0,) for _ in range(100))


def test_a_burst_drops_everything_while_it_lasts():
    schedule = FaultSchedule.from_strings(["packet_loss@4+0.2=1"])
    impairment = _impairment()
    times = np.arange(3.9, 4.3, 0.004)
    kept = [t for t in times if impairment.deliveries(schedule.state(t), "companion", UP, t)]
    assert not any(4.0 <= t < 4.2 for t in kept) and len(kept) == pytest.approx(len(times) - 50, abs=1)


def test_jitter_delays_within_its_bound_and_keeps_the_order():
    impairment, state = _impairment(), _state("latency@0=0.04:*", "jitter@0=0.01:*")
    arrivals = []
    for k in range(2000):
        now = k * 0.004
        (delay,) = impairment.deliveries(state, "companion", DOWN, now)
        assert 0.04 <= delay
        arrivals.append(now + delay)
    assert np.all(np.diff(arrivals) >= 0.0)                       # nothing overtakes
    spread = np.asarray(arrivals) - 0.004 * np.arange(2000) - 0.04
    assert spread.max() <= 0.01 + 1e-12 and spread.mean() > 0.004


def test_a_latency_that_ends_does_not_reorder_what_is_queued():
    schedule = FaultSchedule.from_strings(["latency@0+1=0.05:*"])
    impairment = _impairment()
    (before,) = impairment.deliveries(schedule.state(0.99), "gcs", UP, 0.99)
    (after,) = impairment.deliveries(schedule.state(1.0), "gcs", UP, 1.0)
    assert before == pytest.approx(0.05) and 1.0 + after >= 0.99 + before
    assert impairment.deliveries(schedule.state(1.2), "gcs", UP, 1.2) == (0.0,)


def test_duplicates_and_reordering():
    impairment = _impairment()
    state = _state("duplicate@0=0.25:companion", "reorder@0=0.25:companion")
    arrivals, twice = [], 0
    for k in range(4000):
        delays = impairment.deliveries(state, "companion", DOWN, k * 0.004)
        twice += len(delays) == 2
        arrivals.append(k * 0.004 + delays[0])
    assert twice / 4000 == pytest.approx(0.25, abs=0.02) and impairment.duplicated == twice
    overtaken = np.sum(np.diff(arrivals) < 0)
    assert impairment.held_back / 4000 == pytest.approx(0.25, abs=0.02)
    assert 0.5 * impairment.held_back < overtaken <= impairment.held_back
    assert max(np.asarray(arrivals) - 0.004 * np.arange(4000)) == pytest.approx(REORDER_HOLD_S)


def test_the_draws_repeat_with_the_seed():
    state = _state("packet_loss@0=0.3", "jitter@0=0.01:*", "duplicate@0=0.1")
    runs = [[_impairment(7).deliveries(state, "companion", UP, k * 0.004) for k in range(200)]
            for _ in range(2)]
    assert runs[0] == runs[1]

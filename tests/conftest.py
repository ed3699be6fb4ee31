"""Shared test set-up: headless plotting, and the repository paths tests use."""

from __future__ import annotations

import os
from pathlib import Path

import ni_mav  # noqa: F401  (first: one BLAS thread, set before numpy is imported)

import pytest
from hypothesis import HealthCheck, settings

os.environ.setdefault("MPLBACKEND", "Agg")

# Property tests (tests/unit/test_*_properties.py): the default profile is deterministic, so a CI
# run is reproducible; HYPOTHESIS_PROFILE=thorough searches far more widely (a benchmark-sized run).
settings.register_profile("ci", derandomize=True, deadline=None, max_examples=100,
                          suppress_health_check=[HealthCheck.too_slow])
settings.register_profile("thorough", deadline=None, max_examples=5000,
                          suppress_health_check=[HealthCheck.too_slow])
settings.load_profile(os.environ.get("HYPOTHESIS_PROFILE", "ci"))

REPO = Path(__file__).resolve().parents[1]

#: Integration tests fly real processes in real time on a shared machine: one whose assertion
#: fails is flown once more, from scratch (pytest-rerunfailures; the run prints it as "R" and in
#: its summary, so a flaky test stays visible). A second failure fails the run, and so does any
#: error other than a failed assertion. Unit tests run in simulated time and are never retried.
INTEGRATION_RERUNS = 1


#: Tests without the integration marker that wait on the wall clock (sockets, ptys, the loop's
#: deadlines on the real clock).
REALTIME_UNIT_MODULES = {"test_link_serial", "test_link_udp", "test_loop", "test_precise_wait",
                         "test_bench_timing", "test_realtime", "test_notify", "test_service_loop"}
#: Integration tests that start nothing real-time (file checks; campaigns in simulated time).
NOT_REALTIME_MODULES = {"test_deploy_files", "test_campaign"}


def pytest_collection_modifyitems(items) -> None:
    """Integration tests get one rerun on a failed assertion. Real-time tests (the integration
    tests that start processes, and the unit tests above) are marked ``realtime``: the README's
    test command runs everything else first on every core (``-m "not realtime" -n auto``), then
    these alone, one at a time (``-m realtime``). On 2 cores one busy process beside a SITL and a
    service is enough to starve the SITL's 1 kHz loop, so nothing runs beside them."""
    for item in items:
        integration = item.get_closest_marker("integration") is not None
        if integration:
            item.add_marker(pytest.mark.flaky(reruns=INTEGRATION_RERUNS,
                                              only_rerun=["AssertionError"]))
        module = item.module.__name__.rsplit(".", 1)[-1]
        if (integration and module not in NOT_REALTIME_MODULES) or module in REALTIME_UNIT_MODULES:
            item.add_marker(pytest.mark.realtime)


@pytest.fixture(scope="session")
def repo_root() -> Path:
    """The repository root (where configs/ lives)."""
    return REPO


@pytest.fixture(scope="session")
def default_config_path() -> Path:
    """configs/ni-f450.toml of this checkout."""
    return REPO / "configs" / "ni-f450.toml"

"""``ni-mav-sitl --realtime``: the SITL asks for SCHED_FIFO above the service's priority (an
autopilot has a processor of its own), and says what it was granted."""

from __future__ import annotations

import os

import pytest

from sitl.testing import running_sitl

pytestmark = pytest.mark.integration


def test_the_sitl_runs_under_sched_fifo_when_permitted_and_says_so_either_way():
    with running_sitl(truth_log=False, extra_args=["--realtime", "61"]) as vehicle:
        policy = os.sched_getscheduler(vehicle.process.pid) & ~os.SCHED_RESET_ON_FORK
        priority = os.sched_getparam(vehicle.process.pid).sched_priority
        said = "\n".join(vehicle.output)
    if os.geteuid() == 0:
        assert policy == os.SCHED_FIFO and priority == 61, said
        assert "SCHED_FIFO priority 61" in said
    else:
        assert "not permitted" in said or policy == os.SCHED_FIFO, said

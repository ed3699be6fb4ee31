"""``[loop] realtime``: SCHED_FIFO and locked memory where permitted, said plainly otherwise.
The kernel calls are faked here; the real ones run in ``ni-mav run`` (tests/integration)."""

from __future__ import annotations

import os
from types import SimpleNamespace

import pytest

from ni_mav.config import ConfigError, load_config
from ni_mav.service.realtime import RealtimeError, apply_realtime


class FakeSched:
    SCHED_OTHER, SCHED_FIFO, SCHED_RR, SCHED_RESET_ON_FORK = 0, 1, 2, 0x40000000

    def __init__(self, policy=0, priority=0, permitted=True):
        self.policy, self.priority, self.permitted = policy, priority, permitted
        self.calls = []

    def sched_getscheduler(self, pid):
        return self.policy

    def sched_getparam(self, pid):
        return SimpleNamespace(sched_priority=self.priority)

    def sched_param(self, priority):
        return SimpleNamespace(sched_priority=priority)

    def sched_setscheduler(self, pid, policy, param):
        self.calls.append((policy, param.sched_priority))
        if not self.permitted:
            raise PermissionError(1, "Operation not permitted")
        self.policy, self.priority = policy, param.sched_priority


def test_auto_gets_fifo_with_reset_on_fork_and_locks_memory():
    sched = FakeSched()
    result = apply_realtime("auto", 60, sched=sched, mlockall=lambda flags: 0)
    assert sched.calls == [(FakeSched.SCHED_FIFO | FakeSched.SCHED_RESET_ON_FORK, 60)]
    assert (result.policy, result.priority, result.memory_locked) == ("SCHED_FIFO", 60, True)
    assert result.said == ["real-time scheduling: SCHED_FIFO priority 60",
                           "memory locked (mlockall, as pages are touched): no page faults in the loop"]


def test_auto_says_plainly_when_not_permitted_and_runs_on(caplog):
    sched = FakeSched(permitted=False)
    with caplog.at_level("WARNING"):
        result = apply_realtime("auto", 50, sched=sched, mlockall=lambda flags: -1)
    assert result.policy == "SCHED_OTHER" and not result.memory_locked
    assert "real-time scheduling not permitted" in caplog.text
    assert "CPUSchedulingPolicy=fifo" in caplog.text and "memory not locked" in caplog.text


def test_on_refuses_to_run_without_fifo():
    with pytest.raises(RealtimeError, match="realtime = \"on\""):
        apply_realtime("on", 50, sched=FakeSched(permitted=False), mlockall=lambda flags: 0)


def test_a_policy_given_by_systemd_is_kept():
    sched = FakeSched(policy=FakeSched.SCHED_FIFO, priority=80)
    result = apply_realtime("auto", 50, sched=sched, mlockall=lambda flags: 0)
    assert sched.calls == [] and (result.policy, result.priority) == ("SCHED_FIFO", 80)
    assert "already SCHED_FIFO priority 80" in result.said[0]


def test_off_touches_nothing():
    sched = FakeSched()
    result = apply_realtime("off", 50, sched=sched,
                            mlockall=lambda flags: pytest.fail("mlockall called"))
    assert sched.calls == [] and result.said == [] and result.policy == "SCHED_OTHER"


def test_the_config_keys(tmp_path):
    source = (os.path.dirname(__file__) + "/../../configs/ni-f450.toml")
    text = open(source).read().replace('realtime = "auto"', 'realtime = "always"')
    text = text.replace('file = "airframes/f450.toml"',
                        f'file = "{os.path.abspath(os.path.dirname(source))}/airframes/f450.toml"')
    path = tmp_path / "bad.toml"
    path.write_text(text)
    with pytest.raises(ConfigError) as caught:
        load_config(path)
    assert caught.value.key == "loop.realtime" and caught.value.value == "always"
    assert load_config(source).loop.realtime == "auto"
    assert load_config(source).loop.realtime_priority == 50


def test_memory_is_locked_on_fault_so_untouched_reservations_stay_unbacked():
    from ni_mav.service.realtime import MCL_CURRENT, MCL_FUTURE, MCL_ONFAULT

    flags = []
    result = apply_realtime("auto", 50, sched=FakeSched(permitted=True),
                            mlockall=lambda f: flags.append(f) or 0)
    assert flags == [MCL_CURRENT | MCL_FUTURE | MCL_ONFAULT] and result.memory_locked

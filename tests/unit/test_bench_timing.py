"""ni_mav.bench.timing's pieces: the config copy, the statistics from a loop CSV, the load and the
scheduling helpers. The timing figures themselves are a benchmark's (tests/integration/
test_bench_smoke.py runs the bench end to end without asserting on them)."""

from __future__ import annotations

import os
import time

from ni_mav.bench.timing import (cpu_hogs, loop_statistics, process_cpu_seconds, rate_config,
                                 scheduling_policy)
from ni_mav.config import default_config_path, load_config
from ni_mav.records import LoopRow, Records


def test_rate_config_sets_the_rate_and_the_realtime_policy(tmp_path):
    copy = rate_config(default_config_path(), 500.0, tmp_path / "a.toml", realtime="off")
    config = load_config(copy)
    assert config.loop.rate_hz == 500.0 and config.loop.realtime == "off"
    assert load_config(rate_config(default_config_path(), 250.0, tmp_path / "b.toml")).loop.realtime \
        == load_config(default_config_path()).loop.realtime


def test_rate_config_adds_realtime_to_a_config_without_the_key(tmp_path):
    text = default_config_path().read_text()
    lines = [line for line in text.splitlines() if not line.strip().startswith("realtime =")]
    source = tmp_path / "src.toml"
    source.write_text("\n".join(lines) + "\n")
    airframe = load_config(default_config_path()).airframe
    copy = rate_config(source, 250.0, tmp_path / "c.toml", realtime="on")
    assert load_config(copy).loop.realtime == "on"
    assert load_config(copy).airframe.mass == airframe.mass   # the installed airframes/ file


def _row(t: float, boot_ms: float, state: str = "ACTIVE") -> LoopRow:
    return LoopRow(t=t, state=state, attitude=(0.0, 0.0, boot_ms * 1e-6), reference=(0.0,) * 3,
                   torque=(0.0,) * 3, filter_state=(0.0,) * 3, thrust=0.4, period=0.004,
                   latency=0.0003, overrun=False, boot_ms=boot_ms)


def test_loop_statistics_count_sample_gaps_and_deadline_ticks(tmp_path):
    records = Records.open(tmp_path, tlog=False)
    boots = [1000, 1004, 1008, 1008, 1012, 1024, 1028]     # one reused sample, one 12 ms gap
    for k, boot in enumerate(boots):
        records.record_row(_row(k * 0.004, float(boot)))
    records.record_row(_row(0.03, 2000.0, state="STANDBY"))  # other states are not counted
    records.close()
    stats = loop_statistics(next(tmp_path.glob("*.csv")), 250.0)
    assert stats["ticks"] == len(boots)
    assert stats["deadline_ticks"] == 1 and stats["sample_gaps"] == 1


def test_scheduling_policy_and_cpu_of_this_process():
    assert scheduling_policy(os.getpid()) in ("SCHED_OTHER", "SCHED_FIFO", "SCHED_RR",
                                              "SCHED_BATCH", "SCHED_IDLE")
    assert process_cpu_seconds(os.getpid()) > 0.0


def test_cpu_hogs_spin_and_are_gone_afterwards():
    with cpu_hogs(1) as hogs:
        time.sleep(0.5)
        spent = process_cpu_seconds(hogs[0].pid)
        assert spent is not None and spent > 0.0
    assert all(hog.poll() is not None for hog in hogs)



def test_no_hogs_is_a_plain_block():
    with cpu_hogs(0) as hogs:
        assert hogs == []

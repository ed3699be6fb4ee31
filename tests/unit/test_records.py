"""Records: the .tlog reads back with mavlogdump.py; the CSV has the documented columns."""

import math
import subprocess
import sys
from pathlib import Path

import pytest
from pymavlink import mavutil
from pymavlink.dialects.v20 import common as mavlink

from ni_mav.records import CSV_COLUMNS, LoopCsvWriter, LoopRow, Records, TlogWriter, read_loop_csv

MAVLOGDUMP = Path(sys.executable).parent / "mavlogdump.py"


def write_tlog(path: Path) -> None:
    clock = iter(1.7e9 + 0.004 * i for i in range(100))
    tlog = TlogWriter(path, clock=lambda: next(clock))
    autopilot = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
    companion = mavlink.MAVLink(None, srcSystem=1, srcComponent=191)
    for i in range(5):
        tlog.write(autopilot.attitude_encode(i * 4, 0.1 * i, 0.0, 0.0, 0.0, 0.0, 0.0).pack(autopilot))
        tlog.write(companion.set_actuator_control_target_encode(
            i, 0, 1, 1, [0.01 * i, 0, 0, 0.36, 0, 0, 0, 0]).pack(companion))
    tlog.close()


def test_tlog_is_read_by_mavlogdump(tmp_path):
    path = tmp_path / "run.tlog"
    write_tlog(path)
    result = subprocess.run([sys.executable, str(MAVLOGDUMP), str(path)], capture_output=True,
                            text=True, timeout=60)
    assert result.returncode == 0, result.stderr
    lines = result.stdout.splitlines()
    assert sum("ATTITUDE {" in line for line in lines) == 5
    assert sum("SET_ACTUATOR_CONTROL_TARGET {" in line for line in lines) == 5
    assert "roll : 0.4" in result.stdout


def test_tlog_timestamps_read_back_with_mavutil(tmp_path):
    path = tmp_path / "run.tlog"
    write_tlog(path)
    log = mavutil.mavlink_connection(str(path))
    stamps = []
    while (msg := log.recv_match()) is not None:
        stamps.append(msg._timestamp)
    assert len(stamps) == 10
    assert stamps[0] == 1.7e9 and abs(stamps[-1] - (1.7e9 + 0.036)) < 1e-5


def test_loop_csv_columns_and_values(tmp_path):
    writer = LoopCsvWriter(tmp_path / "loop.csv")
    writer.write(LoopRow(0.004, "ACTIVE", (0.1, -0.2, 3.1), (0.0, 0.0, 3.0), (0.5, -0.25, 0.01),
                         (0.1, 0.2, 0.3), 0.36, 0.004, 0.0011, False))
    writer.write(LoopRow(0.012, "STANDBY", (math.nan,) * 3, (math.nan,) * 3, (0, 0, 0), (0, 0, 0),
                         0.36, 0.008, math.nan, True))
    writer.close()
    header = (tmp_path / "loop.csv").read_text().splitlines()[0].split(",")
    assert tuple(header) == CSV_COLUMNS
    for column in ("t", "state", "roll", "pitch", "yaw", "ref_roll", "ref_pitch", "ref_yaw",
                   "torque_x", "torque_y", "torque_z", "v_x", "v_y", "v_z", "thrust", "period",
                   "latency", "overrun", "boot_ms", "i_x", "i_y", "i_z"):
        assert column in header
    data = read_loop_csv(tmp_path / "loop.csv")
    assert data["state"] == ["ACTIVE", "STANDBY"]
    assert data["yaw"][0] == 3.1 and math.isnan(data["roll"][1])
    assert data["torque_y"][0] == -0.25 and data["latency"][0] == 0.0011
    assert data["overrun"] == [0.0, 1.0]


def test_records_open_in_a_new_directory(tmp_path):
    records = Records.open(tmp_path / "new" / "dir", stem="flight")
    assert [p.name for p in records.paths()] == ["flight.tlog", "flight.csv"]
    records.record_packet(b"\xfd")
    records.close()
    assert (tmp_path / "new" / "dir" / "flight.tlog").stat().st_size == 9
    assert Records.open(None).paths() == []
    only_csv = Records.open(tmp_path / "x", tlog=False, stem="s")
    assert [p.name for p in only_csv.paths()] == ["s.csv"]
    only_csv.close()


def test_records_are_flushed_within_the_interval(tmp_path):
    from ni_mav.records import FLUSH_INTERVAL_S

    records = Records.open(tmp_path, stem="flush")
    records.record_packet(b"\xfd" + b"\x00" * 20)
    assert records.flush_due(100.0)
    size = (tmp_path / "flush.tlog").stat().st_size
    assert size == 8 + 21                                  # on disk without a close
    records.record_packet(b"\xfd" + b"\x00" * 20)
    assert not records.flush_due(100.0 + FLUSH_INTERVAL_S / 2)
    assert records.flush_due(100.0 + FLUSH_INTERVAL_S)
    assert (tmp_path / "flush.tlog").stat().st_size == 2 * (8 + 21)
    records.close()


def test_flush_cost_bench_flushes_once_per_interval(tmp_path):
    from ni_mav.bench.timing import records_flush_cost

    cost = records_flush_cost(tmp_path, rate_hz=250.0, seconds=1.0)
    interval, period = cost["flush_interval_s"], 1.0 / 250.0
    # the first tick at or after each interval flushes: every ceil(interval / period) ticks
    assert cost["flushes"] == math.ceil(250.0 / math.ceil(interval / period - 1e-9))
    assert 0.0 < cost["flush_p50_s"] <= cost["flush_max_s"]


def csv_row(k: int) -> LoopRow:
    return LoopRow(t=0.004 * k, state="ACTIVE", attitude=(0.1, 0.0, 0.0), reference=(0.0,) * 3,
                   torque=(0.0,) * 3, filter_state=(0.0,) * 3, thrust=0.5, period=0.004,
                   latency=0.0003, overrun=False, boot_ms=float(1000 + 4 * k))


def test_csv_rows_are_formatted_at_the_flush_and_none_is_lost_on_close(tmp_path):
    """Rows wait in memory until the flush (what a SIGKILL can lose: the rows since the last
    flush); close (SIGTERM, end of a run) writes every pending row."""
    writer = LoopCsvWriter(tmp_path / "loop.csv")
    for k in range(3):
        writer.write(csv_row(k))
    assert len((tmp_path / "loop.csv").read_text().splitlines()) <= 1      # no row on disk yet
    writer.flush()
    assert len(read_loop_csv(tmp_path / "loop.csv")["t"]) == 3
    for k in range(3, 7):
        writer.write(csv_row(k))
    writer.close()
    columns = read_loop_csv(tmp_path / "loop.csv")
    assert columns["boot_ms"] == [1000.0 + 4 * k for k in range(7)]
    writer.write(csv_row(7))                                  # after close: ignored, no error


# ------------------------------------------------------------------ a full disk (/dev/full)
def _row(k: int) -> LoopRow:
    return LoopRow(t=k * 0.004, state="ACTIVE", attitude=(0.0, 0.0, 0.0), reference=(0.0,) * 3,
                   torque=(0.0,) * 3, filter_state=(0.0,) * 3, thrust=0.4, period=0.004,
                   latency=0.0003, overrun=False, boot_ms=float(k))


def test_a_full_disk_is_said_once_counted_and_never_raises(caplog):
    """/dev/full accepts the open and refuses every write with ENOSPC: a real full device."""
    records = Records(tlog=TlogWriter("/dev/full"), csv=LoopCsvWriter("/dev/full"))
    with caplog.at_level("ERROR"):
        for k in range(3000):                       # ~12 s at 250 Hz, far beyond one buffer
            records.record_row(_row(k))
            records.record_packet(bytes(40))
            records.record_packet(bytes(30))
            records.flush_due(k * 0.004)
        records.close()
    said = [r for r in caplog.records if "records: cannot write /dev/full" in r.getMessage()]
    assert len(said) == 2                           # once per file
    assert "No space left on device" in said[0].getMessage()
    lost = records.lost()
    assert lost["tlog_packets"] == 6000 - records.tlog.packets and lost["tlog_packets"] > 5900
    assert lost["csv_rows"] == 3000 - records.csv.rows and lost["csv_rows"] > 2900


def test_records_that_write_fine_lose_nothing(tmp_path):
    records = Records.open(tmp_path)
    for k in range(100):
        records.record_row(_row(k))
        records.record_packet(bytes(40))
    records.close()
    assert records.lost() == {"tlog_packets": 0, "csv_rows": 0}


# ------------------------------------------------------------------ size cap and rotation
def _fill(records: Records, ticks: int) -> None:
    mav = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
    for k in range(ticks):
        records.record_row(_row(k))
        records.record_packet(mav.attitude_encode(k, 0.1, 0.0, 0.0, 0, 0, 0).pack(mav))
        records.flush_due(k * 0.004)


def test_files_past_the_size_cap_go_on_in_parts_and_nothing_is_lost(tmp_path):
    records = Records.open(tmp_path, stem="ni-mav-run", max_file_bytes=20_000)
    _fill(records, 2000)
    records.close()
    tlogs = [p for p in records.written() if p.suffix == ".tlog"]
    csvs = [p for p in records.written() if p.suffix == ".csv"]
    assert set(tlogs) == set(tmp_path.glob("ni-mav-run*.tlog"))
    assert set(csvs) == set(tmp_path.glob("ni-mav-run*.csv"))
    assert len(tlogs) >= 3 and len(csvs) >= 3            # ~72 kB of tlog, ~160 kB of CSV
    assert [p.name for p in tlogs[:3]] == ["ni-mav-run.tlog", "ni-mav-run-001.tlog",
                                           "ni-mav-run-002.tlog"]
    assert all(p.stat().st_size < 20_000 + 1_000 for p in tlogs[:-1])
    times = []
    for part in tlogs:                      # every part is a tlog on its own
        log = mavutil.mavlink_connection(str(part))
        while (message := log.recv_match(type="ATTITUDE")) is not None:
            times.append(message.time_boot_ms)
    assert times == list(range(2000))
    rows = [b for part in csvs for b in read_loop_csv(part)["boot_ms"]]
    assert rows == [float(k) for k in range(2000)]


def test_keep_files_deletes_the_oldest_records_but_never_the_current_ones(tmp_path):
    import os
    import time as clock

    for k in range(4):                      # four older runs
        for suffix in (".tlog", ".csv"):
            old = tmp_path / f"ni-mav-2026010{k}-000000{suffix}"
            old.write_text("x")
            os.utime(old, (clock.time() - 1000 + k, clock.time() - 1000 + k))
    records = Records.open(tmp_path, stem="ni-mav-run", keep_files=3)
    _fill(records, 10)
    records.close()
    names = sorted(p.name for p in tmp_path.iterdir())
    assert names == ["ni-mav-20260102-000000.csv", "ni-mav-20260102-000000.tlog",
                     "ni-mav-20260103-000000.csv", "ni-mav-20260103-000000.tlog",
                     "ni-mav-run.csv", "ni-mav-run.tlog"]


def test_the_log_size_keys_are_read_and_checked(tmp_path):
    from ni_mav.config import default_config_path, load_config
    from ni_mav.errors import ConfigError

    text = default_config_path().read_text().replace(
        'file = "airframes/', f'file = "{default_config_path().parent}/airframes/')
    good = tmp_path / "good.toml"
    good.write_text(text.replace("max_file_mb = 0 ", "max_file_mb = 50 ")
                    .replace("keep_files = 0 ", "keep_files = 20 "))
    log = load_config(good, certify=False).log
    assert log.max_file_mb == 50.0 and log.keep_files == 20
    bad = tmp_path / "bad.toml"
    bad.write_text(text.replace("max_file_mb = 0 ", "max_file_mb = -1 "))
    with pytest.raises(ConfigError, match=r"log\.max_file_mb = -1"):
        load_config(bad, certify=False)


def test_a_part_that_cannot_be_opened_is_counted_not_raised(tmp_path, caplog):
    records = Records.open(tmp_path, stem="ni-mav-run", max_file_bytes=5_000)
    (tmp_path / "ni-mav-run-001.tlog").mkdir()     # the next tlog part cannot be created
    with caplog.at_level("ERROR"):
        _fill(records, 400)
    records.close()
    assert records.lost()["tlog_packets"] > 0 and records.lost()["csv_rows"] == 0
    assert any("cannot write" in r.getMessage() and "ni-mav-run-001.tlog" in r.getMessage()
               for r in caplog.records)

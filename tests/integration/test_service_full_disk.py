"""A log disk that fills up mid-flight: the service keeps flying, says so once per file, and
counts what it could not write (a real 256 kB tmpfs as the log directory, the real SITL)."""

from __future__ import annotations

import subprocess

import pytest

from ni_mav.config import default_config_path, load_config
from ni_mav.service.testing import engaged_for, fly
from sitl.testing import running_sitl

pytestmark = pytest.mark.integration


@pytest.fixture
def small_disk(tmp_path):
    disk = tmp_path / "disk"
    disk.mkdir()
    mounted = subprocess.run(["mount", "-t", "tmpfs", "-o", "size=256k", "tmpfs", str(disk)],
                             capture_output=True, text=True)
    if mounted.returncode != 0:
        pytest.skip(f"mounting a tmpfs needs root with CAP_SYS_ADMIN ({mounted.stderr.strip()}); "
                    "tests/unit/test_records.py covers the writers on /dev/full")
    try:
        yield disk
    finally:
        subprocess.run(["umount", str(disk)], check=False)


def test_a_log_disk_that_fills_mid_flight_does_not_stop_the_flight(small_disk, caplog):
    config = load_config(default_config_path())
    with caplog.at_level("ERROR"), running_sitl(truth_log=False) as vehicle:
        flight = fly(config, vehicle.companion_url, log_dir=small_disk, timeout=40,
                     until=lambda s: engaged_for(s) > 5.0)
    assert flight.reason == "condition met", flight.service.machine.history
    assert flight.report.loop["failsafes"] == 0
    lost = flight.report.records_lost
    assert lost["tlog_packets"] > 0 and lost["csv_rows"] > 0
    said = [r.getMessage() for r in caplog.records if "records: cannot write" in r.getMessage()]
    assert len(said) == 2 and all("No space left on device" in m for m in said)
    assert any(line.startswith("records not written (write error):")
               for line in flight.report.lines())
    print(f"measured: 256 kB log disk, 5 s ACTIVE: {lost['tlog_packets']} tlog packets and "
          f"{lost['csv_rows']} CSV rows not written, no failsafe")

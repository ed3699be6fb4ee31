"""``ni-mav bench fuzz`` (short version, 10,000 hostile datagrams): the real SITL and the real
service as separate processes, hostile traffic injected between them over loopback UDP."""

from __future__ import annotations

import json
import subprocess
import sys

import pytest

from ni_mav.bench.fuzz import KINDS

pytestmark = pytest.mark.integration


def test_ten_thousand_hostile_datagrams_neither_crash_the_service_nor_reach_the_wire(tmp_path):
    out = tmp_path / "fuzz.json"
    run = subprocess.run([sys.executable, "-m", "ni_mav", "bench", "fuzz", "--datagrams", "10000",
                          "--rate", "2000", "--json", str(out)],
                         capture_output=True, text=True, timeout=300)
    assert run.returncode == 0, run.stdout + run.stderr
    result = json.loads(out.read_text())
    assert result["datagrams"] >= 10_000 and set(result["by_kind"]) == set(KINDS)
    assert result["reached_active"] and result["crashes"] == 0 and result["exit_code"] == 0
    assert result["fuzzer_errors"] == {}
    assert result["commands_seen"] > 500 and result["bad_commands"] == {}
    link = result["service_counters"]["link"]
    # Each family of hostile input was seen and counted for what it is.
    for counter in ("bad_crc", "foreign", "dropped", "out_of_order", "time_jumps"):
        assert link[counter] > 0, counter
    assert result["tracking"]["active_rows"] > 0
    print(f"measured: {result['datagrams']} hostile datagrams at {result['rate_per_s']:.0f}/s: "
          f"bad_crc {link['bad_crc']}, foreign {link['foreign']}, dropped {link['dropped']}, "
          f"out_of_order {link['out_of_order']}, time_jumps {link['time_jumps']}; tracking RMS "
          f"{result['tracking']['rms_deg']:.2f} deg")


def test_on_a_signed_link_nothing_hostile_gets_past_the_signature_not_even_a_replay(tmp_path):
    out = tmp_path / "fuzz.json"
    run = subprocess.run([sys.executable, "-m", "ni_mav", "bench", "fuzz", "--datagrams", "4000",
                          "--rate", "2000", "--signed", "--json", str(out)],
                         capture_output=True, text=True, timeout=300)
    assert run.returncode == 0, run.stdout + run.stderr
    result = json.loads(out.read_text())
    assert result["signed"] and result["datagrams"] >= 4000 and result["by_kind"]["replay"] > 100
    assert result["crashes"] == 0 and result["bad_commands"] == {} and result["commands_seen"] > 200
    link = result["service_counters"]["link"]
    # Refused at the signature (unsigned, or a signed replay whose timestamp the link has passed),
    # or unparseable: nothing reached the identity filter, the range checks or the sample clock.
    assert link["unsigned_rejected"] >= result["by_kind"]["replay"]
    for counter in ("foreign", "dropped", "out_of_order", "time_jumps"):
        assert link[counter] == 0, (counter, link)
    assert result["tracking"]["active_rows"] > 0
    print(f"measured: signed link, {result['datagrams']} hostile datagrams "
          f"({result['by_kind']['replay']} signed replays): unsigned_rejected "
          f"{link['unsigned_rejected']}, bad_crc {link['bad_crc']}; tracking RMS "
          f"{result['tracking']['rms_deg']:.2f} deg")

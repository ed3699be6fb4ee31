"""``ni-mav check``: exit codes 0/1/2, the readable report and --json, run as a real process."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

from ni_mav.config import default_airframe_path, default_config_path

GOOD = {"kp": [31.0, 31.0, 14.6], "gamma": [3392.0, 3392.0, 1150.0], "phi": [0.03396, 0.03396, 0.0721]}


def check(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "ni_mav", "check", *args], capture_output=True,
                          text=True, timeout=120)


def write_config(directory: Path, controller: dict, extra: str = "") -> Path:
    lines = ["[airframe]", f'file = "{default_airframe_path()}"', "[controller]"]
    lines += [f"{key} = {json.dumps(value)}" for key, value in controller.items()]
    path = directory / "gains.toml"
    path.write_text("\n".join(lines) + "\n" + extra)
    return path


def test_default_config_is_certified():
    result = check(str(default_config_path()))
    assert result.returncode == 0, result.stdout + result.stderr
    out = result.stdout
    assert "verdict: CERTIFIED" in out
    for text in ("DC-gain condition", "SNI, continuous", "SNI, sampled", "sampled closed loop stable",
                 "roll:", "pitch:", "yaw:", "poles, continuous", "poles, sampled", "2% settling",
                 "clipped at", "+10 ms latency", "robustness (informative", "gain margin up",
                 "phase margin", "delay margin", "points stable; worst max |z|"):
        assert text in out, text
    assert "FAIL" not in out


def test_uncertified_gains_exit_1_and_name_the_failure(tmp_path):
    path = write_config(tmp_path, {**GOOD, "phi": [0.02, 0.03396, 0.0721]})
    result = check(str(path))
    assert result.returncode == 1
    assert "verdict: NOT CERTIFIED" in result.stdout
    assert "FAIL roll: phi*kp = 0.02 * 31 = 0.62 <= 1: the DC-gain condition phi_i kp_i > 1 fails" \
        in result.stdout


def test_sampled_instability_exits_1(tmp_path):
    path = write_config(tmp_path, {"kp": [300.0, 31.0, 14.6], "gamma": [240000.0, 3392.0, 1150.0],
                                   "phi": [1 / 270.0, 0.03396, 0.0721]})
    result = check(str(path))
    assert result.returncode == 1
    assert "FAIL roll: the sampled closed loop (250 Hz, 1 sample delay" in result.stdout


def test_config_error_exits_2(tmp_path):
    path = write_config(tmp_path, {**GOOD, "kd": 1.0})
    result = check(str(path))
    assert result.returncode == 2
    assert "config error" in result.stderr and "controller.kd" in result.stderr and str(path) in result.stderr
    assert result.stdout == ""


def test_missing_file_exits_2(tmp_path):
    result = check(str(tmp_path / "none.toml"))
    assert result.returncode == 2 and "none.toml" in result.stderr


def test_json_report(tmp_path):
    result = check(str(default_config_path()), "--json")
    assert result.returncode == 0
    report = json.loads(result.stdout)
    assert report["certified"] is True and report["failures"] == []
    assert report["gamma"] <= report["gamma_design_limit"]
    assert [axis["axis"] for axis in report["axes"]] == ["roll", "pitch", "yaw"]
    pole = report["loops"][0]["sampled_poles"][0]
    assert len(pole) == 2 and all(isinstance(part, float) for part in pole)
    assert report["axes"][0]["step_clipped"]["settling_time"] > 0
    margins = {m["loop"]: m for m in report["robustness"]}
    assert set(margins) == {"roll", "pitch", "yaw"}
    for key in ("gain_margin_up", "phase_margin_deg", "delay_margin_s", "box_stable",
                "box_worst_radius", "box_worst_point"):
        assert margins["roll"][key] is not None, key


def test_json_report_of_failing_gains(tmp_path):
    result = check(str(write_config(tmp_path, {**GOOD, "kp": [31.0, 31.0, 5.0]})), "--json")
    assert result.returncode == 1
    report = json.loads(result.stdout)
    assert report["certified"] is False and report["failures"][0].startswith("yaw:")


def test_full_gamma_is_checked_as_a_coupled_loop(tmp_path):
    gamma = [[3392.0, 300.0, 0.0], [300.0, 3392.0, 100.0], [0.0, 100.0, 1150.0]]
    result = check(str(write_config(tmp_path, {**GOOD, "gamma": gamma})))
    assert result.returncode == 0, result.stdout
    assert "coupled loop roll+pitch+yaw" in result.stdout


def test_help_teaches_what_is_checked():
    result = subprocess.run([sys.executable, "-m", "ni_mav", "check", "--help"], capture_output=True,
                            text=True, timeout=60)
    assert result.returncode == 0
    for text in ("phi_i kp_i > 1", "positive definite", "strictly negative imaginary",
                 "j[C(e^jw) - C(e^jw)^*] > 0", "one sample of computation delay", "exit status",
                 "--json"):
        assert text in result.stdout, text


def test_bad_usage_exits_2():
    result = check()
    assert result.returncode == 2 and "config" in result.stderr

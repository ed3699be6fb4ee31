"""``ni-mav check``: exit codes 0/1/2, the readable report and --json.

The default config's check and the usage error run as real processes (the entry point, exit
codes); the rest call the same ``ni_mav.cli.main`` in this process, which saves a second of
imports per case."""

from __future__ import annotations

import contextlib
import io
import json
import subprocess
import sys
from pathlib import Path
from types import SimpleNamespace


from ni_mav.cli import main

from ni_mav.config import default_airframe_path, default_config_path

GOOD = {"kp": [31.0, 31.0, 14.6], "gamma": [3392.0, 3392.0, 1150.0], "phi": [0.03396, 0.03396, 0.0721]}


def check_process(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "ni_mav", "check", *args], capture_output=True,
                          text=True, timeout=120)


def check(*args: str) -> SimpleNamespace:
    """``ni-mav check ARGS`` in this process: exit code, stdout and stderr as a process has them."""
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        try:
            code = main(["check", *args])
        except SystemExit as exit_:                        # argparse's usage errors
            code = exit_.code
    return SimpleNamespace(returncode=code, stdout=out.getvalue(), stderr=err.getvalue())


def write_config(directory: Path, controller: dict, extra: str = "") -> Path:
    lines = ["[airframe]", f'file = "{default_airframe_path()}"', "[controller]"]
    lines += [f"{key} = {json.dumps(value)}" for key, value in controller.items()]
    path = directory / "gains.toml"
    path.write_text("\n".join(lines) + "\n" + extra)
    return path


def test_default_config_is_certified():
    result = check_process(str(default_config_path()))
    assert result.returncode == 0, result.stdout + result.stderr
    out = result.stdout
    assert "verdict: CERTIFIED" in out
    for text in ("DC-gain condition", "SNI, continuous", "SNI, sampled", "sampled closed loop stable",
                 "roll:", "pitch:", "yaw:", "poles, continuous", "poles, sampled", "2% settling",
                 "clipped at", "+10 ms latency", "robustness (informative", "gain margin up",
                 "phase margin", "delay margin", "points stable; worst max |z|",
                 "loop: torque (actuator mode)"):
        assert text in out, text
    certificate, _, rates = out.partition("rates mode (the service picks it")
    assert "FAIL" not in certificate
    # [output] mode = "auto": the rates loop the service flies on PX4 v1.14+ and ArduPilot,
    # informative (exit 0 above): these torque-loop gains fail ArduCopter's default yaw loop.
    assert "[pass] px4 default rate loop: max |z| = 0.998" in rates
    assert "[FAIL] ardupilot default rate loop: max |z| = 1.004" in rates and "(yaw)" in rates


def test_the_shipped_rates_configs_are_certified_on_their_autopilots_rate_loop():
    for name, flavour in (("ni-f450-rates.toml", "px4"), ("ni-f450-ardupilot.toml", "ardupilot")):
        result = check(str(default_config_path().parent / name))
        assert result.returncode == 0, result.stdout + result.stderr
        assert f"loop: rates: the NI law through the {flavour} rate loop at 250 Hz" in result.stdout
        assert "the " + flavour + " defaults the project's SITL emulates" in result.stdout
        assert "FAIL" not in result.stdout and "verdict: CERTIFIED" in result.stdout


def test_the_px4_rates_gains_are_refused_on_ardupilots_rate_loop():
    """Tuned through PX4's rate loop, they are unstable through ArduCopter's (its lightly damped
    yaw loop limit-cycles even with a yaw kp of 1.2: tests/integration/test_rates_certificate.py)."""
    result = check(str(default_config_path().parent / "ni-f450-rates.toml"), "--autopilot", "ardupilot")
    assert result.returncode == 1
    assert ("FAIL yaw: the sampled closed loop (250 Hz, 1 sample delay, motor lag 0.03 s, through "
            "the ardupilot rate loop at 250 Hz) is unstable") in result.stdout


def test_a_saved_parameter_file_is_the_loop_certified(tmp_path):
    params = tmp_path / "copter.parm"
    params.write_text("ATC_RAT_RLL_P,0.135\nATC_RAT_YAW_P,0.18\nSCHED_LOOP_RATE,400\n")
    result = check(str(default_config_path().parent / "ni-f450-ardupilot.toml"),
                   "--autopilot-params", str(params), "--json")
    assert result.returncode == 0, result.stdout + result.stderr
    report = json.loads(result.stdout)
    assert report["output_mode"] == "rates" and report["rate_loop"]["flavour"] == "ardupilot"
    assert report["rate_loop"]["rate_hz"] == 400.0 and report["rate_loop_ticks"] == 2
    assert report["rate_loop"]["sources"]["ATC_RAT_YAW_P"] == "file"
    assert report["rate_loop"]["sources"]["ATC_RAT_PIT_P"] == "default"
    text = check(str(default_config_path().parent / "ni-f450-ardupilot.toml"),
                 "--autopilot-params", str(params)).stdout
    assert "modelled at 500 Hz (2 autopilot tick(s) per loop period; the vehicle's 400 Hz rounded)" in text
    assert "3 of 26 parameters from the file; defaults for ATC_ANG_PIT_P" in text


def test_a_parameter_file_of_the_other_autopilot_is_a_config_error(tmp_path):
    params = tmp_path / "vehicle.params"
    params.write_text("1\t1\tMC_ROLLRATE_P\t0.15\t9\n")
    result = check(str(default_config_path()), "--autopilot-params", str(params), "--autopilot",
                   "ardupilot")
    assert result.returncode == 2
    assert "--autopilot = 'ardupilot': expected px4 (the file holds px4 parameters)" in result.stderr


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
    result = check_process()
    assert result.returncode == 2 and "config" in result.stderr

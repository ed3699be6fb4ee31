"""``ni-mav sim``: a real subprocess run, its table and plot, JSON output and exit codes."""

from __future__ import annotations

import re

import json
import math
import subprocess
import sys

import pytest

from ni_mav.cli import main
from sitl.harness.scenarios import SCENARIOS

PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"


def test_subprocess_run_prints_metrics_and_writes_a_png(default_config_path, repo_root, tmp_path):
    plot = tmp_path / "tmp" / "x.png"
    result = subprocess.run(
        [sys.executable, "-m", "ni_mav", "sim", str(default_config_path), "--scenario", "roll-step",
         "--plot", str(plot)],
        cwd=tmp_path, capture_output=True, text=True, timeout=120)
    assert result.returncode == 0, result.stderr
    out = result.stdout
    for column in ("rise [s]", "settle 2% [s]", "overshoot [%]", "ss err [deg]", "RMS err [deg]"):
        assert column in out
    roll_row = next(line for line in out.splitlines() if line.strip().startswith("roll (step)"))
    numbers = [float(cell) for cell in roll_row.split()[2:]]
    assert len(numbers) == 7 and all(math.isfinite(n) for n in numbers)
    assert str(plot) in out
    data = plot.read_bytes()
    assert data[:8] == PNG_SIGNATURE and len(data) > 10_000


def test_default_plot_path_is_in_the_current_directory(default_config_path, tmp_path, monkeypatch,
                                                       capsys):
    monkeypatch.chdir(tmp_path)
    code = main(["sim", str(default_config_path), "--scenario", "disturbance-impulse",
                 "--duration", "1.0"])
    assert code == 0
    assert (tmp_path / "sim-disturbance-impulse.png").read_bytes()[:8] == PNG_SIGNATURE
    assert "sim-disturbance-impulse.png" in capsys.readouterr().out


def test_json_and_npz_outputs(default_config_path, tmp_path, capsys):
    report_path, npz_path = tmp_path / "m.json", tmp_path / "t.npz"
    code = main(["sim", str(default_config_path), "--scenario", "disturbance-step", "--no-plot",
                 "--json", str(report_path), "--npz", str(npz_path), "--rig", "gimbal"])
    assert code == 0
    report = json.loads(report_path.read_text())
    assert report["scenario"] == "disturbance-step" and report["diverged"] is False
    assert report["plot"] is None and not list(tmp_path.glob("*.png"))
    roll = report["metrics"]["roll"]
    assert roll["kind"] == "disturbance" and roll["steady_state_error"] > 0.0
    assert set(report["metrics"]) == {"roll", "pitch", "yaw"}
    assert npz_path.stat().st_size > 1000


def test_unknown_scenario_exits_2_with_the_names(default_config_path, capsys):
    code = main(["sim", str(default_config_path), "--scenario", "loop-the-loop"])
    assert code == 2
    err = capsys.readouterr().err
    assert "loop-the-loop" in err
    for name in SCENARIOS:
        assert name in err


def test_list_needs_no_config(capsys):
    assert main(["sim", "--list"]) == 0
    out = capsys.readouterr().out
    for name, scenario in SCENARIOS.items():
        assert name in out and scenario.description in out


def test_config_error_exits_2(tmp_path, capsys):
    assert main(["sim", str(tmp_path / "missing.toml"), "--scenario", "roll-step"]) == 2
    assert "missing.toml" in capsys.readouterr().err


def test_a_diverging_run_exits_1(default_config_path, repo_root, tmp_path, capsys):
    text = default_config_path.read_text()
    airframe = (repo_root / "configs" / "airframes" / "f450.toml").as_posix()
    text = text.replace('file = "airframes/f450.toml"', f'file = "{airframe}"', 1)
    text = re.sub(r"(?m)^phi = \[[^\]]*\]", "phi = [0.01, 0.01, 0.14]", text, count=1)
    text = text.replace("allow_uncertified = false", "allow_uncertified = true", 1)
    assert "phi = [0.01, 0.01, 0.14]" in text and "allow_uncertified = true" in text
    config = tmp_path / "unstable.toml"
    config.write_text(text)
    code = main(["sim", str(config), "--scenario", "roll-step", "--no-plot", "--duration", "8"])
    captured = capsys.readouterr()
    assert code == 1
    assert "DIVERGED" in captured.err


@pytest.mark.parametrize("bad", ["0", "-1", "nan"])
def test_bad_duration_exits_2(default_config_path, bad, capsys):
    assert main(["sim", str(default_config_path), "--duration", bad]) == 2


def test_long_runs_show_progress_on_stderr(default_config_path, monkeypatch, capsys):
    from ni_mav.commands import sim

    monkeypatch.setattr(sim, "PROGRESS_AFTER_S", 0.0)
    assert main(["sim", str(default_config_path), "--no-plot", "--duration", "0.5"]) == 0
    captured = capsys.readouterr()
    assert "simulating... 100 %" in captured.err and "simulating" not in captured.out


@pytest.mark.parametrize("source, code, says", [
    ("estimator", 1, "attitude from the estimator (PX4 attitude_estimator_q"),
    ("external", 0, "attitude from the external source (0.1 deg noise, 10 ms latency"),
])
def test_a_gyro_dying_mid_run_and_the_attitude_source(default_config_path, tmp_path, capsys,
                                                      source, code, says):
    """The gyro dies 1 s into the roll step's hold, 9 s flown: the NI law is lost with the
    estimator's attitude (exit 1, DIVERGED: 5.4 s after, measured) and flies on with an external
    one."""
    result = main(["sim", str(default_config_path), "--no-plot", "--duration", "9",
                   "--attitude-source", source, "--fault", "gyro_dead@1"])
    out = capsys.readouterr()
    assert result == code, out.out + out.err
    assert says in out.out and "fault event(s) from" in out.out and "--fault" in out.out
    assert ("DIVERGED" in out.err) == (code == 1)


def test_a_bad_fault_spec_is_a_config_error(default_config_path, capsys):
    assert main(["sim", str(default_config_path), "--no-plot", "--fault", "gyro_dead@x"]) != 0
    assert "gyro_dead@x" in capsys.readouterr().err

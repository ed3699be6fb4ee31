"""``ni-mav tune --peer px4``: PX4's cascade tuned by the NI tuner's objective; its .params file."""

from __future__ import annotations

import json

import numpy as np
import pytest

from ni_mav.analysis.rate_loop_params import rate_loop_from_params, read_param_file
from ni_mav.bench import px4_tuner, tuner
from ni_mav.bench.control import build_controller, px4_tuned_params_path
from ni_mav.cli import main
from ni_mav.config import default_config_path, load_config
from ni_mav.control import px4_cascade as px4


def test_the_search_is_centred_on_px4s_defaults_and_spans_a_factor_of_four_each_way():
    group = tuner.AxisGroup("roll+pitch", (0, 1))
    centre = px4_tuner.gains_at([0.5] * 4, group, px4_tuner.Px4Gains())
    assert centre == px4_tuner.Px4Gains()
    high = px4_tuner.gains_at([1.0] * 4, group, px4_tuner.Px4Gains())
    assert high.rate_p[:2] == pytest.approx(np.array(px4.PX4_RATE_P[:2]) * 4.0)
    assert high.rate_p[2] == px4.PX4_RATE_P[2]                    # yaw untouched by this group
    assert px4_tuner.searched(tuner.AxisGroup("yaw", (2,))) == ("attitude_gain", "rate_p", "rate_i")


def test_the_params_file_is_what_qgroundcontrol_and_check_read(tmp_path):
    gains = px4_tuner.Px4Gains(attitude_gain=(7.0, 7.0, 3.0), rate_p=(0.2, 0.2, 0.3))
    path = tmp_path / "px4.params"
    px4_tuner.write_params(path, gains, "tuned here\nsecond line")
    flavour, params = read_param_file(path)
    assert flavour == "px4"
    assert params["MC_ROLL_P"] == 7.0 and params["MC_YAWRATE_P"] == 0.3
    assert px4_tuner.read_params(path) == gains
    assert path.read_text().startswith("# tuned here\n# second line\n")
    # `ni-mav check --autopilot-params` reads it as the vehicle's rate loop.
    assert rate_loop_from_params(flavour, params, source="file").p == (0.2, 0.2, 0.3)


def test_the_bench_flies_the_shipped_tuned_gains():
    config = load_config(default_config_path(), certify=False)
    cascade = build_controller("px4-tuned", config, 250.0, 1000.0)
    shipped = px4_tuner.read_params(px4_tuned_params_path())
    assert shipped != px4_tuner.Px4Gains()                        # really tuned
    assert cascade.attitude_control.proportional_gain == pytest.approx(shipped.attitude_gain)


def test_peer_tuning_writes_gains_no_worse_than_px4s_defaults(tmp_path):
    out, report = tmp_path / "peer.params", tmp_path / "peer.json"
    assert main(["tune", str(default_config_path()), "--peer", "px4", "--budget", "6",
                 "--out", str(out), "--json", str(report)]) == 0
    data = json.loads(report.read_text())
    assert px4_tuner.read_params(out).params() == pytest.approx(data["tuned"])
    for group in data["groups"]:
        assert group["best_cost"] <= group["start_cost"]
        assert group["harness_runs"] <= 3           # budget 6 over two groups

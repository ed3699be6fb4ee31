"""The autopilot's rate loop from its parameters: names, defaults, sources and the two file
formats users save (QGroundControl's PX4 .params, ArduPilot's .parm)."""

from __future__ import annotations

import pytest

from ni_mav.analysis.rate_loop import default_rate_loop
from ni_mav.analysis.rate_loop_params import (rate_loop_from_params, rate_loop_param_names,
                                              read_param_file)
from ni_mav.errors import ConfigError

QGC_PARAMS = """\
# Onboard parameters for Vehicle 1
#
# Vehicle-Id Component-Id Name Value Type
1\t1\tIMU_DGYRO_CUTOFF\t25.000000000000000000\t9
1\t1\tIMU_GYRO_CUTOFF\t40.000000000000000000\t9
1\t1\tIMU_GYRO_RATEMAX\t1000\t6
1\t1\tMC_ROLLRATE_P\t0.180000007152557373\t9
1\t1\tMC_ROLLRATE_K\t0.800000011920928955\t9
1\t1\tMC_PITCHRATE_P\t0.180000007152557373\t9
1\t1\tMPC_THR_HOVER\t0.3\t9
"""

ARDUPILOT_PARM = """\
# saved by MAVProxy
ATC_RAT_RLL_P,0.12
ATC_RAT_PIT_P 0.125
ATC_RAT_YAW_FLTE,2
SCHED_LOOP_RATE,400
INS_GYRO_FILTER,30
"""


def test_a_qgc_params_file_is_px4_and_its_values_are_used(tmp_path):
    path = tmp_path / "vehicle.params"
    path.write_text(QGC_PARAMS)
    flavour, params = read_param_file(path)
    assert flavour == "px4" and params["MC_ROLLRATE_K"] == pytest.approx(0.8)
    loop = rate_loop_from_params(flavour, params, source="file")
    assert loop.rate_hz == 1000.0 and loop.gyro_cutoff_hz == 40.0 and loop.dgyro_cutoff_hz == 25.0
    assert loop.p == pytest.approx((0.18, 0.18, 0.2))           # yaw P absent: PX4's default
    assert loop.proportional[0] == pytest.approx(0.8 * 0.18)
    assert loop.sources["MC_ROLLRATE_P"] == "file" and loop.sources["MC_YAWRATE_P"] == "default"


def test_an_ardupilot_parm_file_in_either_separator(tmp_path):
    path = tmp_path / "copter.parm"
    path.write_text(ARDUPILOT_PARM)
    flavour, params = read_param_file(path)
    assert flavour == "ardupilot"
    loop = rate_loop_from_params(flavour, params, source="file")
    assert loop.p == pytest.approx((0.12, 0.125, 0.18)) and loop.filter_error_hz[2] == 2.0
    assert loop.rate_hz == 400.0 and loop.gyro_cutoff_hz == 30.0
    assert loop.angle_p == pytest.approx((4.5, 4.5, 4.5))       # ATC_ANG_*: defaults
    assert loop.sources["ATC_ANG_RLL_P"] == "default"


def test_without_parameters_the_loop_is_the_autopilots_defaults():
    for flavour in ("px4", "ardupilot"):
        loop = rate_loop_from_params(flavour, {})
        emulated = default_rate_loop(flavour)
        assert loop.p == emulated.p and loop.i == emulated.i and loop.d == emulated.d
        assert set(loop.sources.values()) == {"default"}
        assert set(loop.sources) == set(rate_loop_param_names(flavour))
    assert rate_loop_from_params("px4", {"IMU_GYRO_RATEMAX": 0}).rate_hz == 1000.0   # native


def test_non_finite_or_negative_values_fall_back_to_the_default():
    loop = rate_loop_from_params("px4", {"MC_ROLLRATE_P": float("nan"), "MC_PITCHRATE_P": -1.0})
    assert loop.p[:2] == (0.15, 0.15)
    assert loop.sources["MC_ROLLRATE_P"] == loop.sources["MC_PITCHRATE_P"] == "default"


def test_a_bad_line_names_the_file_and_the_line(tmp_path):
    path = tmp_path / "broken.parm"
    path.write_text("ATC_RAT_RLL_P,0.1\nthis is not a parameter\n")
    with pytest.raises(ConfigError, match=r"broken.parm:2: line = 'this is not a parameter': expected a parameter line"):
        read_param_file(path)


def test_a_file_without_rate_loop_parameters_is_refused(tmp_path):
    path = tmp_path / "other.parm"
    path.write_text("MPC_THR_HOVER,0.3\n")
    with pytest.raises(ConfigError, match="rate-loop parameters = .none of 1 parameters.: expected PX4.s"):
        read_param_file(path)
    with pytest.raises(ConfigError, match="expected a readable file"):
        read_param_file(tmp_path / "missing.parm")

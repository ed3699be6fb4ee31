"""SITL configuration (sitl.config, configs/sitl-f450.toml): defaults, units and error paths."""

from __future__ import annotations

import math
from dataclasses import fields
from pathlib import Path

import pytest

from ni_mav.config import default_airframe_path
from ni_mav.errors import ConfigError
from sitl.config import (AutopilotConfig, PlantConfig, SitlConfig, default_sitl_config_path,
                         load_sitl_config)
from sitl.vehicle.plants import make_plant, plant_from_config
from sitl.vehicle.estimator import EstimatorConfig
from sitl.vehicle.sensors import SensorConfig


def write(tmp_path: Path, text: str) -> Path:
    path = tmp_path / "sitl.toml"
    path.write_text(f'[airframe]\nfile = "{default_airframe_path()}"\n' + text)
    return path


def test_shipped_file_spells_out_the_defaults():
    path = default_sitl_config_path()
    assert path.is_file() and path.name == "sitl-f450.toml"
    config = load_sitl_config(path)
    assert isinstance(config, SitlConfig) and config.source == path
    assert config.airframe.name == "F450"
    assert config.plant == PlantConfig()
    assert config.autopilot == AutopilotConfig()
    assert config.sensors == SensorConfig()
    assert len(config.faults) == 0
    keys = [line.split("=")[0].strip() for line in path.read_text().splitlines()
            if "=" in line and not line.lstrip().startswith("#")]
    # [sensors] estimator is the [sensors.estimator] table, with one key per EstimatorConfig field
    expected = (1 + len(fields(PlantConfig)) + len(fields(SensorConfig)) - 1
                + len(fields(EstimatorConfig)) + len(fields(AutopilotConfig)))
    assert len(keys) == len(set(keys)) == expected      # every key of every section, once


def test_an_almost_empty_file_gives_the_defaults(tmp_path):
    config = load_sitl_config(write(tmp_path, ""))
    assert config.plant == PlantConfig() and config.autopilot == AutopilotConfig()
    assert config.sensors == SensorConfig()


def test_units_are_converted_to_si(tmp_path):
    config = load_sitl_config(write(tmp_path, """
[plant]
kind = "paper"
rig = "gimbal"
wind_ned_mps = [1.0, -2.0, 0.5]
[sensors]
attitude_noise_deg = [0.5, 0.5, 1.0]
attitude_bias_deg = [1.0, 0.0, -2.0]
attitude_latency_ms = 25.0
gyro_noise_radps = 0.02
seed = 42
[autopilot]
start = "ground"
offboard_warmup_s = 2.0
[[faults]]
at_s = 3.0
kind = "attitude_stall"
duration_s = 0.5
[[faults]]
at_s = 0.0
kind = "inertia_scale"
value = 1.3
"""))
    assert config.plant.kind == "paper" and config.plant.rig == "gimbal"
    assert config.plant.wind_ned == (1.0, -2.0, 0.5)
    assert config.sensors.attitude_noise == pytest.approx(tuple(math.radians(v) for v in (0.5, 0.5, 1.0)))
    assert config.sensors.attitude_bias[2] == pytest.approx(math.radians(-2.0))
    assert config.sensors.attitude_latency == pytest.approx(0.025)
    assert config.sensors.gyro_noise == (0.02, 0.02, 0.02) and config.sensors.seed == 42
    assert config.autopilot.start == "ground" and config.autopilot.offboard_warmup == 2.0
    assert config.faults.state(3.2).attitude_stalled
    assert config.faults.initial_scales()["inertia_scale"] == pytest.approx(1.3)


def test_relative_airframe_path_is_resolved_against_the_config_file(tmp_path):
    (tmp_path / "frames").mkdir()
    (tmp_path / "frames" / "mine.toml").write_text(default_airframe_path().read_text())
    path = tmp_path / "sitl.toml"
    path.write_text('[airframe]\nfile = "frames/mine.toml"\n')
    assert load_sitl_config(path).airframe.source == str(tmp_path / "frames" / "mine.toml")


@pytest.mark.parametrize("text, key", [
    ("typo = 1\n", "airframe.typo"),
    ("[extra]\nx = 1\n", "extra"),
    ("[plant]\nkind = \"gazebo\"\n", "plant.kind"),
    ("[plant]\nrig = \"table\"\n", "plant.rig"),
    ("[plant]\nphysics_rate_hz = 10.0\n", "plant.physics_rate_hz"),
    ("[plant]\ncrash_speed_mps = 0.0\n", "plant.crash_speed_mps"),
    ("[plant]\nwind_ned_mps = [1.0, 2.0]\n", "plant.wind_ned_mps"),
    ("[plant]\nmass_scale = -1.0\n", "plant.mass_scale"),
    ("[plant]\ncrash_speed = 3.0\n", "plant.crash_speed"),
    ("[sensors]\nattitude_noise = 0.1\n", "sensors.attitude_noise"),
    ("[sensors]\nattitude_noise_deg = -0.1\n", "sensors.attitude_noise_deg"),
    ("[sensors]\ngyro_noise_radps = [0.1, -0.1, 0.1]\n", "sensors.gyro_noise_radps"),
    ("[sensors]\nattitude_latency_ms = \"10\"\n", "sensors.attitude_latency_ms"),
    ("[sensors]\ngyro_fault = \"flaky\"\n", "sensors.gyro_fault"),
    ("[sensors]\nseed = 1.5\n", "sensors.seed"),
    ("[autopilot]\nstart = \"orbit\"\n", "autopilot.start"),
    ("[autopilot]\nsystem_id = 0\n", "autopilot.system_id"),
    ("[autopilot]\noffboard_min_rate_hz = 0.0\n", "autopilot.offboard_min_rate_hz"),
    ("[autopilot]\nflavour = \"betaflight\"\n", "autopilot.flavour"),
    ("[[faults]]\nat_s = 1.0\nkind = \"reboot\"\nvalue = 3\n", "faults[0].value"),
    ("[faults]\nat_s = 1.0\n", "faults"),
])
def test_errors_name_file_key_and_value(tmp_path, text, key):
    path = write(tmp_path, text)
    with pytest.raises(ConfigError) as info:
        load_sitl_config(path)
    assert info.value.source == str(path) and info.value.key == key
    assert str(path) in str(info.value) and "expected" in str(info.value)


def test_file_level_errors(tmp_path):
    with pytest.raises(ConfigError, match="an existing SITL config file"):
        load_sitl_config(tmp_path / "missing.toml")
    broken = tmp_path / "broken.toml"
    broken.write_text("[plant\nkind = 1\n")
    with pytest.raises(ConfigError, match="valid TOML"):
        load_sitl_config(broken)
    lost = tmp_path / "lost.toml"
    lost.write_text('[airframe]\nfile = "nowhere.toml"\n')
    with pytest.raises(ConfigError) as info:
        load_sitl_config(lost)
    assert info.value.key == "airframe.file"


@pytest.mark.parametrize("kind", ["builtin", "paper", "jsbsim"])
def test_plant_config_builds_each_plant(kind):
    config = load_sitl_config(default_sitl_config_path())
    plant = plant_from_config(PlantConfig(kind=kind, rig="gimbal", mass_scale=1.1), config.airframe)
    assert plant.name == kind and plant.rig == "gimbal"
    state = plant.initial_state(altitude=5.0)
    assert state.altitude == pytest.approx(5.0, abs=1e-3) and not state.landed


def test_make_plant_rejects_unknown_kinds_and_options():
    airframe = load_sitl_config(default_sitl_config_path()).airframe
    with pytest.raises(ValueError, match="kind"):
        make_plant("gazebo", airframe)
    with pytest.raises(ValueError, match="rotor_reaction"):
        make_plant("paper", airframe, rotor_reaction=False)


def test_sensors_estimator_and_attitude_source_keys(tmp_path):
    path = write(tmp_path, '[sensors]\nattitude_source = "external"\nattitude_rate_hz = 120.0\n'
                 'accel_vibration_mps2 = 15.0\n[sensors.estimator]\natt_w_acc = 0.5\n'
                 'att_acc_comp = false\nmag_declination_deg = -3.0\n')
    sensors = load_sitl_config(path).sensors
    assert (sensors.attitude_source, sensors.attitude_rate_hz, sensors.accel_vibration) == \
        ("external", 120.0, 15.0)
    assert sensors.estimator.w_acc == 0.5 and sensors.estimator.acc_comp is False
    assert sensors.estimator.mag_declination == pytest.approx(math.radians(-3.0))


@pytest.mark.parametrize("text, key", [
    ('[sensors]\nattitude_source = "mocap"\n', "sensors.attitude_source"),
    ('[sensors.estimator]\natt_w_acc = 2.0\n', "sensors.estimator.att_w_acc"),
    ('[sensors.estimator]\nmag_declination_deg = "north"\n', "sensors.estimator.mag_declination_deg"),
    ('[sensors.estimator]\natt_w_accel = 0.2\n', "sensors.estimator.att_w_accel"),
])
def test_bad_sensor_keys_name_the_key(tmp_path, text, key):
    path = write(tmp_path, text)
    with pytest.raises(ConfigError) as error:
        load_sitl_config(path)
    assert key in str(error.value) and str(path) in str(error.value)

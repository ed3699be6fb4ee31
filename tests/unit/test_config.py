"""Service config loading (ni_mav.config, ni_mav.tomlreader): every error path names file, key,
value and what is allowed; the default file documents the code's defaults; the certificate gate."""

from __future__ import annotations

import json
import logging
import math
import shutil
import tomllib
from pathlib import Path

import numpy as np
import pytest

from ni_mav import config as config_module
from ni_mav.config import default_airframe_path, default_config_path, load_config
from ni_mav.errors import CertificateError, ConfigError

AIRFRAME = default_airframe_path()
SECTIONS = {
    "loop": config_module.LoopConfig, "link": config_module.LinkConfig,
    "output": config_module.OutputConfig, "thrust": config_module.ThrustConfig,
    "reference": config_module.ReferenceConfig, "safety": config_module.SafetyConfig,
    "engage": config_module.EngageConfig, "log": config_module.LogConfig,
}


def default_gains() -> dict:
    with open(default_config_path(), "rb") as handle:
        controller = tomllib.load(handle)["controller"]
    return {key: controller[key] for key in ("kp", "gamma", "phi")}


# --------------------------------------------------------------------------- writing configs
def toml_value(value) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, float) and not math.isfinite(value):
        return "nan" if math.isnan(value) else ("inf" if value > 0 else "-inf")
    if isinstance(value, (int, float)):
        return repr(value)
    if isinstance(value, str):
        return json.dumps(value)
    return "[" + ", ".join(toml_value(item) for item in value) + "]"


def write_config(directory: Path, sections: dict, root: dict | None = None,
                 name: str = "test.toml") -> Path:
    """Write a config: ``sections`` maps table names to key/values (a list of dicts is an array
    of tables, e.g. ``"reference.script"``); ``root`` holds top-level keys."""
    lines = [f"{key} = {toml_value(value)}" for key, value in (root or {}).items()]
    for table, content in sections.items():
        items = content if isinstance(content, list) else [content]
        for item in items:
            lines.append(f"[[{table}]]" if isinstance(content, list) else f"[{table}]")
            lines += [f"{key} = {toml_value(value)}" for key, value in item.items()]
    path = directory / name
    path.write_text("\n".join(lines) + "\n")
    return path


def base_sections() -> dict:
    return {"airframe": {"file": str(AIRFRAME)}, "controller": default_gains()}


def with_keys(**tables) -> dict:
    """The minimal valid config with some keys set: ``with_keys(loop={"rate_hz": 20.0})``."""
    sections = base_sections()
    for table, values in tables.items():
        if isinstance(values, list):
            sections[table.replace("__", ".")] = values
        else:
            sections.setdefault(table, {}).update(values)
    return sections


def assert_config_error(error: ConfigError, path: Path, key: str, value, allowed: str) -> None:
    assert error.source == str(path)
    assert error.key == key
    assert error.value == value
    assert allowed in error.allowed
    message = str(error)
    for part in (str(path), key, repr(value), error.allowed):
        assert part in message


def load_expecting_error(path: Path) -> ConfigError:
    with pytest.raises(ConfigError) as caught:
        load_config(path)
    return caught.value


# -------------------------------------------------------------------------------- file level
def test_missing_file(tmp_path):
    path = tmp_path / "absent.toml"
    assert_config_error(load_expecting_error(path), path, "<file>", str(path), "an existing config file")


def test_bad_toml(tmp_path):
    path = tmp_path / "broken.toml"
    path.write_text("[controller\nkp = [1, 2, 3]\n")
    error = load_expecting_error(path)
    assert error.key == "<syntax>" and error.source == str(path) and "valid TOML" in error.allowed
    assert "line 1" in str(error.value)


def test_unknown_root_key(tmp_path):
    path = write_config(tmp_path, base_sections(), root={"colour": "red"})
    assert_config_error(load_expecting_error(path), path, "colour", "red", "no such key")


@pytest.mark.parametrize("table", ["airframe", "controller", "loop", "link", "output", "thrust",
                                   "reference", "safety", "engage", "log"])
def test_unknown_key_in_each_section(tmp_path, table):
    path = write_config(tmp_path, with_keys(**{table: {"bogus_key": 1}}))
    error = load_expecting_error(path)
    assert_config_error(error, path, f"{table}.bogus_key", 1, "no such key; known keys are:")


def test_unknown_key_in_a_script_step(tmp_path):
    steps = [{"at_s": 1.0, "roll_deg": 10.0, "speed": 3}]
    path = write_config(tmp_path, with_keys(reference={"mode": "script"}, reference__script=steps))
    assert_config_error(load_expecting_error(path), path, "reference.script[0].speed", 3, "no such key")


def test_missing_required_gain(tmp_path):
    sections = base_sections()
    del sections["controller"]["kp"]
    path = write_config(tmp_path, sections)
    assert_config_error(load_expecting_error(path), path, "controller.kp", "<missing>", "required")


# ------------------------------------------------------------------------ types and ranges
@pytest.mark.parametrize("table, key, value, allowed", [
    ("controller", "kp", "stiff", "3 finite positive numbers"),
    ("controller", "kp", [31.0, 31.0], "3 finite positive numbers"),
    ("controller", "kp", [31.0, -1.0, 14.6], "3 finite positive numbers"),
    ("controller", "kp", [31.0, math.inf, 14.6], "3 finite positive numbers"),
    ("controller", "phi", [0.03, "x", 0.07], "one or 3 finite positive numbers"),
    ("controller", "phi", 0.0, "one or 3 finite positive numbers"),
    ("controller", "torque_limit_nm", "max", "one or 3 finite positive numbers"),
    ("controller", "torque_limit_nm", [1.0, 0.0, 1.0], "one or 3 finite positive numbers"),
    ("controller", "discretisation", "euler", "one of 'zoh', 'tustin'"),
    ("controller", "allow_uncertified", 1, "true or false"),
    ("loop", "rate_hz", "fast", "a number in [50.0, 1000.0]"),
    ("loop", "rate_hz", 20.0, "a number in [50.0, 1000.0]"),
    ("loop", "rate_hz", 2000.0, "a number in [50.0, 1000.0]"),
    ("link", "connect", 14540, "a string"),
    ("link", "system_id", 1.5, "an integer in [1, 255]"),
    ("link", "system_id", 0, "an integer in [1, 255]"),
    ("link", "component_id", 256, "an integer in [1, 255]"),
    ("link", "require_signed", "yes", "true or false"),
    ("link", "autopilot", "inav", "one of 'auto', 'px4', 'ardupilot'"),
    ("output", "mode", "torque", "one of 'auto', 'actuator', 'rates', 'attitude'"),
    ("output", "rate_loop_p", [0.15, 0.15], "3 finite positive numbers"),
    ("thrust", "fixed", 1.5, "a number in [0.0, 1.0]"),
    ("thrust", "altitude_kp", 0.0, "a number in (0.0"),
    ("thrust", "takeoff_height_m", -1.0, "a number in [0.0, 100.0] m"),
    ("thrust", "takeoff_climb_rate_mps", 0.0, "a number in (0.0, 3.0] m/s"),
    ("reference", "roll_deg", 100.0, "a number in [-80.0, 80.0] deg"),
    ("reference", "mode", "joystick", "one of 'fixed', 'script', 'mavlink'"),
    ("reference", "mavlink_timeout_ms", 1.0, "a number in [10.0, 10000.0] ms"),
    ("safety", "max_tilt_deg", 90.0, "a number in [5.0, 80.0] deg"),
    ("safety", "handoff", "drop", "one of 'hold', 'level', 'stop'"),
    ("safety", "ardupilot_handoff_mode", "STABILIZE", "one of 'auto', 'ALT_HOLD'"),
    ("engage", "mode", "manual", "one of 'auto', 'pilot'"),
    ("engage", "stream_before_s", -1.0, "a number in [0.0, 30.0] s"),
    ("log", "tlog", "yes", "true or false"),
])
def test_wrong_types_and_out_of_range_values(tmp_path, table, key, value, allowed):
    path = write_config(tmp_path, with_keys(**{table: {key: value}}))
    assert_config_error(load_expecting_error(path), path, f"{table}.{key}", value, allowed)


def test_a_take_off_needs_the_altitude_hold(tmp_path):
    path = write_config(tmp_path, with_keys(thrust={"mode": "hover", "takeoff_height_m": 2.0}))
    assert_config_error(load_expecting_error(path), path, "thrust.takeoff_height_m", 2.0,
                        'unless mode = "altitude"')
    path = write_config(tmp_path, with_keys(thrust={"mode": "altitude", "takeoff_height_m": 2.0,
                                                    "takeoff_climb_rate_mps": 0.8}))
    thrust = load_config(path).thrust
    assert (thrust.takeoff_height, thrust.takeoff_climb_rate) == (2.0, 0.8)


def test_a_wrong_gain_type_in_a_script_step(tmp_path):
    steps = [{"at_s": "soon"}]
    path = write_config(tmp_path, with_keys(reference={"mode": "script"}, reference__script=steps))
    assert_config_error(load_expecting_error(path), path, "reference.script[0].at_s", "soon", "a number")


# ---------------------------------------------------------------------------------- gamma
@pytest.mark.parametrize("gamma, allowed", [
    ([[1.0, 2.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]], "3x3 symmetric positive-definite"),
    ([[1.0, 2.0, 0.0], [2.0, 1.0, 0.0], [0.0, 0.0, 1.0]], "not positive definite"),
    ([[1.0, 0.0], [0.0, 1.0]], "3x3 symmetric positive-definite"),
    ([[1.0, 0.0, 0.0], [0.0, 1.0, 0.0]], "3x3 symmetric positive-definite"),
    ([[1.0, 0.0, 0.0], [0.0, 1.0], [0.0, 0.0, 1.0]], "3x3 symmetric positive-definite"),
    ([3392.0, -3392.0, 1150.0], "3 finite positive numbers"),
    ([3392.0, 3392.0], "3 finite positive numbers"),
])
def test_bad_gamma(tmp_path, gamma, allowed):
    path = write_config(tmp_path, with_keys(controller={"gamma": gamma}))
    assert_config_error(load_expecting_error(path), path, "controller.gamma", gamma, allowed)


def test_full_gamma_matrix_is_accepted(tmp_path):
    matrix = [[3392.0, 200.0, 0.0], [200.0, 3392.0, 50.0], [0.0, 50.0, 1150.0]]
    config = load_config(write_config(tmp_path, with_keys(controller={"gamma": matrix})))
    np.testing.assert_array_equal(config.controller.gamma_matrix, matrix)


# ------------------------------------------------------------------------------------- link
@pytest.mark.parametrize("connect", ["udpin:0.0.0.0", "udpin:0.0.0.0:70000", "udpout:host:port",
                                     "udpin:0.0.0.0:0", "/dev/ttyAMA0", "/dev/ttyAMA0:fast", ":921600"])
def test_bad_connection_string(tmp_path, connect):
    path = write_config(tmp_path, with_keys(link={"connect": connect}))
    assert_config_error(load_expecting_error(path), path, "link.connect", connect,
                        "a mavutil connection string")


@pytest.mark.parametrize("connect", ["udpin:0.0.0.0:14540", "udpout:127.0.0.1:14550",
                                     "/dev/ttyAMA0:921600", "udp:localhost:14541"])
def test_good_connection_strings(tmp_path, connect):
    assert load_config(write_config(tmp_path, with_keys(link={"connect": connect}))).link.connect == connect


def test_require_signed_needs_a_key_file(tmp_path):
    path = write_config(tmp_path, with_keys(link={"require_signed": True}))
    assert_config_error(load_expecting_error(path), path, "link.require_signed", True,
                        "false unless signing_key_file is set")


def test_relative_paths_resolve_against_the_config_file(tmp_path, monkeypatch):
    shutil.copy(AIRFRAME, tmp_path / "frame.toml")
    sections = with_keys(link={"signing_key_file": "keys/vehicle.key", "require_signed": True},
                         log={"dir": "logs"})
    sections["airframe"] = {"file": "frame.toml"}
    path = write_config(tmp_path, sections)
    monkeypatch.chdir("/")
    config = load_config(path)
    assert config.airframe.source == str(tmp_path / "frame.toml")
    assert config.link.signing_key_file == tmp_path / "keys" / "vehicle.key"
    assert config.log.directory == tmp_path / "logs"


# ------------------------------------------------------------------ reference and safety rules
def test_script_must_increase(tmp_path):
    steps = [{"at_s": 2.0, "roll_deg": 10.0}, {"at_s": 1.0, "roll_deg": 0.0}]
    path = write_config(tmp_path, with_keys(reference={"mode": "script"}, reference__script=steps))
    assert_config_error(load_expecting_error(path), path, "reference.script", [2.0, 1.0],
                        "strictly increasing at_s")


def test_script_mode_needs_steps(tmp_path):
    path = write_config(tmp_path, with_keys(reference={"mode": "script"}))
    assert_config_error(load_expecting_error(path), path, "reference.script", [], "at least one")


def test_script_steps_are_parsed_in_si(tmp_path):
    steps = [{"at_s": 1.0, "roll_deg": 20.0, "ramp_s": 0.5}, {"at_s": 3.0, "yaw_deg": -90.0}]
    config = load_config(write_config(tmp_path, with_keys(reference={"mode": "script"},
                                                          reference__script=steps)))
    first, second = config.reference.script
    assert first.at == 1.0 and first.ramp == 0.5
    np.testing.assert_allclose(first.attitude, [math.radians(20.0), 0.0, 0.0])
    np.testing.assert_allclose(second.attitude, [0.0, 0.0, math.radians(-90.0)])


@pytest.mark.parametrize("rate_hz, timeout_ms, period_ms", [(50.0, 10.0, "20.0"), (100.0, 9.9, "10.0")])
def test_attitude_timeout_below_one_loop_period(tmp_path, rate_hz, timeout_ms, period_ms):
    path = write_config(tmp_path, with_keys(loop={"rate_hz": rate_hz},
                                            safety={"attitude_timeout_ms": timeout_ms}))
    assert_config_error(load_expecting_error(path), path, "safety.attitude_timeout_ms", timeout_ms,
                        f"at least one loop period ({period_ms} ms)")


def test_attitude_timeout_of_exactly_one_period_is_allowed(tmp_path):
    # certify=False: the 250 Hz default gains are (rightly) not certified at 50 Hz.
    config = load_config(write_config(tmp_path, with_keys(loop={"rate_hz": 50.0},
                                                          safety={"attitude_timeout_ms": 20.0})),
                         certify=False)
    assert config.safety.attitude_timeout == pytest.approx(0.020)


def test_airframe_file_missing(tmp_path):
    path = write_config(tmp_path, with_keys(airframe={"file": "airframes/none.toml"}))
    error = load_expecting_error(path)
    assert_config_error(error, path, "airframe.file", "airframes/none.toml", "airframe TOML file")
    assert str(tmp_path / "airframes" / "none.toml") in error.allowed


# ------------------------------------------------------------------------------- defaults
def test_default_config_matches_the_code_defaults():
    config = load_config(default_config_path())
    for name, section in SECTIONS.items():
        assert getattr(config, name) == section(), name
    airframe = config.airframe
    np.testing.assert_allclose(config.controller.torque_limit, airframe.hover_torque_authority)
    assert config.controller.discretisation == "zoh" and not config.controller.allow_uncertified
    gains = default_gains()
    np.testing.assert_array_equal(config.controller.kp, gains["kp"])
    np.testing.assert_array_equal(np.diag(config.controller.gamma_matrix), gains["gamma"])
    np.testing.assert_array_equal(config.controller.phi, gains["phi"])


def test_a_minimal_config_equals_the_spelled_out_default(tmp_path):
    minimal = load_config(write_config(tmp_path, base_sections()))
    full = load_config(default_config_path())
    for name in SECTIONS:
        assert getattr(minimal, name) == getattr(full, name), name
    assert minimal.controller == full.controller


def test_every_default_key_has_a_comment():
    for number, line in enumerate(default_config_path().read_text().splitlines(), 1):
        stripped = line.strip()
        if stripped and not stripped.startswith(("#", "[")):
            assert "#" in stripped.split("=", 1)[1], f"line {number} has no comment: {line}"


def test_si_conversion_of_degree_and_millisecond_keys(tmp_path):
    config = load_config(write_config(tmp_path, with_keys(
        safety={"max_tilt_deg": 30.0, "attitude_timeout_ms": 40.0},
        output={"max_rate_dps": [180.0, 90.0, 45.0]}, reference={"pitch_deg": -15.0})))
    assert config.safety.max_tilt == pytest.approx(math.radians(30.0))
    assert config.safety.attitude_timeout == pytest.approx(0.040)
    np.testing.assert_allclose(config.output.max_rate, np.radians([180.0, 90.0, 45.0]))
    assert config.reference.attitude[1] == pytest.approx(math.radians(-15.0))


# ---------------------------------------------------------------------------- certificate gate
UNCERTIFIED = {"phi": [0.02, 0.03396, 0.0721]}       # roll: phi kp = 0.62 < 1


def test_uncertified_gains_are_refused(tmp_path):
    path = write_config(tmp_path, with_keys(controller=UNCERTIFIED))
    with pytest.raises(CertificateError) as caught:
        load_config(path)
    message = str(caught.value)
    assert str(path) in message and "roll" in message and "phi_i kp_i > 1" in message
    assert "allow_uncertified" in message


def test_allow_uncertified_loads_with_a_loud_warning(tmp_path, caplog):
    path = write_config(tmp_path, with_keys(controller={**UNCERTIFIED, "allow_uncertified": True}))
    with caplog.at_level(logging.WARNING, logger="ni_mav.config"):
        config = load_config(path)
    assert config.controller.allow_uncertified
    warnings = [record for record in caplog.records if record.levelno == logging.WARNING]
    assert len(warnings) == 1
    assert "UNCERTIFIED" in warnings[0].getMessage() and "roll" in warnings[0].getMessage()


def test_certify_false_skips_the_gate(tmp_path, caplog):
    path = write_config(tmp_path, with_keys(controller=UNCERTIFIED))
    with caplog.at_level(logging.WARNING):
        config = load_config(path, certify=False)
    assert config.controller.phi[0] == 0.02
    assert not caplog.records


def test_certified_gains_load_silently(tmp_path, caplog):
    with caplog.at_level(logging.WARNING):
        load_config(write_config(tmp_path, base_sections()))
    assert not caplog.records


def test_reference_prefilter_defaults_to_roll_and_pitch(default_config_path):
    from ni_mav.config import load_config

    assert load_config(default_config_path).reference.prefilter == (True, True, False)


@pytest.mark.parametrize("value", ['"yes"', "[true, false]", "[1, 1, 0]"])
def test_reference_prefilter_must_be_booleans(tmp_path, default_config_path, value):
    import re as _re

    from ni_mav.config import load_config
    from ni_mav.errors import ConfigError

    text = default_config_path.read_text()
    airframe = (default_config_path.parent / "airframes" / "f450.toml").as_posix()
    text = text.replace('file = "airframes/f450.toml"', f'file = "{airframe}"', 1)
    text = _re.sub(r"(?m)^prefilter = \[[^\]]*\]", f"prefilter = {value}", text, count=1)
    path = tmp_path / "bad.toml"
    path.write_text(text)
    with pytest.raises(ConfigError) as info:
        load_config(path)
    message = str(info.value)
    assert str(path) in message and "reference.prefilter" in message and "3 of them" in message

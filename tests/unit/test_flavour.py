"""Autopilot flavours (PX4 / ArduPilot): detection, modes, output rules, SET_ATTITUDE_TARGET
fields ArduCopter accepts, and the two thrust semantics.

ArduCopter's acceptance is checked with the SITL's independent model of its rules
(``sitl.ardupilot.rules.interpret_attitude_target``), not with the encoder's own validator only.
"""

import itertools
import math
import re
from dataclasses import replace

import numpy as np
import pytest
from pymavlink.dialects.v20 import common as mavlink

from ni_mav.config import OutputConfig, default_config_path, load_config
from ni_mav.control.angles import euler_to_quaternion
from ni_mav.errors import CertificateError, ConfigError
from ni_mav.modes import PX4_HOLD, PX4_OFFBOARD, ArduCopterMode, px4_custom_mode
from ni_mav.service.ardupilot import thrust as apt
from ni_mav.service.ardupilot.target import (IGNORE_ATTITUDE, IGNORE_THRUST, attitude_target_fields,
                                             attitude_target_problems, is_unit_length,
                                             message_problems)
from ni_mav.service.flavour import ArduPilotFlavour, Px4Flavour, detect_autopilot, flavour_for
from ni_mav.service.parameters import ParameterCache, param_id_text, param_request_read
from sitl.ardupilot.rules import AngleTarget, Rejection, interpret_attitude_target
from sitl.ardupilot.rules import thrust_to_climb_rate as sitl_thrust_to_climb_rate

CONFIG = load_config(default_config_path())
AP = ArduPilotFlavour()
PX4 = Px4Flavour()


# ----------------------------------------------------------------------------- detection
@pytest.mark.parametrize("setting, heartbeat, expected", [
    ("auto", mavlink.MAV_AUTOPILOT_PX4, "px4"),
    ("auto", mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA, "ardupilot"),
    ("auto", mavlink.MAV_AUTOPILOT_GENERIC, "px4"),   # unknown: generic MAVLink rules, warned
    ("auto", None, "px4"),
    ("px4", mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA, "px4"),  # an explicit setting wins
    ("ardupilot", mavlink.MAV_AUTOPILOT_PX4, "ardupilot"),
    ("ardupilot", None, "ardupilot"),
])
def test_detection(setting, heartbeat, expected):
    assert detect_autopilot(setting, heartbeat) == expected
    flavour = flavour_for(setting, heartbeat)
    assert flavour.name == expected
    assert isinstance(flavour, ArduPilotFlavour if expected == "ardupilot" else Px4Flavour)


def test_unknown_setting_is_refused():
    with pytest.raises(ValueError, match="ardupilt"):
        detect_autopilot("ardupilt", 3)


# ----------------------------------------------------------------------------- modes
@pytest.mark.parametrize("flavour, custom_mode, engaged", [
    (PX4, PX4_OFFBOARD, True),
    (PX4, PX4_OFFBOARD | (3 << 24), True),           # any sub mode of OFFBOARD
    (PX4, PX4_HOLD, False),
    (PX4, 20, False),                                 # ArduCopter's GUIDED_NOGPS means nothing to PX4
    (PX4, None, False),
    (AP, 20, True),
    (AP, int(ArduCopterMode.GUIDED), False),          # GUIDED is not the companion's mode
    (AP, int(ArduCopterMode.LOITER), False),
    (AP, PX4_OFFBOARD, False),
    (AP, None, False),
])
def test_is_engaged(flavour, custom_mode, engaged):
    assert flavour.is_engaged(custom_mode) is engaged
    assert flavour.is_offboard(custom_mode) is engaged


@pytest.mark.parametrize("flavour, engage, hand_back", [
    (PX4, (1.0, 6.0, 0.0), (1.0, 4.0, 3.0)),
    (AP, (1.0, 20.0, 0.0), (1.0, 2.0, 0.0)),
    (flavour_for("ardupilot", 3, int(ArduCopterMode.LOITER)), (1.0, 20.0, 0.0), (1.0, 5.0, 0.0)),
    (flavour_for("ardupilot", 3, int(ArduCopterMode.BRAKE)), (1.0, 20.0, 0.0), (1.0, 17.0, 0.0)),
    (flavour_for("ardupilot", 3, int(ArduCopterMode.LAND)), (1.0, 20.0, 0.0), (1.0, 9.0, 0.0)),
])
def test_engage_and_hand_back_commands(flavour, engage, hand_back):
    assert flavour.engage_params() == engage
    assert flavour.hand_back_params() == hand_back


@pytest.mark.parametrize("flavour, custom_mode, name", [
    (PX4, PX4_OFFBOARD, "OFFBOARD"), (PX4, PX4_HOLD, "AUTO.LOITER"),
    (AP, 20, "GUIDED_NOGPS"), (AP, 2, "ALT_HOLD"), (AP, 99, "mode 99"), (AP, None, "unknown"),
])
def test_mode_names(flavour, custom_mode, name):
    assert flavour.mode_name(custom_mode) == name


def test_only_px4_needs_a_warm_up_stream():
    assert PX4.needs_warm_up and not AP.needs_warm_up


def test_the_config_default_hand_back_mode_is_alt_hold():
    assert CONFIG.safety.ardupilot_handoff_mode is None          # "auto" by default
    assert flavour_for("ardupilot", None, 2).hold_mode == 2


# ----------------------------------------------------------------------------- output modes
@pytest.mark.parametrize("flavour, mode, allowed", [
    (PX4, "actuator", True), (PX4, "rates", True), (PX4, "attitude", True),
    (AP, "actuator", False), (AP, "rates", True), (AP, "attitude", True),
])
def test_output_modes(flavour, mode, allowed):
    if allowed:
        flavour.check_output_mode(mode, "x.toml")
        return
    with pytest.raises(ConfigError) as caught:
        flavour.check_output_mode(mode, "x.toml")
    text = str(caught.value)
    assert caught.value.key == "[output] mode" and "x.toml" in text
    assert "SET_ACTUATOR_CONTROL_TARGET" in text and "'rates'" in text


def test_rate_loop_p_per_flavour():
    output = OutputConfig(rate_loop_p=(0.15, 0.15, 0.2))
    assert PX4.rate_loop_p(output) == (0.15, 0.15, 0.2)
    assert AP.rate_loop_p(output) == (0.135, 0.135, 0.18)   # ATC_RAT_*_P defaults


# ----------------------------------------------------------------------------- streams
ATT, LPOS = mavlink.MAVLINK_MSG_ID_ATTITUDE, mavlink.MAVLINK_MSG_ID_LOCAL_POSITION_NED


@pytest.mark.parametrize("flavour, thrust_mode, expected", [
    (PX4, "hover", {ATT: 250.0}),
    (PX4, "altitude", {ATT: 250.0, LPOS: 50.0}),
    (AP, "hover", {ATT: 250.0, LPOS: 10.0}),     # ArduPilot streams nothing until asked
    (AP, "altitude", {ATT: 250.0, LPOS: 50.0}),
])
def test_stream_requests(flavour, thrust_mode, expected):
    requests = flavour.stream_requests(250.0, thrust_mode)
    assert {r.message_id: r.rate_hz for r in requests} == expected
    assert requests[0].name == "ATTITUDE"


# ----------------------------------------------------------------------------- SET_ATTITUDE_TARGET
QUATERNIONS = [None, (1.0, 0.0, 0.0, 0.0), tuple(2.0 * euler_to_quaternion((0.3, -0.2, 2.0))),
               tuple(euler_to_quaternion((math.radians(20), 0.0, -3.0)) * 0.9995)]
RATES = [None, (0.0, 0.0, 0.0), (1.5, -0.3, 0.2)]
THRUSTS = [0.0, 0.218, 0.5, 1.0, 1.7, -0.4]


@pytest.mark.parametrize("quaternion, rates, thrust",
                         [c for c in itertools.product(QUATERNIONS, RATES, THRUSTS)
                          if c[0] is not None or c[1] is not None])
def test_fields_are_always_accepted_by_arducopter(quaternion, rates, thrust):
    fields = attitude_target_fields(quaternion, rates, thrust)
    rate_bits = fields.type_mask & 7
    assert rate_bits in (0, 7), "partial rate mask"
    assert not fields.type_mask & IGNORE_THRUST
    assert fields.type_mask in (0, 7, 128)
    assert bool(fields.type_mask & IGNORE_ATTITUDE) == (quaternion is None)
    assert is_unit_length(fields.q)
    assert 0.0 <= fields.thrust <= 1.0
    assert attitude_target_problems(fields.type_mask, fields.q, fields.rates, fields.thrust) == []
    verdict = interpret_attitude_target(fields.type_mask, fields.q, fields.rates, fields.thrust,
                                        0, 2.5, 1.5)
    assert isinstance(verdict, AngleTarget), verdict
    if rates is not None:
        assert verdict.rates == pytest.approx(rates)
    if quaternion is not None:
        q = np.asarray(quaternion) / np.linalg.norm(quaternion)
        assert verdict.quaternion == pytest.approx(q)


@pytest.mark.parametrize("quaternion, rates, thrust", [
    (None, None, 0.5), ((0.0, 0.0, 0.0, 0.0), None, 0.5), ((math.nan, 0, 0, 0), None, 0.5),
    (None, (0.1, math.inf, 0.0), 0.5), (None, (0.0, 0.0, 0.0), math.nan),
])
def test_unencodable_inputs_are_refused(quaternion, rates, thrust):
    with pytest.raises(ValueError):
        attitude_target_fields(quaternion, rates, thrust)


@pytest.mark.parametrize("type_mask, q, expected_problem, rejection", [
    (64 | 7, (1, 0, 0, 0), "bit 64", Rejection.THROTTLE_IGNORED),
    (1, (1, 0, 0, 0), "partial", Rejection.PARTIAL_RATES),
    (3 | 128, (1, 0, 0, 0), "partial", Rejection.PARTIAL_RATES),
    (4, (1, 0, 0, 0), "partial", Rejection.PARTIAL_RATES),
    (7, (1.001, 0, 0, 0), "unit", Rejection.NOT_UNIT_QUATERNION),
    (0, (0.5, 0.5, 0, 0), "unit", Rejection.NOT_UNIT_QUATERNION),
])
def test_validator_finds_what_arducopter_rejects(type_mask, q, expected_problem, rejection):
    problems = attitude_target_problems(type_mask, q, (0.0, 0.0, 0.0), 0.5)
    assert any(expected_problem in p for p in problems), problems
    assert interpret_attitude_target(type_mask, q, (0, 0, 0), 0.5, 0, 2.5, 1.5) is rejection


def test_non_unit_quaternion_is_fine_when_the_attitude_is_ignored():
    assert attitude_target_problems(128, (0.0, 0.0, 0.0, 0.0), (0.1, 0.2, 0.3), 0.5) == []


def test_message_validator_on_the_wire():
    mav = mavlink.MAVLink(None, srcSystem=1, srcComponent=191)
    fields = attitude_target_fields(None, (0.4, -0.1, 0.0), 0.5)
    packet = mav.set_attitude_target_encode(7, 1, 1, fields.type_mask, list(fields.q),
                                            *fields.rates, fields.thrust).pack(mav)
    decoded = mavlink.MAVLink(None).parse_buffer(packet)[0]
    assert message_problems(decoded) == []
    bad = mav.set_attitude_target_encode(7, 1, 1, 1 | 2, [1, 0, 0, 0], 0, 0, 0, 0.5).pack(mav)
    assert message_problems(mavlink.MAVLink(None).parse_buffer(bad)[0])


# ----------------------------------------------------------------------------- thrust semantics
@pytest.mark.parametrize("guid_options, semantics", [
    (None, apt.ThrustSemantics.CLIMB_RATE), (0.0, apt.ThrustSemantics.CLIMB_RATE),
    (8.0, apt.ThrustSemantics.THRUST), (9.0, apt.ThrustSemantics.THRUST),
    (7.0, apt.ThrustSemantics.CLIMB_RATE), (math.nan, apt.ThrustSemantics.CLIMB_RATE),
    (24.0, apt.ThrustSemantics.THRUST),
])
def test_semantics_from_guid_options(guid_options, semantics):
    assert apt.semantics_from_guid_options(guid_options) is semantics


LIMITS = apt.ClimbRateLimits(2.5, 1.5)


@pytest.mark.parametrize("rate", [-3.0, -1.5, -0.7, 0.0, 0.3, 1.0, 2.5, 4.0])
def test_climb_rate_map_inverts_arducopters(rate):
    thrust = apt.climb_rate_to_thrust(rate, LIMITS)
    assert 0.0 <= thrust <= 1.0
    expected = min(max(rate, -1.5), 2.5)
    assert sitl_thrust_to_climb_rate(thrust, 2.5, 1.5) == pytest.approx(expected, abs=1e-12)
    assert apt.thrust_to_climb_rate(thrust, LIMITS) == pytest.approx(expected, abs=1e-12)


def test_limits_from_centimetre_parameters():
    assert apt.ClimbRateLimits.from_params_cm(300.0, 100.0) == apt.ClimbRateLimits(3.0, 1.0)
    assert apt.ClimbRateLimits.from_params_cm(None, -5.0) == apt.ClimbRateLimits(2.5, 1.5)


@pytest.mark.parametrize("error, expected_rate", [
    (0.0, 0.0), (0.3, -0.3), (-0.4, 0.4), (5.0, -1.0), (-5.0, 1.0),   # clipped at 1 m/s
])
def test_altitude_error_to_climb_rate(error, expected_rate):
    assert apt.altitude_climb_rate(error, 1.0, LIMITS, 1.0) == pytest.approx(expected_rate)


def test_climb_rate_limit_never_exceeds_wpnav_speed():
    slow = apt.ClimbRateLimits(0.5, 0.2)
    assert apt.altitude_climb_rate(-10.0, 1.0, slow, 1.0) == pytest.approx(0.5)
    assert apt.altitude_climb_rate(10.0, 1.0, slow, 1.0) == pytest.approx(-0.2)


def config_with_thrust(**thrust):
    return CONFIG.with_overrides(thrust=replace(CONFIG.thrust, **thrust))


@pytest.mark.parametrize("mode, attitude, z, expected", [
    ("hover", (0.3, 0.2, 1.0), -10.0, 0.5),
    ("fixed", (0.3, 0.0, 0.0), -10.0, 0.62),
    ("altitude", (0.0, 0.0, 0.0), -10.0, 0.5),         # at the engaged height: hold
    ("altitude", (0.0, 0.0, 0.0), -9.5, 0.5 + 0.5 / 5.0),   # 0.5 m low: climb 0.5 m/s
    ("altitude", (0.4, 0.0, 0.0), -10.5, 0.5 - 0.5 / 3.0),  # 0.5 m high: descend; tilt ignored
    ("altitude", (0.0, 0.0, 0.0), None, 0.5),          # height unknown: hold
])
def test_climb_rate_semantics_thrust(mode, attitude, z, expected):
    source = apt.ardupilot_thrust(config_with_thrust(mode=mode, fixed=0.62),
                                  apt.ThrustSemantics.CLIMB_RATE, LIMITS)
    source.engage(-10.0)
    assert source.value(attitude, z) == pytest.approx(expected)


@pytest.mark.parametrize("mode", ["hover", "fixed", "altitude"])
def test_thrust_semantics_is_not_tilt_compensated(mode):
    from ni_mav.service.thrust import make_thrust

    config = config_with_thrust(mode=mode, fixed=0.3)
    source = apt.ardupilot_thrust(config, apt.ThrustSemantics.THRUST, LIMITS)
    px4 = make_thrust(config)
    source.engage(-10.0)
    px4.engage(-10.0)
    tilted, level = (math.radians(30), math.radians(10), 0.5), (0.0, 0.0, 0.5)
    value = source.value(tilted, -10.0)
    assert value == pytest.approx(px4.value(level, -10.0))
    if mode != "fixed":  # PX4's sources divide by cos(tilt); ArduPilot's angle boost does that
        assert value < px4.value(tilted, -10.0) - 0.01
    if mode == "hover":
        assert value == pytest.approx(CONFIG.airframe.hover_throttle, rel=1e-6)


@pytest.mark.parametrize("semantics, expected", [
    (apt.ThrustSemantics.CLIMB_RATE, 0.5), (apt.ThrustSemantics.THRUST, 0.218)])
def test_safe_thrust_field(semantics, expected):
    assert apt.safe_thrust_field(semantics, 0.218) == expected


# ----------------------------------------------------------------------------- parameters
def test_parameter_cache_reads_param_value_and_request_is_by_name():
    mav = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
    packet = mav.param_value_encode(b"GUID_OPTIONS", 8.0, mavlink.MAV_PARAM_TYPE_INT32, 40, 3).pack(mav)
    message = mavlink.MAVLink(None).parse_buffer(packet)[0]
    cache = ParameterCache()
    cache.on_param_value(message, arrival=5.0)
    assert cache.since("GUID_OPTIONS", 4.0).value == 8.0
    assert cache.since("GUID_OPTIONS", 6.0) is None and cache.since("GUID_TIMEOUT", 0.0) is None
    request = param_request_read(mav, (1, 1), "GUID_OPTIONS")
    decoded = mavlink.MAVLink(None).parse_buffer(request.pack(mav))[0]
    assert param_id_text(decoded.param_id) == "GUID_OPTIONS" and decoded.param_index == -1


def test_px4_custom_mode_helpers_agree_with_the_flavour():
    assert PX4.offboard_mode == px4_custom_mode(6) and PX4.hold_mode == PX4_HOLD


# ----------------------------------------------------------------------------- config and encoder
def write_config(tmp_path, autopilot: str, mode: str, base: str | None = None):
    text = (default_config_path() if base is None else default_config_path().parent / base).read_text()
    text = text.replace('autopilot = "auto"', f'autopilot = "{autopilot}"', 1)
    text = re.sub(r'\nmode = "(auto|rates)"', f'\nmode = "{mode}"', text, count=1)   # [output] mode
    path = tmp_path / "ni.toml"
    path.write_text(text.replace('file = "airframes/f450.toml"',
                                 f'file = "{default_config_path().parent / "airframes/f450.toml"}"'))
    return path


@pytest.mark.parametrize("autopilot, mode, refused", [
    ("ardupilot", "actuator", True), ("ardupilot", "rates", False), ("ardupilot", "attitude", False),
    ("px4", "actuator", False), ("auto", "actuator", False),   # auto: decided at the HEARTBEAT
    ("ardupilot", "auto", False),                               # output auto: rates there
])
def test_config_refuses_actuator_output_for_ardupilot(tmp_path, autopilot, mode, refused):
    # ArduPilot in rates: the gains certified on ArduCopter's rate loop (the default config's are
    # not: test_the_torque_loop_gains_are_refused_on_ardupilots_rate_loop below).
    rates_on_ardupilot = autopilot == "ardupilot" and mode in ("rates", "auto")
    path = write_config(tmp_path, autopilot, mode,
                        "ni-f450-ardupilot.toml" if rates_on_ardupilot else None)
    if not refused:
        assert load_config(path).output.mode == mode
        return
    with pytest.raises(ConfigError) as caught:
        load_config(path)
    assert caught.value.key == "[output] mode" and str(path) in str(caught.value)


def test_the_torque_loop_gains_are_refused_on_ardupilots_rate_loop(tmp_path):
    """The default config flies rates on ArduPilot ("auto"): its gains fail ArduCopter's default
    yaw loop, so naming ArduPilot in it is refused at load, with the certificate's reason."""
    for mode in ("rates", "auto"):
        with pytest.raises(CertificateError, match=r"yaw: the sampled closed loop .* through the "
                                                   r"ardupilot rate loop at 250 Hz\) is unstable"):
            load_config(write_config(tmp_path, "ardupilot", mode))


def test_default_config_has_the_ardupilot_keys():
    assert CONFIG.output.ardupilot_rate_loop_p == (0.135, 0.135, 0.18)
    assert CONFIG.thrust.ardupilot_climb_gain == 1.0 and CONFIG.thrust.ardupilot_max_climb_rate == 1.0


def ardupilot_encoder(mode, semantics):
    from ni_mav.service.outputs import OutputEncoder

    mav = mavlink.MAVLink(None, srcSystem=1, srcComponent=191)
    enc = OutputEncoder(mode, CONFIG.airframe, CONFIG.output, mav, 1, 1, clock=lambda: 3.0)
    enc.use_autopilot_rules(apt.safe_thrust_field(semantics, CONFIG.airframe.hover_throttle),
                            AP.rate_loop_p(CONFIG.output), check=message_problems)
    return enc


@pytest.mark.parametrize("mode", ["rates", "attitude"])
@pytest.mark.parametrize("semantics", list(apt.ThrustSemantics))
def test_encoder_under_ardupilot_rules(mode, semantics):
    enc = ardupilot_encoder(mode, semantics)
    hold = 0.5 if semantics is apt.ThrustSemantics.CLIMB_RATE else CONFIG.airframe.hover_throttle
    scale = CONFIG.airframe.torque_scale
    messages = [enc.safe(0.3), enc.level(0.3), enc.last_resort(),
                enc.command(scale * np.array([0.027, -0.0135, 0.018]), 0.55, (0.2, 0.0, 0.3), 0.3)]
    for message in messages:
        decoded = mavlink.MAVLink(None).parse_buffer(message.pack(enc.mav))[0]
        assert message_problems(decoded) == []
        assert isinstance(interpret_attitude_target(decoded.type_mask, decoded.q,
                                                    (decoded.body_roll_rate, decoded.body_pitch_rate,
                                                     decoded.body_yaw_rate), decoded.thrust, 0, 2.5,
                                                    1.5), AngleTarget)
    for message in messages[:3]:
        assert message.thrust == pytest.approx(hold)
    if mode == "rates":  # torque / scale / ATC_RAT_*_P: 0.2, -0.1, 0.1 rad/s
        command = messages[3]
        assert (command.body_roll_rate, command.body_pitch_rate, command.body_yaw_rate) == \
            pytest.approx((0.2, -0.1, 0.1))


def test_encoder_check_blocks_a_rejected_message():
    enc = ardupilot_encoder("rates", apt.ThrustSemantics.CLIMB_RATE)
    enc.check = lambda message: ["always"] if message.body_roll_rate != 0.0 else []
    message = enc.command(CONFIG.airframe.torque_scale * np.array([0.1, 0.0, 0.0]), 0.5, (0, 0, 0), 0.0)
    assert message.body_roll_rate == 0.0 and enc.substituted == 1   # the safe set-point instead

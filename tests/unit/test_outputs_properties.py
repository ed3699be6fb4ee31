"""Properties of the output encoders (Hypothesis): any finite law output packs into a valid,
in-range message; any non-finite one is never packed, and the mode's safe set-point goes
instead (counted)."""

from __future__ import annotations

import math

import pytest
from hypothesis import given
from hypothesis import strategies as st
from pymavlink.dialects.v20 import common as mavlink

from ni_mav.config import default_config_path, load_config
from ni_mav.service.outputs import OutputEncoder

CONFIG = load_config(default_config_path(), certify=False)
ANY = st.floats(allow_nan=True, allow_infinity=True)
FINITE = st.floats(allow_nan=False, allow_infinity=False)
TORQUES = st.lists(ANY, min_size=3, max_size=3)


def _encoder(mode: str) -> tuple[OutputEncoder, mavlink.MAVLink]:
    mav = mavlink.MAVLink(None, srcSystem=1, srcComponent=191)
    return OutputEncoder(mode, CONFIG.airframe, CONFIG.output, mav, 1, 1, clock=lambda: 12.5), mav


def _decoded(message, mav):
    """Pack as the service does and decode with a second, independent parser."""
    data = message.pack(mav)
    reader = mavlink.MAVLink(None)
    decoded = reader.parse_char(data)
    assert decoded is not None and decoded.get_type() == message.get_type()
    return decoded


def _finite(*values) -> bool:
    return all(math.isfinite(float(v)) for v in values)


@pytest.mark.filterwarnings("error::RuntimeWarning")   # no overflow on the way, either
@given(torque=TORQUES, thrust=ANY, yaw=FINITE)
def test_actuator_messages_are_finite_and_in_range(torque, thrust, yaw):
    encoder, mav = _encoder("actuator")
    message = _decoded(encoder.command(torque, thrust, (0.0, 0.0, 0.0), yaw=yaw), mav)
    controls = list(message.controls)
    assert _finite(*controls)
    assert all(-1.0 <= c <= 1.0 for c in controls[:3]) and 0.0 <= controls[3] <= 1.0
    assert controls[4:] == [0.0] * 4
    if not _finite(*torque, thrust):
        assert encoder.substituted == 1
        assert controls[:3] == [0.0, 0.0, 0.0]


@pytest.mark.filterwarnings("error::RuntimeWarning")
@given(torque=TORQUES, thrust=ANY, yaw=ANY)
def test_rates_messages_are_finite_and_within_max_rate(torque, thrust, yaw):
    encoder, mav = _encoder("rates")
    message = _decoded(encoder.command(torque, thrust, (0.0, 0.0, 0.0), yaw=yaw), mav)
    rates = (message.body_roll_rate, message.body_pitch_rate, message.body_yaw_rate)
    assert _finite(*rates, message.thrust, *message.q)
    # float32 on the wire: allow its rounding of the limit.
    assert all(abs(r) <= m * (1 + 1e-6) for r, m in zip(rates, CONFIG.output.max_rate))
    assert 0.0 <= message.thrust <= 1.0
    if not _finite(*torque, thrust):
        assert encoder.substituted == 1 and rates == (0.0, 0.0, 0.0)


@pytest.mark.filterwarnings("error::RuntimeWarning")
@given(reference=st.lists(ANY, min_size=3, max_size=3), thrust=ANY, yaw=ANY)
def test_attitude_messages_carry_a_unit_quaternion(reference, thrust, yaw):
    encoder, mav = _encoder("attitude")
    message = _decoded(encoder.command((0.0, 0.0, 0.0), thrust, reference, yaw=yaw), mav)
    assert _finite(*message.q, message.thrust)
    assert math.isclose(sum(q * q for q in message.q), 1.0, rel_tol=1e-5)
    assert 0.0 <= message.thrust <= 1.0

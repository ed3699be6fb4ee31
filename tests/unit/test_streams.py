"""Per-link stream schedules on simulated time: exact rates, -1 / 0 semantics, phase."""

from __future__ import annotations

import numpy as np
import pytest
from pymavlink.dialects.v20 import common as mavlink

from sitl.server.streams import DEFAULT_RATES_HZ, StreamSchedule

ATTITUDE = mavlink.MAVLINK_MSG_ID_ATTITUDE
QUATERNION = mavlink.MAVLINK_MSG_ID_ATTITUDE_QUATERNION
DT = 0.001


def emitted(schedule: StreamSchedule, msg_id: int, start: float, seconds: float) -> list[float]:
    """Times at which ``msg_id`` is due over ``seconds`` of 1 kHz physics steps."""
    times = []
    for k in range(int(round(start / DT)), int(round((start + seconds) / DT))):
        t = k * DT
        if msg_id in schedule.due(t):
            times.append(t)
    return times


@pytest.mark.parametrize("msg_id, rate", sorted(DEFAULT_RATES_HZ.items()))
def test_default_rates_are_exact_on_simulated_time(msg_id, rate):
    times = emitted(StreamSchedule(), msg_id, 0.0, 2.0)
    assert len(times) == pytest.approx(2.0 * rate, abs=1)


@pytest.mark.parametrize("rate_hz", [250.0, 333.0, 500.0])
def test_requested_interval_gives_that_rate(rate_hz):
    schedule = StreamSchedule()
    assert schedule.set_interval(ATTITUDE, 1e6 / rate_hz, now=0.5)
    times = emitted(schedule, ATTITUDE, 0.5, 2.0)
    assert len(times) == pytest.approx(2.0 * rate_hz, abs=1)
    assert np.max(np.diff(times)) <= 1.0 / rate_hz + DT + 1e-9
    assert schedule.interval_us(ATTITUDE) == round(1e6 / rate_hz)


def test_faster_than_physics_is_capped_at_one_per_step():
    schedule = StreamSchedule()
    schedule.set_interval(ATTITUDE, 200, now=0.0)                   # 5 kHz asked
    assert len(emitted(schedule, ATTITUDE, 0.0, 0.5)) == 500


def test_minus_one_disables_zero_restores_and_unknown_is_refused():
    schedule = StreamSchedule()
    assert schedule.set_interval(ATTITUDE, -1, now=0.0)
    assert schedule.interval_us(ATTITUDE) == -1
    assert emitted(schedule, ATTITUDE, 0.0, 0.5) == []
    assert schedule.set_interval(ATTITUDE, 0, now=0.5)
    assert schedule.interval_us(ATTITUDE) == 10_000
    assert not schedule.set_interval(mavlink.MAVLINK_MSG_ID_GPS_RAW_INT, 1000, now=0.5)
    assert schedule.interval_us(mavlink.MAVLINK_MSG_ID_GPS_RAW_INT) == 0


def test_streams_stay_in_phase_after_a_change():
    schedule = StreamSchedule()
    schedule.set_interval(ATTITUDE, 10_000, now=0.1234)
    attitude = set(emitted(schedule, ATTITUDE, 0.1234, 1.0))
    schedule = StreamSchedule()
    quaternion = set(emitted(schedule, QUATERNION, 0.0, 1.2))
    shared = {round(t, 6) for t in attitude} & {round(t, 6) for t in quaternion}
    assert len(shared) >= 45                                          # every QUATERNION step


def test_reset_restores_defaults():
    schedule = StreamSchedule()
    schedule.set_interval(ATTITUDE, 2000, now=0.0)
    schedule.reset(3.0)
    assert schedule.interval_us(ATTITUDE) == 10_000
    assert ATTITUDE in schedule.due(3.0)

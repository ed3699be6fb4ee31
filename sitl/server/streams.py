"""Telemetry stream rates of one link, scheduled on simulated time.

PX4 keeps a set of streams per MAVLink instance, each with an interval that
``MAV_CMD_SET_MESSAGE_INTERVAL`` changes for that link only. The defaults here are PX4's for an
onboard link (``mavlink_main.cpp``, ``MAVLINK_MODE_ONBOARD``), trimmed to what the SITL models.

Streams are due on the simulated clock: a stream with interval ``T`` is emitted at the first
physics step at or after each multiple ``k T`` of simulated time, so its long-run rate is exactly
``1 / T`` (at most one message per physics step, so at most the physics rate) and streams whose
intervals divide each other stay in phase (``ATTITUDE`` and ``ATTITUDE_QUATERNION`` sent at the
same step carry the same estimate).
"""

from __future__ import annotations

import math

from pymavlink.dialects.v20 import common as mavlink

#: Default stream rates [Hz] of an onboard link.
DEFAULT_RATES_HZ = {
    mavlink.MAVLINK_MSG_ID_HEARTBEAT: 1.0,
    mavlink.MAVLINK_MSG_ID_SYS_STATUS: 1.0,
    mavlink.MAVLINK_MSG_ID_ATTITUDE: 100.0,
    mavlink.MAVLINK_MSG_ID_ATTITUDE_QUATERNION: 50.0,
    mavlink.MAVLINK_MSG_ID_LOCAL_POSITION_NED: 30.0,
    mavlink.MAVLINK_MSG_ID_GLOBAL_POSITION_INT: 10.0,
    mavlink.MAVLINK_MSG_ID_HIGHRES_IMU: 50.0,
    mavlink.MAVLINK_MSG_ID_ATTITUDE_TARGET: 10.0,
    mavlink.MAVLINK_MSG_ID_SERVO_OUTPUT_RAW: 10.0,
    mavlink.MAVLINK_MSG_ID_ACTUATOR_OUTPUT_STATUS: 10.0,
    mavlink.MAVLINK_MSG_ID_EXTENDED_SYS_STATE: 5.0,
    mavlink.MAVLINK_MSG_ID_SYSTEM_TIME: 1.0,
}

#: Streams that may be requested although they are off by default.
OPTIONAL_STREAMS = (
    mavlink.MAVLINK_MSG_ID_RC_CHANNELS,
    mavlink.MAVLINK_MSG_ID_HOME_POSITION,
    mavlink.MAVLINK_MSG_ID_BATTERY_STATUS,
    mavlink.MAVLINK_MSG_ID_VFR_HUD,
)


class StreamSchedule:
    """Per-link intervals and due times of the telemetry streams.

    Parameters
    ----------
    defaults_hz : dict, optional
        Message id -> default rate [Hz] (:data:`DEFAULT_RATES_HZ`).
    optional : iterable of int, optional
        Message ids that are off by default but may be switched on.
    """

    def __init__(self, defaults_hz: dict[int, float] | None = None,
                 optional=OPTIONAL_STREAMS) -> None:
        self.defaults = {msg_id: 1.0 / rate for msg_id, rate in
                         (DEFAULT_RATES_HZ if defaults_hz is None else defaults_hz).items()}
        self.streamable = frozenset(self.defaults) | frozenset(optional)
        self.reset(0.0)

    def reset(self, now: float) -> None:
        """Back to the default intervals, all due at ``now`` [s] (boot and reboot)."""
        self.intervals: dict[int, float] = dict(self.defaults)
        self._next_due = {msg_id: now for msg_id in self.intervals}

    def set_interval(self, msg_id: int, interval_us: float, now: float) -> bool:
        """``MAV_CMD_SET_MESSAGE_INTERVAL``: ``interval_us`` > 0 sets, -1 disables, 0 restores.

        Returns False if ``msg_id`` is not a stream this vehicle can send.
        """
        if msg_id not in self.streamable or not math.isfinite(interval_us):
            return False
        if interval_us == 0:
            interval = self.defaults.get(msg_id)
        elif interval_us < 0:
            interval = None
        else:
            interval = interval_us * 1e-6
        if interval is None:
            self.intervals.pop(msg_id, None)
            self._next_due.pop(msg_id, None)
        else:
            self.intervals[msg_id] = interval
            self._next_due[msg_id] = _next_multiple(now, interval)
        return True

    def interval_us(self, msg_id: int) -> int:
        """``MESSAGE_INTERVAL.interval_us``: the interval, -1 if off, 0 if not available."""
        if msg_id in self.intervals:
            return int(round(self.intervals[msg_id] * 1e6))
        return -1 if msg_id in self.streamable else 0

    def due(self, now: float) -> list[int]:
        """Message ids due at ``now`` [s]; each is then scheduled one interval later."""
        due = []
        for msg_id, next_due in self._next_due.items():
            if now + 1e-9 >= next_due:
                due.append(msg_id)
                following = next_due + self.intervals[msg_id]
                # Behind by more than one interval (e.g. faster than the physics rate): no burst.
                self._next_due[msg_id] = following if following > now else _next_multiple(
                    now + 1e-9, self.intervals[msg_id])
        return due


def _next_multiple(now: float, interval: float) -> float:
    """The first multiple of ``interval`` at or after ``now`` [s]."""
    return math.ceil(now / interval - 1e-9) * interval

"""The emulated autopilot's own HOLD loop: altitude and (loosely) position, around its cascade.

PX4's AUTO.LOITER runs a full position controller (``mc_pos_control``). The SITL needs much less:
a vehicle that stays where it was left while no companion is flying it, so a failover to HOLD is
visibly safe. This is a pair of PD loops on acceleration, turned into an attitude reference and
a collective thrust:

* vertical: ``a_down = kp_z (z_t - z) - kd_z v_z``, thrust
  ``T = m (g - a_down) / (cos roll cos pitch)``;
* horizontal: ``a = kp_xy (p_t - p) - kd_xy v`` (NED, clipped to ``max_accel_xy``), rotated into the
  heading frame and mapped to tilt: ``pitch_ref = -atan(a_fwd / g)``,
  ``roll_ref = atan(a_right / g)``, each clipped to ``max_tilt``.

Gains (defaults of :class:`HoldGains`): vertical natural frequency 1.5 rad/s with damping 0.9
(``kp_z = 2.25 s^-2``, ``kd_z = 2.7 s^-1``); horizontal 0.63 rad/s with damping 0.95
(``kp_xy = 0.4 s^-2``, ``kd_xy = 1.2 s^-1``), slow enough to sit well below the attitude loop.
Position and velocity are the plant's true values: the SITL has no position estimator.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ni_mav.airframe import Airframe


@dataclass(frozen=True)
class HoldGains:
    """Gains and limits of :class:`HoldController` (SI)."""

    kp_z: float = 2.25          # [1/s^2]
    kd_z: float = 2.7           # [1/s]
    kp_xy: float = 0.4          # [1/s^2]
    kd_xy: float = 1.2          # [1/s]
    max_accel_z: float = 4.0    # [m/s^2]
    max_accel_xy: float = 2.0   # [m/s^2]
    max_tilt: float = np.deg2rad(15.0)  # [rad]
    max_throttle: float = 0.9   # normalised collective


@dataclass(frozen=True)
class HoldTarget:
    """Where HOLD keeps the vehicle: NED position [m] and yaw [rad]."""

    position: np.ndarray
    yaw: float


class HoldController:
    """Altitude and position hold producing an attitude reference and collective thrust.

    Parameters
    ----------
    airframe : Airframe
        Mass, gravity and rotor thrust (for the normalised collective).
    gains : HoldGains, optional
    """

    def __init__(self, airframe: Airframe, gains: HoldGains = HoldGains()) -> None:
        self.airframe = airframe
        self.gains = gains

    def update(self, target: HoldTarget, position, velocity, euler) -> tuple[np.ndarray, float]:
        """One step of the hold loop.

        Parameters
        ----------
        target : HoldTarget
        position, velocity : array_like, shape (3,)
            NED position [m] and velocity [m/s].
        euler : array_like, shape (3,)
            Current (roll, pitch, yaw) estimate [rad], for heading and tilt compensation.

        Returns
        -------
        reference : numpy.ndarray, shape (3,)
            Attitude reference (roll, pitch, yaw) [rad].
        throttle : float
            Normalised collective thrust, 0..max_throttle.
        """
        g = self.gains
        # Scalar maths (math, not numpy): this runs at the autopilot rate in real time.
        north = g.kp_xy * (target.position[0] - position[0]) - g.kd_xy * velocity[0]
        east = g.kp_xy * (target.position[1] - position[1]) - g.kd_xy * velocity[1]
        norm = math.hypot(north, east)
        if norm > g.max_accel_xy:
            north, east = north * g.max_accel_xy / norm, east * g.max_accel_xy / norm
        yaw = float(euler[2])
        forward = math.cos(yaw) * north + math.sin(yaw) * east
        right = -math.sin(yaw) * north + math.cos(yaw) * east
        gravity = self.airframe.gravity
        roll_ref = _clip(math.atan(right / gravity), g.max_tilt)
        pitch_ref = _clip(-math.atan(forward / gravity), g.max_tilt)

        accel_down = g.kp_z * (target.position[2] - position[2]) - g.kd_z * velocity[2]
        accel_down = _clip(float(accel_down), g.max_accel_z)
        tilt_cos = max(math.cos(euler[0]) * math.cos(euler[1]), 0.5)
        thrust = self.airframe.mass * (gravity - accel_down) / tilt_cos
        throttle = min(max(self.airframe.normalise_thrust(thrust), 0.0), g.max_throttle)
        return np.array([roll_ref, pitch_ref, target.yaw]), throttle


def _clip(value: float, limit: float) -> float:
    return min(max(value, -limit), limit)

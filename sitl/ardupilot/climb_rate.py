"""The ArduCopter flavour's vertical loop: a climb-rate demand (m/s, up) -> collective throttle.

ArduCopter's modes that do not take a manual throttle (ALT_HOLD, LOITER, GUIDED, the climb-rate
semantic of SET_ATTITUDE_TARGET, LAND) hand a climb rate to ``AC_PosControl``'s U axis
(``set_pos_target_U_from_climb_rate_cm``): the rate is integrated into an altitude target, a P
loop on the altitude error (``PSC_POSZ_P``) corrects the velocity target, and a velocity loop
(``PSC_VELZ_P``) feeds an acceleration PID that sets the throttle. This module is a compact
version of that chain, written for the SITL (not a port of ``AC_PosControl``):

* the demand ``w_d`` is clipped to ``[-v_dn, v_up]`` and shaped: the commanded climb rate
  ``w_c`` follows it with at most ``accel_z`` of acceleration (``WPNAV_ACCEL_Z``; ArduPilot's
  shaping is jerk-limited too, left out here), ``a_c = dw_c/dt``;
* altitude target ``h_t += w_c dt``, kept within :attr:`ClimbGains.leash` of the altitude (as
  ArduPilot limits its position error);
* velocity target ``w_t = clip(w_c + kp_pos (h_t - h), -v_dn, v_up)``;
* acceleration ``a = a_c + kp_vel (w_t - w) + I``, ``I += ki_vel (w_t - w) dt`` (clamped at
  ``integrator_max``; it learns any hover-throttle error, as ArduPilot's ``PSC_ACCZ_I`` does),
  ``a`` clipped to ``max_accel``;
* throttle ``u = m (g + a) / T_max`` (``Airframe.normalise_thrust``), then ArduPilot's angle boost
  (``ATC_ANGLE_BOOST``, :func:`angle_boost`).

Gains (:class:`ClimbGains`): ``kp_pos`` 1.0 1/s (ArduCopter's ``PSC_POSZ_P`` default),
``kp_vel`` 5.0 1/s (``PSC_VELZ_P``), ``ki_vel`` 2.0 1/s^2, ``accel_z`` 1 m/s^2
(``WPNAV_ACCEL_Z`` 100 cm/s^2). Linearised (``h'' = a``; with the feed-forward the error
dynamics do not depend on the commanded rate) the closed loop has the characteristic polynomial
``s^3 + kp_vel s^2 + (kp_vel kp_pos + ki_vel) s + ki_vel kp_pos = s^3 + 5 s^2 + 7 s + 2``: real
poles at -0.38, -2 and -2.62 rad/s (stable; Routh: 5 * 7 > 2), well below the attitude loop and
the 0.03 s motor lag.
Altitude and climb rate are the plant's true values (the SITL has no estimator).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from ni_mav.airframe import Airframe


@dataclass(frozen=True)
class ClimbGains:
    """Gains and limits of :class:`ClimbRateController` (SI)."""

    kp_pos: float = 1.0          # [1/s]    PSC_POSZ_P
    kp_vel: float = 5.0          # [1/s]    PSC_VELZ_P
    ki_vel: float = 2.0          # [1/s^2]
    integrator_max: float = 3.0  # [m/s^2]
    max_accel: float = 5.0       # [m/s^2]
    leash: float = 1.0           # [m] largest altitude-target lead over the altitude


def angle_boost(throttle: float, roll: float, pitch: float) -> float:
    """ArduPilot ``get_throttle_boosted``: keep the vertical thrust while tilted.

    ``u / clip(cos(tilt), 0.1, 1)`` times an "inverted factor" ``clip(10 cos(tilt), 0, 1)`` that
    fades the boost out beyond about 84 deg of tilt, with ``cos(tilt) = cos(roll) cos(pitch)``.

    Parameters
    ----------
    throttle : float
        Normalised collective before the boost.
    roll, pitch : float
        Current attitude [rad].
    """
    cos_tilt = math.cos(roll) * math.cos(pitch)
    inverted_factor = min(max(10.0 * cos_tilt, 0.0), 1.0)
    return throttle * inverted_factor / min(max(cos_tilt, 0.1), 1.0)


class ClimbRateController:
    """Climb-rate demand -> boosted normalised collective.

    Parameters
    ----------
    airframe : Airframe
        Mass, gravity and maximum collective thrust.
    period : float
        Time between :meth:`update` calls [s].
    speed_up, speed_down : float
        Largest climb and descent rates [m/s] (``WPNAV_SPEED_UP`` / ``_DN``), both > 0.
    accel_z : float
        Largest change of the commanded climb rate [m/s^2] (``WPNAV_ACCEL_Z``).
    gains : ClimbGains, optional
    """

    def __init__(self, airframe: Airframe, period: float, speed_up: float = 2.5,
                 speed_down: float = 1.5, accel_z: float = 1.0,
                 gains: ClimbGains = ClimbGains()) -> None:
        if period <= 0:
            raise ValueError(f"period must be > 0, got {period}")
        self.airframe = airframe
        self.period = float(period)
        self.gains = gains
        self.set_speed_limits(speed_up, speed_down, accel_z)
        self.reset(0.0)

    def set_speed_limits(self, speed_up: float, speed_down: float, accel_z: float) -> None:
        """New ``WPNAV_SPEED_UP`` / ``_DN`` [m/s] and ``WPNAV_ACCEL_Z`` [m/s^2] (each at least
        0.1)."""
        self.speed_up = max(float(speed_up), 0.1)
        self.speed_down = max(float(speed_down), 0.1)
        self.accel_z = max(float(accel_z), 0.1)

    def reset(self, altitude: float, climb_rate: float = 0.0) -> None:
        """``init_U_controller``: hold ``altitude`` [m] from ``climb_rate`` [m/s], integrator
        cleared."""
        self.altitude_target = float(altitude)
        self.commanded_rate = float(climb_rate)
        self.integrator = 0.0

    def update(self, climb_rate_demand: float, altitude: float, climb_rate: float, roll: float,
               pitch: float) -> float:
        """One period of the loop.

        Parameters
        ----------
        climb_rate_demand : float
            Wanted climb rate [m/s], positive up (clipped to the speed limits).
        altitude, climb_rate : float
            Current altitude [m] and climb rate [m/s], positive up.
        roll, pitch : float
            Current attitude [rad] (for the angle boost).

        Returns
        -------
        float
            Normalised collective in [0, 1], angle boost included.
        """
        g = self.gains
        demand = min(max(float(climb_rate_demand), -self.speed_down), self.speed_up)
        step = self.accel_z * self.period
        previous = self.commanded_rate
        self.commanded_rate = min(max(demand, previous - step), previous + step)
        feed_forward = (self.commanded_rate - previous) / self.period
        target = self.altitude_target + self.commanded_rate * self.period
        self.altitude_target = min(max(target, altitude - g.leash), altitude + g.leash)
        velocity_target = self.commanded_rate + g.kp_pos * (self.altitude_target - altitude)
        velocity_target = min(max(velocity_target, -self.speed_down), self.speed_up)
        velocity_error = velocity_target - climb_rate
        self.integrator += g.ki_vel * velocity_error * self.period
        self.integrator = min(max(self.integrator, -g.integrator_max), g.integrator_max)
        accel = feed_forward + g.kp_vel * velocity_error + self.integrator
        accel = min(max(accel, -g.max_accel), g.max_accel)
        airframe = self.airframe
        throttle = airframe.normalise_thrust(airframe.mass * (airframe.gravity + accel))
        return min(max(angle_boost(throttle, roll, pitch), 0.0), 1.0)

"""Collective thrust: hover, fixed, or a velocity-free NI altitude hold.

* ``hover``    - ``m g / (cos roll cos pitch)``, the tilt compensation clipped at 60 deg, normalised
  with :meth:`ni_mav.airframe.Airframe.normalise_thrust`.
* ``fixed``    - a constant normalised thrust.
* ``altitude`` - the NI structure of the attitude law (paper Sections 4.1-4.2) applied to height
  ``h = -z`` (LOCAL_POSITION_NED z only; no velocity): with ``e = h - h_ref``,
  ``F = m g + (-k_z e + v)``, ``v' = -gamma_z phi_z v + gamma_z e``, tilt-compensated. The plant
  ``m h'' = F - m g`` is a double integrator like each attitude axis, so the same DC-gain
  condition applies: ``phi_z k_z > 1`` (linearised characteristic polynomial
  ``m s^3 + m gamma_z phi_z s^2 + k_z s + gamma_z (k_z phi_z - 1)``, Hurwitz iff
  ``k_z phi_z > 1``). ``h_ref`` is the height at engagement.
"""

from __future__ import annotations

import math

import numpy as np

#: Tilt compensation stops growing beyond this tilt [rad] (1/cos 60 deg = 2).
HOVER_TILT_LIMIT = math.radians(60.0)


def tilt_compensation(roll: float, pitch: float, max_tilt: float) -> float:
    """``1 / cos(tilt)`` with ``cos(tilt) = cos roll cos pitch``, tilt clipped at ``max_tilt`` [rad]."""
    return 1.0 / max(math.cos(roll) * math.cos(pitch), math.cos(max_tilt))


def altitude_dc_gain_margin(kp: float, phi: float) -> float:
    """``phi_z k_z - 1``: positive when the altitude loop meets the NI DC-gain condition."""
    return float(phi) * float(kp) - 1.0


def altitude_certificate(thrust, airframe) -> dict:
    """The altitude loop's stability certificate (for :mod:`ni_mav.analysis`).

    Parameters
    ----------
    thrust : ni_mav.config.ThrustConfig
    airframe : ni_mav.airframe.Airframe

    Returns
    -------
    dict
        ``certified`` (bool), ``condition`` (text), ``phi_kp`` (value), ``margin``
        (``phi_z k_z - 1``) and ``poles`` (linearised closed loop [1/s], complex).
    """
    kp, gamma, phi, m = thrust.altitude_kp, thrust.altitude_gamma, thrust.altitude_phi, airframe.mass
    poles = np.roots([m, m * gamma * phi, kp, gamma * (kp * phi - 1.0)])
    margin = altitude_dc_gain_margin(kp, phi)
    return {"certified": bool(margin > 0.0 and np.all(poles.real < 0.0)),
            "condition": "altitude_phi * altitude_kp > 1",
            "phi_kp": phi * kp, "margin": margin, "poles": poles}


class HoverThrust:
    """``m g`` tilt-compensated, normalised (see module docstring)."""

    def __init__(self, airframe) -> None:
        self.airframe = airframe

    def engage(self, position_z: float | None) -> None:
        """Nothing to remember."""

    def value(self, attitude, position_z: float | None) -> float:
        """Normalised thrust in [0, 1] for the attitude (roll, pitch, yaw) [rad]."""
        force = self.airframe.hover_thrust * tilt_compensation(attitude[0], attitude[1], HOVER_TILT_LIMIT)
        return min(max(self.airframe.normalise_thrust(force), 0.0), 1.0)


class FixedThrust:
    """A constant normalised thrust."""

    def __init__(self, value: float) -> None:
        self.thrust = float(value)

    def engage(self, position_z: float | None) -> None:
        """Nothing to remember."""

    def value(self, attitude, position_z: float | None) -> float:
        """The configured value."""
        return self.thrust


class AltitudeThrust:
    """Velocity-free NI altitude hold (see module docstring), sampled at the loop period.

    Parameters
    ----------
    airframe : ni_mav.airframe.Airframe
    kp : float
        ``k_z`` [N/m].
    gamma : float
        ``gamma_z`` [1/s per unit of phi].
    phi : float
        ``phi_z`` [m/N].
    period : float
        Loop period T [s].
    max_tilt : float
        Tilt-compensation limit [rad].
    """

    def __init__(self, airframe, kp: float, gamma: float, phi: float, period: float,
                 max_tilt: float) -> None:
        if altitude_dc_gain_margin(kp, phi) <= 0.0:
            raise ValueError(f"altitude loop needs phi*kp > 1, got {phi}*{kp} = {phi * kp}")
        self.airframe = airframe
        self.kp = float(kp)
        self.max_tilt = float(max_tilt)
        # Exact zero-order-hold sampling of the scalar lag v' = -g p v + g e (one exponential; no
        # need for scipy's matrix version): v+ = a v + b e, a = exp(-g p T), b = (1 - a)/p.
        self.a = math.exp(-gamma * phi * period)
        self.b = (1.0 - self.a) / phi
        self.target = None
        self.v = 0.0

    def engage(self, position_z: float | None) -> None:
        """Hold the height at engagement (``h_ref = -z``) and clear the filter."""
        self.target = None if position_z is None else -float(position_z)
        self.v = 0.0

    def value(self, attitude, position_z: float | None) -> float:
        """Normalised thrust for the attitude [rad] and NED ``z`` [m] (hover when z is unknown)."""
        if position_z is None or self.target is None or not math.isfinite(position_z):
            force = self.airframe.hover_thrust
        else:
            error = -float(position_z) - self.target
            force = self.airframe.hover_thrust - self.kp * error + self.v
            self.v = self.a * self.v + self.b * error
        force *= tilt_compensation(attitude[0], attitude[1], self.max_tilt)
        return min(max(self.airframe.normalise_thrust(force), 0.0), 1.0)


def make_thrust(config, airframe=None):
    """The thrust source of a :class:`ni_mav.config.Config` (``airframe``: as the vehicle flies
    it, e.g. with its hover throttle; default the config's)."""
    thrust = config.thrust
    airframe = config.airframe if airframe is None else airframe
    if thrust.mode == "hover":
        return HoverThrust(airframe)
    if thrust.mode == "fixed":
        return FixedThrust(thrust.fixed)
    return AltitudeThrust(airframe, thrust.altitude_kp, thrust.altitude_gamma,
                          thrust.altitude_phi, config.loop.period, thrust.altitude_max_tilt)

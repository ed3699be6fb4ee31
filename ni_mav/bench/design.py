"""NI gains in design coordinates, and the cheap linear checks the tuner and its trade-off use.

Design coordinates of one axis
------------------------------
Linearised, the NI law (paper eqs. ``control_law`` and ``SNI_controller``) is the lead filter

    ``tau = -kp (s + a (1 - g)) / (s + a) e``   with   ``g = 1/(phi kp)``,  ``a = Gamma phi``

(DESIGN.md section 2): a high-frequency gain ``kp``, a low-frequency stiffness
``kp - 1/phi = kp (1 - g)``, a pole at ``a`` [1/s] and a zero at ``a (1 - g)``. So ``g`` *is*
the paper's DC-gain ratio (``gamma = max_i g_i``, Assumption 4) and ``1/(1 - g)`` is the lead
ratio: the certificate's ``g <= 0.95`` caps the phase lead the law can give at
``asin((1 - (1-g)) / (1 + (1-g)))`` = 64.8 deg, and the stiffness at ``kp / 20``. Searching over
``(kp, g, a)`` with ``g in (0, 0.95]`` keeps every candidate certified by construction.

Linear checks (pure numpy/scipy, no harness)
--------------------------------------------
* :func:`torque_noise_rms` - RMS torque from white attitude noise, exact for the sampled law
  (open loop); :func:`closed_loop_torque_noise_rms` the same through the closed loop (what flies).
* :func:`loop_margins` - crossover and phase margin of the loop with motor lag and delay.
* :func:`linear_step` - the sampled closed loop's clipped step (:mod:`ni_mav.analysis.response`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.linalg import solve_discrete_lyapunov
from scipy.optimize import brentq

from ni_mav.analysis.linear import sampled_loop
from ni_mav.analysis.response import step_response
from ni_mav.control.ni import discretise_filter


@dataclass(frozen=True)
class AxisDesign:
    """One axis' NI gains in design coordinates.

    Attributes
    ----------
    kp : float
        Inner-loop stiffness, the law's high-frequency gain [N m/rad].
    g : float
        DC-gain ratio ``1/(phi kp)`` in (0, 1); the certificate needs ``g <= 0.95``.
    a : float
        Filter pole ``Gamma phi`` [1/s].
    ki : float
        Integral gain on the attitude error [N m/(rad s)] (0: the paper's law).
    """

    kp: float
    g: float
    a: float
    ki: float = 0.0

    @property
    def phi(self) -> float:
        """``Phi`` [rad/(N m)]."""
        return 1.0 / (self.g * self.kp)

    @property
    def gamma(self) -> float:
        """``Gamma`` (diagonal entry) [N m/(rad s) per rad/(N m), i.e. a / phi]."""
        return self.a / self.phi

    @property
    def stiffness(self) -> float:
        """Disturbance stiffness ``kp - 1/phi`` [N m/rad]: steady error = torque / stiffness."""
        return self.kp * (1.0 - self.g)

    @property
    def lead_ratio(self) -> float:
        """Pole over zero of the lead, ``1/(1 - g)``."""
        return 1.0 / (1.0 - self.g)

    @classmethod
    def from_gains(cls, kp: float, gamma: float, phi: float, ki: float = 0.0) -> "AxisDesign":
        """From raw gains (``gamma`` the axis' diagonal entry)."""
        return cls(kp=float(kp), g=1.0 / (float(phi) * float(kp)), a=float(gamma) * float(phi),
                   ki=float(ki))

    def as_dict(self) -> dict:
        """Raw and design values, for reports."""
        return {"kp": self.kp, "gamma": self.gamma, "phi": self.phi, "g": self.g, "a": self.a,
                "ki": self.ki, "stiffness": self.stiffness}


# ------------------------------------------------------------------------------------ noise
def torque_noise_rms(design: AxisDesign, noise: float, rate_hz: float,
                     discretisation: str = "zoh") -> float:
    """RMS torque [N m] caused by white attitude noise of ``noise`` rad (1 sigma) per sample.

    The sampled law is ``tau_k = -kp e_k + c x_k`` with ``x_{k+1} = A x_k + b e_k``, so its impulse
    response is ``h_0 = d - kp``, ``h_j = c A^(j-1) b`` and for independent samples
    ``RMS = noise sqrt(sum h_j^2) = noise sqrt((d - kp)^2 + (c b)^2 / (1 - A^2))``. Open loop:
    the plant's roll-off makes the closed-loop value a few per cent lower at these gains.
    """
    filt = discretise_filter(np.full(3, design.gamma), np.full(3, design.phi), 1.0 / rate_hz,
                             discretisation)
    a, b, c, d = (float(m[0, 0]) for m in (filt.a, filt.b, filt.c, filt.d))
    tail = (c * b) ** 2 / (1.0 - a * a) if abs(a) < 1.0 else math.inf
    return float(noise * math.sqrt((d - design.kp) ** 2 + tail))


def closed_loop_torque_noise_rms(design: AxisDesign, noise: float, rate_hz: float, inertia: float,
                                 motor_lag: float, latency: float,
                                 discretisation: str = "zoh") -> float:
    """RMS torque command [N m] from white attitude noise (1 sigma ``noise`` rad) in closed loop.

    The noise enters where the measurement does, i.e. like a reference ``-n``, in the sampled
    loop of :func:`ni_mav.analysis.linear.sampled_loop` (``x+ = A x + B r``, ``tau = F x + G r``);
    the stationary variance is ``noise^2 (F W F^T + G G^T)`` with ``W = A W A^T + B B^T`` (discrete
    Lyapunov). Near crossover the loop amplifies the noise, so this is typically 5-20 % above
    :func:`torque_noise_rms`. ``inf`` for an unstable loop.
    """
    loop = sampled_loop([design.kp], [design.gamma], [design.phi], rate_hz, [inertia], motor_lag,
                        delay_samples=1, extra_latency_s=latency, discretisation=discretisation)
    return loop_torque_noise_rms(loop, noise)


def loop_torque_noise_rms(loop, noise: float) -> float:
    """RMS of the law's torque command [N m] on axis 0 of any sampled loop
    (:class:`ni_mav.analysis.linear.ProbedLoop`: the torque loop or the rates loop) from white
    attitude noise of ``noise`` rad (1 sigma), entering like a reference ``-n``
    (:func:`closed_loop_torque_noise_rms`); ``inf`` for an unstable loop."""
    if loop.spectral_radius() >= 1.0:
        return math.inf
    a_cl, b_cl = loop.closed_loop()
    mats = loop.matrices()
    f, g = mats["F"], mats["G"]
    w = solve_discrete_lyapunov(a_cl, b_cl @ b_cl.T)
    variance = float((f @ w @ f.T + g @ g.T)[0, 0])
    return float(noise * math.sqrt(max(variance, 0.0)))


# ---------------------------------------------------------------------------------- margins
@dataclass(frozen=True)
class Margins:
    """Gain crossover ``crossover`` [rad/s] and phase margin ``phase_margin`` [deg]
    (``None`` when the loop gain never crosses 1 below Nyquist)."""

    crossover: float | None
    phase_margin: float | None


def _law_coefficients(design: AxisDesign, period: float, discretisation: str):
    """``(A, b, c, d)`` of the sampled outer filter of one axis (scalars)."""
    filt = discretise_filter(np.full(3, design.gamma), np.full(3, design.phi), period,
                             discretisation)
    return tuple(float(m[0, 0]) for m in (filt.a, filt.b, filt.c, filt.d))


def _loop_gain(coefficients, kp: float, omega, period: float, inertia: float, motor_lag: float,
               delay: float) -> np.ndarray:
    a, b, c, d = coefficients
    omega = np.asarray(omega, dtype=float)
    law = kp - d - c * b / (np.exp(1j * omega * period) - a)
    s = 1j * omega
    return law * np.exp(-s * (delay + period / 2.0)) / (inertia * s * s * (motor_lag * s + 1.0))


def loop_gain(design: AxisDesign, omega, rate_hz: float, inertia: float, motor_lag: float,
              delay: float, discretisation: str = "zoh") -> np.ndarray:
    """Open-loop gain ``L(j omega)`` of one axis [-], negative-feedback convention.

    ``L = K(e^{j omega T}) e^{-j omega (delay + T/2)} / (J (j omega)^2 (tau_m j omega + 1))``:
    the law's exact discrete transfer ``K(z) = kp - d - c b / (z - A)`` (DC value: the stiffness),
    the pure delay (compute delay plus latency) and the hold's half-sample lag.
    """
    period = 1.0 / rate_hz
    return _loop_gain(_law_coefficients(design, period, discretisation), design.kp, omega,
                      period, inertia, motor_lag, delay)


def loop_margins(design: AxisDesign, rate_hz: float, inertia: float, motor_lag: float,
                 delay: float, discretisation: str = "zoh") -> Margins:
    """Crossover and phase margin of :func:`loop_gain` (first crossing of ``|L| = 1``)."""
    period = 1.0 / rate_hz
    coefficients = _law_coefficients(design, period, discretisation)

    def gain(omega):
        return _loop_gain(coefficients, design.kp, omega, period, inertia, motor_lag, delay)

    grid = np.geomspace(0.05, 0.999 * math.pi * rate_hz, 600)
    below = np.flatnonzero(np.abs(gain(grid)) < 1.0)
    if below.size == 0 or below[0] == 0:
        return Margins(None, None)
    k = int(below[0])
    crossover = math.exp(brentq(lambda log_w: math.log(abs(gain(math.exp(log_w)))),
                                math.log(grid[k - 1]), math.log(grid[k])))
    margin = math.degrees(float(np.angle(gain(crossover)))) + 180.0
    return Margins(crossover, float((margin + 180.0) % 360.0 - 180.0))


# ------------------------------------------------------------------------------- step (lin)
def linear_step(design: AxisDesign, rate_hz: float, inertia: float, motor_lag: float,
                latency: float, torque_limit: float, amplitude: float, horizon: float,
                discretisation: str = "zoh"):
    """Clipped step of the sampled linear loop (one sample of compute delay plus ``latency``).

    Returns
    -------
    ni_mav.analysis.response.StepMetrics or None
        ``None`` when the sampled loop is unstable (spectral radius >= 1).
    """
    loop = sampled_loop([design.kp], [design.gamma], [design.phi], rate_hz, [inertia], motor_lag,
                        delay_samples=1, extra_latency_s=latency, discretisation=discretisation)
    if loop.spectral_radius() >= 1.0:
        return None
    return step_response(loop, 0, amplitude, torque_limit=[torque_limit], horizon=horizon)

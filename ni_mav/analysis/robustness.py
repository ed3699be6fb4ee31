"""Robustness of the sampled loop: gain, phase and delay margins, and an uncertainty box.

The loop is the torque loop, or in ``rates`` mode the NI law through the autopilot's rate loop
(:mod:`ni_mav.analysis.rate_loop`); there the gain margins vary the torque the vehicle produces
behind its rate loop, and the phase margin breaks the loop at the NI law's output.

Informative: ``ni-mav check`` prints it and ``--json`` carries it; the service refuses only a
nominally unstable loop (:mod:`ni_mav.analysis.certificate`). Every figure comes from the same
sampled linearised loop the certificate uses (:func:`ni_mav.analysis.linear.sampled_loop`: plant,
motor lag, ZOH, the computation delay, the controller's own sampled filter, and the integral term
when ``ki > 0``), per axis when Gamma is diagonal, the coupled loop otherwise.

* **Gain margins**: the factors by which the torque the vehicle produces per unit commanded may
  grow (``gain_margin_up``) or shrink (``gain_margin_down``) before the loop goes unstable
  (bisection on the spectral radius; ``None`` beyond 100x or below 1/100).
* **Phase margin**: at each crossover of the loop broken at the torque command,
  ``G(z) = -F (zI - P)^-1 E`` on the unit circle, ``180 deg + arg G``; the smallest one (one axis
  only; ``None`` for the coupled loop).
* **Delay margin**: the smallest extra latency [s], beyond the certified loop's, at which the
  loop is unstable (a 5 ms scan to 200 ms, then bisection; ``None`` when stable throughout).
* **Box**: the spectral radius on a grid over inertia, motor lag, extra latency and torque scale
  (:class:`UncertaintyBox`; corners included); how many points are stable, and the worst one.
"""

from __future__ import annotations

import itertools
import math
from dataclasses import asdict, dataclass, field

import numpy as np

from ni_mav.analysis.rate_loop import RateLoop, flown_effectiveness, loop_builder

AXES = ("roll", "pitch", "yaw")
#: Delay margin scan: step and end [s].
DELAY_STEP_S, DELAY_END_S = 0.005, 0.2
#: Gain margin search range (factor).
GAIN_RANGE = 100.0


@dataclass(frozen=True)
class UncertaintyBox:
    """Ranges of the box (issue defaults: inertia x0.5..x2, motor lag x1..x2, extra latency
    0..40 ms, torque scale x0.7..x1.4), each sampled at ``grid`` points."""

    inertia_scale: tuple[float, float] = (0.5, 2.0)
    motor_lag_scale: tuple[float, float] = (1.0, 2.0)
    extra_latency_s: tuple[float, float] = (0.0, 0.040)
    torque_scale: tuple[float, float] = (0.7, 1.4)
    grid: int = 3

    def points(self):
        """Every grid point as a dict (corners included)."""
        axes = [np.linspace(lo, hi, self.grid) for lo, hi in
                (self.inertia_scale, self.motor_lag_scale, self.extra_latency_s, self.torque_scale)]
        for inertia, lag, latency, torque in itertools.product(*axes):
            yield {"inertia_scale": float(inertia), "motor_lag_scale": float(lag),
                   "extra_latency_s": float(latency), "torque_scale": float(torque)}


@dataclass
class LoopRobustness:
    """Margins and box result of one loop (module docstring)."""

    loop: str
    gain_margin_up: float | None = None
    gain_margin_down: float | None = None
    phase_margin_deg: float | None = None
    crossover_rad_s: float | None = None
    delay_margin_s: float | None = None
    box_points: int = 0
    box_stable: int = 0
    box_worst_radius: float = math.nan
    box_worst_point: dict = field(default_factory=dict)

    def to_dict(self) -> dict:
        return asdict(self)


class _Loop:
    """Builds the sampled loop of one group of axes with the box's variations."""

    def __init__(self, config, group: list[int], rate_loop: RateLoop | None = None) -> None:
        controller, airframe = config.controller, config.airframe
        self.group = group
        effectiveness = None if rate_loop is None else flown_effectiveness(airframe, rate_loop)
        self._build = loop_builder(rate_loop, effectiveness, config.loop.rate_hz)
        self.rate_loop = None if rate_loop is None else rate_loop.axis(group)
        self.effectiveness = () if effectiveness is None else tuple(effectiveness[group])
        gamma = controller.gamma_matrix[np.ix_(group, group)]
        self.kp = np.asarray(controller.kp)[group]
        self.gamma = gamma if len(group) > 1 else np.diag(gamma)
        self.phi = np.asarray(controller.phi)[group]
        self.rate_hz = config.loop.rate_hz
        self.inertia = np.asarray(airframe.inertia, dtype=float)[group]
        self.lag = float(airframe.motor_time_constant)
        self.ki = np.asarray(controller.ki, dtype=float)[group]
        self.discretisation = controller.discretisation

    def key(self) -> tuple:
        """Everything the loop depends on (equal keys: equal loops)."""
        return (tuple(np.ravel(self.kp)), tuple(np.ravel(self.gamma)), tuple(np.ravel(self.phi)),
                self.rate_hz, tuple(self.inertia), self.lag, tuple(self.ki), self.discretisation,
                self.rate_loop, self.effectiveness)

    def build(self, inertia_scale=1.0, motor_lag_scale=1.0, extra_latency_s=0.0, torque_scale=1.0):
        return self._build(self.group, self.kp, self.gamma, self.phi, self.inertia * inertia_scale,
                           self.lag * motor_lag_scale, 1, extra_latency_s, self.discretisation,
                           self.ki, torque_scale)

    def stable(self, **variation) -> bool:
        return self.build(**variation).spectral_radius() < 1.0


def robustness(config, box: UncertaintyBox = UncertaintyBox(),
               rate_loop: RateLoop | None = None) -> list[LoopRobustness]:
    """Margins and box of every loop of a :class:`ni_mav.config.Config` (module docstring).

    ``rate_loop``: analyse the ``rates`` loop through this autopilot rate loop
    (:func:`ni_mav.analysis.certificate.certified_rate_loop`) instead of the torque loop.
    """
    gamma = config.controller.gamma_matrix
    diagonal = np.allclose(gamma, np.diag(np.diag(gamma)), rtol=0, atol=0)
    groups = [[i] for i in range(3)] if diagonal else [[0, 1, 2]]
    results, done = [], {}
    for group in groups:
        loop, name = _Loop(config, group, rate_loop), "+".join(AXES[i] for i in group)
        key = loop.key()
        if key in done:                    # roll and pitch of a symmetric frame: one analysis
            results.append(LoopRobustness(**{**done[key].to_dict(), "loop": name}))
            continue
        done[key] = result = _analyse(loop, name, box)
        results.append(result)
    return results


def _analyse(loop: _Loop, name: str, box: UncertaintyBox) -> LoopRobustness:
    result = LoopRobustness(loop=name)
    if not loop.stable():
        return result                      # no margins of an unstable loop
    result.gain_margin_up = _bisect_gain(loop, up=True)
    result.gain_margin_down = _bisect_gain(loop, up=False)
    if len(loop.inertia) == 1:
        result.phase_margin_deg, result.crossover_rad_s = phase_margin(loop.build())
    result.delay_margin_s = _delay_margin(loop)
    worst = -1.0
    for point in box.points():
        radius = loop.build(**point).spectral_radius()
        result.box_points += 1
        result.box_stable += int(radius < 1.0)
        if radius > worst:
            worst, result.box_worst_point = radius, point
    result.box_worst_radius = worst
    return result


def _bisect_gain(loop: _Loop, up: bool, iterations: int = 30) -> float | None:
    """The torque scale at which the loop turns unstable (None beyond the search range)."""
    far = GAIN_RANGE if up else 1.0 / GAIN_RANGE
    if loop.stable(torque_scale=far):
        return None
    good, bad = 1.0, far
    for _ in range(iterations):
        middle = math.sqrt(good * bad)
        good, bad = (middle, bad) if loop.stable(torque_scale=middle) else (good, middle)
    return math.sqrt(good * bad)


def _delay_margin(loop: _Loop, iterations: int = 20) -> float | None:
    steps = int(round(DELAY_END_S / DELAY_STEP_S))
    previous = 0.0
    for k in range(1, steps + 1):
        latency = k * DELAY_STEP_S
        if not loop.stable(extra_latency_s=latency):
            good, bad = previous, latency
            for _ in range(iterations):
                middle = 0.5 * (good + bad)
                good, bad = (middle, bad) if loop.stable(extra_latency_s=middle) else (good, middle)
            return 0.5 * (good + bad)
        previous = latency
    return None


def phase_margin(sampled, points: int = 4000) -> tuple[float | None, float | None]:
    """Smallest phase margin [deg] over the crossovers of the loop broken at the torque command,
    and that crossover's frequency [rad/s]."""
    mats = sampled.matrices()
    p, e, f = mats["P"], mats["E"], mats["F"]
    period = sampled.period
    omega = np.geomspace(0.01, math.pi / period * 0.999, points)
    eye = np.eye(p.shape[0])
    resolvents = np.exp(1j * omega * period)[:, None, None] * eye - p      # one solve for all
    gain = -(f @ np.linalg.solve(resolvents, np.broadcast_to(e, (omega.size, *e.shape))))[:, 0, 0]
    magnitude = np.abs(gain)
    crossings = np.flatnonzero(np.diff(np.sign(magnitude - 1.0)) != 0)
    best = (None, None)
    for k in crossings:
        # Interpolate in log |G| between the grid points on either side of the crossing.
        a, b = np.log(magnitude[k]), np.log(magnitude[k + 1])
        t = a / (a - b) if a != b else 0.0
        w = float(omega[k] * (omega[k + 1] / omega[k]) ** t)
        g = -(f @ np.linalg.solve(np.exp(1j * w * period) * eye - p, e))[0, 0]
        margin = math.degrees(math.remainder(math.pi + np.angle(g), 2.0 * math.pi))
        if best[0] is None or margin < best[0]:
            best = (margin, w)
    return best


__all__ = ["LoopRobustness", "UncertaintyBox", "phase_margin", "robustness"]

"""``ni-mav tune``: optimise the NI gains per axis on the offline harness, certified by construction.

The loop tuned
--------------
``actuator`` mode (default): the torque loop. ``rates`` mode: the NI law flying through the
autopilot's rate loop (:mod:`ni_mav.analysis.rate_loop`: PX4's or ArduCopter's, from a saved
parameter file or the defaults), the loop the rates certificate models; the harness then flies
that autopilot's rate controller (:mod:`sitl.harness.autopilot_rate_loop`). Either way the law
is flown as the service flies it, its reference through the config's zero-cancelling prefilter
(:mod:`ni_mav.control.prefilter`), which the linear steps model too.

What is optimised
-----------------
Per axis group - roll and pitch share gains when ``Ixx = Iyy`` (symmetry), yaw has its own - the
design coordinates of :mod:`ni_mav.bench.design`: ``kp`` (log scale), the DC-gain ratio
``g = 1/(phi kp)`` and the filter pole ``a = Gamma phi`` (log scale), and with ``integral`` the
integral gain ``ki`` (0 .. :data:`KI_MAX_RATIO` kp; beyond the paper), mapped from the unit cube so
that every candidate satisfies, by construction,

* the certificate's design limit ``gamma = max 1/(phi kp) = g <= 0.95`` (paper Assumption 4);
* the disturbance-stiffness floor ``kp - 1/phi = kp (1 - g) >= min_stiffness`` [N m/rad]
  (the steady error under a torque ``d`` is ``d / (kp - 1/phi)``);

and is checked against

* the certificate: the sampled loop's spectral radius below :data:`MAX_RADIUS` (the torque loop,
  or the rates loop through the autopilot's);

* a phase-margin floor (default 15 deg) of the linear loop with the motor lag, the latency and the
  compute delay (:func:`ni_mav.bench.design.loop_margins`): a 20 deg step saturates the torque,
  which hides the small-signal damping, so without it the optimiser may pick gains that ring
  after small disturbances;

* the torque-noise budget: the RMS torque (in rates mode the torque the law asks for) caused by
  the configured attitude noise must stay below
  ``noise_budget`` x the axis' torque limit. The search uses the sampled closed loop's exact value
  for white noise (:func:`ni_mav.bench.design.closed_loop_torque_noise_rms`) with a
  :data:`NOISE_MARGIN` for the cross-axis coupling the single-axis model misses (rotor reaction
  torques feed roll/pitch noise into yaw); a hold run on the harness measures the real value.

The objective is measured on a 20 deg step of the group's axis, flown by the offline harness
(:func:`sitl.harness.harness.run_closed_loop`) on the SITL config's plant and sensor model (attitude noise,
latency, motor lag) at the config's loop rate, with one sample of compute delay:

``settling``  ``t_s + 20 max(0, OS - 0.05)``: the fastest 2 % settling with overshoot <= 5 %.
``balanced``  ``t_s + 5 OS + 0.1 s/deg x e_d``: speed, overshoot and the error ``e_d`` [deg]
              left 2 s after the bench's 0.2 N m torque step (roll; scaled by the torque limit
              on yaw), traded: ``d / stiffness`` without the integral.
``robust``    the ``settling`` cost, worst case over the nominal plant and the edges of the
              certificate's box (:data:`ROBUST_VARIANTS`: 7 runs per candidate); the groups
              are then tuned in turn, yaw first (:func:`_tune_in_turn`).

(``t_s`` [s] is the 2 % settling time, ``window`` plus a penalty when the step does not settle
within the window; ``OS`` the overshoot fraction; a divergence costs 100.) With ``integral`` every
objective adds :data:`DISTURBANCE_PRICE` s per degree of ``e_d`` beyond
:data:`DISTURBANCE_TARGET_DEG` (the control-quality target), ``e_d`` estimated on the linear loop
(:func:`predicted_disturbance_deg`) and flown on the harness (one more run per candidate).

Acceptance: the cheapest candidate the harness saw that passes the saturation check
(:func:`limit_cycle`: no limit cycle after a 60 deg step) is written; gains that limit-cycle at
the torque clip, which the linear loop cannot see, are never handed out.

How
---
1. For every group, a global search on the sampled *linear* loop (:func:`ni_mav.bench.design.linear_step`:
   motor lag, latency, compute delay, torque clip) with :func:`scipy.optimize.differential_evolution`
   (fixed seed; the config's own gains are in the initial population). It costs no harness runs.
2. A local refinement on the harness with bounded Nelder-Mead from that point, within the
   evaluation budget (``budget`` harness runs in all, shared by the groups, which run in
   parallel processes). While one group is refined the other axes fly their own linear result,
   not the config's gains: the box's plants change every axis at once, and an axis left at gains
   that fail there would spoil the group's flights through the coupling.
3. The best candidate the harness saw - the config's own gains included, when they meet the
   constraints - is kept, so the result is never worse than the start on the objective.
"""

from __future__ import annotations

import math
import os
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass, field, replace

import numpy as np
from scipy.optimize import differential_evolution, minimize

from ni_mav.analysis.rate_loop import RateLoop, flown_effectiveness, loop_builder
from ni_mav.analysis.response import step_response
from ni_mav.analysis.robustness import phase_margin
from ni_mav.bench.design import (
    AxisDesign, closed_loop_torque_noise_rms, loop_margins, loop_torque_noise_rms, torque_noise_rms,
)

OBJECTIVES = ("settling", "balanced", "robust")
OUTPUT_MODES = ("actuator", "rates")
#: The certificate's design limit on g = 1/(phi kp) (ni_mav.analysis.certificate.GAMMA_DESIGN_LIMIT).
G_MAX = 0.95
#: Smallest g searched (kp phi = 20: almost no filter).
G_MIN = 0.05
#: Search range of the filter pole a = Gamma phi [1/s].
POLE_RANGE = (2.0, 1500.0)
#: Largest kp searched when there is no attitude noise to bound it [N m/rad].
KP_CEILING = 500.0
STEP_DEG = 20.0
#: Seconds flown after the step.
WINDOW_S = 2.5
OVERSHOOT_TARGET = 0.05
DISTURBANCE_NM = 0.2
DIVERGED_COST = 100.0
#: The search keeps predicted torque noise below budget / NOISE_MARGIN (module docstring).
NOISE_MARGIN = 1.25
#: The ``robust`` objective's plants: nominal and each edge of the certificate's uncertainty box
#: (:class:`ni_mav.analysis.robustness.UncertaintyBox`: inertia x0.5..x2, motor lag x2, +40 ms
#: latency, torque x0.7..x1.4).
ROBUST_VARIANTS = ({}, {"inertia_scale": 0.5}, {"inertia_scale": 2.0}, {"motor_lag_scale": 2.0},
                   {"latency": 0.040}, {"torque_scale": 0.7}, {"torque_scale": 1.4})
#: The sampled loop must be inside this radius (the certificate refuses >= 1; the hair of margin
#: keeps gains written with 10 digits certified).
MAX_RADIUS = 0.99999
#: Saturation check: a step this many times the tuning step, flown this long [s] after it. The
#: error of the last two LIMIT_CYCLE_TAIL_S windows, each with its linear trend removed, is a
#: limit cycle when the last swings more than LIMIT_CYCLE_PP_DEG peak to peak and has not shrunk
#: below LIMIT_CYCLE_DECAY of the one before (a slow approach or a decaying ring passes).
SATURATION_STEP_FACTOR = 3.0
SATURATION_WINDOW_S = 6.0
LIMIT_CYCLE_TAIL_S = 1.5
LIMIT_CYCLE_PP_DEG = 1.0
LIMIT_CYCLE_DECAY = 0.7
#: Candidates the saturation check may turn down before a group gives up.
SATURATION_TRIES = 4
#: ``--integral``: largest ki searched, as a multiple of kp [1/s].
KI_MAX_RATIO = 0.5
#: ``--integral``: the error left this long after the torque step [s] is priced beyond
#: DISTURBANCE_TARGET_DEG at DISTURBANCE_PRICE seconds of cost per degree.
DISTURBANCE_WINDOW_S = 2.0
DISTURBANCE_TARGET_DEG = 0.3
DISTURBANCE_PRICE = 1.0
AXES = ("roll", "pitch", "yaw")


# ----------------------------------------------------------------------------------- problem
@dataclass(frozen=True)
class TuneProblem:
    """Everything one tuning run needs (picklable: plain numbers and paths).

    Attributes
    ----------
    config_path, sitl_config_path : str
        Service config (gains, rate, airframe) and SITL config (sensors, plant settings).
    objective : str
        One of :data:`OBJECTIVES`.
    budget : int
        Harness runs in all (the linear search is free).
    min_stiffness : tuple of 3 float
        Floor of ``kp - 1/phi`` per axis [N m/rad].
    noise_budget : float
        Allowed RMS torque noise as a fraction of each axis' torque limit.
    min_phase_margin_deg : float
        Floor of the linear loop's phase margin [deg] (with motor lag, latency, compute delay).
    plant : str
        Plant kind for the harness.
    seed : int
        Sensor-noise seed and optimiser seed.
    linear_iterations : int
        Generations of the linear differential evolution.
    output_mode : str
        ``"actuator"``: the torque loop. ``"rates"``: the NI law through the autopilot's rate loop,
        from ``autopilot_params`` (a saved ``.params`` / ``.parm``) or the defaults of
        ``autopilot`` (default the config's ``[link] autopilot``, PX4 for ``auto``).
    autopilot : str
        ``"px4"``, ``"ardupilot"`` or ``""``.
    autopilot_params : str
        Parameter file path or ``""``.
    integral : bool
        Also search the integral gain ki (beyond the paper) and price the error left
        :data:`DISTURBANCE_WINDOW_S` after a torque step (module docstring).
    """

    config_path: str
    sitl_config_path: str
    objective: str = "settling"
    budget: int = 80
    min_stiffness: tuple[float, float, float] = (1.0, 1.0, 1.0)
    noise_budget: float = 0.10
    min_phase_margin_deg: float = 15.0
    plant: str = "builtin"
    seed: int = 0
    linear_iterations: int = 20
    output_mode: str = "actuator"
    autopilot: str = ""
    autopilot_params: str = ""
    integral: bool = False

    def __post_init__(self) -> None:
        if self.objective not in OBJECTIVES:
            raise ValueError(f"objective must be one of {OBJECTIVES}, not {self.objective!r}")
        if self.output_mode not in OUTPUT_MODES:
            raise ValueError(f"output mode must be one of {OUTPUT_MODES}, not {self.output_mode!r}")
        if self.autopilot not in ("", "px4", "ardupilot"):
            raise ValueError(f"autopilot must be px4 or ardupilot, not {self.autopilot!r}")
        if self.output_mode == "actuator" and (self.autopilot_params or self.autopilot):
            raise ValueError("--autopilot and --autopilot-params describe a rate loop: they need "
                             "--output-mode rates")
        if self.budget < 1 or self.linear_iterations < 1:
            raise ValueError("budget and linear_iterations must be >= 1")
        if not all(s > 0 for s in self.min_stiffness) or not self.noise_budget > 0:
            raise ValueError("min_stiffness and noise_budget must be positive")


@dataclass(frozen=True)
class Plant:
    """The physical quantities of the tuned loop, from the configs (SI).

    ``rate_loop`` is the autopilot's rate loop in ``rates`` mode (None: the torque loop),
    ``effectiveness`` the torque per unit of that autopilot's mixer [N m] per axis, and
    ``prefilter`` the axes whose reference the service shapes (``[reference] prefilter``).
    """

    rate_hz: float
    inertia: tuple[float, float, float]
    motor_lag: float
    latency: float
    noise: tuple[float, float, float]
    torque_limit: tuple[float, float, float]
    discretisation: str
    rate_loop: RateLoop | None = None
    effectiveness: tuple | None = None
    prefilter: tuple = (False, False, False)

    @classmethod
    def of(cls, config, sitl_config, rate_loop: RateLoop | None = None) -> "Plant":
        """The plant the harness will fly: the airframe scaled by the SITL config's factors."""
        p, s = sitl_config.plant, sitl_config.sensors
        effectiveness = (None if rate_loop is None else
                         tuple(float(c) for c in flown_effectiveness(config.airframe, rate_loop)))
        return cls(rate_hz=config.loop.rate_hz,
                   inertia=tuple(float(i) * p.inertia_scale for i in config.airframe.inertia),
                   motor_lag=config.airframe.motor_time_constant * p.motor_lag_scale,
                   latency=s.attitude_latency, noise=tuple(s.attitude_noise),
                   torque_limit=tuple(config.controller.torque_limit),
                   discretisation=config.controller.discretisation, rate_loop=rate_loop,
                   effectiveness=effectiveness,
                   prefilter=tuple(bool(b) for b in config.reference.prefilter))

    def reference_pole(self, design: AxisDesign, axis: int) -> float | None:
        """The sampled pole of the reference prefilter on ``axis`` (None: not shaped), as the
        service builds it (:func:`ni_mav.control.prefilter.build_attitude_controller`)."""
        zero = design.a * (1.0 - design.g)          # Gamma phi (1 - 1/(kp phi))
        if not self.prefilter[axis] or zero <= 0.0:
            return None
        return math.exp(-zero / self.rate_hz)

    def sampled(self, design: AxisDesign, axis: int, variant: dict | None = None):
        """The sampled linear loop of ``design`` on ``axis`` (the torque loop, or the rates loop
        through :attr:`rate_loop`), one sample of compute delay plus the latency, with a
        variant's ``inertia_scale``, ``motor_lag_scale``, ``latency`` [s] and ``torque_scale``."""
        v = variant or {}
        build = loop_builder(self.rate_loop, self.effectiveness, self.rate_hz)
        return build([axis], [design.kp], [design.gamma], [design.phi],
                     [self.inertia[axis] * v.get("inertia_scale", 1.0)],
                     self.motor_lag * v.get("motor_lag_scale", 1.0), 1,
                     self.latency + v.get("latency", 0.0), self.discretisation,
                     [design.ki] if design.ki > 0 else None, v.get("torque_scale", 1.0))

    def phase_margin(self, design: AxisDesign, axis: int) -> tuple[float | None, float | None]:
        """Phase margin [deg] and crossover [rad/s] of the nominal loop broken at the law's
        output (the torque loop's continuous-frequency form, or the sampled rates loop's)."""
        if self.rate_loop is None:
            margins = loop_margins(design, self.rate_hz, self.inertia[axis], self.motor_lag,
                                   1.0 / self.rate_hz + self.latency, self.discretisation)
            return margins.phase_margin, margins.crossover
        return phase_margin(self.sampled(design, axis), points=800)


def problem_rate_loop(problem: TuneProblem, config) -> RateLoop | None:
    """The autopilot rate loop a ``rates`` problem tunes through (None in ``actuator`` mode)."""
    from ni_mav.analysis.rate_loop import default_rate_loop
    from ni_mav.analysis.rate_loop_params import rate_loop_from_params, read_param_file

    if problem.output_mode != "rates":
        return None
    if problem.autopilot_params:
        flavour, params = read_param_file(problem.autopilot_params)
        if problem.autopilot and problem.autopilot != flavour:
            raise ValueError(f"{problem.autopilot_params} holds {flavour} parameters, not "
                             f"{problem.autopilot}")
        return rate_loop_from_params(flavour, params, source="file")
    flavour = problem.autopilot or ("ardupilot" if config.link.autopilot == "ardupilot" else "px4")
    return default_rate_loop(flavour)


def problem_plant(problem: TuneProblem) -> tuple:
    """``(config, sitl_config, plant)`` of a problem."""
    config, sitl_config = load(problem)
    return config, sitl_config, Plant.of(config, sitl_config, problem_rate_loop(problem, config))


@dataclass(frozen=True)
class AxisGroup:
    """Axes that share gains; ``axes[0]`` is stepped."""

    name: str
    axes: tuple[int, ...]


def axis_groups(inertia) -> list[AxisGroup]:
    """``roll+pitch`` and ``yaw`` when ``Ixx = Iyy`` (to 0.1 %), else ``roll``, ``pitch``, ``yaw``."""
    if math.isclose(inertia[0], inertia[1], rel_tol=1e-3):
        return [AxisGroup("roll+pitch", (0, 1)), AxisGroup("yaw", (2,))]
    return [AxisGroup("roll", (0,)), AxisGroup("pitch", (1,)), AxisGroup("yaw", (2,))]


def load(problem: TuneProblem):
    """``(config, sitl_config)`` of a problem (gains not certified yet: the start may be poor)."""
    from ni_mav.config import load_config
    from sitl.config import load_sitl_config

    return load_config(problem.config_path, certify=False), load_sitl_config(problem.sitl_config_path)


def config_designs(config) -> list[AxisDesign]:
    """The config's gains per axis in design coordinates (Gamma's diagonal)."""
    c = config.controller
    gamma = np.diag(c.gamma_matrix)
    return [AxisDesign.from_gains(c.kp[i], gamma[i], c.phi[i], c.ki[i]) for i in range(3)]


# ------------------------------------------------------------------------------ coordinates
@dataclass(frozen=True)
class Coordinates:
    """The unit cube <-> :class:`AxisDesign` map of one axis (module docstring).

    ``x = (u_kp, u_g, u_a[, u_ki])``: ``kp = kp_lo (kp_hi/kp_lo)^u_kp``,
    ``g = G_MIN + u_g (g_hi(kp) - G_MIN)`` with ``g_hi(kp) = min(G_MAX, 1 - min_stiffness/kp)``,
    ``a`` log-uniform over :data:`POLE_RANGE`, and with ``integral`` ``ki = KI_MAX_RATIO kp u_ki``.
    """

    kp_lo: float
    kp_hi: float
    min_stiffness: float
    integral: bool = False

    @property
    def dimensions(self) -> int:
        """3, or 4 with the integral gain."""
        return 4 if self.integral else 3

    @classmethod
    def for_axis(cls, min_stiffness: float, noise: float, noise_budget_nm: float,
                 integral: bool = False) -> "Coordinates":
        """kp from just above what the stiffness floor needs up to what the noise budget allows
        (``RMS >= noise kp``, so ``kp <= budget / noise``)."""
        kp_lo = 1.001 * min_stiffness / (1.0 - G_MIN)
        # Open loop RMS >= noise kp, and closing the loop changes it by a few per cent at most.
        kp_hi = 1.5 * noise_budget_nm / noise if noise > 0 else KP_CEILING
        if kp_hi <= kp_lo:
            raise ValueError(f"no gains meet both the stiffness floor {min_stiffness:g} N m/rad and "
                             f"the torque-noise budget {noise_budget_nm:.3g} N m at "
                             f"{math.degrees(noise):.3g} deg attitude noise")
        return cls(kp_lo, kp_hi, min_stiffness, integral)

    def g_high(self, kp: float) -> float:
        # A hair inside both limits, so that the gains written with 10 digits still meet them.
        return min(G_MAX - 1e-6, 1.0 - self.min_stiffness * (1.0 + 1e-6) / kp)

    def design(self, x) -> AxisDesign:
        """The design at unit-cube point ``x``."""
        u = np.clip(np.asarray(x, dtype=float), 0.0, 1.0)
        kp = self.kp_lo * (self.kp_hi / self.kp_lo) ** u[0]
        g = G_MIN + u[1] * (self.g_high(kp) - G_MIN)
        a = POLE_RANGE[0] * (POLE_RANGE[1] / POLE_RANGE[0]) ** u[2]
        ki = KI_MAX_RATIO * kp * u[3] if self.integral else 0.0
        return AxisDesign(kp=float(kp), g=float(g), a=float(a), ki=float(ki))

    def point(self, design: AxisDesign) -> np.ndarray:
        """The unit-cube point nearest to ``design`` (clipped into the box)."""
        kp = float(np.clip(design.kp, self.kp_lo, self.kp_hi))
        u_kp = math.log(kp / self.kp_lo) / math.log(self.kp_hi / self.kp_lo)
        span = self.g_high(kp) - G_MIN
        u_g = (design.g - G_MIN) / span if span > 0 else 0.0
        u_a = math.log(design.a / POLE_RANGE[0]) / math.log(POLE_RANGE[1] / POLE_RANGE[0])
        point = [u_kp, u_g, u_a] + ([design.ki / (KI_MAX_RATIO * kp)] if self.integral else [])
        return np.clip(point, 0.0, 1.0)


# -------------------------------------------------------------------------------- constraints
def constraint_violations(design: AxisDesign, axis: int, problem: TuneProblem,
                          plant: Plant, margin: float = NOISE_MARGIN) -> list[str]:
    """Which constraints ``design`` breaks on ``axis`` (empty: feasible).

    ``margin`` divides the noise budget (1 checks the plain budget, as reports do)."""
    return [text for text, _ in _violations(design, axis, problem, plant, margin)]


def violation_measure(design: AxisDesign, axis: int, problem: TuneProblem, plant: Plant) -> float:
    """Sum of the relative constraint excesses (0 when feasible): steers searches to feasibility."""
    return float(sum(excess for _, excess in _violations(design, axis, problem, plant,
                                                         NOISE_MARGIN)))


def _violations(design, axis, problem, plant, margin) -> list[tuple[str, float]]:
    name, found = AXES[axis], []
    if not design.g <= G_MAX + 1e-12:
        found.append((f"{name}: gamma = 1/(phi kp) = {design.g:.4f} > {G_MAX}", design.g - G_MAX))
    floor = problem.min_stiffness[axis]
    if design.stiffness < floor * (1 - 1e-9):
        found.append((f"{name}: stiffness kp - 1/phi = {design.stiffness:.3f} < {floor:g} N m/rad",
                      1.0 - design.stiffness / floor))
    radius = plant.sampled(design, axis).spectral_radius()
    if radius >= MAX_RADIUS:
        found.append((f"{name}: sampled loop max |z| = {radius:.4f} >= {MAX_RADIUS} (not certified)",
                      1.0 + min(10.0, radius - MAX_RADIUS)))
    pm = plant.phase_margin(design, axis)[0]
    wanted = problem.min_phase_margin_deg
    if pm is None or pm < wanted:
        found.append((f"{name}: phase margin {'-' if pm is None else f'{pm:.1f}'} deg < "
                      f"{wanted:g} deg", 1.0 if pm is None else (wanted - pm) / max(wanted, 1.0)))
    noise = predicted_noise(design, axis, plant)
    allowed = problem.noise_budget * plant.torque_limit[axis] / margin
    if noise > allowed * (1 + 1e-9):
        found.append((f"{name}: predicted torque noise {noise:.4f} N m RMS > budget "
                      f"{allowed * margin:.4f} N m" + (f" / margin {margin:g}" if margin != 1 else ""),
                      min(10.0, noise / allowed - 1.0)))
    return found


def predicted_noise(design: AxisDesign, axis: int, plant: Plant) -> float:
    """Closed-loop RMS torque [N m] from the configured attitude noise on ``axis`` (in ``rates``
    mode the torque the law asks the rate loop for)."""
    if plant.rate_loop is None:
        return closed_loop_torque_noise_rms(design, plant.noise[axis], plant.rate_hz,
                                            plant.inertia[axis], plant.motor_lag, plant.latency,
                                            plant.discretisation)
    return loop_torque_noise_rms(plant.sampled(design, axis), plant.noise[axis])


# ---------------------------------------------------------------------------------- costs
def step_cost(objective: str, settling: float | None, overshoot: float, final_error: float,
              amplitude: float, disturbance_deg: float, diverged: bool) -> float:
    """The objective of one step (module docstring); ``final_error`` [rad] prices no settling,
    ``disturbance_deg`` is the error left after the torque step (:func:`disturbance_nm`)."""
    if diverged:
        return DIVERGED_COST
    if settling is None:
        settling = WINDOW_S * (1.1 + min(1.0, abs(final_error) / abs(amplitude)))
    if objective == "balanced":
        return settling + 5.0 * overshoot + 0.1 * disturbance_deg
    return settling + 20.0 * max(0.0, overshoot - OVERSHOOT_TARGET)


def disturbance_nm(axis: int, plant: Plant) -> float:
    """The torque step of the disturbance terms [N m]: 0.2 N m on roll (the bench's
    ``disturbance-step``), scaled by the torque limit on the other axes."""
    return DISTURBANCE_NM * plant.torque_limit[axis] / plant.torque_limit[0]


def predicted_disturbance_deg(design: AxisDesign, axis: int, plant: Plant) -> float:
    """The error left :data:`DISTURBANCE_WINDOW_S` after the torque step [deg], estimated:
    ``d / stiffness``, decaying as ``exp(-t ki / stiffness)`` with the integral (its slow pole
    in a loop much faster than it)."""
    steady = disturbance_nm(axis, plant) / design.stiffness
    return math.degrees(steady * math.exp(-DISTURBANCE_WINDOW_S * design.ki / design.stiffness))


def integral_cost(problem: TuneProblem, disturbance_deg: float) -> float:
    """With ``integral``: the price of the error left after the torque step beyond target."""
    if not problem.integral:
        return 0.0
    return DISTURBANCE_PRICE * max(0.0, disturbance_deg - DISTURBANCE_TARGET_DEG)


def _variants(objective: str) -> tuple[dict, ...]:
    return ROBUST_VARIANTS if objective == "robust" else ({},)


def runs_per_candidate(problem: TuneProblem) -> int:
    """Harness runs one candidate costs: one per plant of the objective, plus the torque step
    with ``integral``."""
    return len(_variants(problem.objective)) + int(problem.integral)


def linear_cost(design: AxisDesign, axis: int, problem: TuneProblem, plant: Plant) -> float:
    """The objective on the sampled linear loop (no harness run)."""
    costs = []
    amplitude = math.radians(STEP_DEG)
    disturbance = predicted_disturbance_deg(design, axis, plant)
    for variant in _variants(problem.objective):
        loop = plant.sampled(design, axis, variant)
        if loop.spectral_radius() >= 1.0:
            costs.append(DIVERGED_COST)
            continue
        step = step_response(loop, 0, amplitude, torque_limit=[plant.torque_limit[axis]],
                             horizon=WINDOW_S, reference_pole=plant.reference_pole(design, axis))
        costs.append(step_cost(problem.objective, step.settling_time, step.overshoot,
                               step.final_error, amplitude, disturbance, False))
    return max(costs) + integral_cost(problem, disturbance)


def harness_step(designs: list[AxisDesign], axis: int, problem: TuneProblem, variant: dict,
                 hold: bool = False, amplitude_deg: float = STEP_DEG, window_s: float = WINDOW_S,
                 prefilter: bool = True):
    """Fly a step of ``amplitude_deg`` on ``axis`` (or a level hold) with per-axis ``designs``
    for ``window_s`` after it, in the problem's output mode (``prefilter=False``: the law without
    the config's reference prefilter); a RunMetrics and the trace."""
    def make(config, plant, physics_hz):
        plant = plant if prefilter else replace(plant, prefilter=(False, False, False))
        return _controller(designs, config, plant, physics_hz)

    return fly(make, axis, problem, variant, hold, amplitude_deg, window_s)


def fly(make_controller, axis: int, problem: TuneProblem, variant: dict, hold: bool = False,
        amplitude_deg: float = STEP_DEG, window_s: float = WINDOW_S,
        torque_step_nm: float | None = None):
    """Fly the tuner's step (or a level hold, with ``torque_step_nm`` a hold with that torque
    step on ``axis`` at 0.2 s) with ``make_controller(config, plant, physics_rate_hz)`` on the
    problem's plant with a variant's changes; a RunMetrics and the trace."""
    from ni_mav.bench.control import build_plant
    from sitl.harness.harness import run_closed_loop
    from sitl.harness.scenarios import Hold, Step, get_scenario
    from sitl.vehicle.faults import FaultEvent

    config, sitl_config, plant_model = problem_plant(problem)
    step_at = 0.2
    final = [0.0, 0.0, 0.0]
    final[axis] = math.radians(amplitude_deg)
    scenario = get_scenario("roll-step").with_(
        name=f"tune-{AXES[axis]}", axis=axis, duration=step_at + window_s,
        reference=Hold() if hold else Step(step_at, tuple(final)),
        description="tuner step",
        plant={k: v for k, v in variant.items() if k not in ("latency", "torque_scale")},
        sensors={"attitude_latency": sitl_config.sensors.attitude_latency
                 + variant.get("latency", 0.0)},
        torque_scale=variant.get("torque_scale", 1.0))
    if torque_step_nm is not None:
        torque = [0.0, 0.0, 0.0]
        torque[axis] = torque_step_nm
        scenario = scenario.with_(reference=Hold(), event_time=step_at, faults=(FaultEvent(
            at=step_at, kind="torque_step", duration=0.0, value=tuple(torque)),))
    if hold or torque_step_nm is not None:
        scenario = replace(scenario, kind="disturbance")
    controller = make_controller(config, plant_model, sitl_config.plant.physics_rate_hz)
    plant = build_plant(problem.plant, config.airframe, sitl_config.plant, scenario)
    try:
        # The external attitude model (latency + noise) is what the tuner's linear model
        # describes; the estimator's own dynamics are for bench sensors to show.
        trace = run_closed_loop(controller, plant, config.airframe, scenario,
                                sensors=replace(sitl_config.sensors, attitude_source="external"),
                                rate_hz=config.loop.rate_hz,
                                physics_rate_hz=sitl_config.plant.physics_rate_hz,
                                seed=problem.seed)
    finally:
        getattr(plant, "close", lambda: None)()
    return trace.metrics(axis), trace


def _controller(designs: list[AxisDesign], config, plant: Plant, physics_rate_hz: float):
    """The NI law with ``designs`` as the service flies it (its reference prefilter as the config
    says); in ``rates`` mode through the plant's rate loop."""
    from ni_mav.control.prefilter import build_attitude_controller
    from sitl.harness.harness import RateSetpointAdapter

    gains = replace(config.controller, kp=tuple(d.kp for d in designs),
                    gamma=tuple(tuple(d.gamma if i == j else 0.0 for j in range(3))
                                for i, d in enumerate(designs)),
                    phi=tuple(d.phi for d in designs), ki=tuple(d.ki for d in designs))
    law = build_attitude_controller(gains, config.loop.rate_hz, prefilter=plant.prefilter)
    if plant.rate_loop is None:
        return law
    return RateSetpointAdapter.through(law, config.airframe, plant.rate_loop,
                                       config.output.max_rate, physics_rate_hz)


def limit_cycle(designs: list[AxisDesign], axis: int, problem: TuneProblem) -> str | None:
    """The saturation check (module docstring): why ``designs`` limit-cycle or diverge on
    ``axis`` after a step of :data:`SATURATION_STEP_FACTOR` x the tuning step, or None."""
    amplitude = SATURATION_STEP_FACTOR * STEP_DEG
    metrics, trace = harness_step(designs, axis, problem, {}, amplitude_deg=amplitude,
                                  window_s=SATURATION_WINDOW_S)
    return limit_cycle_of(metrics, trace, axis, amplitude)


def limit_cycle_of(metrics, trace, axis: int, amplitude: float) -> str | None:
    """Why a saturation-check flight (:func:`limit_cycle`) fails, or None."""
    if metrics.diverged:
        return f"{AXES[axis]}: a {amplitude:g} deg step diverges"
    end = trace.t[-1]
    late = _swing_deg(trace, axis, end - LIMIT_CYCLE_TAIL_S, end)
    early = _swing_deg(trace, axis, end - 2 * LIMIT_CYCLE_TAIL_S, end - LIMIT_CYCLE_TAIL_S)
    if late > LIMIT_CYCLE_PP_DEG and late >= LIMIT_CYCLE_DECAY * early:
        return (f"{AXES[axis]}: after a {amplitude:g} deg step the error still swings "
                f"{late:.2f} deg peak to peak (> {LIMIT_CYCLE_PP_DEG:g}, {early:.2f} the "
                f"{LIMIT_CYCLE_TAIL_S:g} s before) {SATURATION_WINDOW_S:g} s later: a limit cycle")
    return None


def _swing_deg(trace, axis: int, start: float, end: float) -> float:
    """Peak to peak [deg] of the error over ``[start, end)``, its linear trend removed."""
    window = (trace.t >= start) & (trace.t < end)
    t = trace.t[window]
    error = np.degrees(trace.attitude_true[window, axis] - trace.reference[window, axis])
    return float(np.ptp(error - np.polyval(np.polyfit(t, error, 1), t)))


def harness_cost(designs: list[AxisDesign], axis: int, problem: TuneProblem) -> tuple[float, dict]:
    """The objective on the harness, and the nominal step's metrics."""
    make = (lambda config, plant, hz: _controller(designs, config, plant, hz))
    if problem.integral:
        disturbance = flown_disturbance_deg(make, axis, problem)
    else:
        disturbance = predicted_disturbance_deg(designs[axis], axis, problem_plant(problem)[2])
    cost, nominal = flown_cost(make, axis, problem, disturbance)
    return cost + integral_cost(problem, disturbance), {**nominal, "disturbance_deg": disturbance}


def flown_disturbance_deg(make_controller, axis: int, problem: TuneProblem) -> float:
    """The error left :data:`DISTURBANCE_WINDOW_S` after the torque step, flown [deg]."""
    plant = problem_plant(problem)[2]
    _, trace = fly(make_controller, axis, problem, {}, window_s=DISTURBANCE_WINDOW_S,
                   torque_step_nm=disturbance_nm(axis, plant))
    return float(abs(np.degrees(trace.attitude_true[-1, axis] - trace.reference[-1, axis])))


def flown_cost(make_controller, axis: int, problem: TuneProblem,
               disturbance_deg: float) -> tuple[float, dict]:
    """The objective flown with ``make_controller`` (see :func:`fly`) over the objective's
    plants; ``disturbance_deg`` is the error left after the torque step (priced by
    ``balanced``). The cost and the nominal step's metrics."""
    costs, nominal = [], None
    for variant in _variants(problem.objective):
        metrics, _ = fly(make_controller, axis, problem, variant)
        costs.append(step_cost(problem.objective, metrics.settling_time, metrics.overshoot or 0.0,
                               metrics.steady_state_error or 0.0, math.radians(STEP_DEG),
                               disturbance_deg, metrics.diverged))
        nominal = nominal or metrics.to_dict()
    return max(costs), nominal


# ------------------------------------------------------------------------------- one group
@dataclass
class GroupResult:
    """Outcome of tuning one axis group."""

    group: AxisGroup
    start: AxisDesign
    best: AxisDesign
    start_cost: float
    best_cost: float
    start_feasible: list[str]
    linear_design: AxisDesign
    linear_cost: float
    harness_runs: int
    history: list[dict] = field(default_factory=list)
    start_metrics: dict | None = None
    best_metrics: dict | None = None
    #: Candidates the saturation check turned down, and why.
    refused: list[str] = field(default_factory=list)
    #: Harness runs of the saturation check (on top of ``harness_runs``).
    check_runs: int = 0


class InfeasibleError(ValueError):
    """No gains meet the constraints for an axis group."""


class _BudgetSpent(Exception):
    """The harness budget of a group is used up (stops the local search)."""


class _HarnessObjective:
    """Cached, budgeted harness objective over the unit cube of one group."""

    def __init__(self, problem, plant, group, coordinates, base, budget, report) -> None:
        self.problem, self.plant, self.group = problem, plant, group
        self.coordinates, self.base, self.budget, self.report = coordinates, base, budget, report
        self.cache: dict[tuple, tuple[float, dict | None]] = {}
        self.runs = 0
        self.best: tuple[float, AxisDesign, dict | None] | None = None
        self.history: list[dict] = []
        self.seen: list[tuple[float, AxisDesign, dict | None]] = []
        self.check_runs = 0

    def designs_with(self, design: AxisDesign) -> list[AxisDesign]:
        designs = list(self.base)
        for axis in self.group.axes:
            designs[axis] = design
        return designs

    def evaluate(self, design: AxisDesign, force: bool = False) -> tuple[float, dict | None]:
        key = (round(design.kp, 9), round(design.g, 9), round(design.a, 9), round(design.ki, 9))
        if key in self.cache:
            return self.cache[key]
        axis = self.group.axes[0]
        excess = violation_measure(design, axis, self.problem, self.plant)
        if excess > 0:
            result = (2 * DIVERGED_COST + excess, None)
        elif self.runs >= self.budget and not (force and self.best is None):
            raise _BudgetSpent
        else:
            runs = runs_per_candidate(self.problem)
            self.runs += runs
            result = harness_cost(self.designs_with(design), axis, self.problem)
            self.report(runs)
            self.remember(design, *result)
        self.cache[key] = result
        return result

    def remember(self, design: AxisDesign, cost: float, metrics: dict | None) -> None:
        """Record a feasible harness result; keep the best."""
        self.history.append({**design.as_dict(), "cost": cost})
        self.seen.append((cost, design, metrics))
        if self.best is None or cost < self.best[0]:
            self.best = (cost, design, metrics)

    def accept(self) -> list[str]:
        """Keep as :attr:`best` the cheapest candidate that passes the saturation check
        (:func:`limit_cycle`), trying at most :data:`SATURATION_TRIES`; what the turned-down
        ones did. :attr:`best` is None when none passed."""
        refused = []
        for cost, design, metrics in sorted(self.seen, key=lambda seen: seen[0])[:SATURATION_TRIES]:
            self.check_runs += 1
            self.report(1)
            reason = limit_cycle(self.designs_with(design), self.group.axes[0], self.problem)
            if reason is None:
                self.best = (cost, design, metrics)
                return refused
            refused.append(f"kp {design.kp:.4g}, g {design.g:.3g}, a {design.a:.4g}: {reason}")
        self.best = None
        return refused

    def __call__(self, x) -> float:
        return self.evaluate(self.coordinates.design(x))[0]


@dataclass(frozen=True)
class LinearResult:
    """The linear global search of one group: the unit-cube point, its design and cost."""

    group: AxisGroup
    x: tuple
    design: AxisDesign
    cost: float


def group_coordinates(problem: TuneProblem, plant: Plant, group: AxisGroup) -> Coordinates:
    """The search space of a group (its first axis' constraints)."""
    axis = group.axes[0]
    return Coordinates.for_axis(problem.min_stiffness[axis], plant.noise[axis],
                                problem.noise_budget * plant.torque_limit[axis], problem.integral)


def linear_search(problem: TuneProblem, group: AxisGroup) -> LinearResult:
    """Step 1 (module docstring): differential evolution on the sampled linear loop, from the
    config's gains."""
    config, _, plant = problem_plant(problem)
    axis = group.axes[0]
    coordinates = group_coordinates(problem, plant, group)

    def linear(x) -> float:
        design = coordinates.design(x)
        excess = violation_measure(design, axis, problem, plant)
        if excess > 0:
            return 2 * DIVERGED_COST + excess
        return linear_cost(design, axis, problem, plant)

    found = differential_evolution(linear, [(0.0, 1.0)] * coordinates.dimensions, seed=problem.seed,
                                   maxiter=problem.linear_iterations, popsize=8, tol=1e-4,
                                   init="latinhypercube",
                                   x0=coordinates.point(config_designs(config)[axis]),
                                   polish=False)
    return LinearResult(group, tuple(found.x), coordinates.design(found.x), float(found.fun))


def others_at(linear: list[LinearResult], config) -> list[AxisDesign]:
    """The per-axis designs the other groups fly while one group is refined on the harness:
    each group's linear result (so that a plant at the box's edge does not fail through an axis
    still at the config's gains; :data:`ROBUST_VARIANTS` change every axis at once)."""
    designs = config_designs(config)
    for result in linear:
        for axis in result.group.axes:
            designs[axis] = result.design
    return designs


def tune_group(problem: TuneProblem, group: AxisGroup, budget: int,
               report=lambda runs: None, linear: LinearResult | None = None,
               others: list[AxisDesign] | None = None) -> GroupResult:
    """Tune one group: linear global search (or its ``linear`` result), then harness refinement
    with the other axes at ``others`` (default the config's gains) (module docstring).

    ``report(runs)`` is called after each harness evaluation with the runs it took."""
    config, _, plant = problem_plant(problem)
    axis = group.axes[0]
    coordinates = group_coordinates(problem, plant, group)
    start = config_designs(config)[axis]
    linear = linear or linear_search(problem, group)
    found_x, linear_design = np.asarray(linear.x), linear.design
    objective = _HarnessObjective(problem, plant, group, coordinates,
                                  others or config_designs(config), budget, report)
    start_violations = constraint_violations(start, axis, problem, plant)
    # The start is always measured (the "before", every axis at the config's gains); it competes
    # only when it meets the constraints.
    start_designs = config_designs(config)
    start_cost, start_metrics = harness_cost(start_designs, axis, problem)
    objective.runs += runs_per_candidate(problem)
    report(runs_per_candidate(problem))
    if not start_violations:
        objective.remember(start, start_cost, start_metrics)
    try:
        objective.evaluate(linear_design, force=True)   # always one feasible candidate if it is
        minimize(objective, found_x, method="Nelder-Mead",
                 bounds=[(0.0, 1.0)] * coordinates.dimensions,
                 options={"initial_simplex": _initial_simplex(found_x, 0.08),
                          "maxfev": 10 * budget, "xatol": 2e-3, "fatol": 2e-3})
    except _BudgetSpent:
        pass
    refused = objective.accept() if objective.best is not None else []
    if objective.best is None and refused:
        raise InfeasibleError(f"{group.name}: every candidate limit-cycles: " + "; ".join(refused))
    if objective.best is None:
        closest = "; ".join(constraint_violations(linear_design, axis, problem, plant))
        raise InfeasibleError(f"{group.name}: no gains found that meet the constraints; the "
                              f"closest ({linear_design.kp:.3g}, g {linear_design.g:.3g}, a "
                              f"{linear_design.a:.3g}) breaks: {closest}. Lower --min-stiffness "
                              "or --min-phase-margin, or raise --noise-budget")
    best_cost, best, best_metrics = objective.best
    return GroupResult(group, start, best, start_cost, best_cost, start_violations,
                       linear_design, linear.cost, objective.runs, objective.history,
                       start_metrics, best_metrics, refused, objective.check_runs)


def _initial_simplex(x0: np.ndarray, step: float) -> np.ndarray:
    """A simplex around ``x0`` inside the unit cube (steps point inwards at a face)."""
    points = [np.asarray(x0, dtype=float)]
    for i in range(len(x0)):
        point = points[0].copy()
        point[i] += step if point[i] + step <= 1.0 else -step
        points.append(point)
    return np.array(points)


# -------------------------------------------------------------------------------- the tuner
@dataclass
class TuneResult:
    """All groups' results and the tuned per-axis designs."""

    problem: TuneProblem
    plant: Plant
    groups: list[GroupResult]
    start: list[AxisDesign]
    tuned: list[AxisDesign]
    wall_time_s: float = 0.0


def group_budget(problem: TuneProblem, groups: int) -> int:
    """Harness runs of each group's search (the saturation check comes on top)."""
    return max(2 * runs_per_candidate(problem), problem.budget // groups)


def _linear_worker(args) -> LinearResult:
    problem, group = args
    return linear_search(problem, group)


def _group_worker(args) -> GroupResult:
    problem, group, budget, queue, linear, others = args
    try:
        return tune_group(problem, group, budget,
                          report=lambda runs: queue.put(runs) if queue else None,
                          linear=linear, others=others)
    except InfeasibleError:
        raise
    except Exception as exc:    # e.g. ConfigError, which does not survive pickling back
        raise RuntimeError(f"{group.name}: {type(exc).__name__}: {exc}") from None


def tune(problem: TuneProblem, workers: int = 2, progress=None,
         scheduler: str | None = None) -> TuneResult:
    """Tune every axis group (in parallel processes when ``workers > 1``, or as tasks of the
    Dask cluster at ``scheduler``, the executor of ``ni-mav campaign``).

    ``progress(n)`` is called as harness runs complete (``n`` runs each call; on Dask once per
    group, when it finishes).
    """
    import multiprocessing
    import queue as queue_module
    import time

    started = time.perf_counter()
    config, _, plant = problem_plant(problem)
    groups = axis_groups(plant.inertia)
    per_group = group_budget(problem, len(groups))
    workers = max(1, min(workers, len(groups), os.cpu_count() or 1))
    if scheduler:
        results = _tune_on_dask(problem, groups, per_group, progress, config, scheduler)
    elif problem.objective == "robust":
        results = _tune_in_turn(problem, groups, per_group, workers, progress, config)
    elif workers == 1:
        linear = [linear_search(problem, g) for g in groups]
        others = others_at(linear, config)
        results = [tune_group(problem, g, per_group,
                              report=lambda runs: progress and progress(runs), linear=found,
                              others=others) for g, found in zip(groups, linear)]
    else:
        with multiprocessing.Manager() as manager, ProcessPoolExecutor(workers) as pool:
            linear = list(pool.map(_linear_worker, [(problem, g) for g in groups]))
            others = others_at(linear, config)
            runs = manager.Queue()
            futures = [pool.submit(_group_worker, (problem, g, per_group, runs, found, others))
                       for g, found in zip(groups, linear)]
            while not all(f.done() for f in futures):
                try:
                    done = runs.get(timeout=0.2)
                    if progress:
                        progress(done)
                except queue_module.Empty:
                    pass
            results = [f.result() for f in futures]
    start = config_designs(config)
    tuned = list(start)
    for result in results:
        for axis in result.group.axes:
            tuned[axis] = result.best
    return TuneResult(problem, plant, results, start, tuned, time.perf_counter() - started)


def _tune_on_dask(problem, groups, per_group, progress, config, scheduler) -> list[GroupResult]:
    """:func:`tune` with every group a task of a Dask cluster (``robust``: the linear searches
    are, the refinement runs in turn here, as in :func:`_tune_in_turn`)."""
    from dask.distributed import Client

    with Client(scheduler, timeout="30s") as client:
        pool = client.get_executor(pure=False)
        linear = list(pool.map(_linear_worker, [(problem, g) for g in groups]))
        others = others_at(linear, config)
        if problem.objective == "robust":
            return _refine_in_turn(problem, groups, per_group, progress, linear, others)
        futures = [pool.submit(_group_worker, (problem, g, per_group, None, found, others))
                   for g, found in zip(groups, linear)]
        results = []
        for future in futures:
            results.append(future.result())
            if progress:
                progress(results[-1].harness_runs)
        return results


def _tune_in_turn(problem, groups, per_group, workers, progress, config) -> list[GroupResult]:
    """``robust``: the groups one after the other, yaw first, each refined with the groups
    before it at their tuned gains and the ones after at their linear result. At the box's
    edges the axes couple through the torque clip (a stiff yaw that saturates at half the
    inertia shakes roll and pitch), so each group must be flown with gains that hold there."""
    if workers > 1:
        with ProcessPoolExecutor(min(workers, len(groups))) as pool:
            linear = list(pool.map(_linear_worker, [(problem, g) for g in groups]))
    else:
        linear = [linear_search(problem, g) for g in groups]
    return _refine_in_turn(problem, groups, per_group, progress, linear,
                           others_at(linear, config))


def _refine_in_turn(problem, groups, per_group, progress, linear, others) -> list[GroupResult]:
    """The ``robust`` refinement, yaw first (:func:`_tune_in_turn`)."""
    done = {}
    for index in sorted(range(len(groups)), key=lambda i: -groups[i].axes[0]):
        result = tune_group(problem, groups[index], per_group,
                            report=lambda runs: progress and progress(runs),
                            linear=linear[index], others=others)
        for axis in result.group.axes:
            others[axis] = result.best
        done[index] = result
    return [done[i] for i in range(len(groups))]


# --------------------------------------------------------------------------------- reports
def axis_summary(design: AxisDesign, axis: int, plant: Plant, problem: TuneProblem) -> dict:
    """Gains, constraints and linear predictions of one axis (SI)."""
    margin, crossover = plant.phase_margin(design, axis)
    return {**design.as_dict(), "axis": AXES[axis],
            "torque_noise_rms": predicted_noise(design, axis, plant),
            "open_loop_noise_rms": torque_noise_rms(design, plant.noise[axis], plant.rate_hz,
                                                    plant.discretisation),
            "torque_noise_budget": problem.noise_budget * plant.torque_limit[axis],
            "disturbance_error": math.radians(predicted_disturbance_deg(design, axis, plant)),
            "crossover": crossover, "phase_margin_deg": margin,
            "violations": constraint_violations(design, axis, problem, plant, margin=1.0)}


def evaluate_hold_noise(designs: list[AxisDesign], problem: TuneProblem) -> list[float]:
    """Measured RMS torque command per axis [N m] in a level hold with the configured noise
    (the first 0.5 s left out), to check :func:`torque_noise_rms` against the harness."""
    _, hold = harness_step(designs, 0, problem, {}, hold=True)
    settled = hold.t >= 0.5
    return np.sqrt(np.mean(hold.torque_cmd[settled] ** 2, axis=0)).tolist()

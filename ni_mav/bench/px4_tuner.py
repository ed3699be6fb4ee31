"""``ni-mav tune --peer px4``: PX4's attitude + rate cascade tuned for the airframe by the same
objective as the NI law, so the bench compares the NI law with PX4 at its best (``px4-tuned``),
not only with PX4's defaults (``px4``).

What is searched, per axis group (roll and pitch share gains when ``Ixx = Iyy``, as for the NI
law): the attitude P (``MC_ROLL_P`` / ``MC_YAW_P``) and the rate PID (``MC_ROLLRATE_P/I/D``,
``MC_YAWRATE_P/I``; yaw's D stays at PX4's 0), each over x1/4 .. x4 of PX4's default on a log
scale. The cascade is :class:`ni_mav.control.px4_cascade.Px4Cascade` (PX4 v1.13-v1.15
``mc_att_control`` + ``mc_rate_control``) at the loop rate, on the gyro, as ``px4`` in the bench.

How: Nelder-Mead on the offline harness from PX4's defaults, within the budget, with the NI
tuner's objective and plants (:func:`ni_mav.bench.tuner.flown_cost`); there is no linear model of
the cascade to search first. The cost of a roll+pitch candidate is the mean of its roll and its
pitch steps: the cascade reads the gyro, whose noise differs per axis (the default SITL config's
0.14 rad/s on roll against 0.07 on pitch), and on roll alone that noise decides the 2 % settling
(PX4's defaults settle the roll step in 2.02 s with it, 0.55 s without), so a search on roll
alone would trade pitch away for nothing. Each candidate first flies a level hold with the SITL config's
attitude and gyro noise: above the torque-noise budget it is priced out without its steps. The
cheapest candidate that passes the NI tuner's saturation check (no limit cycle after a 60 deg
step) is kept; PX4's defaults compete too.
The gyro noise of the default SITL config (PX4 SIH levels, on a gyro the SITL does not low-pass:
``IMU_GYRO_CUTOFF`` 0) puts PX4's own defaults far above that budget (about 0.8 N m RMS on roll
through the D term), so the budget of the cascade is the larger of the NI law's and what PX4's
defaults measure: the tuned cascade is never noisier than the one users fly.

The result is a QGroundControl ``.params`` file: load it into the vehicle, or pass it to
``ni-mav bench control --px4-params`` (the installed ``px4-f450-tuned.params`` by default).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from scipy.optimize import minimize

from ni_mav.bench import tuner
from ni_mav.control import px4_cascade as px4

#: Factor range searched around PX4's default of each gain.
SPAN = 4.0
#: Gains searched per group: (parameter stem, cascade keyword); the stem's axis names follow.
GAINS = (("_P", "attitude_gain"), ("RATE_P", "rate_p"), ("RATE_I", "rate_i"),
         ("RATE_D", "rate_d"))
AXIS_NAMES = ("ROLL", "PITCH", "YAW")
DEFAULTS = {"attitude_gain": px4.PX4_ATTITUDE_P, "rate_p": px4.PX4_RATE_P,
            "rate_i": px4.PX4_RATE_I, "rate_d": px4.PX4_RATE_D}


@dataclass(frozen=True)
class Px4Gains:
    """The cascade's gains per axis (PX4 units: attitude P [1/s], rate P [1/(rad/s)], I [1/rad],
    D [1/(rad/s^2)], on PX4's normalised torque)."""

    attitude_gain: tuple = px4.PX4_ATTITUDE_P
    rate_p: tuple = px4.PX4_RATE_P
    rate_i: tuple = px4.PX4_RATE_I
    rate_d: tuple = px4.PX4_RATE_D

    def with_group(self, axes, values: dict) -> "Px4Gains":
        """These gains with ``values`` (keyword -> value) on every axis of ``axes``."""
        changed = {}
        for key, value in values.items():
            gains = list(getattr(self, key))
            for axis in axes:
                gains[axis] = float(value)
            changed[key] = tuple(gains)
        return Px4Gains(**{**self.as_dict(), **changed})

    def as_dict(self) -> dict:
        return {key: tuple(getattr(self, key)) for key in DEFAULTS}

    def params(self) -> dict[str, float]:
        """PX4 parameter name -> value."""
        return {f"MC_{AXIS_NAMES[axis]}{stem}": float(getattr(self, key)[axis])
                for stem, key in GAINS for axis in range(3)}

    @classmethod
    def from_params(cls, params: dict) -> "Px4Gains":
        """From parameter values; what is missing keeps PX4's default."""
        values = {}
        for stem, key in GAINS:
            values[key] = tuple(float(params.get(f"MC_{AXIS_NAMES[a]}{stem}", DEFAULTS[key][a]))
                                for a in range(3))
        return cls(**values)

    def cascade(self, airframe, rate_hz: float, torque_limit=None) -> px4.Px4Cascade:
        """The cascade with these gains (``ni-mav bench control``'s ``px4-tuned``)."""
        return px4.Px4Cascade(rate_hz, airframe.control_effectiveness, torque_limit=torque_limit,
                              **self.as_dict())


def searched(group: tuner.AxisGroup) -> tuple[str, ...]:
    """The keywords searched for a group (yaw's D stays at PX4's 0)."""
    keys = tuple(key for _, key in GAINS)
    return keys[:3] if group.axes == (2,) else keys


def gains_at(x, group: tuner.AxisGroup, base: Px4Gains) -> Px4Gains:
    """The gains at unit-cube point ``x`` (0.5: PX4's defaults; 0 and 1: x1/SPAN and xSPAN)."""
    u = np.clip(np.asarray(x, dtype=float), 0.0, 1.0)
    axis = group.axes[0]
    values = {key: DEFAULTS[key][axis] * SPAN ** (2.0 * u[i] - 1.0)
              for i, key in enumerate(searched(group))}
    return base.with_group(group.axes, values)


@dataclass
class PeerResult:
    """Outcome of tuning PX4's cascade: per group the cost before and after."""

    start: Px4Gains
    tuned: Px4Gains
    groups: list[dict] = field(default_factory=list)
    wall_time_s: float = 0.0


def _maker(gains: Px4Gains):
    def make(config, plant, physics_hz):
        return gains.cascade(config.airframe, config.loop.rate_hz,
                             torque_limit=config.controller.torque_limit)
    return make


def hold_noise(gains: Px4Gains, problem: tuner.TuneProblem) -> np.ndarray:
    """Measured RMS torque command per axis [N m] in a level hold (the first 0.5 s left out)."""
    _, hold = tuner.fly(_maker(gains), 0, problem, {}, hold=True)
    settled = hold.t >= 0.5
    return np.sqrt(np.mean(hold.torque_cmd[settled] ** 2, axis=0))


def limit_cycle(gains: Px4Gains, group: tuner.AxisGroup, problem: tuner.TuneProblem) -> str | None:
    """Why ``gains`` fail the NI tuner's saturation check on ``group``, or None."""
    axis = group.axes[0]
    amplitude = tuner.SATURATION_STEP_FACTOR * tuner.STEP_DEG
    metrics, trace = tuner.fly(_maker(gains), axis, problem, {}, amplitude_deg=amplitude,
                               window_s=tuner.SATURATION_WINDOW_S)
    return tuner.limit_cycle_of(metrics, trace, axis, amplitude)


def noise_budget(problem: tuner.TuneProblem, torque_limit) -> np.ndarray:
    """Per axis [N m RMS]: the NI tuner's budget or PX4's defaults' measured noise, the larger
    (module docstring)."""
    return np.maximum(problem.noise_budget * np.asarray(torque_limit, dtype=float),
                      hold_noise(Px4Gains(), problem) * (1.0 + 1e-6))


def tune_group(problem: tuner.TuneProblem, group: tuner.AxisGroup, budget: int,
               noise: np.ndarray, base: Px4Gains = Px4Gains()) -> tuple[Px4Gains, dict]:
    """Nelder-Mead on the harness from PX4's defaults; the best gains acceptable under the
    ``noise`` budget (per axis, N m RMS) and a record."""
    axes, seen, runs = list(group.axes), [], [0]
    per_candidate = 1 + len(axes) * len(tuner._variants(problem.objective))

    def cost(x) -> float:
        if runs[0] + per_candidate > budget:
            raise tuner._BudgetSpent
        gains = gains_at(x, group, base)
        runs[0] += 1
        excess = float(np.max(hold_noise(gains, problem)[axes] / noise[axes])) - 1.0
        if excess > 0:
            return 2 * tuner.DIVERGED_COST + excess
        flown = [tuner.flown_cost(_maker(gains), axis, problem, 0.0) for axis in axes]  # it has I
        runs[0] += per_candidate - 1
        value = float(np.mean([c for c, _ in flown]))
        seen.append((value, gains, flown[0][1]))
        return value

    start = np.full(len(searched(group)), 0.5)
    try:
        cost(start)
        minimize(cost, start, method="Nelder-Mead", bounds=[(0.0, 1.0)] * start.size,
                 options={"initial_simplex": tuner._initial_simplex(start, 0.15),
                          "xatol": 1e-3, "fatol": 1e-3})
    except tuner._BudgetSpent:
        pass
    refused = []
    for value, gains, metrics in sorted(seen, key=lambda s: s[0])[:tuner.SATURATION_TRIES]:
        reason = limit_cycle(gains, group, problem)
        if reason is None:
            return gains, {"group": group.name, "start_cost": seen[0][0], "best_cost": value,
                           "noise_budget": [float(noise[a]) for a in axes],
                           "start_metrics": seen[0][2], "best_metrics": metrics,
                           "harness_runs": runs[0],
                           "refused": refused}
        refused.append(f"{gains.params()}: {reason}")
    raise tuner.InfeasibleError(f"{group.name}: no PX4 gains passed the checks: "
                                + "; ".join(refused))


def tune_px4(problem: tuner.TuneProblem, progress=None) -> PeerResult:
    """Tune every axis group in turn (each group's search keeps the others' tuned gains)."""
    import time

    started = time.perf_counter()
    config, _ = tuner.load(problem)
    groups = tuner.axis_groups(config.airframe.inertia)
    gains, records = Px4Gains(), []
    noise = noise_budget(problem, config.controller.torque_limit)
    for group in groups:
        gains_for_group, record = tune_group(problem, group, problem.budget // len(groups), noise,
                                             gains)
        gains = gains.with_group(group.axes, {key: getattr(gains_for_group, key)[group.axes[0]]
                                              for key in searched(group)})
        records.append(record)
        if progress:
            progress(group.name)
    return PeerResult(Px4Gains(), gains, records, time.perf_counter() - started)


def write_params(path, gains: Px4Gains, header: str, system_id: int = 1) -> None:
    """Write ``gains`` as a QGroundControl ``.params`` file (``sysid compid NAME value type``,
    type 9 = MAV_PARAM_TYPE_REAL32), ``header`` as ``#`` comments."""
    lines = [f"# {line}" if line else "#" for line in header.splitlines()]
    lines += ["# Vehicle-Id Component-Id Name Value Type"]
    lines += [f"{system_id}\t1\t{name}\t{value:.6g}\t9" for name, value in gains.params().items()]
    from pathlib import Path

    Path(path).write_text("\n".join(lines) + "\n")


def read_params(path) -> Px4Gains:
    """The cascade gains of a saved PX4 parameter file (missing: PX4's defaults)."""
    from ni_mav.analysis.rate_loop_params import read_param_file

    flavour, params = read_param_file(path)
    if flavour != "px4":
        raise ValueError(f"{path}: holds {flavour} parameters, not PX4's")
    return Px4Gains.from_params(params)

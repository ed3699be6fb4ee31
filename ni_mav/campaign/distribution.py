"""The campaign file: what varies from run to run, how, and what every run flies.

A campaign file is TOML (``configs/campaign-f450.toml`` is the shipped default, with the reason
for every range)::

    [campaign]
    config = "ni-f450.toml"          # the service config the controllers come from (next to
                                     # this file, or a packaged config name)
    integral_config = "ni-f450-integral.toml"   # the config of "ni-integral" (ki > 0)
    controllers = ["ni", "ni-integral", "px4", "px4-tuned"]
    duration_s = 6.0
    seed = 1                         # run i's seed derives from (seed, i)

    [scenario]                       # what happens in every run
    step_deg = [10.0, 0.0, 0.0]      # attitude step (roll, pitch, yaw) [deg] ...
    step_at_s = 0.5                  # ... at this time [s]
    disturbance_at_s = 3.0           # a body-torque step from here to the end [s]
    disturbance_axis = [1.0, 0.0, 0.0]   # its direction (scaled by the drawn disturbance_nm)
    gust_at_s = 4.5                  # a 1-cosine torque gust [s] ...
    gust_s = 0.5                     # ... this long [s]
    gust_axis = [0.0, 1.0, 0.0]      # its direction (scaled by the drawn gust_nm)
    gyro_fault = "dead"              # "dead" or "stuck", in a share of the runs:
    gyro_fault_probability = 0.02
    gyro_fault_window_s = [1.0, 5.0] # onset drawn uniformly in this window [s]

    [success]
    settling_band = 0.05             # settled: within 5 % of the step and stays there
    final_error_deg = 2.0            # and the error over the last 0.5 s below this

    [uncertain.mass_scale]           # one table per uncertain quantity (QUANTITIES)
    distribution = "uniform"         # "uniform", "normal", "loguniform" or "fixed"
    low = 0.85
    high = 1.25
    reason = "battery 2200-5000 mAh and up to 300 g of payload on the 1.4 kg F450"

``normal`` takes ``mean`` and ``std`` and optional ``low``/``high`` (values are clipped to
them); ``fixed`` takes ``value``. A quantity not listed stays at its nominal value.

Every run has its own seed, derived from the campaign's seed and the run's index; the seed alone
fixes the run's draws (:func:`draw_run`) and its sensor noise, so one run can be replayed by its
seed (``ni-mav sim --campaign FILE --seed S``).
"""

from __future__ import annotations

import math
import tomllib
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ni_mav.errors import ConfigError
from ni_mav.tomlreader import Table

#: Uncertain quantities: name -> (unit, nominal value, how many values a run draws, meaning).
QUANTITIES = {
    "mass_scale": ("", 1.0, 1, "true mass / the airframe's"),
    "inertia_scale": ("", 1.0, 1, "true inertia / the airframe's (all axes)"),
    "motor_lag_scale": ("", 1.0, 1, "true motor time constant / the airframe's"),
    "motor_thrust_spread": ("", 0.0, 4, "each motor's thrust coefficient is (1 + this) x nominal"),
    "cg_x_m": ("m", 0.0, 1, "centre of gravity ahead of the rotor centre"),
    "cg_y_m": ("m", 0.0, 1, "centre of gravity right of the rotor centre"),
    "latency_ms": ("ms", 0.0, 1, "attitude latency (whole physics steps)"),
    "attitude_noise_deg": ("deg", 0.0, 1, "1-sigma attitude noise, every axis"),
    "gyro_noise_dps": ("deg/s", 0.0, 1, "1-sigma gyro noise, every axis"),
    "gyro_bias_dps": ("deg/s", 0.0, 3, "gyro bias per axis"),
    "disturbance_nm": ("N m", 0.0, 1, "size of the torque step"),
    "gust_nm": ("N m", 0.0, 1, "peak of the torque gust"),
}
DISTRIBUTIONS = ("uniform", "normal", "loguniform", "fixed")
#: Campaign controller names: the NI law as the service flies it (``ni``), without its reference
#: prefilter (``ni-raw``), with the integral of ``integral_config`` (``ni-integral``); PX4's
#: cascade with default (``px4``) and tuned (``px4-tuned``) gains.
CONTROLLERS = ("ni", "ni-raw", "ni-integral", "px4", "px4-tuned")
GYRO_FAULTS = ("none", "dead", "stuck")


@dataclass(frozen=True)
class Uncertain:
    """One uncertain quantity's distribution (see the module docstring)."""

    name: str
    distribution: str
    low: float = -math.inf
    high: float = math.inf
    mean: float = 0.0
    std: float = 0.0
    value: float = 0.0
    reason: str = ""

    def draw(self, rng: np.random.Generator, size: int) -> np.ndarray:
        """``size`` values from this distribution."""
        if self.distribution == "fixed":
            return np.full(size, self.value)
        if self.distribution == "uniform":
            return rng.uniform(self.low, self.high, size)
        if self.distribution == "loguniform":
            return np.exp(rng.uniform(math.log(self.low), math.log(self.high), size))
        return np.clip(rng.normal(self.mean, self.std, size), self.low, self.high)

    def describe(self) -> str:
        """The distribution in a few words, for tables."""
        if self.distribution == "fixed":
            return f"fixed {self.value:g}"
        if self.distribution == "normal":
            clip = "" if not (math.isfinite(self.low) or math.isfinite(self.high)) else \
                f", clipped to [{self.low:g}, {self.high:g}]"
            return f"normal({self.mean:g}, {self.std:g}){clip}"
        return f"{self.distribution}[{self.low:g}, {self.high:g}]"


@dataclass(frozen=True)
class Scenario:
    """What happens in every run (times [s], angles [rad], directions unit-less)."""

    step: tuple[float, float, float]
    step_at: float
    disturbance_at: float
    disturbance_axis: tuple[float, float, float]
    gust_at: float
    gust_s: float
    gust_axis: tuple[float, float, float]
    gyro_fault: str
    gyro_fault_probability: float
    gyro_fault_window: tuple[float, float]

    @property
    def step_axis(self) -> int:
        """The axis the step metrics look at: the largest step (roll when there is none)."""
        return int(np.argmax(np.abs(self.step)))


@dataclass(frozen=True)
class CampaignSpec:
    """A parsed campaign file."""

    source: Path
    text: str
    config_path: Path
    integral_config_path: Path
    controllers: tuple[str, ...]
    duration_s: float
    seed: int
    scenario: Scenario
    settling_band: float
    final_error: float
    uncertain: dict[str, Uncertain] = field(default_factory=dict)


def load_campaign(path: str | Path) -> CampaignSpec:
    """Read and check a campaign file; a :class:`ConfigError` names file, key, value and what is
    allowed."""
    path = Path(path)
    try:
        text = path.read_text()
    except FileNotFoundError:
        raise ConfigError(path, "<file>", str(path), "an existing campaign file") from None
    return parse_campaign(text, path)


def parse_campaign(text: str, path: str | Path) -> CampaignSpec:
    """:func:`load_campaign` of a file's ``text`` (``path`` for messages and for finding the
    service config next to it): what a Dask worker gets."""
    path = Path(path)
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(path, "<syntax>", str(exc), "valid TOML") from None
    root = Table(path, "", data)
    campaign = root.table("campaign")
    spec_config = _config_path(campaign, path, "config", "ni-f450.toml")
    integral_config = _config_path(campaign, path, "integral_config", "ni-f450-integral.toml")
    controllers = campaign.raw("controllers", ["ni", "ni-integral", "px4", "px4-tuned"])
    if not (isinstance(controllers, list) and controllers
            and all(c in CONTROLLERS for c in controllers) and len(set(controllers)) == len(controllers)):
        raise campaign.error("controllers", controllers,
                             "a list of distinct names out of " + ", ".join(CONTROLLERS))
    duration = campaign.number("duration_s", 6.0, 0.5, 600.0, unit="s")
    seed = campaign.integer("seed", 1, 0, 2**31 - 1)
    campaign.finish()
    scenario = _scenario(root.table("scenario"), duration)
    success = root.table("success")
    band = success.number("settling_band", 0.05, 0.0, 1.0, low_open=True)
    final_error = success.number("final_error_deg", 2.0, 0.0, 90.0, low_open=True, unit="deg")
    success.finish()
    tables = root.table("uncertain")
    for name in tables.data:
        if name not in QUANTITIES:
            raise tables.error(name, tables.data[name],
                               "one of the uncertain quantities " + ", ".join(QUANTITIES))
    uncertain = {name: _uncertain(tables.table(name), name) for name in tables.data}
    tables.finish()
    root.finish()
    return CampaignSpec(source=path, text=text, config_path=spec_config,
                        integral_config_path=integral_config,
                        controllers=tuple(controllers), duration_s=duration, seed=seed,
                        scenario=scenario, settling_band=band,
                        final_error=math.radians(final_error), uncertain=uncertain)


def _config_path(campaign: Table, path: Path, key: str, default: str) -> Path:
    from importlib import resources

    name = campaign.string(key, default)
    beside = (path.parent / name).resolve()
    if beside.is_file():
        return beside
    packaged = Path(str(resources.files("ni_mav.configs").joinpath(name)))
    if packaged.is_file():
        return packaged
    raise campaign.error(key, name, "a service config file next to the campaign file, or the "
                                    f"name of a packaged one ({default})")


def _scenario(table: Table, duration: float) -> Scenario:
    step = tuple(math.radians(v) for v in table.vector("step_deg", 3, (10.0, 0.0, 0.0), unit="deg"))
    times = {key: table.number(key, default, 0.0, duration, unit="s") for key, default in
             (("step_at_s", 0.5), ("disturbance_at_s", duration), ("gust_at_s", duration))}
    gust_s = table.number("gust_s", 0.5, 0.0, duration, unit="s")
    fault = table.choice("gyro_fault", GYRO_FAULTS, "none")
    probability = table.number("gyro_fault_probability", 0.0 if fault == "none" else 1.0, 0.0, 1.0)
    window = table.vector("gyro_fault_window_s", 2, (1.0, max(1.0, duration - 1.0)), unit="s")
    if not 0.0 <= window[0] <= window[1] <= duration:
        raise table.error("gyro_fault_window_s", list(window), f"[from, to] within [0, {duration:g}] s")
    scenario = Scenario(step=step, step_at=times["step_at_s"],
                        disturbance_at=times["disturbance_at_s"],
                        disturbance_axis=table.vector("disturbance_axis", 3, (1.0, 0.0, 0.0)),
                        gust_at=times["gust_at_s"], gust_s=gust_s,
                        gust_axis=table.vector("gust_axis", 3, (0.0, 1.0, 0.0)),
                        gyro_fault=fault, gyro_fault_probability=probability,
                        gyro_fault_window=window)
    table.finish()
    return scenario


def _uncertain(table: Table, name: str) -> Uncertain:
    kind = table.choice("distribution", DISTRIBUTIONS)
    reason = table.string("reason", "")
    if kind == "fixed":
        result = Uncertain(name, kind, value=table.number("value"), reason=reason)
    elif kind == "normal":
        result = Uncertain(name, kind, mean=table.number("mean"),
                           std=table.number("std", low=0.0),
                           low=table.number("low", -math.inf), high=table.number("high", math.inf),
                           reason=reason)
    else:
        low = table.number("low", low=0.0, low_open=kind == "loguniform")
        high = table.number("high", low=low)
        result = Uncertain(name, kind, low=low, high=high, reason=reason)
    table.finish()
    if result.distribution == "normal" and result.low > result.high:
        raise table.error("high", result.high, f"a number >= low ({result.low:g})")
    _check_range(table, name, result)
    return result


def _check_range(table: Table, name: str, uncertain: Uncertain) -> None:
    """Scales stay positive, latencies and noises non-negative, whatever is drawn."""
    low = uncertain.value if uncertain.distribution == "fixed" else uncertain.low
    if name.endswith("_scale") and not low > 0.0:
        raise table.error("low", low, "a positive lower bound (a scale must stay > 0)")
    if name in ("latency_ms", "attitude_noise_deg", "gyro_noise_dps") and not low >= 0.0:
        raise table.error("low", low, "a lower bound >= 0")
    if name == "motor_thrust_spread" and not low > -1.0:
        raise table.error("low", low, "a lower bound > -1 (a motor must keep some thrust)")


# ------------------------------------------------------------------------------- draws
def run_seed(campaign_seed: int, index: int) -> int:
    """The seed of run ``index`` (a 31-bit integer, from numpy's SeedSequence)."""
    return int(np.random.SeedSequence([campaign_seed, index]).generate_state(1)[0] >> 1)


def draw_run(spec: CampaignSpec, seed: int) -> dict[str, float | str]:
    """Everything random in the run of ``seed``: its parameter columns (units of
    :data:`QUANTITIES`) and its gyro fault. The same seed always gives the same draws."""
    rng = np.random.default_rng(seed)
    draws: dict[str, float | str] = {}
    for name, (_, nominal, count, _) in QUANTITIES.items():
        uncertain = spec.uncertain.get(name)
        values = np.full(count, nominal) if uncertain is None else uncertain.draw(rng, count)
        if count == 1:
            draws[name] = float(values[0])
        else:
            suffixes = ("1", "2", "3", "4") if count == 4 else ("x", "y", "z")
            for suffix, value in zip(suffixes, values):
                draws[f"{name}_{suffix}"] = float(value)
    scenario = spec.scenario
    faulty = scenario.gyro_fault != "none" and rng.uniform() < scenario.gyro_fault_probability
    draws["gyro_fault"] = scenario.gyro_fault if faulty else "none"
    draws["gyro_fault_at_s"] = float(rng.uniform(*scenario.gyro_fault_window)) if faulty else math.inf
    return draws


def parameter_columns() -> list[str]:
    """The drawn columns of :func:`draw_run`, in order."""
    columns = []
    for name, (_, _, count, _) in QUANTITIES.items():
        if count == 1:
            columns.append(name)
        else:
            suffixes = ("1", "2", "3", "4") if count == 4 else ("x", "y", "z")
            columns += [f"{name}_{suffix}" for suffix in suffixes]
    return columns + ["gyro_fault", "gyro_fault_at_s"]


__all__ = ["CONTROLLERS", "CampaignSpec", "DISTRIBUTIONS", "QUANTITIES", "Scenario", "Uncertain",
           "draw_run", "load_campaign", "parameter_columns", "parse_campaign", "run_seed"]

"""``ni-mav bench control``: the NI law against the baselines, in simulated time.

Every controller flies every scenario on an identical plant with an identical sensor model (same
noise seed, so the NI law and a gyro baseline see the same attitude noise), through the offline
harness :func:`sitl.harness.harness.run_closed_loop`: one sample of compute delay, the service's normalised
torque clip and the airframe's allocation, the physics at the SITL config's rate.

Controllers (:data:`CONTROLLERS`)
---------------------------------
``ni``              the configured NI law (paper Sections 4.1-4.2) as the service flies it, with the
                    zero-cancelling reference prefilter when ``[reference] prefilter`` is on (default);
                    attitude only, never a gyro.
``ni-raw``          the NI law alone, no prefilter: the paper's loop as it stands.
``px4``             PX4 ``mc_att_control`` + ``mc_rate_control`` with PX4's default gains; gyro.
``lead-pd``         lead-filtered PD with the NI law's linearised poles; attitude only.
``lizarralde-wen``  velocity-free quaternion law (1996) matched to the same bandwidth.
``ni-rates``        the NI law of the PX4 rates config (``--rates-config``, default the installed
                    ``ni-f450-rates.toml``) sending body-rate set-points through PX4's default rate
                    loop as the SITL runs it (250 Hz; the service's ``[output] mode = "rates"``):
                    the autopilot uses its gyro.
``ni-rates-ardupilot``  the same through ArduCopter's default rate input (``input_rate_bf``, angle
                    P, ``ATC_RAT_*`` PIDs), with the ArduPilot config (``--ardupilot-config``,
                    default the installed ``ni-f450-ardupilot.toml``).
``px4-tuned``       PX4's cascade with gains tuned for the airframe by ``ni-mav tune --peer px4``
                    (``--px4-params``, default the installed ``px4-f450-tuned.params``); gyro.
``ardupilot``       (optional) ArduCopter's attitude + rate controllers with default gains; gyro.

Scenarios (:func:`bench_scenarios`)
-----------------------------------
The named scenarios of :mod:`sitl.harness.scenarios` (20 deg roll/pitch steps, a 90 deg yaw step, the
170 -> -170 deg wrap, 0.5 Hz 15 deg sine tracking, a 0.2 N m torque step and a 0.02 N m s impulse)
flown with the SITL config's sensor model, and one-factor sweeps around the roll step: attitude
noise 0.1 / 0.5 deg, latency 10 / 20 / 40 ms, loop rate 100 / 250 / 500 Hz, inertia x0.5 / x2,
motor lag x2, and the gyro: PX4 SIH noise, a 5 deg/s bias, a dead gyro (reads 0). Sweep points
that equal another case exactly are run once and reported under both names.

The attitude every controller reads comes from an external source (``attitude_source =
"external"``: the truth late by ``attitude_latency``, with ``attitude_noise``; 0.1 deg and 10 ms
by default), whatever the SITL config says, so that the laws are compared on one measurement and
the gyro cases show what a gyro fault does to each *controller*. With ``--attitude-source
estimator`` the attitude comes from the autopilot's estimator on the same gyro instead; what that
does to every case is ``ni-mav bench sensors`` (:mod:`ni_mav.bench.sensors`).
"""

from __future__ import annotations

import math
import os
from concurrent.futures import ProcessPoolExecutor, as_completed
from dataclasses import dataclass, field
from functools import lru_cache


#: Bench controller names -> one-line description.
CONTROLLERS = {
    "ni": "NI law (configured gains and reference prefilter), attitude only",
    "ni-raw": "NI law alone, no reference prefilter (the paper's loop as it stands)",
    "px4": "PX4 attitude P + rate PID cascade, default gains, gyro",
    "lead-pd": "lead-filtered PD with the NI linearised poles, attitude only",
    "lizarralde-wen": "Lizarralde-Wen velocity-free quaternion law, same bandwidth",
    "ni-rates": "NI law (PX4 rates config) as rate set-points through PX4's rate loop (autopilot gyro)",
    "ni-rates-ardupilot": "NI law (ArduPilot config) as rate set-points through ArduCopter's rate "
                          "loop (autopilot gyro)",
    "px4-tuned": "PX4 cascade, gains tuned for the airframe by the NI tuner's objective, gyro",
    "ardupilot": "ArduCopter attitude + rate cascade, default gains, gyro",
}
DEFAULT_CONTROLLERS = ("ni", "ni-raw", "px4", "px4-tuned", "lead-pd", "lizarralde-wen",
                       "ni-rates", "ni-rates-ardupilot")
QUICK_CONTROLLERS = ("ni", "px4")
QUICK_SCENARIOS = ("roll-step", "disturbance-step")
#: The rates-mode controllers and the autopilot whose default rate loop each flies through.
RATES_AUTOPILOTS = {"ni-rates": "px4", "ni-rates-ardupilot": "ardupilot"}
#: Names of :func:`ni_mav.control.baselines.make_controller` for the bench names.
_BASELINE_NAMES = {"px4": "px4", "lead-pd": "lead_pd", "lizarralde-wen": "lizarralde_wen",
                   "ardupilot": "ardupilot"}
#: Points of a plotted curve at most (the traces are decimated for plots and JSON-free transfer).
PLOT_POINTS = 1500
#: Gyro bias of the ``gyro-bias-5dps`` case [rad/s].
GYRO_BIAS = math.radians(5.0)


@dataclass(frozen=True)
class BenchScenario:
    """One row group of the bench: a harness scenario plus where it comes from.

    Attributes
    ----------
    name : str
        Bench name, e.g. ``"latency-40ms"``.
    family : str
        ``"nominal"`` (the named scenarios) or the sweep: ``"noise"``, ``"latency"``, ``"rate"``,
        ``"model"``, ``"gyro"``.
    label : str
        What changed, for tables, e.g. ``"attitude latency 40 ms"``.
    scenario : sitl.harness.scenarios.Scenario
        What the harness flies.
    """

    name: str
    family: str
    label: str
    scenario: object


def bench_scenarios() -> list[BenchScenario]:
    """Every bench case, in report order (see the module docstring)."""
    from sitl.harness.scenarios import SCENARIOS, get_scenario

    cases = [BenchScenario(name, "nominal", s.description, s) for name, s in SCENARIOS.items()]
    roll = get_scenario("roll-step")

    def sweep(name, family, label, **changes):
        cases.append(BenchScenario(name, family, label, roll.with_(name=name, **changes)))

    for noise_deg in (0.1, 0.5):
        sweep(f"noise-{noise_deg:g}deg", "noise", f"roll step, attitude noise {noise_deg:g} deg",
              sensors={"attitude_noise": (math.radians(noise_deg),) * 3})
    for latency_ms in (10, 20, 30, 40):
        sweep(f"latency-{latency_ms}ms", "latency", f"roll step, attitude latency {latency_ms} ms",
              sensors={"attitude_latency": latency_ms / 1000.0})
    for rate in (100, 250, 500):
        sweep(f"rate-{rate}hz", "rate", f"roll step, loop rate {rate} Hz", rate_hz=float(rate))
    for scale in (0.5, 2.0):
        sweep(f"inertia-x{scale:g}", "model", f"roll step, plant inertia x{scale:g}",
              plant={"inertia_scale": scale})
    sweep("motor-lag-x2", "model", "roll step, plant motor time constant x2",
          plant={"motor_lag_scale": 2.0})
    for scale in (0.7, 1.4):
        sweep(f"torque-scale-x{scale:g}", "model",
              f"roll step, the vehicle makes x{scale:g} the torque per unit commanded",
              torque_scale=scale)
    # 10 ms is the SITL config's own attitude latency: worst-box adds 20 ms to it.
    sweep("worst-box", "model", "roll step; inertia x0.5, motor lag x2, +20 ms latency, 0.5 deg "
          "noise together", plant={"inertia_scale": 0.5, "motor_lag_scale": 2.0},
          sensors={"attitude_latency": 0.030, "attitude_noise": (math.radians(0.5),) * 3})
    cases.append(BenchScenario("cg-offset", "model", "hold level; constant 0.14 N m roll torque "
                               "from hover (1 cm CG offset on the 1.4 kg F450)", _cg_offset()))
    from sitl.vehicle.sensors import DEFAULT_GYRO_NOISE

    sweep("gyro-noise-sih", "gyro", "roll step, gyro noise at PX4 SIH levels (0.14/0.07/0.03 rad/s)",
          sensors={"gyro_noise": DEFAULT_GYRO_NOISE})
    sweep("gyro-bias-5dps", "gyro", "roll step, gyro bias 5 deg/s on every axis",
          sensors={"gyro_bias": (GYRO_BIAS,) * 3})
    sweep("gyro-dead", "gyro", "roll step, dead gyro (reads 0 from the start)",
          sensors={"gyro_fault": "dead"})
    return cases


def _cg_offset():
    """A constant 0.14 N m roll torque from the start: m g x 1 cm on the 1.4 kg F450."""
    from sitl.harness.scenarios import Hold, Scenario
    from sitl.vehicle.faults import FaultEvent

    return Scenario("cg-offset", "hold level; constant 0.14 N m roll torque from hover", 4.0,
                    Hold(), axis=0, kind="disturbance", event_time=0.0,
                    faults=(FaultEvent(at=0.0, kind="torque_step", duration=0.0,
                                       value=(0.14, 0.0, 0.0)),))


def select_scenarios(names=None, quick: bool = False) -> list[BenchScenario]:
    """The bench cases called ``names`` (default: all, or the quick subset).

    Raises
    ------
    KeyError
        Naming the unknown case and listing the known ones.
    """
    cases = {case.name: case for case in bench_scenarios()}
    wanted = list(names) if names else list(QUICK_SCENARIOS if quick else cases)
    unknown = [name for name in wanted if name not in cases]
    if unknown:
        raise KeyError(f"unknown bench scenario {unknown[0]!r}; known: {', '.join(cases)}")
    return [cases[name] for name in wanted]


def select_controllers(names=None, quick: bool = False) -> list[str]:
    """Validated controller names (default: all five, or the quick pair)."""
    wanted = list(names) if names else list(QUICK_CONTROLLERS if quick else DEFAULT_CONTROLLERS)
    unknown = [name for name in wanted if name not in CONTROLLERS]
    if unknown:
        raise KeyError(f"unknown controller {unknown[0]!r}; known: {', '.join(CONTROLLERS)}")
    return wanted


# ------------------------------------------------------------------------------------ settings
@dataclass(frozen=True)
class BenchSettings:
    """What every run shares (picklable: paths, not loaded objects).

    Attributes
    ----------
    config_path : str
        Service config (gains, rate, airframe, output settings).
    sitl_config_path : str
        SITL config (sensor model, plant settings).
    plant : str
        ``"builtin"``, ``"jsbsim"`` or ``"paper"``.
    seed : int
        Sensor-noise seed (the same for every controller).
    rates_config_path, ardupilot_config_path : str
        The configs ``ni-rates`` and ``ni-rates-ardupilot`` fly (``""``: the installed
        ``ni-f450-rates.toml`` and ``ni-f450-ardupilot.toml``).
    px4_params_path : str
        The PX4 parameter file ``px4-tuned`` flies (``""``: the installed
        ``px4-f450-tuned.params``).
    attitude_source : {"external", "estimator"}
        Where every controller's attitude comes from (replaces the SITL config's); a case's own
        sensor overrides still apply on top.
    """

    config_path: str
    sitl_config_path: str
    plant: str = "builtin"
    seed: int = 0
    rates_config_path: str = ""
    ardupilot_config_path: str = ""
    px4_params_path: str = ""
    attitude_source: str = "external"

    def sensors(self, sitl_sensors):
        """The base sensor model of every run: the SITL config's, from this attitude source."""
        from dataclasses import replace

        return replace(sitl_sensors, attitude_source=self.attitude_source)

    def config_for(self, controller: str) -> str:
        """The service config whose gains ``controller`` flies."""
        from ni_mav.config import rates_config_path

        if controller == "ni-rates":
            return self.rates_config_path or str(rates_config_path("px4"))
        if controller == "ni-rates-ardupilot":
            return self.ardupilot_config_path or str(rates_config_path("ardupilot"))
        return self.config_path


@lru_cache(maxsize=4)
def load_configs(config_path: str, sitl_config_path: str):
    """``(service config, SITL config)``, cached per process; gains are not certified here (an
    uncertified config may be benchmarked; the report says whether it is certified)."""
    from ni_mav.config import load_config
    from sitl.config import load_sitl_config

    return load_config(config_path, certify=False), load_sitl_config(sitl_config_path)


def px4_tuned_params_path() -> str:
    """The installed ``px4-f450-tuned.params``."""
    from importlib import resources

    return str(resources.files("ni_mav.configs").joinpath("px4-f450-tuned.params"))


def build_controller(name: str, config, rate_hz: float, physics_rate_hz: float,
                     px4_params: str = ""):
    """The bench controller ``name`` at ``rate_hz``, configured from the service config."""
    from ni_mav.control.baselines import make_controller
    from ni_mav.control.ni import NIAttitudeController
    from ni_mav.control.prefilter import build_attitude_controller
    from sitl.harness.harness import RateSetpointAdapter

    ni = NIAttitudeController.from_config(config.controller, rate_hz)
    if name == "ni-raw":
        return ni               # the law itself: the harness reads its torque limit
    if name == "ni":            # as the service flies it (the wrapper forwards torque_limit)
        return build_attitude_controller(config.controller, rate_hz,
                                         prefilter=config.reference.prefilter)
    if name == "px4-tuned":
        from ni_mav.bench.px4_tuner import read_params

        gains = read_params(px4_params or px4_tuned_params_path())
        return gains.cascade(config.airframe, rate_hz, torque_limit=ni.torque_limit)
    if name in RATES_AUTOPILOTS:
        from ni_mav.analysis.rate_loop import default_rate_loop

        shaped = build_attitude_controller(config.controller, rate_hz,
                                           prefilter=config.reference.prefilter)
        return RateSetpointAdapter.through(shaped, config.airframe,
                                           default_rate_loop(RATES_AUTOPILOTS[name]),
                                           config.output.max_rate, physics_rate_hz)
    return make_controller(_BASELINE_NAMES[name], ni, config.airframe.control_effectiveness)


def build_plant(kind: str, airframe, plant_settings, scenario):
    """A fresh plant of ``kind`` with the SITL config's settings and the scenario's overrides."""
    from sitl.vehicle.plants import make_plant

    options = {"rig": plant_settings.rig, "inertia_scale": plant_settings.inertia_scale,
               "mass_scale": plant_settings.mass_scale,
               "motor_lag_scale": plant_settings.motor_lag_scale,
               "wind_ned": plant_settings.wind_ned, "crash_speed": plant_settings.crash_speed,
               "physics_rate_hz": plant_settings.physics_rate_hz}
    for name, value in scenario.plant.items():      # scales compose with the config's
        options[name] = options.get(name, 1.0) * value if name.endswith("_scale") else value
    return make_plant(kind, airframe, **options)


# ----------------------------------------------------------------------------------- one run
@dataclass(frozen=True)
class Job:
    """One (controller, case) run; ``aliases`` are other case names with the same physics."""

    controller: str
    case: BenchScenario
    settings: BenchSettings
    aliases: tuple[str, ...] = ()
    keep_curves: bool = False


def run_job(job: Job) -> dict:
    """Fly one job and return its result record (JSON-ready, plus decimated curves if asked)."""
    from sitl.harness.harness import run_closed_loop

    config, sitl_config = load_configs(job.settings.config_for(job.controller),
                                       job.settings.sitl_config_path)
    scenario = job.case.scenario
    physics_rate = sitl_config.plant.physics_rate_hz
    rate_hz = scenario.rate_hz or config.loop.rate_hz
    controller = build_controller(job.controller, config, rate_hz, physics_rate,
                                  job.settings.px4_params_path)
    plant = build_plant(job.settings.plant, config.airframe, sitl_config.plant, scenario)
    try:
        trace = run_closed_loop(controller, plant, config.airframe, scenario,
                                sensors=job.settings.sensors(sitl_config.sensors), rate_hz=rate_hz,
                                physics_rate_hz=physics_rate, thrust=_thrust(config),
                                seed=job.settings.seed)
    finally:
        getattr(plant, "close", lambda: None)()
    metrics = trace.metrics()
    record = {"controller": job.controller, "scenario": job.case.name,
              "rate_hz": trace.rate_hz, "physics_rate_hz": trace.physics_rate_hz,
              "simulated_s": float(trace.t[-1] + 1.0 / trace.rate_hz) if len(trace.t) else 0.0,
              "wall_time_s": trace.wall_time, "diverged": bool(trace.diverged or metrics.diverged),
              "metrics": metrics.to_dict(),
              "hold_peak_error": {m.axis: m.peak_error for m in
                                  (trace.metrics(axis) for axis in range(3) if axis != scenario.axis)}}
    if job.keep_curves:
        record["curves"] = _curves(trace, scenario.axis)
    return record


def _thrust(config):
    return config.thrust.fixed if config.thrust.mode == "fixed" else "hover"


def _curves(trace, axis: int) -> dict:
    reference, true, _ = trace.axis_signals(axis)
    every = max(1, int(math.ceil(len(trace.t) / PLOT_POINTS)))
    pick = slice(None, None, every)
    return {"t": trace.t[pick], "reference": reference[pick], "true": true[pick],
            "torque": trace.torque_cmd[pick, axis], "limit": float(trace.torque_limit[axis])}


#: Controllers that never read a gyro: gyro settings cannot change their runs.
GYRO_FREE = ("ni", "lead-pd", "lizarralde-wen")


def physics_key(controller: str, case: BenchScenario, sensors, default_rate_hz: float) -> tuple:
    """What determines a run's outcome: equal keys fly identical physics.

    For a controller that never reads a gyro, on an external attitude source, the gyro settings
    are left out (the harness draws gyro noise from its own random stream, so the attitude noise
    is the same either way). From the estimator they count: the attitude integrates the gyro.
    """
    from dataclasses import replace

    s = case.scenario
    effective = s.apply_sensors(sensors)
    if controller in GYRO_FREE and effective.attitude_source == "external":
        effective = replace(effective, gyro_noise=0.0, gyro_bias=(0.0, 0.0, 0.0), gyro_fault="none")
    return (controller, s.reference, s.duration, s.axis, s.kind, s.event_time, s.initial_euler,
            s.faults, s.plant_overrides, float(s.rate_hz or default_rate_hz), effective,
            s.torque_scale)


def plan_jobs(controllers, cases, settings: BenchSettings, keep_curves: bool = False) -> list[Job]:
    """One job per distinct (controller, physics); duplicates become aliases of the first."""
    config, sitl_config = load_configs(settings.config_path, settings.sitl_config_path)
    jobs: dict[tuple, Job] = {}
    for case in cases:
        for controller in controllers:
            key = physics_key(controller, case, settings.sensors(sitl_config.sensors),
                              config.loop.rate_hz)
            if key in jobs:
                first = jobs[key]
                jobs[key] = Job(first.controller, first.case, settings,
                                first.aliases + (case.name,), keep_curves)
            else:
                jobs[key] = Job(controller, case, settings, (), keep_curves)
    # Longest first: better load balance over the workers.
    return sorted(jobs.values(), key=lambda j: -j.case.scenario.duration
                  * (j.case.scenario.rate_hz or 250.0))


# -------------------------------------------------------------------------------- the bench
@dataclass
class ControlBenchResult:
    """All records of a bench run, in (case, controller) order, plus what was run."""

    settings: BenchSettings
    controllers: list[str]
    cases: list[BenchScenario]
    records: list[dict] = field(default_factory=list)
    wall_time_s: float = 0.0
    workers: int = 1

    def record(self, case: str, controller: str) -> dict | None:
        """The record of one cell (``None`` if it was not run)."""
        for record in self.records:
            if record["scenario"] == case and record["controller"] == controller:
                return record
        return None


def run_control_bench(settings: BenchSettings, controllers, cases, workers: int = 2,
                      keep_curves: bool = False, progress=None) -> ControlBenchResult:
    """Run every (case, controller) pair; ``progress(note)`` is called after each run.

    Parameters
    ----------
    settings : BenchSettings
    controllers : sequence of str
    cases : sequence of BenchScenario
    workers : int
        Processes (1 runs in this process).
    keep_curves : bool
        Keep decimated curves in the records (for plots).
    progress : callable, optional
        ``progress(note: str)`` after each job.
    """
    import time

    started = time.perf_counter()
    jobs = plan_jobs(controllers, cases, settings, keep_curves)
    workers = max(1, min(int(workers), len(jobs), os.cpu_count() or 1))
    finished = []
    if workers == 1:
        for job in jobs:
            finished.append((job, run_job(job)))
            if progress:
                progress(f"{job.controller} / {job.case.name}")
    else:
        with ProcessPoolExecutor(max_workers=workers) as pool:
            futures = {pool.submit(run_job, job): job for job in jobs}
            for future in as_completed(futures):
                job = futures[future]
                finished.append((job, future.result()))
                if progress:
                    progress(f"{job.controller} / {job.case.name}")
    result = ControlBenchResult(settings, list(controllers), list(cases), workers=workers)
    by_cell = {}
    for job, record in finished:
        for name in (job.case.name,) + job.aliases:
            by_cell[(name, job.controller)] = {**record, "scenario": name,
                                               "same_run_as": None if name == job.case.name
                                               else job.case.name}
    result.records = [by_cell[(case.name, c)] for case in cases for c in controllers]
    result.wall_time_s = time.perf_counter() - started
    return result


def job_count(controllers, cases, settings: BenchSettings) -> int:
    """How many distinct runs :func:`run_control_bench` will make."""
    return len(plan_jobs(controllers, cases, settings))

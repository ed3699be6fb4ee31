"""One campaign task: a batch of runs of one controller, flown at once by the compiled loop.

:func:`run_batch` is what a Dask worker executes. It takes only plain values (the campaign
file's text, run indices and seeds, a controller name), so that it pickles to any worker, and
returns plain columns (lists), one row per run: the run's index and seed, the controller, every
drawn parameter (:func:`ni_mav.campaign.distribution.draw_run`) and the metrics
(:mod:`ni_mav.campaign.metrics`).
"""

from __future__ import annotations

import math
import time
from functools import lru_cache

import numpy as np

from ni_mav.campaign.distribution import draw_run, parameter_columns, parse_campaign

#: The physics rate of every campaign run [Hz] (as the SITL's).
PHYSICS_RATE_HZ = 1000.0


@lru_cache(maxsize=4)
def _setup(spec_text: str, spec_source: str, controller_name: str):
    """Parse the campaign and build the controller once per worker process."""
    from ni_mav.bench.control import build_controller
    from ni_mav.config import load_config

    spec = parse_campaign(spec_text, spec_source)
    integral = controller_name == "ni-integral"
    config = load_config(spec.integral_config_path if integral else spec.config_path,
                         certify=False)
    controller = build_controller("ni" if integral else controller_name, config,
                                  config.loop.rate_hz, PHYSICS_RATE_HZ)
    return spec, config, controller


def run_batch(spec_text: str, spec_source: str, controller_name: str, indices, seeds) -> dict:
    """Fly runs ``indices`` (their ``seeds``) with ``controller_name``; columns of the results."""
    started = time.perf_counter()
    spec, config, controller = _setup(spec_text, spec_source, controller_name)
    seeds = [int(s) for s in seeds]
    columns, metrics, _ = fly_runs(spec, config.airframe, controller, seeds)
    out = {"run": [int(i) for i in indices], "seed": seeds,
           "controller": [controller_name] * len(seeds), **columns}
    for name, values in metrics.items():
        out[name] = [bool(v) for v in values] if values.dtype == bool else [float(v) for v in values]
    out["wall_s"] = [(time.perf_counter() - started) / max(1, len(seeds))] * len(seeds)
    return out


def replay(spec, controller_name: str, seed: int):
    """One run alone, by its seed: ``(drawn parameters, metrics, the CompiledRun)``. The same
    seed gives the same numbers as the campaign's row."""
    _, config, controller = _setup(spec.text, str(spec.source), controller_name)
    columns, metrics, run = fly_runs(spec, config.airframe, controller, [int(seed)])
    return ({name: values[0] for name, values in columns.items()},
            {name: values[0].item() for name, values in metrics.items()}, run)


def fly_runs(spec, airframe, controller, seeds: list[int]):
    """``(drawn columns, metrics, CompiledRun)`` of the runs of ``seeds``, flown at once."""
    from ni_mav.campaign.metrics import batch_metrics
    from sitl.harness.compiled.engine import fly_batch

    draws = [draw_run(spec, seed) for seed in seeds]
    columns = {name: [d[name] for d in draws] for name in parameter_columns()}
    vehicles, scenarios, window_end, event_at = batch_inputs(spec, airframe, columns)
    run = fly_batch(controller, airframe, len(seeds), spec.duration_s, vehicles=vehicles,
                    scenarios=scenarios, seeds=seeds, physics_rate_hz=PHYSICS_RATE_HZ)
    metrics = batch_metrics(run.t, run.attitude, run.reference, run.saturated, run.diverged_at,
                            spec.scenario.step_axis, spec.scenario.step_at, window_end,
                            event_at, spec.settling_band, spec.final_error)
    return columns, metrics, run


def batch_inputs(spec, airframe, columns: dict):
    """(vehicle rows, scenario rows, end of the step window [s], first event [s]) of the drawn
    ``columns`` (:func:`ni_mav.campaign.metrics.batch_metrics`)."""
    from sitl.harness.compiled.engine import scenario_rows
    from sitl.harness.compiled.plant import vehicle_params

    n = len(columns["mass_scale"])
    col = {name: np.asarray(values) for name, values in columns.items()}
    spread = np.stack([col[f"motor_thrust_spread_{k}"] for k in "1234"], axis=1).astype(float)
    vehicles = vehicle_params(airframe, n, mass_scale=col["mass_scale"].astype(float),
                              inertia_scale=col["inertia_scale"].astype(float),
                              motor_lag_scale=col["motor_lag_scale"].astype(float),
                              motor_thrust_scale=1.0 + spread,
                              cg_offset=np.stack([col["cg_x_m"], col["cg_y_m"]], axis=1).astype(float))
    scenario = spec.scenario
    ones = np.ones((n, 1))
    fault_at = col["gyro_fault_at_s"].astype(float)
    bias = np.radians(np.stack([col[f"gyro_bias_dps_{k}"] for k in "xyz"], axis=1).astype(float))
    rows = scenario_rows(
        n, step_at=scenario.step_at, step=scenario.step,
        dist_on=scenario.disturbance_at, dist_off=math.inf,
        dist=col["disturbance_nm"].astype(float)[:, None] * np.asarray(scenario.disturbance_axis)[None, :],
        gust_at=scenario.gust_at, gust_s=scenario.gust_s,
        gust=col["gust_nm"].astype(float)[:, None] * np.asarray(scenario.gust_axis)[None, :],
        gyro_fault=list(col["gyro_fault"]), gyro_fault_at=fault_at,
        att_noise=np.radians(col["attitude_noise_deg"].astype(float))[:, None] * ones,
        gyro_noise=np.radians(col["gyro_noise_dps"].astype(float))[:, None] * ones,
        gyro_bias=bias,
        latency_steps=np.round(col["latency_ms"].astype(float) * PHYSICS_RATE_HZ / 1000.0))
    disturbances = [np.full(n, math.inf)]
    if scenario.disturbance_at < spec.duration_s:
        disturbances.append(np.where(col["disturbance_nm"].astype(float) != 0.0,
                                     scenario.disturbance_at, math.inf))
    if scenario.gust_at < spec.duration_s and scenario.gust_s > 0:
        disturbances.append(np.where(col["gust_nm"].astype(float) != 0.0, scenario.gust_at, math.inf))
    window_end = np.min(np.stack(disturbances), axis=0)
    return vehicles, rows, window_end, np.minimum(window_end, fault_at)

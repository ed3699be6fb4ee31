"""``ni-mav bench sensors``: gyro and IMU faults under both attitude sources, every controller.

Why: the NI law never reads a gyro, but on a flight controller the attitude it reads is the
estimator's, which integrates that gyro (:mod:`sitl.vehicle.estimator`). So whether a gyro fault
touches the NI law depends on where its attitude comes from. This bench flies every case with
the attitude from

``estimator``  PX4's ``attitude_estimator_q`` on the simulated IMU (the SITL's default), and
``mocap``      an external system independent of the gyro: 0.05 deg noise, 15 ms latency,
               120 Hz (motion capture; ``attitude_source = "external"``),

and every controller sees the same sensors: the NI law (``ni``, actuator path), the NI law
through PX4's rate loop (``ni-rates``: the autopilot's gyro in its rate loop), PX4's cascade
with default and tuned gains (``px4``, ``px4-tuned``: gyro in the rate loop, attitude from the
same source).

Each run: a 10 deg roll step at 0.5 s from level hover, then a hold; :data:`DURATION_S` of
flight on the offline harness (:func:`sitl.harness.harness.run_closed_loop`, built-in plant,
1 kHz physics). A fault "at 4 s" strikes after the step has settled. Reported per run: the
outcome (kept flying, or lost: tilt beyond 80 deg or rates beyond 30 rad/s, and how long after
the fault), the roll step's 2 % settling time, and the error from the fault on (from 1.5 s for
faults present from the start): RMS and peak, in degrees, of the true attitude against the
reference (the truth, not the estimate).
"""

from __future__ import annotations

import math
import os
import time
from concurrent.futures import ProcessPoolExecutor, as_completed
from dataclasses import dataclass

import numpy as np

#: Simulated seconds per run.
DURATION_S = 10.0
#: When a mid-flight fault strikes [s].
FAULT_AT_S = 4.0
#: Errors of faults present from the start are measured from here [s].
SETTLED_FROM_S = 1.5
STEP_AT_S = 0.5
STEP_DEG = 10.0
CONTROLLERS = ("ni", "ni-rates", "px4", "px4-tuned")
#: Attitude sources: name -> sensor overrides.
SOURCES = {
    "estimator": {"attitude_source": "estimator"},
    "mocap": {"attitude_source": "external", "attitude_noise": (math.radians(0.05),) * 3,
              "attitude_latency": 0.015, "attitude_rate_hz": 120.0},
}


@dataclass(frozen=True)
class Case:
    """One sensor condition: sensor overrides and fault specs (``ni-mav-sitl --fault``)."""

    name: str
    label: str
    sensors: tuple = ()
    faults: tuple = ()

    @property
    def fault_at(self) -> float | None:
        """When the mid-flight fault strikes [s] (``None``: present from the start)."""
        return FAULT_AT_S if self.faults else None


def cases() -> list[Case]:
    """The bench's sensor conditions, in report order."""
    from sitl.vehicle.sensors import DEFAULT_GYRO_NOISE

    ten_x = tuple(10.0 * n for n in DEFAULT_GYRO_NOISE)
    bias = math.radians(5.0)
    return [
        Case("clean", "SIH sensor noise, no fault"),
        Case("gyro-noise-10x", "gyro noise x10 (1.4 / 0.7 / 0.3 rad/s)", (("gyro_noise", ten_x),)),
        Case("gyro-bias-5dps", "gyro bias 5 deg/s on every axis", (("gyro_bias", (bias,) * 3),)),
        Case("vibration", "accelerometer vibration, 15 m/s^2 at the rotor frequency",
             (("accel_vibration", 15.0),)),
        Case("gyro-dead", "dead gyro (reads 0) from the start", (("gyro_fault", "dead"),)),
        Case("gyro-dies", f"gyro dies (reads 0) at {FAULT_AT_S:g} s",
             faults=(f"gyro_dead@{FAULT_AT_S:g}",)),
        Case("gyro-sticks", f"gyro stuck at its {FAULT_AT_S:g} s reading from then on",
             faults=(f"gyro_stuck@{FAULT_AT_S:g}",)),
    ]


@dataclass(frozen=True)
class Job:
    controller: str
    case: Case
    source: str
    config_path: str
    sitl_config_path: str
    seed: int = 0


def run_job(job: Job) -> dict:
    """Fly one (controller, case, source) and measure it (see the module docstring)."""
    from ni_mav.bench.control import build_controller, build_plant, load_configs, _thrust
    from sitl.harness.harness import run_closed_loop
    from sitl.harness.scenarios import Step, get_scenario
    from sitl.vehicle.faults import FaultSchedule

    config, sitl_config = load_configs(_config_for(job), job.sitl_config_path)
    faults = FaultSchedule.from_strings(list(job.case.faults)) if job.case.faults else None
    scenario = get_scenario("roll-step").with_(
        name=f"{job.case.name}@{job.source}", duration=DURATION_S,
        reference=Step(STEP_AT_S, (math.radians(STEP_DEG), 0.0, 0.0)),
        description=job.case.label,
        sensors={**SOURCES[job.source], **dict(job.case.sensors)},
        faults=tuple(faults.events) if faults is not None else ())
    physics = sitl_config.plant.physics_rate_hz
    controller = build_controller(job.controller, config, config.loop.rate_hz, physics)
    plant = build_plant("builtin", config.airframe, sitl_config.plant, scenario)
    trace = run_closed_loop(controller, plant, config.airframe, scenario,
                            sensors=sitl_config.sensors, rate_hz=config.loop.rate_hz,
                            physics_rate_hz=physics, thrust=_thrust(config), seed=job.seed)
    return measure(job, trace)


def _config_for(job: Job) -> str:
    """``ni-rates`` flies the PX4 rates config (as in bench control); the rest ``config_path``."""
    from ni_mav.config import rates_config_path

    return str(rates_config_path("px4")) if job.controller == "ni-rates" else job.config_path


def measure(job: Job, trace) -> dict:
    """The record of one run from its trace."""
    from ni_mav.control.angles import wrap_pi

    error = np.degrees(wrap_pi(trace.attitude_true - trace.reference))
    estimate_error = np.degrees(wrap_pi(trace.attitude_measured - trace.attitude_true))
    since = job.case.fault_at if job.case.fault_at is not None else SETTLED_FROM_S
    window = trace.t >= since
    lost_at = float(trace.t[-1]) if trace.diverged else None
    step = trace.metrics(0)
    return {
        "controller": job.controller, "case": job.case.name, "source": job.source,
        "label": job.case.label, "fault_at_s": job.case.fault_at,
        "kept_flying": not trace.diverged,
        "lost_at_s": lost_at,
        "lost_after_fault_s": (None if lost_at is None else lost_at - (job.case.fault_at or 0.0)),
        "settling_s": None if trace.diverged else step.settling_time,
        "rms_error_deg": _rms(error[window]),
        "peak_error_deg": _peak(error[window]),
        "estimate_rms_error_deg": _rms(estimate_error[window]),
        "wall_time_s": trace.wall_time,
    }


def _rms(values: np.ndarray) -> float | None:
    return float(np.sqrt(np.mean(values ** 2))) if len(values) else None


def _peak(values: np.ndarray) -> float | None:
    return float(np.max(np.abs(values))) if len(values) else None


def plan(controllers, sources, config_path: str, sitl_config_path: str, seed: int = 0) -> list[Job]:
    return [Job(controller, case, source, config_path, sitl_config_path, seed)
            for case in cases() for source in sources for controller in controllers]


def run(jobs: list[Job], workers: int = 2, progress=None) -> list[dict]:
    """Every job, on ``workers`` processes; records in the order of ``jobs``."""
    workers = max(1, min(int(workers), len(jobs), os.cpu_count() or 1))
    if workers == 1:
        records = []
        for job in jobs:
            records.append(run_job(job))
            if progress:
                progress(f"{job.controller} / {job.case.name} / {job.source}")
        return records
    with ProcessPoolExecutor(max_workers=workers) as pool:
        futures = {pool.submit(run_job, job): index for index, job in enumerate(jobs)}
        records = [None] * len(jobs)
        for future in as_completed(futures):
            index = futures[future]
            records[index] = future.result()
            if progress:
                job = jobs[index]
                progress(f"{job.controller} / {job.case.name} / {job.source}")
    return records


def cell(record: dict) -> str:
    """One table cell: ``"0.21 / 0.9"`` (RMS / peak deg) or ``"lost +0.47 s"``."""
    if not record["kept_flying"]:
        return f"lost +{record['lost_after_fault_s']:.2f} s"
    return f"{record['rms_error_deg']:.2f} / {record['peak_error_deg']:.1f}"


def report(records: list[dict], controllers, sources) -> str:
    """The Markdown table: one row per (case, source), one column per controller."""
    from ni_mav.bench.table import markdown_table

    by_key = {(r["case"], r["source"], r["controller"]): r for r in records}
    rows = []
    for case in cases():
        for source in sources:
            found = [by_key.get((case.name, source, c)) for c in controllers]
            if not any(found):
                continue
            rows.append([case.name, source] + [cell(r) if r else "-" for r in found])
    return markdown_table(["case", "attitude"] + list(controllers), rows)


def main(config_path: str, sitl_config_path: str, controllers, sources, workers: int,
         json_path: str | None, machine: dict) -> int:
    from ni_mav.bench.table import ProgressBar, write_json

    jobs = plan(controllers, sources, config_path, sitl_config_path)
    bar = ProgressBar(len(jobs), "bench sensors")
    started = time.perf_counter()
    records = run(jobs, workers, progress=lambda note: bar.advance(note=note))
    bar.close()
    wall = time.perf_counter() - started
    print("# ni-mav bench sensors: gyro and IMU faults under both attitude sources\n")
    print(f"Each cell: error RMS / peak [deg] of the true roll against the reference from the "
          f"fault on ({FAULT_AT_S:g} s; from {SETTLED_FROM_S:g} s for faults present from the "
          f"start), or `lost +T`: the vehicle diverged T s after the fault. {len(jobs)} runs of "
          f"{DURATION_S:g} s, {wall:.0f} s wall on {machine.get('nproc')} cores.\n")
    print(report(records, controllers, sources))
    print()
    for case in cases():
        print(f"- `{case.name}`: {case.label}")
    if json_path:
        path = write_json(json_path, {"records": records, "controllers": list(controllers),
                                      "sources": {s: SOURCES[s] for s in sources},
                                      "duration_s": DURATION_S, "fault_at_s": FAULT_AT_S,
                                      "step_deg": STEP_DEG, "wall_time_s": wall,
                                      "machine": machine})
        print(f"json: {path}", file=__import__("sys").stderr)
    return 0

"""``ni-mav bench sim``: how fast the simulators step, at the same 1 kHz physics step.

Each plant is stepped for ``seconds`` of simulated time at ``dt = 1 ms`` from a hover state with
its hover motor command held (the cost of a step does not depend on what it is asked to do):

* ``builtin``  :class:`sitl.vehicle.dynamics.RigidBodyQuadrotor` (fixed-step RK4 in Python floats);
* ``jsbsim``   :class:`sitl.vehicle.jsbsim_plant.JsbsimF450` (JSBSim's C++ FDM through its Python API);
* ``paper``    :class:`sitl.vehicle.paper_model.PaperModel` (the paper's 12-state model, RK4);
* ``rotorpy``  when importable: RotorPy's ``Multirotor`` with its own Hummingbird parameters and
  ``cmd_motor_speeds`` at its hover speed, one ``Multirotor.step`` (``scipy.integrate.solve_ivp``,
  RK45) per 1 ms step - an outside reference, not the F450;
* ``closed loop``  the NI law + the built-in plant through :func:`sitl.harness.harness.run_closed_loop`
  (250 Hz control, 4 physics steps per sample, sensor model, allocation);
* ``batched plant`` / ``batched closed loop``: :data:`BATCH` vehicles at once with numpy
  (:mod:`sitl.vehicle.batched_dynamics`; the NI law and mixer batched,
  :mod:`sitl.harness.batched_loop`);
* ``compiled plant`` / ``compiled closed loop`` (NI, PX4) / ``compiled closed loop, 1 vehicle``:
  the numba kernels ``ni-mav campaign`` flies (:mod:`sitl.harness.compiled`), warmed up first
  (the one-off compilation is not timed); only when numba is installed (the [cluster] extra).

``real-time factor`` is simulated seconds per wall-clock second (on one core); for a batch it
counts vehicle-seconds (the batch's simulated seconds times its vehicles).
"""

from __future__ import annotations

import dataclasses

import cProfile
import io
import math
import pstats
import sys
import time

import numpy as np

PHYSICS_DT = 0.001


def time_plant(plant, seconds: float, dt: float = PHYSICS_DT) -> dict:
    """Step ``plant`` (the Plant protocol) from hover with its hover command held."""
    from sitl.vehicle.plant import PlantInput

    state = plant.initial_state(altitude=100.0)
    command = PlantInput(motors=np.asarray(plant.hover_command(), dtype=float))
    steps = int(round(seconds / dt))
    started = time.perf_counter()
    for _ in range(steps):
        state = plant.step(state, command, dt)
    wall = time.perf_counter() - started
    return _rates(steps, steps * dt, wall, drift_m=float(abs(state.position[2] + 100.0)))


def _rates(steps: int, simulated: float, wall: float, **extra) -> dict:
    return {"steps": steps, "simulated_s": simulated, "wall_s": wall,
            "steps_per_s": steps / wall if wall > 0 else math.inf,
            "real_time_factor": simulated / wall if wall > 0 else math.inf, **extra}


def time_rotorpy(seconds: float, dt: float = PHYSICS_DT) -> dict | None:
    """RotorPy's Multirotor stepped at ``dt`` (None when RotorPy is not importable)."""
    try:
        from rotorpy.vehicles.hummingbird_params import quad_params
        from rotorpy.vehicles.multirotor import Multirotor
    except Exception:                 # not installed, or a dependency missing
        return None
    hover = math.sqrt(quad_params["mass"] * 9.81 / (4.0 * quad_params["k_eta"]))
    state = {"x": np.zeros(3), "v": np.zeros(3), "q": np.array([0.0, 0.0, 0.0, 1.0]),
             "w": np.zeros(3), "wind": np.zeros(3), "rotor_speeds": np.full(4, hover)}
    vehicle = Multirotor(quad_params, initial_state=state)
    control = {"cmd_motor_speeds": np.full(4, hover)}
    steps = int(round(seconds / dt))
    started = time.perf_counter()
    for _ in range(steps):
        state = vehicle.step(state, control, dt)
    wall = time.perf_counter() - started
    from importlib.metadata import PackageNotFoundError, version

    try:
        release = version("rotorpy")
    except PackageNotFoundError:
        release = "?"
    return _rates(steps, steps * dt, wall, version=release,
                  drift_m=float(abs(state["x"][2])))


def time_closed_loop(seconds: float) -> dict:
    """The NI law + built-in plant through the harness (default configs, sensor model)."""
    from ni_mav.config import default_config_path, load_config
    from ni_mav.control.ni import NIAttitudeController
    from sitl.config import default_sitl_config_path, load_sitl_config
    from sitl.harness.harness import run_closed_loop
    from sitl.harness.scenarios import get_scenario

    config = load_config(default_config_path(), certify=False)
    sitl_config = load_sitl_config(default_sitl_config_path())
    law = NIAttitudeController.from_config(config.controller, config.loop.rate_hz)
    scenario = get_scenario("roll-step").with_(duration=max(seconds, 0.3))
    sensors = dataclasses.replace(sitl_config.sensors, attitude_source="external")
    trace = run_closed_loop(law, "builtin", config.airframe, scenario, sensors=sensors,
                            physics_rate_hz=1.0 / PHYSICS_DT)
    simulated = float(trace.t[-1] + 1.0 / trace.rate_hz)
    steps = int(round(simulated * trace.physics_rate_hz))
    return _rates(steps, simulated, trace.wall_time, control_rate_hz=trace.rate_hz)


#: Vehicles per batch in the batched rows.
BATCH = 1000


def time_batched(seconds: float, closed_loop: bool, n: int = BATCH) -> dict:
    """``n`` vehicles at once: the batched plant from hover, or the batched NI closed loop on the
    roll step; steps and the real-time factor count vehicle-steps and vehicle-seconds."""
    from ni_mav.config import default_config_path, load_config
    from ni_mav.control.batched_ni import BatchedNIController
    from sitl.harness.batched_loop import run_batched
    from sitl.harness.scenarios import get_scenario
    from sitl.vehicle.batched_dynamics import BatchedQuadrotor

    config = load_config(default_config_path(), certify=False)
    plant = BatchedQuadrotor(config.airframe, n)
    steps = int(round(seconds / PHYSICS_DT))
    if closed_loop:
        law = BatchedNIController.from_config(n, config.controller, config.loop.rate_hz)
        run = run_batched(law, plant, config.airframe, get_scenario("roll-step").reference,
                          seconds, physics_rate_hz=1.0 / PHYSICS_DT)
        wall = run.wall_time
    else:
        y = plant.hover_state()
        motors = np.full((n, 4), config.airframe.hover_throttle)
        started = time.perf_counter()
        for _ in range(steps):
            y = plant.step(y, motors, PHYSICS_DT)
        wall = time.perf_counter() - started
    return _rates(steps * n, steps * PHYSICS_DT * n, wall, vehicles=n)


def time_compiled(seconds: float, kind: str, n: int = BATCH) -> dict | None:
    """The compiled kernels (None without numba): ``kind`` "plant" (hover command held), or
    "ni" / "px4" (the closed loop on a 10 deg roll step with attitude and gyro noise)."""
    from importlib.util import find_spec

    if find_spec("numba") is None:
        return None
    from ni_mav.bench.control import build_controller
    from ni_mav.config import default_config_path, load_config
    from sitl.harness.compiled import plant as compiled_plant
    from sitl.harness.compiled.engine import fly_batch, scenario_rows

    config = load_config(default_config_path(), certify=False)
    airframe = config.airframe
    steps = int(round(seconds / PHYSICS_DT))
    if kind == "plant":
        vp = compiled_plant.vehicle_params(airframe, n)
        ac = compiled_plant.airframe_constants(airframe)
        y = np.zeros((n, compiled_plant.STATE_SIZE))
        y[:, 2], y[:, 6] = -100.0, 1.0
        y[:, 13:17] = compiled_plant.hover_speed(vp[0], ac)
        motors = np.full((n, 4), airframe.hover_throttle)
        torque = np.zeros((n, 3))
        compiled_plant.step_many(y[:1].copy(), motors[:1], torque[:1], PHYSICS_DT, vp[:1], ac, 1)
        started = time.perf_counter()
        compiled_plant.step_many(y, motors, torque, PHYSICS_DT, vp, ac, steps)
        wall = time.perf_counter() - started
        return _rates(steps * n, steps * PHYSICS_DT * n, wall, vehicles=n)
    controller = build_controller(kind, config, config.loop.rate_hz, 1.0 / PHYSICS_DT)
    rows = scenario_rows(n, step_at=0.5, step=(math.radians(10.0), 0.0, 0.0),
                         att_noise=(math.radians(0.1),) * 3, gyro_noise=(math.radians(0.5),) * 3)
    fly_batch(controller, airframe, 1, 0.1, scenarios=rows[:1])            # compile / load
    run = fly_batch(controller, airframe, n, seconds, scenarios=rows, seeds=np.arange(n))
    return _rates(steps * n, steps * PHYSICS_DT * n, run.wall_time, vehicles=n,
                  control_rate_hz=config.loop.rate_hz)


def run_all(seconds: float, rotorpy: bool = True, progress=None) -> list[dict]:
    """Every timing as a list of rows (``name``, ``how``, rates)."""
    from ni_mav.config import default_config_path, load_config
    from sitl.vehicle.plants import make_plant

    airframe = load_config(default_config_path(), certify=False).airframe
    rows = []
    for kind, how in (("builtin", "RK4, Python floats"), ("jsbsim", "JSBSim C++ FDM via Python"),
                      ("paper", "paper 12-state model, RK4")):
        plant = make_plant(kind, airframe)
        try:
            rows.append({"name": kind, "how": how, **time_plant(plant, seconds)})
        finally:
            getattr(plant, "close", lambda: None)()
        if progress:
            progress(kind)
    if rotorpy:
        timing = time_rotorpy(seconds)
        if timing is not None:
            rows.append({"name": "rotorpy", "how": f"RotorPy {timing['version']} Multirotor "
                         "(Hummingbird params), solve_ivp RK45 per 1 ms step", **timing})
        if progress:
            progress("rotorpy" if timing is not None else "rotorpy (not importable)")
    rows.append({"name": "closed loop", "how": "NI law 250 Hz + builtin plant via harness",
                 **time_closed_loop(seconds)})
    if progress:
        progress("closed loop")
    batch_seconds = min(seconds, 2.0)
    rows.append({"name": "batched plant", "how": f"{BATCH} builtin plants, numpy RK4",
                 **time_batched(batch_seconds, closed_loop=False)})
    rows.append({"name": "batched closed loop", "how": f"{BATCH} x (NI law 250 Hz + builtin "
                 "plant), numpy", **time_batched(batch_seconds, closed_loop=True)})
    if progress:
        progress("batched")
    compiled = (("compiled plant", "plant", BATCH, f"{BATCH} builtin plants, numba RK4"),
                ("compiled closed loop", "ni", BATCH, f"{BATCH} x (NI law 250 Hz + builtin plant), "
                                                      "numba, noise"),
                ("compiled closed loop, px4", "px4", BATCH, f"{BATCH} x (PX4 cascade 250 Hz + "
                                                            "builtin plant), numba, noise"),
                ("compiled closed loop, 1 vehicle", "ni", 1, "NI law 250 Hz + builtin plant, numba"))
    for name, kind, n, how in compiled:
        timing = time_compiled(min(seconds, 5.0) if n > 1 else max(seconds, 10.0), kind, n)
        if timing is not None:
            rows.append({"name": name, "how": how, **timing})
    if progress:
        progress("compiled" if rows[-1]["name"].startswith("compiled") else "compiled (no numba)")
    return rows


def profile_builtin(seconds: float, top: int = 12) -> str:
    """cProfile of the built-in plant stepping ``seconds``: the ``top`` functions by own time."""
    from ni_mav.config import default_config_path, load_config
    from sitl.vehicle.plants import make_plant

    plant = make_plant("builtin", load_config(default_config_path(), certify=False).airframe)
    profiler = cProfile.Profile()
    profiler.enable()
    time_plant(plant, seconds)
    profiler.disable()
    text = io.StringIO()
    pstats.Stats(profiler, stream=text).sort_stats("tottime").print_stats(top)
    return text.getvalue()


def sim_table(rows: list[dict]) -> str:
    """Markdown table of :func:`run_all`."""
    from ni_mav.bench.table import Column, records_table

    return records_table(rows, (
        Column("simulator", "name"), Column("how it is stepped", "how"),
        Column("vehicles", lambda r: r.get("vehicles", 1), 1.0, "{:.0f}"),
        Column("steps", "steps", 1.0, "{:.0f}"),
        Column("steps/s", "steps_per_s", 1.0, "{:.0f}"),
        Column("us/step", lambda r: 1e6 / r["steps_per_s"], 1.0, "{:.1f}"),
        Column("real-time factor", "real_time_factor", 1.0, "{:.2f}")))


def main(seconds: float, json_path, profile: bool, rotorpy: bool, machine: dict) -> int:
    """``ni-mav bench sim``."""
    from ni_mav.bench.table import ProgressBar, write_json

    bar = ProgressBar(6 + int(rotorpy), "bench sim")
    rows = run_all(seconds, rotorpy, progress=lambda note: bar.advance(1, note=note))
    bar.close()
    print(f"# ni-mav bench sim ({seconds:g} s simulated per row at a 1 kHz physics step; "
          f"{machine['nproc']} x {machine['cpu']}, Python {machine['python']})\n")
    print(sim_table(rows))
    report = {"machine": machine, "seconds": seconds, "physics_dt": PHYSICS_DT, "rows": rows}
    if profile:
        text = profile_builtin(min(seconds, 2.0))
        print("\n## built-in plant profile (cProfile, by own time)\n\n```\n" + text.strip() + "\n```")
        report["profile"] = text
    if json_path:
        print(f"json: {write_json(json_path, report)}", file=sys.stderr)
    return 0

"""``ni-mav sim CONFIG --scenario NAME``: fly a config's NI law offline and get metrics and a plot.

Runs the offline closed loop (:mod:`sitl.harness.harness`) in simulated time: the service's controller
(``NIAttitudeController.from_config``) at the config's loop rate, the config's airframe, the SITL's
sensor model and plant settings (``configs/sitl-f450.toml`` or ``--sitl-config``) and one of the
named scenarios (:mod:`sitl.harness.scenarios`).
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from pathlib import Path

from ni_mav.config import load_config

HELP = """\
Fly a config's NI gains offline, in simulated time (no MAVLink, no sockets, much faster than
real time), and report step metrics per axis with a PNG plot.

What runs: the service's NI law built from [controller] at [loop] rate_hz (or the scenario's
rate); the config's airframe for the torque scale, hover thrust and mixer; one sample of compute
delay, like the real service; and, from the SITL config, the sensor model (attitude noise, bias,
latency; the gyro model for rate-loop paths), the plant settings and any fault events. The plant
flies the service config's airframe, scaled by the SITL config's inertia/mass/motor-lag factors.
The scenario adds its own reference, faults and overrides. [output] mode "rates" flies the NI
torque as body-rate set-points through an emulated PX4 rate loop (1 kHz, on the gyro);
"actuator" and "attitude" fly the torque path (SET_ACTUATOR_CONTROL_TARGET into the mixer).

Metrics are taken on the TRUE attitude of the scenario's axis from the step (or disturbance) on:
10-90 % rise time, 2 % settling time, overshoot, steady-state error (mean of the last 10 %),
RMS error; the other axes show how well they held.

examples:
  ni-mav sim --list                                          the scenarios
  ni-mav sim configs/ni-f450.toml --scenario roll-step       plot to ./sim-roll-step.png
  ni-mav sim configs/ni-f450.toml --scenario yaw-wrap --plant jsbsim
  ni-mav sim configs/ni-f450.toml --scenario disturbance-step --rig gimbal --json out.json
  ni-mav sim my.toml --scenario sine --duration 10 --npz sine.npz --plot sine.png
  ni-mav sim --campaign configs/campaign-f450.toml --seed 1234 --controller px4
                                                             one campaign run, by its seed

exit status: 0 success, 1 the run diverged (or the gains fail the certificate),
2 usage or config error (unknown scenario, bad file).
"""

PROGRESS_AFTER_S = 2.0


def add_parser(subparsers) -> None:
    parser = subparsers.add_parser("sim", help="fly a config offline (simulated time): metrics, plot",
                                   description=HELP,
                                   formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("config", nargs="?", help="service config TOML, e.g. configs/ni-f450.toml")
    parser.add_argument("--scenario", default="roll-step", metavar="NAME",
                        help="scenario to fly (default roll-step; --list shows them)")
    parser.add_argument("--list", action="store_true", help="list the scenarios and exit")
    parser.add_argument("--plant", choices=("builtin", "jsbsim", "paper"),
                        help="plant model (default: the SITL config's, normally builtin)")
    parser.add_argument("--rig", choices=("free", "gimbal"),
                        help="free flight or the 3-DOF gimbal stand (default: the SITL config's)")
    parser.add_argument("--duration", type=float, metavar="S",
                        help="simulated seconds (default: the scenario's)")
    parser.add_argument("--plot", metavar="FILE.png",
                        help="PNG plot to write (default ./sim-<scenario>.png)")
    parser.add_argument("--no-plot", action="store_true", help="write no plot")
    parser.add_argument("--json", metavar="FILE", help="also write the metrics as JSON")
    parser.add_argument("--npz", metavar="FILE", help="also write the full trace (numpy .npz)")
    parser.add_argument("--sitl-config", metavar="FILE",
                        help="SITL config for the sensor model and plant settings "
                             "(default: the installed sitl-f450.toml)")
    parser.add_argument("--seed", type=int,
                        help="sensor-noise seed (default: the SITL config's [sensors] seed)")
    parser.add_argument("--attitude-source", choices=("estimator", "external"),
                        help="where the law's attitude comes from (default: the SITL config's, "
                        "normally estimator: PX4's attitude_estimator_q on the simulated IMU, as "
                        "ni-mav-sitl; external: motion capture / vision, independent of the gyro)")
    parser.add_argument("--fault", action="append", default=[], metavar="SPEC",
                        help="add a fault as ni-mav-sitl --fault spells it, e.g. gyro_dead@3 "
                        "(the gyro dies 3 s in), gyro_stuck@2+1, torque_step@2=0.2,0,0; "
                        "link faults and reboots need the MAVLink SITL and are ignored")
    parser.add_argument("--campaign", metavar="FILE",
                        help="replay one run of an `ni-mav campaign` file alone, by its --seed "
                             "(the seed column of the results): same draws, same noise, same "
                             "metrics; needs the [cluster] extra")
    parser.add_argument("--controller", metavar="NAME",
                        help="with --campaign: the controller to replay (default the file's "
                             "first: ni, ni-raw, ni-integral, px4, px4-tuned)")
    parser.set_defaults(handler=run)


def run(args) -> int:
    from sitl.harness.scenarios import SCENARIOS

    if args.list:
        _print_scenarios(SCENARIOS)
        return 0
    if args.campaign:
        from ni_mav.campaign.replay_command import replay_command

        return replay_command(args)
    if args.scenario not in SCENARIOS:
        print(f"ni-mav sim: unknown scenario {args.scenario!r}; known scenarios: "
              f"{', '.join(SCENARIOS)} (see `ni-mav sim --list`)", file=sys.stderr)
        return 2
    if not args.config:
        print("ni-mav sim: CONFIG is required (e.g. configs/ni-f450.toml)", file=sys.stderr)
        return 2
    if args.duration is not None and not (math.isfinite(args.duration) and args.duration > 0):
        print(f"ni-mav sim: --duration must be positive, got {args.duration}", file=sys.stderr)
        return 2
    return _simulate(args, SCENARIOS[args.scenario])


def _print_scenarios(scenarios) -> None:
    width = max(len(name) for name in scenarios)
    for name, scenario in scenarios.items():
        print(f"{name:<{width}}  {scenario.duration:4.1f} s  {scenario.axis_name:<5}  "
              f"{scenario.description}")


def _simulate(args, scenario) -> int:
    from sitl.harness.harness import run_closed_loop

    config = load_config(args.config)
    sitl_config = _load_sitl_config(args.sitl_config, args.attitude_source, args.fault)
    plant_settings = sitl_config.plant
    kind = args.plant or plant_settings.kind
    plant = _make_plant(kind, config.airframe, plant_settings, scenario, args.rig)
    rate_hz = scenario.rate_hz or config.loop.rate_hz
    controller = _controller(config, rate_hz, plant_settings.physics_rate_hz)
    print(f"ni-mav sim: {scenario.name} ({scenario.description})\n"
          f"  {kind} plant, {args.rig or plant_settings.rig} rig, NI law at {rate_hz:g} Hz "
          f"({config.output.mode if config.output.mode == 'rates' else 'actuator'} path), "
          f"physics {plant_settings.physics_rate_hz:g} Hz, config {config.source}\n"
          f"  attitude from the {_attitude_source_text(sitl_config.sensors)}")
    if len(sitl_config.faults):
        origin = f"{sitl_config.source} and --fault" if args.fault else str(sitl_config.source)
        print(f"  + {len(sitl_config.faults)} fault event(s) from {origin} "
              "(link faults and reboots need the MAVLink SITL and are ignored offline)")
    trace = run_closed_loop(controller, plant, config.airframe, scenario,
                            sensors=sitl_config.sensors, faults=sitl_config.faults,
                            rate_hz=rate_hz,
                            physics_rate_hz=plant_settings.physics_rate_hz,
                            duration=args.duration, thrust=_thrust(config), seed=args.seed,
                            progress=_Progress())
    results = {axis: trace.metrics(axis) for axis in range(3)}
    _print_table(trace, results)
    _write_outputs(args, scenario, config, kind, trace, results)
    diverged = trace.diverged or results[scenario.axis].diverged
    if diverged:
        print(f"ni-mav sim: DIVERGED ({scenario.name})", file=sys.stderr)
    return 1 if diverged else 0


def _load_sitl_config(path, attitude_source=None, faults=()):
    import dataclasses

    from sitl.config import default_sitl_config_path, load_sitl_config
    from sitl.vehicle.faults import FaultSchedule

    config = load_sitl_config(default_sitl_config_path() if path is None else path)
    if attitude_source:
        config = dataclasses.replace(config, sensors=dataclasses.replace(
            config.sensors, attitude_source=attitude_source))
    if faults:
        config = dataclasses.replace(config,
                                     faults=config.faults.merged(FaultSchedule.from_strings(faults)))
    return config


def _attitude_source_text(sensors) -> str:
    if sensors.attitude_source == "estimator":
        return (f"estimator (PX4 attitude_estimator_q at {sensors.estimator.rate_hz:g} Hz on the "
                "simulated gyro, accelerometer and magnetometer)")
    rate = f"{sensors.attitude_rate_hz:g} Hz" if sensors.attitude_rate_hz else "continuous"
    return (f"external source ({math.degrees(max(sensors.attitude_noise)):.3g} deg noise, "
            f"{sensors.attitude_latency * 1000:g} ms latency, {rate})")


def _make_plant(kind, airframe, settings, scenario, rig):
    from sitl.vehicle.plants import make_plant

    options = {"rig": settings.rig, "inertia_scale": settings.inertia_scale,
               "mass_scale": settings.mass_scale, "motor_lag_scale": settings.motor_lag_scale,
               "wind_ned": settings.wind_ned, "crash_speed": settings.crash_speed,
               "physics_rate_hz": settings.physics_rate_hz}
    options.update(scenario.plant)
    if rig is not None:
        options["rig"] = rig
    return make_plant(kind, airframe, **options)


def _controller(config, rate_hz: float, physics_rate_hz: float):
    from ni_mav.control.prefilter import build_attitude_controller

    ni = build_attitude_controller(config.controller, rate_hz, prefilter=config.reference.prefilter)
    if config.output.mode != "rates":
        return ni
    from sitl.harness.harness import RateSetpointAdapter

    return RateSetpointAdapter.px4(ni, config.airframe, rate_loop_p=config.output.rate_loop_p,
                                   max_rate=config.output.max_rate, rate_loop_hz=physics_rate_hz)


def _thrust(config):
    """The service's collective: ``fixed`` is a number; ``hover`` and ``altitude`` fly hover."""
    return config.thrust.fixed if config.thrust.mode == "fixed" else "hover"


class _Progress:
    """A percentage on stderr, only once a run has taken longer than ``PROGRESS_AFTER_S``."""

    def __init__(self) -> None:
        self.started = time.perf_counter()
        self.shown = False

    def __call__(self, fraction: float) -> None:
        if time.perf_counter() - self.started < PROGRESS_AFTER_S and not self.shown:
            return
        self.shown = True
        end = "\n" if fraction >= 1.0 else ""
        print(f"\r  simulating... {100.0 * fraction:3.0f} %", end=end, file=sys.stderr, flush=True)


# --------------------------------------------------------------------------------- output
_COLUMNS = (("rise [s]", "rise_time", 1.0, "{:.3f}"),
            ("settle 2% [s]", "settling_time", 1.0, "{:.3f}"),
            ("overshoot [%]", "overshoot", 100.0, "{:.1f}"),
            ("ss err [deg]", "steady_state_error", math.degrees(1.0), "{:+.3f}"),
            ("RMS err [deg]", "rms_error", math.degrees(1.0), "{:.3f}"),
            ("peak err [deg]", "peak_error", math.degrees(1.0), "{:.2f}"),
            ("peak tau [N m]", "peak_torque", 1.0, "{:.3f}"))
_WIDTH = 15


def _cell(value, scale: float, form: str) -> str:
    return "-" if value is None else form.format(value * scale)


def _print_table(trace, results) -> None:
    header = f"  {'axis':<18}" + "".join(f"{title:>{_WIDTH}}" for title, *_ in _COLUMNS)
    print(header)
    for axis, result in results.items():
        label = result.axis + (f" ({result.kind})" if axis == trace.scenario.axis else "")
        cells = "".join(f"{_cell(getattr(result, key), scale, form):>{_WIDTH}}"
                        for _, key, scale, form in _COLUMNS)
        print(f"  {label:<18}{cells}")
    focus = results[trace.scenario.axis]
    if focus.time_optimal_bound is not None:
        ratio = "-" if focus.settling_ratio is None else f"{focus.settling_ratio:.2f}"
        print(f"  time-optimal bound {focus.time_optimal_bound:.3f} s (settling / bound = {ratio})")
    simulated = trace.t[-1] + 1.0 / trace.rate_hz if len(trace.t) else 0.0
    print(f"  {simulated:.2f} s simulated in {trace.wall_time:.2f} s wall "
          f"({trace.real_time_factor:.0f}x real time)" + ("  DIVERGED" if trace.diverged else ""))


def _write_outputs(args, scenario, config, kind, trace, results) -> None:
    plot_path = None
    if not args.no_plot:
        from ni_mav.plotting import plot_trace

        plot_path = plot_trace(trace, args.plot or f"sim-{scenario.name}.png")
        print(f"  plot: {plot_path}")
    if args.npz:
        print(f"  trace: {trace.to_npz(args.npz)}")
    if args.json:
        report = {"scenario": scenario.name, "description": scenario.description,
                  "config": str(config.source), "plant": kind, "rate_hz": trace.rate_hz,
                  "physics_rate_hz": trace.physics_rate_hz, "diverged": trace.diverged,
                  "simulated_s": float(trace.t[-1] + 1.0 / trace.rate_hz) if len(trace.t) else 0.0,
                  "wall_time_s": trace.wall_time, "plot": str(plot_path) if plot_path else None,
                  "metrics": {result.axis: result.to_dict() for result in results.values()}}
        path = Path(args.json)
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(json.dumps(report, indent=2) + "\n")
        print(f"  metrics: {path}")

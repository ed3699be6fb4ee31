"""``ni-mav tune CONFIG``: optimise the NI gains on the offline harness and write a certified config."""

from __future__ import annotations

import argparse
import math
import re
import sys
import time
from pathlib import Path

HELP = """\
Optimise kp, Gamma and Phi per axis (roll and pitch share gains when Ixx = Iyy; yaw has its own)
for the configured airframe, loop rate and the SITL config's sensor model (attitude noise, latency)
and plant (motor lag, inertia): a global search on the sampled linear loop, then a local
Nelder-Mead on the offline harness (20 deg steps in simulated time) within --budget harness runs.

Constraints, by construction or checked:
  certificate   gamma = max 1/(phi kp) <= 0.95 (the paper's DC-gain condition with margin)
  stiffness     kp - 1/phi >= --min-stiffness [N m/rad] (steady error = torque / stiffness)
  torque noise  RMS torque from the attitude noise <= --noise-budget x the axis' torque limit
  damping       linear phase margin (motor lag, latency, compute delay) >= --min-phase-margin
  certified     the sampled loop's max |z| < 0.99999 (`ni-mav check` and the service refuse >= 1)
  saturation    a 60 deg step must not limit-cycle: 6 s after it, the error (trend removed) swings
                less than 1 deg peak to peak over the last 1.5 s, or has shrunk below 0.7 of
                the 1.5 s before; the cheapest candidate that passes wins

--integral also searches the integral gain ki (0..0.5 kp; beyond the paper: the certificate puts
the integrator in the sampled loop) and adds to the cost 1 s per degree of error left 2 s after a
0.2 N m torque step (roll; scaled by the torque limit on yaw) beyond 0.3 deg, flown on the
harness (one more run per candidate). Without it ki keeps the config's value.

Objectives: settling (fastest 2% settling with overshoot <= 5%), balanced (settling + overshoot
+ the error left 2 s after a 0.2 N m torque step), robust (settling, worst case over the nominal plant and the
edges of the certificate's box: inertia x0.5 and x2, motor lag x2, +40 ms latency, torque x0.7
and x1.4; 7 harness runs per candidate, so give it a larger --budget).

Output modes: actuator (default) tunes the torque loop. rates tunes the NI law flying through the
autopilot's rate loop (SET_ATTITUDE_TARGET body rates: PX4 v1.14+, ArduPilot): the loop the
certificate models (`ni-mav check --output-mode rates`), from --autopilot-params FILE (a QGC
.params or ArduPilot .parm saved from your vehicle) or the defaults of --autopilot (default the
config's [link] autopilot, PX4 for "auto"). The harness then flies that autopilot's rate
controller (PX4 RateControl, or ArduCopter's input_rate_bf + angle P + ATC_RAT PIDs) at its rate.

--peer px4 tunes PX4's attitude P and rate PID (MC_ROLL_P, MC_ROLLRATE_P/I/D, ...; x1/4..x4 of
PX4's defaults) for the same airframe, by the same objective, plants, saturation check and noise
budget, on the harness alone (Nelder-Mead from PX4's defaults), and writes a QGroundControl
.params file: the fair peer `ni-mav bench control --controllers px4-tuned` flies.

Writes a copy of CONFIG with the [controller] kp, gamma, phi (and ki) replaced (--out; in rates
mode also [output] mode = "rates"), checks that it loads and is certified through the same loop
(the check of `ni-mav check`), and prints the before/after metrics. Every candidate flies the law
as the service does, its reference through the config's prefilter.
--pareto instead prints the front of nominal settling against the worst edge of that box (roll;
weighted searches on the linear loop, each result flown on the harness at every edge), with
--plot a PNG: when no gains meet a speed target and every edge at once, what each costs.
--tradeoff instead prints, per disturbance stiffness, the best step the law can reach and its
phase margin: why stiffness and speed cannot both be had with the configured delays.

examples:
  ni-mav tune configs/ni-f450.toml --out tuned.toml
  ni-mav tune configs/ni-f450.toml --objective robust --budget 160 --out robust.toml
  ni-mav tune configs/ni-f450.toml --tradeoff
  ni-mav tune configs/ni-f450.toml --pareto --plot pareto.png
  ni-mav tune configs/ni-f450.toml --integral --budget 280 --out integral.toml
  ni-mav tune configs/ni-f450-rates.toml --output-mode rates --autopilot-params vehicle.params
  ni-mav tune configs/ni-f450-ardupilot.toml --output-mode rates --autopilot ardupilot
  ni-mav tune configs/ni-f450.toml --peer px4 --out px4-tuned.params

exit status: 0 tuned and certified, 1 no certified result, 2 usage or config error.
"""

DEG = math.degrees(1.0)


def add_parser(subparsers) -> None:
    from ni_mav.commands.check import add_rate_loop_arguments

    parser = subparsers.add_parser("tune", help="optimise the NI gains offline; writes a certified config",
                                   description=HELP,
                                   formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("config", help="service config TOML, e.g. configs/ni-f450.toml")
    parser.add_argument("--objective", choices=("settling", "balanced", "robust"),
                        default="settling", help="what to minimise (default settling)")
    parser.add_argument("--out", metavar="FILE",
                        help="tuned config to write (default ./<config name>-tuned.toml)")
    parser.add_argument("--budget", type=int, default=80,
                        help="harness runs in all (default 80: about two minutes on 2 cores)")
    parser.add_argument("--min-stiffness", default="1.0", metavar="NM_PER_RAD[,PITCH,YAW]",
                        help="floor of kp - 1/phi [N m/rad], one value or three (default 1.0)")
    parser.add_argument("--noise-budget", type=float, default=0.10, metavar="FRACTION",
                        help="allowed RMS torque noise as a fraction of the torque limit (0.10)")
    parser.add_argument("--min-phase-margin", type=float, default=15.0, metavar="DEG",
                        help="floor of the linear loop's phase margin [deg] (default 15)")
    parser.add_argument("--sitl-config", metavar="FILE",
                        help="SITL config: sensor model and plant (default: the installed one)")
    parser.add_argument("--plant", choices=("builtin", "jsbsim", "paper"), default="builtin",
                        help="plant the harness flies (default builtin)")
    parser.add_argument("--workers", type=int, default=2, help="processes (default 2)")
    parser.add_argument("--scheduler", metavar="URL",
                        help="run the axis groups as tasks of a running Dask cluster, e.g. "
                             "tcp://10.0.0.2:8786 (the executor of `ni-mav campaign`; needs the "
                             "[cluster] extra; the gain tuning only, not --pareto, --peer or "
                             "--tradeoff); default: local processes (--workers)")
    parser.add_argument("--seed", type=int, default=0, help="noise and optimiser seed (default 0)")
    parser.add_argument("--output-mode", choices=("actuator", "rates"), default="actuator",
                        help="the loop to tune: the torque loop (default) or the NI law through "
                             "the autopilot's rate loop")
    add_rate_loop_arguments(parser)
    parser.add_argument("--integral", action="store_true",
                        help="also search ki (beyond the paper) and price the error left 2 s "
                             "after a 0.2 N m torque step beyond 0.3 deg")
    parser.add_argument("--peer", choices=("px4",),
                        help="tune PX4's cascade instead of the NI law; writes a .params file")
    parser.add_argument("--json", metavar="PATH", help="also write the results as JSON")
    parser.add_argument("--tradeoff", action="store_true",
                        help="print the stiffness / phase-margin / settling trade-off and exit")
    parser.add_argument("--pareto", action="store_true",
                        help="print the front of nominal settling against the worst edge of "
                             "the certificate's box (roll), flown on the harness, and exit")
    parser.add_argument("--plot", metavar="PNG", help="--pareto: also plot the front")
    parser.set_defaults(handler=run)


def _stiffness(text: str) -> tuple[float, float, float]:
    values = [float(v) for v in text.split(",") if v.strip()]
    if len(values) == 1:
        values *= 3
    if len(values) != 3 or not all(v > 0 and math.isfinite(v) for v in values):
        raise ValueError(f"--min-stiffness needs one or three positive numbers, got {text!r}")
    return tuple(values)


def run(args) -> int:
    from ni_mav.bench.tuner import TuneProblem
    from sitl.config import default_sitl_config_path

    try:
        stiffness = _stiffness(args.min_stiffness)
        problem = TuneProblem(str(args.config), str(args.sitl_config or default_sitl_config_path()),
                              objective=args.objective, budget=args.budget,
                              min_stiffness=stiffness, noise_budget=args.noise_budget,
                              min_phase_margin_deg=args.min_phase_margin,
                              plant=args.plant, seed=args.seed,
                              linear_iterations=max(4, min(20, args.budget // 4)),
                              output_mode=args.output_mode, autopilot=args.autopilot or "",
                              autopilot_params=str(args.autopilot_params or ""),
                              integral=args.integral)
    except ValueError as exc:
        print(f"ni-mav tune: {exc}", file=sys.stderr)
        return 2
    if args.workers < 1:
        print("ni-mav tune: --workers must be >= 1", file=sys.stderr)
        return 2
    if args.scheduler and (args.pareto or args.peer or args.tradeoff):
        print("ni-mav tune: --scheduler runs the gain tuning only (not --pareto, --peer or "
              "--tradeoff)", file=sys.stderr)
        return 2
    if args.scheduler:
        from ni_mav.campaign.executor import cluster_extra_missing

        if cluster_extra_missing("ni-mav tune: --scheduler"):
            return 3
    from ni_mav.bench.tuner import load

    load(problem)                      # config errors surface here (exit 2 via the CLI)
    if args.tradeoff and problem.output_mode != "actuator":
        print("ni-mav tune: --tradeoff studies the torque loop only", file=sys.stderr)
        return 2
    if args.tradeoff:
        return _run_tradeoff(problem, args)
    if args.peer:
        return _run_peer(problem, args)
    if args.pareto:
        return _run_pareto(problem, args)
    return _run_tune(problem, args)


# ----------------------------------------------------------------------------------- tuning
def _run_tune(problem, args) -> int:
    from ni_mav.bench import tuner
    from ni_mav.bench.table import ProgressBar, write_json

    try:
        config, _, plant = tuner.problem_plant(problem)
    except ValueError as exc:          # a parameter file of the other autopilot
        print(f"ni-mav tune: {exc}", file=sys.stderr)
        return 2
    _print_problem(problem, plant)
    groups = tuner.axis_groups(plant.inertia)
    runs = (tuner.group_budget(problem, len(groups)) + 1) * len(groups)
    bar = ProgressBar(runs, "tune (harness runs)")
    try:
        result = tuner.tune(problem, workers=args.workers, progress=lambda n: bar.advance(n),
                            scheduler=args.scheduler)
    except ValueError as exc:          # infeasible constraints
        bar.close()
        print(f"ni-mav tune: {exc}", file=sys.stderr)
        return 1
    bar.close()
    out = Path(args.out or f"{Path(problem.config_path).stem}-tuned.toml")
    write_tuned_config(Path(problem.config_path), out, result.tuned, _header(problem, result),
                       output_mode="rates" if plant.rate_loop is not None else None)
    report = _verify(out, plant.rate_loop)
    before_noise = tuner.evaluate_hold_noise(result.start, problem)
    after_noise = tuner.evaluate_hold_noise(result.tuned, problem)
    rows = _comparison_rows(result, before_noise, after_noise)
    print(_comparison_table(rows))
    print(f"\nwrote {out}: {'CERTIFIED' if report.certified else 'NOT CERTIFIED'}, "
          f"gamma = {report.gamma:.4f} (design limit {report.gamma_design_limit}); "
          f"{sum(g.harness_runs for g in result.groups)} harness runs and "
          f"{sum(g.check_runs for g in result.groups)} saturation checks in "
          f"{result.wall_time_s:.0f} s")
    for group in result.groups:
        for refused in group.refused:
            print(f"  LIMIT CYCLE, turned down: {group.group.name} {refused}")
    for failure in report.failures:
        print(f"  FAIL {failure}")
    violations = [v for row in rows if row["when"] == "after" for v in row["violations"]]
    for violation in violations:
        print(f"  CONSTRAINT {violation}")
    if args.json:
        write_json(args.json, {"problem": problem, "plant": plant, "rows": rows,
                               "certified": report.certified, "gamma": report.gamma,
                               "out": str(out), "wall_time_s": result.wall_time_s,
                               "groups": [{"group": g.group.name, "harness_runs": g.harness_runs,
                                           "check_runs": g.check_runs, "refused": g.refused,
                                           "start_cost": g.start_cost, "best_cost": g.best_cost,
                                           "linear_design": g.linear_design.as_dict(),
                                           "linear_cost": g.linear_cost, "history": g.history}
                                          for g in result.groups]})
    return 0 if report.certified and not violations else 1


def _run_pareto(problem, args) -> int:
    from ni_mav.bench import pareto
    from ni_mav.bench.table import Column, ProgressBar, records_table, write_json

    config, _, plant = tuner_plant(problem)
    _print_problem(problem, plant)
    bar = ProgressBar(pareto.FLOWN + 1, "pareto (front points flown)")
    try:
        result = pareto.pareto(problem, progress=lambda n: bar.advance(n))
    except ValueError as exc:
        bar.close()
        print(f"ni-mav tune: {exc}", file=sys.stderr)
        return 1
    bar.close()
    columns = (Column("kp", "kp", 1.0, "{:.3g}"), Column("gamma", "g", 1.0, "{:.2f}"),
               Column("Gamma phi [1/s]", "a", 1.0, "{:.3g}"), Column("ki", "ki", 1.0, "{:.3g}"),
               Column("linear nominal [s]", "linear_nominal", 1.0, "{:.3f}"),
               Column("linear worst [s]", "linear_worst", 1.0, "{:.3f}"),
               Column("harness settle [s]", "harness_settling", 1.0, "{:.3f}"),
               Column("harness OS [%]", "harness_overshoot", 100.0, "{:.1f}"),
               Column("harness worst [s]", "harness_worst", 1.0, "{:.3f}"),
               Column("worst edge", "harness_worst_edge"))
    flown = [row for row in result["front"] if "harness_worst" in row]
    print(f"Roll axis: {len(result['front'])} front points from {result['searched']} weighted "
          f"searches, {len(flown)} flown, then the config's gains. Costs: 2 % settling [s] + "
          "20 s per unit of overshoot beyond 5 % (unsettled in 2.5 s: 2.75-5, diverged: 100).\n")
    print(records_table(flown + [{**result["start"], "harness_worst_edge":
                                  result["start"]["harness_worst_edge"] + " (config)"}], columns))
    if args.plot:
        pareto.plot_front(result, args.plot, f"{Path(problem.config_path).name}, "
                          f"{problem.output_mode} mode: nominal vs worst box edge (roll)")
        print(f"plot: {args.plot}", file=sys.stderr)
    if args.json:
        write_json(args.json, {"problem": problem, "plant": plant, **result})
    return 0


def tuner_plant(problem):
    """``(config, sitl_config, plant)`` of a problem (:func:`ni_mav.bench.tuner.problem_plant`)."""
    from ni_mav.bench.tuner import problem_plant

    return problem_plant(problem)


def _run_peer(problem, args) -> int:
    from ni_mav.bench import px4_tuner
    from ni_mav.bench.table import write_json

    if problem.output_mode != "actuator":
        print("ni-mav tune: --peer px4 tunes PX4's own cascade; drop --output-mode rates",
              file=sys.stderr)
        return 2
    print(f"ni-mav tune --peer px4: PX4's cascade for {problem.config_path} (objective "
          f"{problem.objective}, budget {problem.budget} harness runs)", file=sys.stderr)
    try:
        result = px4_tuner.tune_px4(problem, progress=lambda name: print(
            f"  {name} tuned", file=sys.stderr))
    except ValueError as exc:
        print(f"ni-mav tune: {exc}", file=sys.stderr)
        return 1
    out = Path(args.out or f"{Path(problem.config_path).stem}-px4-tuned.params")
    header = (f"PX4 cascade gains tuned by `ni-mav tune --peer px4` on "
              f"{time.strftime('%Y-%m-%d %H:%M:%S')}\nfor the airframe of "
              f"{Path(problem.config_path).name}: objective {problem.objective}, "
              f"{problem.budget} harness runs, SITL config {Path(problem.sitl_config_path).name}.")
    px4_tuner.write_params(out, result.tuned, header)
    for record in result.groups:
        metrics = record["best_metrics"] or {}
        print(f"{record['group']}: cost {record['start_cost']:.3f} -> {record['best_cost']:.3f}; "
              f"nominal 20 deg step settles in {_seconds(metrics.get('settling_time'))}, "
              f"overshoot {100 * (metrics.get('overshoot') or 0):.1f} %")
    for name, value in result.tuned.params().items():
        print(f"  {name:16s} {value:.4g}")
    print(f"\nwrote {out} ({result.wall_time_s:.0f} s)")
    if args.json:
        write_json(args.json, {"problem": problem, "start": result.start.params(),
                               "tuned": result.tuned.params(), "groups": result.groups,
                               "out": str(out), "wall_time_s": result.wall_time_s})
    return 0


def _seconds(value) -> str:
    return "-" if value is None else f"{value:.3f} s"


def _print_problem(problem, plant) -> None:
    noise = ", ".join(f"{math.degrees(n):g}" for n in plant.noise)
    loop = ("the torque loop (actuator mode)" if plant.rate_loop is None else
            f"rates mode through the {plant.rate_loop.describe()}")
    print(f"ni-mav tune: {problem.config_path} (objective {problem.objective}, budget "
          f"{problem.budget} harness runs, {problem.plant} plant)\n  loop: {loop}\n"
          f"  loop {plant.rate_hz:g} Hz, inertia {list(plant.inertia)} kg m2, motor lag "
          f"{plant.motor_lag * 1000:g} ms, attitude latency {plant.latency * 1000:g} ms, "
          f"noise {noise} deg\n  constraints: gamma <= 0.95, kp - 1/phi >= "
          f"{list(problem.min_stiffness)} N m/rad, torque noise <= {problem.noise_budget:g} x "
          f"torque limit {[round(t, 4) for t in plant.torque_limit]} N m, phase margin >= "
          f"{problem.min_phase_margin_deg:g} deg", file=sys.stderr)


def _header(problem, result) -> str:
    stamp = time.strftime("%Y-%m-%d %H:%M:%S")
    loop = result.plant.rate_loop
    through = ("" if loop is None else
               f"# Output mode rates, through the {loop.flavour} rate loop of "
               f"{problem.autopilot_params or 'the autopilot defaults'}.\n")
    return (f"# Tuned by `ni-mav tune` on {stamp}: objective {problem.objective}, "
            f"{problem.budget} harness runs, {problem.plant} plant,\n{through}"
            f"# SITL config {problem.sitl_config_path}; min stiffness "
            f"{list(problem.min_stiffness)} N m/rad, noise budget {problem.noise_budget:g} x "
            f"torque limit.\n# Source: {problem.config_path}. Gamma written as its diagonal.\n")


def _verify(out: Path, rate_loop=None):
    """The certificate of the written file, through the rate loop it was tuned for."""
    from ni_mav.analysis.certificate import certify
    from ni_mav.config import load_config

    return certify(load_config(out, certify=False), rate_loop)


def _comparison_rows(result, before_noise, after_noise) -> list[dict]:
    from ni_mav.bench.tuner import axis_summary

    rows = []
    for group in result.groups:
        axis = group.group.axes[0]
        for when, design, metrics, noise in (("before", group.start, group.start_metrics,
                                              before_noise),
                                             ("after", group.best, group.best_metrics, after_noise)):
            summary = axis_summary(design, axis, result.plant, result.problem)
            if noise[axis] > summary["torque_noise_budget"]:
                summary["violations"].append(
                    f"{summary['axis']}: measured torque noise {noise[axis]:.4f} N m RMS > budget "
                    f"{summary['torque_noise_budget']:.4f} N m")
            rows.append({**summary, "group": group.group.name, "when": when,
                         "settling_time": metrics and metrics["settling_time"],
                         "overshoot": metrics and metrics["overshoot"],
                         "diverged": bool(metrics and metrics["diverged"]),
                         "measured_noise_rms": noise[axis]})
    return rows


def _comparison_table(rows) -> str:
    from ni_mav.bench.table import Column, records_table

    columns = (Column("axes", "group"), Column("", "when"),
               Column("kp [N m/rad]", "kp", 1.0, "{:.2f}"), Column("Gamma", "gamma", 1.0, "{:.1f}"),
               Column("phi [rad/N m]", "phi", 1.0, "{:.5f}"),
               Column("ki [N m/(rad s)]", "ki", 1.0, "{:.3g}"),
               Column("gamma=1/(phi kp)", "g", 1.0, "{:.4f}"),
               Column("kp-1/phi [N m/rad]", "stiffness", 1.0, "{:.3f}"),
               Column("noise RMS pred/meas [N m]",
                      lambda r: f"{r['torque_noise_rms']:.4f}/{r['measured_noise_rms']:.4f}"),
               Column("noise budget [N m]", "torque_noise_budget", 1.0, "{:.4f}"),
               Column("PM [deg]", "phase_margin_deg", 1.0, "{:.1f}"),
               Column("crossover [rad/s]", "crossover", 1.0, "{:.1f}"),
               Column("settle 2% [s]", "settling_time", 1.0, "{:.3f}"),
               Column("overshoot [%]", "overshoot", 100.0, "{:.1f}"),
               Column("err 2 s after torque step [deg]", "disturbance_error", DEG, "{:.2f}"))
    return records_table(rows, columns)


# -------------------------------------------------------------------------------- trade-off
def _run_tradeoff(problem, args) -> int:
    from ni_mav.bench import tradeoff, tuner
    from ni_mav.bench.table import Column, ProgressBar, records_table, write_json

    config, sitl_config = tuner.load(problem)
    plant = tuner.Plant.of(config, sitl_config)
    _print_problem(problem, plant)
    bar = ProgressBar(len(tradeoff.TRADEOFF_STIFFNESS), "tradeoff")
    rows = tradeoff.tradeoff(problem, progress=lambda n: bar.advance(n))
    bar.close()
    columns = (Column("kp-1/phi [N m/rad]", "stiffness", 1.0, "{:.2f}"),
               Column("ss err @0.2 N m [deg]", "disturbance_error", DEG, "{:.2f}"),
               Column("kp", "kp", 1.0, "{:.1f}"), Column("gamma", "g", 1.0, "{:.2f}"),
               Column("Gamma phi [1/s]", "a", 1.0, "{:.0f}"),
               Column("crossover [rad/s]", "crossover", 1.0, "{:.1f}"),
               Column("PM [deg]", "phase_margin_deg", 1.0, "{:.1f}"),
               Column("noise RMS [N m]", "torque_noise_rms", 1.0, "{:.3f}"),
               Column("linear settle [s]", "linear_settling", 1.0, "{:.3f}"),
               Column("linear OS [%]", "linear_overshoot", 100.0, "{:.1f}"),
               Column("harness settle [s]", "harness_settling", 1.0, "{:.3f}"),
               Column("harness OS [%]", "harness_overshoot", 100.0, "{:.1f}"),
               Column("diverged", "harness_diverged"))
    print(f"Roll axis, {STEP_NOTE}; motor lag {plant.motor_lag * 1000:g} ms, latency "
          f"{plant.latency * 1000:g} ms + 1 sample, {plant.rate_hz:g} Hz.\n")
    print(records_table(rows, columns))
    if args.json:
        write_json(args.json, {"problem": problem, "plant": plant, "rows": rows})
    return 0


STEP_NOTE = "best 20 deg step per stiffness (linear search over gamma and Gamma phi)"


# ------------------------------------------------------------------------------- the file
_SECTION = re.compile(r"^\s*\[([^\[\]]+)\]\s*(#.*)?$")
_GAIN_KEY = re.compile(r"^(\s*)(kp|gamma|phi|ki)(\s*=\s*)")
_MODE_KEY = re.compile(r"^(\s*mode\s*=\s*)")
_PATH_KEYS = {"airframe": "file", "link": "signing_key_file", "log": "dir"}


def write_tuned_config(source: Path, out: Path, designs, header: str,
                       output_mode: str | None = None) -> Path:
    """Copy ``source`` to ``out`` with the ``[controller]`` kp, gamma (diagonal), phi replaced,
    and ``[output] mode`` set to ``output_mode`` when given (the mode the gains were tuned for).

    Comments and every other key are kept. When ``out`` is in another directory, relative paths
    (``[airframe] file``, ``[link] signing_key_file``, ``[log] dir``) that exist beside the source
    are made absolute so the copy still finds them.
    """
    values = {"kp": [d.kp for d in designs], "gamma": [d.gamma for d in designs],
              "phi": [d.phi for d in designs], "ki": [d.ki for d in designs]}
    wrote_ki = not any(d.ki > 0 for d in designs)        # a ki line is needed only if ki > 0
    lines = source.read_text().splitlines()
    result, section, skipping, wrote_mode, seen = [], "", 0, False, set()
    for line in lines:
        if skipping:                          # continuation lines of a multi-line gain value
            skipping += line.count("[") - line.count("]")
            continue
        match = _SECTION.match(line)
        if match:
            seen.add(section)
            section = match.group(1).strip()
        gain = _GAIN_KEY.match(line) if section == "controller" else None
        if gain:
            value = line[gain.end():].split("#", 1)[0]
            skipping = value.count("[") - value.count("]")
            result.append(f"{gain.group(1)}{gain.group(2)}{gain.group(3)}"
                          f"{_toml_list(values[gain.group(2)])}"
                          f"   # tuned ({_unit(gain.group(2))})")
            wrote_ki = wrote_ki or gain.group(2) == "ki"
            continue
        if match and section != "controller" and not wrote_ki and "controller" in seen:
            result.append(f"ki = {_toml_list(values['ki'])}   # tuned ({_unit('ki')})")
            wrote_ki = True
        if output_mode and section == "output" and _MODE_KEY.match(line):
            continue                          # replaced under the section header
        result.append(_absolutise(line, section, source.parent, out.parent))
        if output_mode and match and section == "output":
            result.append(f'mode = "{output_mode}"   # the output mode these gains were tuned for')
            wrote_mode = True
    if not wrote_ki and section == "controller":          # [controller] was the last table
        result.append(f"ki = {_toml_list(values['ki'])}   # tuned ({_unit('ki')})")
    if output_mode and not wrote_mode:
        result += ["", "[output]", f'mode = "{output_mode}"   # the output mode these gains were tuned for']
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(header + "\n".join(result) + "\n")
    return out


def _toml_list(values) -> str:
    return "[" + ", ".join(f"{v:.10g}" for v in values) + "]"


def _unit(key: str) -> str:
    return {"kp": "N m/rad", "gamma": "diagonal", "phi": "rad/(N m)", "ki": "N m/(rad s)"}[key]


def _absolutise(line: str, section: str, source_dir: Path, out_dir: Path) -> str:
    key = _PATH_KEYS.get(section)
    if key is None or source_dir.resolve() == out_dir.resolve():
        return line
    match = re.match(rf'^(\s*{key}\s*=\s*)"([^"]+)"(.*)$', line)
    if not match or Path(match.group(2)).is_absolute():
        return line
    candidate = (source_dir / match.group(2)).resolve()
    return f'{match.group(1)}"{candidate}"{match.group(3)}' if candidate.exists() else line

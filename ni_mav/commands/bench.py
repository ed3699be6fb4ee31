"""``ni-mav bench control|timing|sim|fuzz|soak|link``: control quality, real-time behaviour,
simulator speed, hostile traffic, endurance, link faults."""

from __future__ import annotations

import argparse
import contextlib
import math
import platform
import signal
import sys

HELP = """\
Benchmarks of ni-mav. Each prints a Markdown table on stdout, progress on stderr, and with --json
writes every number as JSON.

  control  the NI law against PX4's cascade, a lead-PD and Lizarralde-Wen (and the NI law through
           PX4's rate loop) on identical plants and sensors, in simulated time: steps, wrap, sine,
           disturbances, noise/latency/rate/model sweeps, gyro faults.
  timing   the SITL and the service as separate processes over loopback UDP: loop period error,
           overruns, ATTITUDE-to-command latency, the service's CPU share, ATTITUDE rate.
  sim      steps per second and real-time factor of the plants at a 1 kHz physics step, and of
           the closed loop.
  fuzz     hostile datagrams injected between the SITL and the service over real UDP: what the
           service counted, crashes, bad commands on the wire, tracking during the attack.
  soak     the service flying a repeating script for minutes: memory, descriptors, tasks, period
           and latency per window, records rotation; fails on a leak or a drift.
  link     link faults in flight (loss, 200 ms bursts, latency, jitter, duplication, reordering,
           on each direction and both): kept flying or failed safe, re-engaged, tracking, records.
"""

CONTROL_HELP = """\
Fly every controller through every case on identical plants and sensor models (offline harness,
simulated time, one sample of compute delay, the airframe's mixer) and tabulate rise time, 2%
settling, overshoot, steady-state and RMS error, peak torque, time in saturation, control effort,
divergence, and settling time over the torque-limited time-optimal bound.

ni-rates and ni-rates-ardupilot fly the NI law in rates mode (body-rate set-points) through PX4's
and ArduCopter's default rate loops as the SITL runs them, with the gains of the rates configs
made for each (--rates-config, --ardupilot-config; default the installed ni-f450-rates.toml and
ni-f450-ardupilot.toml), since the torque-loop gains of --config are not made for that loop.

examples:
  ni-mav bench control --quick
  ni-mav bench control --json bench.json --plots bench-plots/
  ni-mav bench control --controllers ni,px4 --scenarios roll-step,gyro-dead --plant jsbsim
  ni-mav bench control --controllers ni-rates --rates-config tuned-rates.toml
  ni-mav bench control --list
"""

TIMING_HELP = """\
Start ni-mav-sitl and `ni-mav run` as separate processes on free loopback UDP ports, once per
loop rate, let the service fly for --seconds in OFFBOARD, and read its per-loop CSV: period error
(p50/p99/max), overruns, latency from the ATTITUDE datagram's arrival to the command's send
(p50/p99), the service's CPU time as a share of one core (/proc/<pid>/stat while ACTIVE) and the
ATTITUDE rate it received.

The SITL stands in for the flight controller: by default it steps on time to a few microseconds
(--sitl-pacing precise), so the period measured is the service's own; "batched" is the SITL's
default pacing, whose streams are up to 1 ms late (asyncio's millisecond timers).

--load N runs N busy processes during the measured window (e.g. --load 0,2: without, then
with two hogs on a 2-core machine); the SITL then gets SCHED_FIFO when permitted, since a real
flight controller's CPU is not the companion's. --realtime overrides the config's [loop]
realtime for the service (auto / on / off); the table shows the policy it ran with.

--profile first times each stage of one sample in this process, with the service's own objects
on a real ATTITUDE datagram (decode, vehicle, safety, reference, law, thrust, encode, send,
record; median and p99 in microseconds), back to back and paced at the loop rate (the cost of
the same code with cold caches, as in the service), so the path can be read stage by stage.

examples:
  ni-mav bench timing --rates 250,500,1000 --seconds 10 --json timing.json
  ni-mav bench timing --rates 250,1000 --load 0,2 --realtime on
  ni-mav bench timing --rates 250,1000 --load 2 --realtime off
  ni-mav bench timing --profile --rates 250 --seconds 5
  ni-mav bench timing --profile --rates 0        # the profile alone
"""

FUZZ_HELP = """\
Put a UDP man-in-the-middle between ni-mav-sitl and `ni-mav run` (separate processes, free
loopback ports). It relays both directions and injects hostile datagrams built from the real
traffic: bit flips, truncation, duplicates, reordered ATTITUDE, MAVLink 1 re-framing, valid-CRC
ATTITUDE with NaN/inf/huge angles or absurd time_boot_ms from the autopilot's ids, commands for
other systems, a bogus "signed" flag, random bytes, another system's ATTITUDE from a third
port, and real ATTITUDE replayed 0.1-0.25 s late (with --signed: still correctly signed). The
service flies the config's step script meanwhile. It checks every command the service sends
(finite, in range), and reports the service's own counters, whether it survived, and the
tracking error. Exit 1 on a crash or a bad command.

examples:
  ni-mav bench fuzz --datagrams 100000 --rate 2000 --json fuzz.json
  ni-mav bench fuzz --datagrams 10000
  ni-mav bench fuzz --datagrams 100000 --signed     the same on a signed link
"""

SOAK_HELP = """\
Start ni-mav-sitl and `ni-mav run` (separate processes, loopback UDP) and fly a repeating step
script (roll and pitch +-10 deg every 2 s) for --minutes, with the records capped at
--max-file-mb per file so that rotation is exercised. Every --window seconds: the service's
resident memory, open descriptors and threads (/proc), its asyncio task count (its sd_notify
STATUS, on a socket the bench listens on), and the size of its log directory; per window from
its CSV: period error and latency p50/p99.

exit status:
  0  every check passed
  1  a leak or a death: memory grew faster than 200 kB a minute, descriptors or tasks grew, or
     the service stopped before the end
  3  only the timing drifted: the median period error rose by more than 0.2 ms. That is wall-clock
     timing, so on a shared machine it also measures the neighbours' load.
Failsafes are listed with their reasons; they do not fail the soak (the safety net working).

examples:
  ni-mav bench soak --minutes 60 --json soak.json
  ni-mav bench soak --minutes 2 --window 15
"""

SENSORS_HELP = """\
Gyro and IMU faults under both attitude sources, every controller on the same sensors, in
simulated time (the offline harness, built-in plant). The attitude comes either from the
autopilot's estimator (PX4's attitude_estimator_q on the simulated gyro, accelerometer and
magnetometer: what ATTITUDE carries on a real flight controller, and the SITL's default) or from
motion capture (0.05 deg, 15 ms, 120 Hz, independent of the gyro). The NI law reads no gyro, so
a gyro fault reaches it only through the estimator; PX4's cascade reads it in its rate loop.

Cases: clean (PX4 SIH noise), gyro noise x10, a 5 deg/s gyro bias, accelerometer vibration,
a dead gyro from the start, a gyro that dies at 4 s, a gyro stuck at 4 s. Each run: 10 deg roll
step at 0.5 s, then a hold, 10 s. A cell is the error RMS / peak [deg] of the true roll from
the fault on, or "lost +T s": diverged T s after the fault.

examples:
  ni-mav bench sensors --json sensors.json
  ni-mav bench sensors --controllers ni,px4 --sources estimator
"""

LINK_HELP = """\
Start ni-mav-sitl and `ni-mav run` (separate processes, loopback UDP), hold a 10 deg roll
reference, and impair the companion link in the SITL, one fault at a
time: 4 s of the fault, then 6 s clean; the first window is a clean baseline. Faults:

  loss-20%       20 % of the messages lost at random
  burst-200ms    everything lost for 200 ms, once a second
  latency-40ms   40 ms added to every message
  jitter-10ms    0..10 ms added at random, order kept
  duplicate-20%  20 % of the messages delivered twice
  reorder-20%    20 % held back 10 ms, overtaken by the next

each on the "down" direction (the autopilot's telemetry, ATTITUDE included), "up" (the service's
set-points and commands) and both. Per window: kept flying, or failed safe (after how long, why),
re-engaged (how soon after the fault ended), the roll/pitch error while ACTIVE, and the loop's
ticks against the attitude samples they carried. Then whether the
records hold everything the service received and sent (.tlog packets against its link counters,
CSV rows against its loop ticks).

exit status: 0 when the service flew to the end, came back after every fault and its records are
complete; 1 otherwise.

examples:
  ni-mav bench link --json link.json
  ni-mav bench link --faults loss-20%,burst-200ms --directions both
"""

SIM_HELP = """\
Steps per second and real-time factor of each plant at the same 1 kHz physics step (hover
command held), and of the closed loop (the NI law + the built-in plant through the harness).
RotorPy is included as an outside reference when it is importable. --profile prints the
built-in plant's cProfile top functions.

example:
  ni-mav bench sim --seconds 5 --json sim.json
"""


def add_parser(subparsers) -> None:
    parser = subparsers.add_parser("bench", help="benchmarks: control quality, timing, sim speed",
                                   description=HELP,
                                   formatter_class=argparse.RawDescriptionHelpFormatter)
    kinds = parser.add_subparsers(dest="bench",
                                  metavar="{control,sensors,timing,sim,fuzz,soak,link}")
    _add_control(kinds)
    _add_sensors(kinds)
    _add_timing(kinds)
    _add_sim(kinds)
    _add_fuzz(kinds)
    _add_soak(kinds)
    _add_link(kinds)
    parser.set_defaults(handler=run, parser=parser)


def _csv(text: str) -> list[str]:
    return [item.strip() for item in text.split(",") if item.strip()]


def _add_control(kinds) -> None:
    p = kinds.add_parser("control", help="controller comparison in simulated time",
                         description=CONTROL_HELP,
                         formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--quick", action="store_true",
                   help="a small subset (roll step and torque step; ni and px4): well under a minute")
    p.add_argument("--plant", choices=("builtin", "jsbsim", "paper"), default="builtin",
                   help="plant model (default builtin)")
    p.add_argument("--config", metavar="FILE", help="service config (default: the installed "
                   "ni-f450.toml)")
    p.add_argument("--sitl-config", metavar="FILE", help="SITL config for the sensor model and "
                   "plant settings (default: the installed sitl-f450.toml)")
    p.add_argument("--controllers", type=_csv, metavar="A,B,...",
                   help="controllers (default ni,ni-raw,px4,px4-tuned,lead-pd,lizarralde-wen,"
                        "ni-rates,ni-rates-ardupilot; also ardupilot)")
    p.add_argument("--rates-config", metavar="FILE", help="the config ni-rates flies (default: "
                   "the installed ni-f450-rates.toml)")
    p.add_argument("--ardupilot-config", metavar="FILE", help="the config ni-rates-ardupilot "
                   "flies (default: the installed ni-f450-ardupilot.toml)")
    p.add_argument("--px4-params", metavar="FILE", help="the PX4 gains px4-tuned flies, a .params "
                   "file from `ni-mav tune --peer px4` (default: the installed px4-f450-tuned.params)")
    p.add_argument("--scenarios", type=_csv, metavar="A,B,...",
                   help="cases to run (default all; --list shows them)")
    p.add_argument("--list", action="store_true", help="list the cases and controllers and exit")
    p.add_argument("--json", metavar="PATH", help="write all results as JSON")
    p.add_argument("--plots", metavar="DIR", help="write one PNG per case, controllers overlaid")
    p.add_argument("--workers", type=int, default=2, help="worker processes (default 2)")
    p.add_argument("--seed", type=int, help="sensor-noise seed (default: the SITL config's)")
    p.add_argument("--attitude-source", choices=("external", "estimator"), default="external",
                   help="every controller's attitude: external (default: the truth late, with "
                   "the SITL config's attitude noise and latency; one measurement for all laws) "
                   "or estimator (PX4's attitude_estimator_q on the same gyro; see bench sensors)")
    p.set_defaults(bench_handler=_run_control)


def _add_sensors(kinds) -> None:
    from ni_mav.bench.sensors import CONTROLLERS, SOURCES

    p = kinds.add_parser("sensors", help="gyro / IMU faults under both attitude sources",
                         description=SENSORS_HELP,
                         formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--controllers", type=_csv, default=list(CONTROLLERS), metavar="A,B,...",
                   help="controllers (default " + ",".join(CONTROLLERS) + ")")
    p.add_argument("--sources", type=_csv, default=list(SOURCES), metavar="A,B",
                   help="attitude sources (default " + ",".join(SOURCES) + ")")
    p.add_argument("--config", metavar="FILE", help="service config (default: installed)")
    p.add_argument("--sitl-config", metavar="FILE", help="SITL config for the sensor levels and "
                   "the estimator's gains (default: the installed sitl-f450.toml)")
    p.add_argument("--workers", type=int, default=2, help="worker processes (default 2)")
    p.add_argument("--json", metavar="PATH", help="write all results as JSON")
    p.set_defaults(bench_handler=_run_sensors)


def _run_sensors(args) -> int:
    from ni_mav.bench import sensors

    known = set(sensors.CONTROLLERS) | {"ni-raw", "lead-pd", "lizarralde-wen"}
    unknown = [c for c in args.controllers if c not in known]
    unknown += [s for s in args.sources if s not in sensors.SOURCES]
    if unknown or not args.controllers or not args.sources or args.workers < 1:
        print(f"ni-mav bench sensors: unknown {', '.join(unknown) or 'empty list or --workers'}; "
              f"controllers are {', '.join(sorted(known))}, sources "
              f"{', '.join(sensors.SOURCES)}", file=sys.stderr)
        return 2
    config_path, sitl_path = _default_paths(args.config, args.sitl_config)
    return sensors.main(config_path, sitl_path, args.controllers, args.sources, args.workers,
                        args.json, machine_info())


def _add_timing(kinds) -> None:
    p = kinds.add_parser("timing", help="real processes over loopback UDP: period, latency, CPU",
                         description=TIMING_HELP,
                         formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--rates", type=_csv, default=["250", "500", "1000"], metavar="HZ,HZ,...",
                   help="loop rates to measure (default 250,500,1000)")
    p.add_argument("--seconds", type=float, default=10.0,
                   help="measured seconds in OFFBOARD per rate (default 10)")
    p.add_argument("--config", metavar="FILE", help="service config to copy (default: installed)")
    p.add_argument("--json", metavar="PATH", help="write the results as JSON")
    p.add_argument("--keep-logs", metavar="DIR", help="keep the service logs (CSV, tlog) here")
    p.add_argument("--profile", action="store_true",
                   help="time each stage of one sample's path first (microseconds per stage)")
    p.add_argument("--profile-samples", type=int, default=5000, metavar="N",
                   help="samples the profile times back to back (default 5000; paced: at most "
                   "1000)")
    p.add_argument("--sitl-pacing", choices=("precise", "batched"), default="precise",
                   help="the SITL's pacing (ni-mav-sitl --pacing; default precise)")
    p.add_argument("--load", type=_csv, default=["0"], metavar="N,N,...",
                   help="busy processes during the measured window, one run per value "
                   "(default 0)")
    p.add_argument("--realtime", choices=("auto", "on", "off"),
                   help="the service's [loop] realtime (default: the config's)")
    p.set_defaults(bench_handler=_run_timing)


def _add_sim(kinds) -> None:
    p = kinds.add_parser("sim", help="simulator speed: steps/s and real-time factor",
                         description=SIM_HELP,
                         formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--seconds", type=float, default=5.0,
                   help="simulated seconds per plant (default 5)")
    p.add_argument("--json", metavar="PATH", help="write the results as JSON")
    p.add_argument("--profile", action="store_true", help="print the built-in plant's profile")
    p.add_argument("--no-rotorpy", action="store_true", help="skip RotorPy even if importable")
    p.set_defaults(bench_handler=_run_sim)


def run(args) -> int:
    handler = getattr(args, "bench_handler", None)
    if handler is None:
        args.parser.print_help()
        return 2
    with _sigterm_as_exit():
        return handler(args)


@contextlib.contextmanager
def _sigterm_as_exit():
    """SIGTERM (``kill``, ``systemctl stop``, a CI timeout) unwinds like Ctrl-C: the benches'
    ``finally`` blocks stop the SITL and service processes they started, instead of the default
    action leaving them running."""
    def terminate(signum, frame):
        raise SystemExit(128 + signum)

    previous = signal.signal(signal.SIGTERM, terminate)
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, previous)


def machine_info() -> dict:
    """The machine a benchmark ran on (for reports)."""
    import os

    cpu = "unknown"
    try:
        with open("/proc/cpuinfo") as handle:
            for line in handle:
                if line.startswith("model name"):
                    cpu = line.split(":", 1)[1].strip()
                    break
    except OSError:
        pass
    return {"nproc": os.cpu_count(), "cpu": cpu, "python": platform.python_version(),
            "platform": platform.platform()}


def _default_paths(config, sitl_config) -> tuple[str, str]:
    from ni_mav.config import default_config_path
    from sitl.config import default_sitl_config_path

    return (str(config or default_config_path()), str(sitl_config or default_sitl_config_path()))


# ------------------------------------------------------------------------------------ control
def _run_control(args) -> int:
    from ni_mav.bench import control, control_report
    from ni_mav.bench.table import ProgressBar, write_json

    if args.list:
        _list_control(control)
        return 0
    try:
        cases = control.select_scenarios(args.scenarios, args.quick)
        controllers = control.select_controllers(args.controllers, args.quick)
    except KeyError as exc:
        print(f"ni-mav bench control: {exc.args[0]}", file=sys.stderr)
        return 2
    if args.workers < 1:
        print("ni-mav bench control: --workers must be >= 1", file=sys.stderr)
        return 2
    config_path, sitl_path = _default_paths(args.config, args.sitl_config)
    config, sitl_config = control.load_configs(config_path, sitl_path)
    seed = sitl_config.sensors.seed if args.seed is None else args.seed
    settings = control.BenchSettings(config_path, sitl_path, args.plant, seed,
                                     rates_config_path=str(args.rates_config or ""),
                                     ardupilot_config_path=str(args.ardupilot_config or ""),
                                     px4_params_path=str(args.px4_params or ""),
                                     attitude_source=args.attitude_source)
    bar = ProgressBar(control.job_count(controllers, cases, settings), "bench control")
    result = control.run_control_bench(settings, controllers, cases, workers=args.workers,
                                       keep_curves=bool(args.plots),
                                       progress=lambda note: bar.advance(note=note))
    bar.close()
    meta = _control_meta(config, sitl_config, settings, result)
    checks = control_report.target_checks(result)
    print(control_report.full_report(result, meta, checks))
    if args.plots:
        paths = control_report.plot_cases(result, args.plots)
        print(f"plots: {len(paths)} PNG files in {args.plots}", file=sys.stderr)
    if args.json:
        path = write_json(args.json, control_report.to_json(result, meta, checks))
        print(f"json: {path}", file=sys.stderr)
    return 0


def _control_meta(config, sitl_config, settings, result) -> dict:
    from ni_mav.analysis.certificate import certify
    from ni_mav.bench.control import plan_jobs

    s = settings.sensors(sitl_config.sensors)
    if s.attitude_source == "external":
        sensors = (f"attitude from an external source: noise {math.degrees(s.attitude_noise[0]):g} "
                   f"deg, latency {1000 * s.attitude_latency:g} ms; gyro noise "
                   f"{list(s.gyro_noise)} rad/s")
    else:
        sensors = (f"attitude from PX4's attitude_estimator_q on the IMU: gyro noise "
                   f"{list(s.gyro_noise)} rad/s, accelerometer {list(s.accel_noise)} m/s^2")
    return {"config": settings.config_path, "sitl_config": settings.sitl_config_path,
            "plant": settings.plant, "seed": settings.seed, "sensors": sensors,
            "certified": certify(config).certified, "rate_hz": config.loop.rate_hz,
            "physics_rate_hz": sitl_config.plant.physics_rate_hz,
            "motor_time_constant_s": config.airframe.motor_time_constant,
            "gains": {"kp": config.controller.kp, "gamma": config.controller.gamma,
                      "phi": config.controller.phi,
                      "torque_limit_nm": config.controller.torque_limit},
            "runs": len(plan_jobs(result.controllers, result.cases, settings)),
            "machine": machine_info()}


def _list_control(control) -> None:
    print("controllers:")
    for name, text in control.CONTROLLERS.items():
        default = "" if name in control.DEFAULT_CONTROLLERS else "  (not in the default set)"
        print(f"  {name:<16} {text}{default}")
    print("cases:")
    for case in control.bench_scenarios():
        quick = "  (quick)" if case.name in control.QUICK_SCENARIOS else ""
        print(f"  {case.name:<20} {case.label}{quick}")


# ------------------------------------------------------------------------------------- timing
def _run_timing(args) -> int:
    from ni_mav.bench import timing

    try:
        rates = [float(r) for r in args.rates]
        loads = [int(n) for n in args.load]
    except ValueError:
        print(f"ni-mav bench timing: --rates must be numbers and --load whole numbers, got "
              f"--rates {','.join(args.rates)} --load {','.join(args.load)}", file=sys.stderr)
        return 2
    if not loads or any(n < 0 or n > 64 for n in loads):
        print("ni-mav bench timing: --load takes 0..64 processes", file=sys.stderr)
        return 2
    rates = [r for r in rates if r != 0.0] if args.profile else rates
    if (not rates and not args.profile) or any(not (50.0 <= r <= 1000.0) for r in rates) \
            or args.seconds <= 0 or args.profile_samples < 10:
        print("ni-mav bench timing: rates must be in 50..1000 Hz (0 = none, with --profile), "
              "--seconds positive, --profile-samples at least 10", file=sys.stderr)
        return 2
    config_path, _ = _default_paths(args.config, None)
    profile = None
    if args.profile:
        from ni_mav.bench.path_profile import profile_paths, profile_table
        from ni_mav.config import load_config

        profile = profile_paths(load_config(config_path), args.profile_samples,
                                min(args.profile_samples, 1000))
        hot = profile["back_to_back"]
        print(f"# one sample's path, this process, {hot['repeats']} samples back to back and "
              f"{profile['paced']['repeats']} paced (law float path: {hot['law_scalar_path']})\n")
        print(profile_table(profile) + "\n")
    if not rates:
        if args.json:
            from ni_mav.bench.table import write_json
            print(f"json: {write_json(args.json, {'machine': machine_info(), 'profile': profile})}",
                  file=sys.stderr)
        return 0
    return timing.main(config_path, rates, args.seconds, args.json, args.keep_logs,
                       machine_info(), profile=profile, sitl_pacing=args.sitl_pacing,
                       loads=loads, realtime=args.realtime)


# --------------------------------------------------------------------------------------- fuzz
def _add_fuzz(kinds) -> None:
    p = kinds.add_parser("fuzz", help="hostile traffic on the real link: survival and counters",
                         description=FUZZ_HELP,
                         formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--datagrams", type=int, default=100_000,
                   help="hostile datagrams to send (default 100000)")
    p.add_argument("--rate", type=float, default=2000.0, help="hostile datagrams a second "
                   "(default 2000)")
    p.add_argument("--seed", type=int, default=0, help="random seed (default 0)")
    p.add_argument("--signed", action="store_true", help="sign the link (a key of the seed's) and "
                   "require signed traffic: the attacker has no key, and replays a real signed "
                   "packet")
    p.add_argument("--config", metavar="FILE", help="service config (default: installed)")
    p.add_argument("--json", metavar="PATH", help="write the results as JSON")
    p.set_defaults(bench_handler=_run_fuzz)


def _run_fuzz(args) -> int:
    from ni_mav.bench import fuzz

    if args.datagrams < 1 or not 1.0 <= args.rate <= 20000.0:
        print("ni-mav bench fuzz: --datagrams must be positive and --rate in 1..20000 /s",
              file=sys.stderr)
        return 2
    config_path, _ = _default_paths(args.config, None)
    return fuzz.main(config_path, args.datagrams, args.rate, args.seed, args.json, args.signed)


# --------------------------------------------------------------------------------------- soak
def _add_soak(kinds) -> None:
    p = kinds.add_parser("soak", help="minutes of flight: leaks, drift, records rotation",
                         description=SOAK_HELP,
                         formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--minutes", type=float, default=60.0, help="flight time (default 60)")
    p.add_argument("--window", type=float, default=60.0, metavar="S",
                   help="seconds per sample and statistics window (default 60)")
    p.add_argument("--max-file-mb", type=float, default=5.0, metavar="MB",
                   help="records cap per file (default 5)")
    p.add_argument("--config", metavar="FILE", help="service config (default: installed)")
    p.add_argument("--json", metavar="PATH", help="write the results as JSON")
    p.set_defaults(bench_handler=_run_soak)


def _run_soak(args) -> int:
    from ni_mav.bench import soak

    if not (args.minutes > 0 and 1.0 <= args.window <= args.minutes * 60.0 and args.max_file_mb > 0):
        print("ni-mav bench soak: --minutes positive, --window 1 s .. the whole run, "
              "--max-file-mb positive", file=sys.stderr)
        return 2
    config_path, _ = _default_paths(args.config, None)
    return soak.main(config_path, args.minutes, args.window, args.json, args.max_file_mb)


# --------------------------------------------------------------------------------------- link
def _add_link(kinds) -> None:
    from ni_mav.bench.linkfaults import DIRECTIONS, FAULTS

    p = kinds.add_parser("link", help="link faults in flight: failsafe, re-engagement, records",
                         description=LINK_HELP,
                         formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--faults", type=_csv, default=list(FAULTS), metavar="LIST",
                   help="comma-separated faults (default: all: " + ",".join(FAULTS) + ")")
    p.add_argument("--directions", type=_csv, default=list(DIRECTIONS), metavar="LIST",
                   help="comma-separated directions (default: " + ",".join(DIRECTIONS) + ")")
    p.add_argument("--seed", type=int, default=0, help="seed of the faults' draws (default 0)")
    p.add_argument("--config", metavar="FILE", help="service config (default: installed)")
    p.add_argument("--json", metavar="PATH", help="write the results as JSON")
    p.set_defaults(bench_handler=_run_link)


def _run_link(args) -> int:
    from ni_mav.bench import linkfaults

    unknown = [f for f in args.faults if f not in linkfaults.FAULTS]
    unknown += [d for d in args.directions if d not in linkfaults.DIRECTIONS]
    if unknown or not args.faults or not args.directions:
        print(f"ni-mav bench link: unknown {', '.join(unknown) or 'empty list'}; faults are "
              f"{', '.join(linkfaults.FAULTS)}, directions {', '.join(linkfaults.DIRECTIONS)}",
              file=sys.stderr)
        return 2
    config_path, _ = _default_paths(args.config, None)
    return linkfaults.main(config_path, args.faults, args.directions, args.seed, args.json)


# ---------------------------------------------------------------------------------------- sim
def _run_sim(args) -> int:
    from ni_mav.bench import simspeed

    if not args.seconds > 0:
        print("ni-mav bench sim: --seconds must be positive", file=sys.stderr)
        return 2
    return simspeed.main(args.seconds, args.json, args.profile, not args.no_rotorpy,
                         machine_info())

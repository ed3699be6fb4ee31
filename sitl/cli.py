"""``ni-mav-sitl``: the project's quadrotor SITL, speaking MAVLink like PX4 (or ArduCopter).

Parses the command line, builds the :class:`sitl.simulation.Simulation` from the SITL config and
runs :class:`sitl.server.mavlink_server.MavlinkServer` until Ctrl-C / SIGTERM, then writes the truth log.
Exit codes: 0 clean stop, 2 usage or configuration error.
"""

from __future__ import annotations

import argparse
import asyncio
import dataclasses
import signal
import sys
from pathlib import Path

from ni_mav.errors import ConfigError
from ni_mav.link.signing import load_signing_key
from sitl.server.transport import PTY, parse_link_spec

DESCRIPTION = """\
A software-in-the-loop quadrotor (DJI F450 by default) behind an emulated PX4 autopilot.

It streams telemetry at PX4's onboard-link rates (ATTITUDE 100 Hz, ATTITUDE_QUATERNION 50 Hz,
LOCAL_POSITION_NED 30 Hz, HIGHRES_IMU 50 Hz, HEARTBEAT 1 Hz, ...), answers commands
(arm/disarm, DO_SET_MODE, SET_MESSAGE_INTERVAL, REQUEST_MESSAGE, ...) and flies the companion's
SET_ACTUATOR_CONTROL_TARGET / SET_ATTITUDE_TARGET set-points in OFFBOARD, with PX4 v1.13's rules
and defaults (--px4-version 1.15 for v1.15's): OFFBOARD accepted on the first set-point, but
kept out of by the RC-loss failsafe while no RC is connected unless COM_RCL_EXCEPT = 4; set-points
silent for COM_OF_LOSS_T (1.0 s) -> COM_OBL_ACT (Land). No RC is connected unless
SITL_RC_PRESENT = 1. Set parameters at boot with --param, at run time with PARAM_SET.
Physics runs at 1 kHz in real time; all streams follow the simulated clock.

With --autopilot ardupilot it behaves like ArduCopter instead: MAV_AUTOPILOT_ARDUPILOTMEGA,
ArduCopter mode numbers (LOITER 5, GUIDED 4, GUIDED_NOGPS 20, ...), nothing but HEARTBEAT
until streams are requested, SET_ATTITUDE_TARGET in GUIDED/GUIDED_NOGPS with ArduCopter's rules
(GUID_OPTIONS, GUID_TIMEOUT), SET_ACTUATOR_CONTROL_TARGET ignored.
"""

EPILOG = """\
links (repeat --link; names link0, link1, ... or NAME=URL, used by per-link faults):
  udpout:HOST:PORT   send to HOST:PORT (and answer whoever talks to us)
  udpin:HOST:PORT    listen on HOST:PORT, answer whoever spoke last
  --pty              also open a pseudo-terminal serial link (prints "pty: /dev/pts/N")

examples:
  ni-mav-sitl                                   PX4 SITL ports: sends to 127.0.0.1:14540
                                                (companion) and 127.0.0.1:14550 (ground station)
  ni-mav-sitl --link udpout:127.0.0.1:14540     companion only; then, in another shell:
      ni-mav run configs/ni-f450.toml --connect udpin:0.0.0.0:14540
  ni-mav-sitl --link udpin:0.0.0.0:14550        wait for a ground station to connect
  ni-mav-sitl --pty --start ground              serial link on a pty, vehicle landed, disarmed
  ni-mav-sitl --fault reboot@5 --fault attitude_stall@10+0.5 --truth-log run.npz
  ni-mav-sitl --fault packet_loss@0+60=0.2:link0 --fault latency@0=0.05:link0
  ni-mav-sitl --fault latency@5+10=0.04:*/up --fault jitter@5+10=0.01/down
                                                40 ms on every link's uplink, 10 ms jitter down
  ni-mav-sitl --rig gimbal --plant jsbsim --signing-key key.bin --speed-report
  ni-mav-sitl --autopilot ardupilot             ArduCopter on the wire (docs/sitl.md)
  ni-mav-sitl --param COM_RCL_EXCEPT=4          PX4 without RC, ready for a companion
  ni-mav-sitl --px4-version 1.15 --param SITL_RC_PRESENT=1   PX4 v1.15 with a pilot on the sticks

It prints one line per link, then "ready" once the streams run; Ctrl-C or SIGTERM stops it
(exit 0) and writes the truth log (--truth-log FILE.npz or FILE.csv).
"""

DEFAULT_LINKS = ("udpout:127.0.0.1:14540", "udpout:127.0.0.1:14550")


def build_parser() -> argparse.ArgumentParser:
    """The ``ni-mav-sitl`` argument parser."""
    parser = argparse.ArgumentParser(prog="ni-mav-sitl", description=DESCRIPTION, epilog=EPILOG,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--config", type=Path, help="SITL config TOML (default: the installed "
                        "configs/sitl-f450.toml)")
    parser.add_argument("--plant", choices=("builtin", "jsbsim", "paper"),
                        help="vehicle model (overrides [plant] kind)")
    parser.add_argument("--airframe", metavar="NAME|FILE",
                        help="vehicle airframe (overrides [airframe] file): an installed one "
                        "(f450, iris = PX4 jMAVSim's iris on the quad_w mixer, ardupilot-quad = "
                        "ArduPilot SITL's + quad) or an airframe TOML file; its mixer is the "
                        "frame the emulated autopilot mixes for")
    parser.add_argument("--rig", choices=("free", "gimbal"),
                        help="free flight, or a 3-DOF attitude gimbal (overrides [plant] rig)")
    parser.add_argument("--link", action="append", default=[], metavar="[NAME=]URL",
                        help="udpout:HOST:PORT or udpin:HOST:PORT; repeat for several links "
                        f"(default: {' and '.join(DEFAULT_LINKS)})")
    parser.add_argument("--pty", action="store_true", help="add a pseudo-terminal serial link")
    parser.add_argument("--autopilot", choices=("px4", "ardupilot"),
                        help="autopilot to emulate on the wire (overrides [autopilot] flavour): "
                        "px4 (default) or ardupilot (ArduCopter: GUIDED_NOGPS, "
                        "SET_ATTITUDE_TARGET only, no streams until requested)")
    parser.add_argument("--px4-version", choices=("1.13", "1.15"),
                        help="PX4 version to emulate (overrides [autopilot] px4_version): its "
                        "parameters, failsafes and inputs (1.15: no SET_ACTUATOR_CONTROL_TARGET)")
    parser.add_argument("--ardupilot-version", choices=("4.5", "4.8"),
                        help="ArduCopter version to emulate (overrides [autopilot] "
                        "ardupilot_version): 4.5 (4.5.7, old parameter names) or 4.8 (4.8.0-dev: "
                        "WP_SPD_UP/DN in m/s, MAV_SYSID, LAND_SPD_MS..., PARAM_ERROR for an "
                        "unknown parameter)")
    parser.add_argument("--param", action="append", default=[], metavar="NAME=VALUE",
                        help="set an autopilot parameter at boot (repeat), as PX4's rcS "
                        "'param set' or an ArduPilot defaults file; e.g. COM_RCL_EXCEPT=4")
    parser.add_argument("--attitude-source", choices=("estimator", "external"),
                        help="where ATTITUDE comes from (overrides [sensors] attitude_source): "
                        "estimator (PX4's attitude_estimator_q on the simulated gyro, "
                        "accelerometer and magnetometer: a gyro fault reaches the attitude) or "
                        "external (motion capture / vision, independent of the gyro: the truth "
                        "late, with [sensors] attitude_* noise)")
    parser.add_argument("--start", choices=("hover", "ground"),
                        help="hover: armed in HOLD at the start altitude (default); "
                        "ground: landed and disarmed")
    parser.add_argument("--fault", action="append", default=[], metavar="SPEC",
                        help="add a scheduled fault KIND@AT[+DURATION][=VALUE][:LINK][/DIRECTION], "
                        "e.g. reboot@5, attitude_stall@10+0.5, packet_loss@2+3=0.3:link0, "
                        "packet_loss@4+0.2=1/down (a 200 ms burst), duplicate@0=0.2/up, "
                        "gyro_dead@4, torque_step@2=0,0.2,0 (see docs/sitl.md); repeatable")
    parser.add_argument("--signing-key", type=Path, metavar="FILE",
                        help="32-byte MAVLink 2 signing key (raw or 64 hex digits): sign all "
                        "traffic and accept only signed messages")
    parser.add_argument("--truth-log", type=Path, metavar="FILE",
                        help="write the ground truth on exit (.npz or .csv)")
    parser.add_argument("--truth-rate", type=float, default=250.0, metavar="HZ",
                        help="truth-log sample rate [Hz] (default 250; the physics rate at most)")
    parser.add_argument("--seed", type=int, default=None, help="random seed (sensor noise, loss)")
    parser.add_argument("--speed-report", nargs="?", const=5.0, default=0.0, type=float,
                        metavar="SECONDS", help="print real-time performance every SECONDS "
                        "(default 5 when given)")
    parser.add_argument("--pacing", choices=("batched", "precise"), default="batched",
                        help="batched: wake every 2 ms and run the physics steps due (default; "
                        "asyncio's timers make the streams up to 1 ms late); precise: wake for "
                        "every physics step, on time to a few microseconds, so ATTITUDE leaves "
                        "on a clean grid as from a real autopilot's scheduler (costs up to 10 %% "
                        "of a core more at 1 kHz)")
    parser.add_argument("--realtime", nargs="?", const=60, default=None, type=int,
                        metavar="PRIORITY",
                        help="run under SCHED_FIFO at PRIORITY (default 60 when given; needs root "
                        "or CAP_SYS_NICE, else it says so and runs on). A real autopilot has a "
                        "processor of its own: on a machine shared with a companion under test, "
                        "give the SITL a priority above the companion's (ni-mav run asks for 50) "
                        "so that the companion's load cannot stall the vehicle")
    return parser


def load_config(args):
    """The SITL config with the command-line overrides applied."""
    from sitl.config import default_sitl_config_path, load_sitl_config

    config = load_sitl_config(args.config or default_sitl_config_path())
    plant = config.plant
    if args.plant:
        plant = dataclasses.replace(plant, kind=args.plant)
    if args.rig:
        plant = dataclasses.replace(plant, rig=args.rig)
    autopilot = config.autopilot
    if args.start:
        autopilot = dataclasses.replace(autopilot, start=args.start)
    if args.autopilot:
        autopilot = dataclasses.replace(autopilot, flavour=args.autopilot)
    if args.px4_version:
        autopilot = dataclasses.replace(autopilot, px4_version=args.px4_version)
    if args.ardupilot_version:
        autopilot = dataclasses.replace(autopilot, ardupilot_version=args.ardupilot_version)
    faults = config.faults
    if args.fault:
        faults = _with_faults(faults, args.fault)
    sensors = config.sensors
    if getattr(args, "attitude_source", None):
        sensors = dataclasses.replace(sensors, attitude_source=args.attitude_source)
    airframe = config.airframe if not args.airframe else installed_or_file_airframe(args.airframe)
    return dataclasses.replace(config, plant=plant, autopilot=autopilot, faults=faults,
                               airframe=airframe, sensors=sensors)


def installed_or_file_airframe(value: str):
    """``--airframe``: an installed airframe's name (``iris``) or a path to an airframe file."""
    from ni_mav.airframe import Airframe
    from ni_mav.config import default_airframe_path

    installed = default_airframe_path().parent / f"{value}.toml"
    return Airframe.from_toml(installed if installed.is_file() else Path(value))


def _with_faults(schedule, specs: list[str]):
    from sitl.vehicle.faults import FaultSchedule

    return schedule.merged(FaultSchedule.from_strings(specs))


def boot_parameters(texts: list[str]) -> dict[str, float]:
    """``--param NAME=VALUE`` arguments as a dict (ValueError on a malformed one)."""
    values = {}
    for text in texts:
        name, sep, value = text.partition("=")
        try:
            values[name.strip()] = float(value)
        except ValueError:
            sep = ""
        if not sep or not name.strip():
            raise ValueError(f"--param {text!r}: expected NAME=VALUE with a number, e.g. "
                             "COM_RCL_EXCEPT=4")
    return values


def apply_boot_parameters(autopilot, values: dict[str, float]) -> None:
    """Set each parameter in the autopilot's store (ValueError naming an unknown one)."""
    for name, value in values.items():
        if name not in autopilot.params:
            known = ", ".join(spec.name for spec in autopilot.params.specs)
            raise ValueError(f"--param {name}: this autopilot has no such parameter (it has {known})")
        if not autopilot.params.set(name, value):
            raise ValueError(f"--param {name}={value:g}: not accepted (not finite)")


def link_specs(args) -> list:
    """The links to open: ``--link`` arguments (or the PX4 defaults) plus the pty."""
    texts = list(args.link) or list(DEFAULT_LINKS)
    if args.pty:
        texts.append(PTY)
    return [parse_link_spec(text, index) for index, text in enumerate(texts)]


async def serve(args, config, specs, signing_key) -> int:
    """Run the server until a stop signal; print the summary and write the truth log."""
    from sitl.server.mavlink_server import MavlinkServer
    from sitl.simulation import Simulation
    from sitl.harness.truth_log import TruthLog

    simulation = Simulation(config, seed=args.seed)
    apply_boot_parameters(simulation.autopilot, boot_parameters(args.param))
    truth_log = None
    if args.truth_log is not None:
        decimation = max(1, round(simulation.physics_rate_hz / max(args.truth_rate, 1e-3)))
        truth_log = TruthLog(args.truth_log, decimation)
    server = MavlinkServer(simulation, specs, signing_key=signing_key, truth_log=truth_log,
                           seed=args.seed, report=_say, speed_report=args.speed_report,
                           pacing=args.pacing)
    stop = asyncio.Event()
    loop = asyncio.get_running_loop()
    for signum in (signal.SIGINT, signal.SIGTERM):
        loop.add_signal_handler(signum, stop.set)
    if args.realtime is not None:
        from ni_mav.service.realtime import apply_realtime

        granted = apply_realtime("auto", args.realtime)
        for line in granted.said:
            _say(f"ni-mav-sitl: {line}")
    _say(f"ni-mav-sitl: {simulation.plant.name} plant ({config.plant.rig} rig), "
         f"{config.airframe.name}, physics {simulation.physics_rate_hz:g} Hz, "
         f"{_autopilot_name(simulation)} autopilot, start {config.autopilot.start}, "
         f"{simulation.autopilot.mode_name}, "
         f"{'armed' if simulation.autopilot.armed else 'disarmed'}"
         f"{', signed' if signing_key else ''}")
    await server.open()
    try:
        summary = await server.run(stop)
    finally:
        server.close()
    _say(_summary_line(summary))
    if truth_log is not None:
        _say(f"truth log: {truth_log.save(summary)}")
    return 0


def _autopilot_name(simulation) -> str:
    version = getattr(simulation.autopilot, "version", None)
    return simulation.flavour.name + (f" {version}" if version else "")


def _summary_line(summary: dict) -> str:
    links = ", ".join(f"{name} sent {c['sent']} received {c['received']} bad {c['bad_crc']}"
                      for name, c in summary["links"].items())
    return (f"stopped: {summary['sim_time_s']:.2f} s simulated in {summary['wall_time_s']:.2f} s "
            f"(real-time factor {summary['real_time_factor']:.3f}, CPU "
            f"{100 * summary['cpu_fraction']:.0f}%); {links}")


def _say(line: str) -> None:
    print(line, flush=True)


def main(argv: list[str] | None = None) -> int:
    """Entry point of ``ni-mav-sitl``; returns the exit code."""
    args = build_parser().parse_args(argv)
    try:
        config = load_config(args)
        boot_parameters(args.param)
        specs = link_specs(args)
        signing_key = load_signing_key(args.signing_key) if args.signing_key else None
    except (ConfigError, ValueError, OSError) as exc:
        print(f"ni-mav-sitl: {exc}", file=sys.stderr)
        return 2
    try:
        return asyncio.run(serve(args, config, specs, signing_key))
    except (ConfigError, OSError, ValueError) as exc:  # a port in use, an unknown --param, a frame
        # the autopilot has no table for
        print(f"ni-mav-sitl: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    raise SystemExit(main())

"""``ni-mav run CONFIG``: fly the NI attitude law on a vehicle (or a SITL) over MAVLink."""

from __future__ import annotations

import argparse
import asyncio
import os
import signal
import sys
import time

from ni_mav.config import load_config

HELP = """\
Run the ni-mav service: connect to the autopilot, read ATTITUDE (angles only -- never angular
rates), run the velocity-free NI law at [loop] rate_hz and send the commands; hand control back to
the autopilot (HOLD) whenever anything is wrong, and on SIGTERM/SIGINT.

States (printed as they change): CONNECTING (waiting for the autopilot HEARTBEAT) -> CONFIGURING
(ATTITUDE requested at the loop rate, rate measured) -> STANDBY (streaming safe set-points) ->
ACTIVE (the autopilot is in OFFBOARD and the NI law flies) -> FAILSAFE (stale or invalid
attitude, tilt limit, lost heartbeat, autopilot reboot: control handed back per [safety] handoff).
The gains are certified (`ni-mav check`) before anything is sent.

While configuring it reads from the vehicle, and logs in words: the autopilot version (PX4 v1.14+
has no actuator input: [output] mode "actuator" is refused there), the time the autopilot flies a
dead companion's last set-point (PX4 COM_OF_LOSS_T, ArduPilot GUID_TIMEOUT; above
[safety] max_autopilot_hold_s = 0.1 s it is set, or refused, per [safety] autopilot_hold), PX4's
offboard-loss action and COM_RCL_EXCEPT. ACTIVE starts only when the autopilot's HEARTBEAT shows
OFFBOARD / GUIDED_NOGPS, never on an acknowledgement alone; a refusal is said once, with the
parameter to fix.

The law runs as each ATTITUDE arrives ([loop] clock = "sample"; a deadline tick 1.5 periods after
the last one watches for missing samples). Before anything else it asks for real-time
scheduling ([loop] realtime = "auto": SCHED_FIFO at realtime_priority, memory locked) and prints
what it got, or that it was not permitted and what would permit it.
"""

EPILOG = """\
examples:
  the project's own SITL, in two shells:
    ni-mav-sitl --link udpout:127.0.0.1:14540
    ni-mav run configs/ni-f450.toml --connect udpin:127.0.0.1:14540 --log-dir runs/
  PX4 SITL (it sends to the companion port 14540; needs COM_RCL_EXCEPT=4 without RC; v1.14+
  needs [output] mode = "rates"; jMAVSim in real time: docs/deploy.md):
    ni-mav run configs/ni-f450.toml --connect udpin:0.0.0.0:14540
  a Pixhawk on a Raspberry Pi's UART (TELEM2 at 921600 baud, MAVLink 2):
    ni-mav run configs/ni-f450.toml --connect /dev/ttyAMA0:921600
  a 30 s test flight that hands back and exits by itself:
    ni-mav run configs/ni-f450.toml --connect udpin:127.0.0.1:14540 --duration 30

exit status: 0 after an orderly stop (SIGTERM/SIGINT, --duration), 1 on a run-time failure,
2 on a configuration error; a second SIGINT/SIGTERM exits at once (130/143).
Records: --log-dir DIR writes DIR/ni-mav-*.tlog (all MAVLink traffic; mavlogdump.py reads it)
and DIR/ni-mav-*.csv (one row per loop period).
"""


def add_parser(subparsers) -> None:
    parser = subparsers.add_parser("run", help="fly the NI law over MAVLink (the service)",
                                   description=HELP, epilog=EPILOG,
                                   formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("config", help="service config TOML, e.g. configs/ni-f450.toml")
    parser.add_argument("--connect", metavar="URL",
                        help="override [link] connect: udpin:HOST:PORT, udpout:HOST:PORT, DEVICE:BAUD")
    parser.add_argument("--log-dir", metavar="DIR", help="write the .tlog and loop CSV here")
    parser.add_argument("--duration", metavar="S", type=float,
                        help="hand back and stop after S seconds")
    parser.set_defaults(handler=run)


def print_transition(transition) -> None:
    """Print one state change on stdout (flushed: journald and pipes see it at once)."""
    stamp = time.strftime("%H:%M:%S")
    print(f"{stamp} {transition.old.value} -> {transition.new.value}: {transition.reason}", flush=True)


def install_signal_handlers(service) -> None:
    """First SIGINT/SIGTERM: orderly hand-back and stop; a second one: exit at once."""
    loop = asyncio.get_running_loop()

    def on_signal(signum: int) -> None:
        name = signal.Signals(signum).name
        if service.stopping or service.stop_reason:
            print(f"ni-mav: second {name}: exiting now", file=sys.stderr, flush=True)
            os._exit(128 + signum)
        service.request_stop(name)

    for signum in (signal.SIGINT, signal.SIGTERM):
        loop.add_signal_handler(signum, on_signal, signum)


async def serve(service) -> object:
    """Run ``service`` with the signal handlers installed; returns its report."""
    install_signal_handlers(service)
    return await service.run()


def run(args) -> int:
    from ni_mav.service.service import NiMavService

    from ni_mav.service.realtime import RealtimeError, apply_realtime

    config = load_config(args.config)
    if args.duration is not None and args.duration <= 0:
        print("ni-mav run: --duration must be positive", file=sys.stderr)
        return 2
    try:
        for line in apply_realtime(config.loop.realtime, config.loop.realtime_priority).said:
            print(f"ni-mav run: {line}", flush=True)
    except RealtimeError as exc:
        print(f"ni-mav run: {exc}", file=sys.stderr)
        return 2
    try:
        service = NiMavService(config, connect=args.connect, log_dir=args.log_dir,
                               duration=args.duration, on_transition=print_transition)
    except ValueError as exc:  # bad connection string, signing key
        print(f"ni-mav run: {exc}", file=sys.stderr)
        return 2
    try:
        report = asyncio.run(serve(service))
    except OSError as exc:
        print(f"ni-mav run: {exc}", file=sys.stderr)
        return 1
    for line in report.lines():
        print(line)
    if service.error is not None:  # e.g. [output] mode = "actuator" on ArduPilot
        print(f"ni-mav run: {service.error}", file=sys.stderr)
        return 2
    return 0

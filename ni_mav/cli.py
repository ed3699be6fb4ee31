"""The ``ni-mav`` command line: one subcommand per module in :mod:`ni_mav.commands`.

Each command module exposes ``add_parser(subparsers)`` (its arguments and help) and
``run(args) -> int`` (the exit code). Exit codes: 0 success, 1 a check or run failed,
2 a usage or configuration error.
"""

from __future__ import annotations

import argparse
import importlib
import logging
import sys

from ni_mav import __version__
from ni_mav.errors import CertificateError, ConfigError

COMMANDS = ("run", "demo", "check", "sim", "bench", "tune", "campaign", "signing")

DESCRIPTION = """\
Velocity-free nonlinear negative-imaginary (NI) attitude control of a quadrotor over MAVLink.

The NI law (Ghallab & Petersen) uses attitude angles only -- never angular rates -- and is
certified stable by the paper's DC-gain condition phi_i kp_i > 1 before anything flies.
"""

EPILOG = """\
typical workflow:
  ni-mav check configs/ni-f450.toml          certify the gains (exit 0 = certified)
  ni-mav sim configs/ni-f450.toml --scenario roll-step   fly them offline, get a plot
  ni-mav demo                                fly the built-in SITL end to end over MAVLink
  ni-mav run configs/ni-f450.toml --connect /dev/ttyAMA0:921600   fly a real vehicle

Run `ni-mav COMMAND --help` for each command's options.
"""


def build_parser() -> argparse.ArgumentParser:
    """The full argument parser (every subcommand registered)."""
    parser = argparse.ArgumentParser(
        prog="ni-mav", description=DESCRIPTION, epilog=EPILOG,
        formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--version", action="version", version=f"ni-mav {__version__}")
    parser.add_argument("-v", "--verbose", action="count", default=0,
                        help="more log output (-v info, -vv debug)")
    subparsers = parser.add_subparsers(dest="command", metavar="COMMAND")
    for name in COMMANDS:
        module = importlib.import_module(f"ni_mav.commands.{name}")
        module.add_parser(subparsers)
    return parser


def setup_logging(verbosity: int) -> None:
    """Log to stderr in a journald-friendly one-line format (no timestamps: journald adds them)."""
    level = logging.WARNING if verbosity <= 0 else logging.INFO if verbosity == 1 else logging.DEBUG
    logging.basicConfig(level=level, format="%(levelname)s %(name)s: %(message)s", stream=sys.stderr)


def main(argv: list[str] | None = None) -> int:
    """Entry point of ``ni-mav``; returns the process exit code."""
    parser = build_parser()
    args = parser.parse_args(argv)
    setup_logging(args.verbose)
    if not args.command:
        parser.print_help()
        return 2
    try:
        return int(args.handler(args) or 0)
    except ConfigError as exc:
        print(f"ni-mav: config error: {exc}", file=sys.stderr)
        return 2
    except CertificateError as exc:
        print(f"ni-mav: {exc}", file=sys.stderr)
        return 1


if __name__ == "__main__":
    raise SystemExit(main())

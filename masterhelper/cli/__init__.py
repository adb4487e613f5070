"""The ``masterhelper`` command line: one module per command (``add_parser(sub)`` and
``run(args) -> int``), the shared parts in :mod:`.common`.

Exit codes: 0 success, 1 a check failed (``verify`` above tolerance, ``check``
finding the reference beyond a joint limit, a run that diverged or was
interrupted, ``run --strict`` not followed), 2 bad input (one line on stderr,
no traceback, nothing written; an output folder that already holds results,
unless ``--overwrite``).
"""

from __future__ import annotations

import argparse
import os
import sys

from .. import __version__
from ..app.provenance import command_line
from ..errors import MasterHelperError
from . import (
    capacity,
    check,
    compare,
    demo,
    replay,
    retime,
    ros2,
    ros2_sim,
    run,
    scenarios,
    sweep,
    verify,
)
from .common import EXIT_BAD_INPUT, EXIT_FAILED, Parser

__all__ = ["COMMANDS", "build_parser", "main"]

DESCRIPTION = """\
Master-helper torque sharing for teams of torque-limited robot arms carrying
one object (Gao & Cheng, Mechatronics 1991), on Pinocchio.

The master arm runs computed-torque control as if it alone carried the object;
its torques are clipped at its limits; what it could not give is handed on
through the object to the next arm, and so on down the team.

A SCENARIO is a TOML file (see README, "Scenario format"), NAME for NAME.toml in
the current folder, or the name of a bundled one (`masterhelper scenarios` lists
them)."""

EPILOG = """\
examples:
  masterhelper run paper_planar                 simulate, write runs/paper_planar/
  masterhelper verify scenarios/paper_planar.toml
  masterhelper run ur5_ring --set ring.m=4      override a scenario key
  masterhelper compare paper_planar             every allocator side by side
  masterhelper retime ur5_pair_box --allocators all   the fastest timing per allocator
  masterhelper replay runs/paper_planar --live  stream to a meshcat server
"""

#: Command modules by name, in ``--help`` order.
COMMANDS = {"run": run, "verify": verify, "check": check, "compare": compare,
            "scenarios": scenarios, "replay": replay, "demo": demo, "sweep": sweep,
            "capacity": capacity, "retime": retime, "ros2": ros2, "ros2-sim": ros2_sim}


def build_parser() -> argparse.ArgumentParser:
    """The parser of every command."""
    parser = Parser(prog="masterhelper", description=DESCRIPTION, epilog=EPILOG,
                    formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--version", action="version", version=f"masterhelper {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", parser_class=Parser)
    for module in COMMANDS.values():
        module.add_parser(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    """Run the command line; returns the exit code."""
    parser = build_parser()
    args = parser.parse_args(argv)
    args.command_line = command_line(argv)
    if args.command is None:
        parser.print_help()
        return EXIT_BAD_INPUT
    try:
        return COMMANDS[args.command].run(args)
    except MasterHelperError as exc:
        print(f"masterhelper: error: {exc}", file=sys.stderr)
        return EXIT_BAD_INPUT
    except KeyboardInterrupt:
        print("masterhelper: interrupted", file=sys.stderr)
        return 130
    except BrokenPipeError:  # the reader went away (`... | head`): stop quietly
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return EXIT_FAILED

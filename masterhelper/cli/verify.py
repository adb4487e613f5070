"""``masterhelper verify SCENARIO``: the controller against Pinocchio's constrained
forward dynamics on the reference; exit 1 above the tolerance."""

from __future__ import annotations

import argparse
import json

from ..app.runner import VERIFY_TOLERANCE, verify
from ..errors import MasterHelperError
from .common import (
    EXIT_FAILED,
    EXIT_OK,
    add_scenario_arguments,
    allocator_help,
    check_allocator,
    load_scenario,
    on_trajectory,
)

HELP = ("check the controller against Pinocchio's constrained forward dynamics on the "
        "reference (feedback zero); exit 1 above 1e-8")


def add_parser(sub) -> argparse.ArgumentParser:
    p = add_scenario_arguments(sub.add_parser("verify", help=HELP, description=HELP))
    p.add_argument("--allocator", metavar="NAME", help=allocator_help())
    p.add_argument("--states", type=int, default=50, metavar="N",
                   help="number of reference states (default 50)")
    return p


def run(args: argparse.Namespace) -> int:
    if args.states < 1:
        raise MasterHelperError(f"--states = {args.states}: must be >= 1")
    check_allocator(args.allocator)
    sc = load_scenario(args)
    with on_trajectory(sc):
        result = verify(sc, args.allocator, states=args.states)
    print(json.dumps(result))
    worst = max(result["max_joint_acc_error"], result["max_object_acc_error"])
    return EXIT_OK if worst <= VERIFY_TOLERANCE else EXIT_FAILED

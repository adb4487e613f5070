"""``masterhelper check SCENARIO``: validate a scenario and its path through every arm's
workspace, without simulating."""

from __future__ import annotations

import argparse

from ..app.runner import reference_for
from .common import EXIT_OK, add_scenario_arguments, load_scenario, on_trajectory

HELP = ("validate a scenario file and its path through every arm's workspace (inverse "
        "kinematics), without simulating")


def add_parser(sub) -> argparse.ArgumentParser:
    return add_scenario_arguments(sub.add_parser("check", help=HELP, description=HELP))


def run(args: argparse.Namespace) -> int:
    sc = load_scenario(args)
    with on_trajectory(sc):  # the path must stay in every arm's workspace
        ref = reference_for(sc)
    print(f"{sc.path}: ok — {sc.name}: {sc.team.m} arm(s), allocator {sc.allocator}, "
          f"{sc.duration:g} s at {1 / sc.control_dt:g} Hz, IK along {len(ref.times)} samples")
    print(sc.team.describe())
    return EXIT_OK

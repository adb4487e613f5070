"""``masterhelper check SCENARIO``: validate a scenario, its path through every arm's
workspace and its joint velocity and position limits, without simulating."""

from __future__ import annotations

import argparse
import sys

from ..app.retime import fastest_scenario, retime_note
from ..app.runner import reference_crossings, reference_for
from .common import EXIT_FAILED, EXIT_OK, add_scenario_arguments, load_scenario, on_trajectory

HELP = ("validate a scenario file and its path through every arm's workspace (inverse "
        "kinematics) and joint velocity and position limits, without simulating; exit 1 "
        "(one line per crossing) when the planned reference crosses a limit. With "
        "trajectory.timing = \"fastest\" the path is retimed first (as `retime` does, for the "
        "scenario's allocator)")


def add_parser(sub) -> argparse.ArgumentParser:
    return add_scenario_arguments(sub.add_parser("check", help=HELP, description=HELP))


def run(args: argparse.Namespace) -> int:
    sc = load_scenario(args)
    if sc.timing == "fastest":  # check the path on the scenario allocator's fastest timing
        with on_trajectory(sc):
            sc, retimed = fastest_scenario(sc)
        print(f"masterhelper: note: {retime_note(retimed, sc)}", file=sys.stderr)
    with on_trajectory(sc):  # the path must stay in every arm's workspace
        ref = reference_for(sc)
    for name, choice in ref.starts.items():  # arms without ik_seed: the start chosen
        print(f"masterhelper: note: {choice.describe(name)}", file=sys.stderr)
    crossed = reference_crossings(sc, ref)
    if crossed:
        print(f"{sc.path}: the planned reference crosses {len(crossed)} joint limit(s) — "
              f"{sc.name}, {sc.duration:g} s at {1 / sc.control_dt:g} Hz:")
        for c in crossed:
            print(f"  limit: {c.describe()}")
        return EXIT_FAILED
    print(f"{sc.path}: ok — {sc.name}: {sc.team.m} arm(s), allocator {sc.allocator}, "
          f"{sc.duration:g} s at {1 / sc.control_dt:g} Hz, IK along {len(ref.times)} samples, "
          "within every joint velocity and position limit")
    print(sc.team.describe())
    return EXIT_OK

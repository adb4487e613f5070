"""``masterhelper run SCENARIO``: simulate, print the summary, write the outputs."""

from __future__ import annotations

import argparse
import sys

from ..app.runner import run as run_scenario
from .common import (
    EXIT_FAILED,
    EXIT_OK,
    add_scenario_arguments,
    allocator_help,
    check_allocator,
    load_scenario,
    on_trajectory,
    run_progress,
)
from .summary import format_summary

HELP = ("simulate a scenario; print a summary; write summary.json, log.npz, plots and "
        "replay.html")


def add_parser(sub) -> argparse.ArgumentParser:
    p = add_scenario_arguments(sub.add_parser("run", help=HELP, description=HELP))
    p.add_argument("--out", metavar="DIR", help="output folder (default: the scenario's "
                   "output.dir, else runs/<scenario name>)")
    p.add_argument("--allocator", metavar="NAME", help=allocator_help())
    p.add_argument("--no-plots", action="store_true", help="skip the PNG plots")
    p.add_argument("--no-replay", action="store_true", help="skip replay.html")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    return p


def run(args: argparse.Namespace) -> int:
    check_allocator(args.allocator)
    sc = load_scenario(args)
    with on_trajectory(sc):
        result = run_scenario(sc, args.out, args.allocator,
                              progress=None if args.quiet else run_progress(sc.name),
                              plots=False if args.no_plots else None,
                              replay=False if args.no_replay else None)
    print(format_summary(result.summary))
    print(f"results in {result.out_dir}/: " + ", ".join(f.name for f in result.files))
    if not result.log.complete:
        print(f"masterhelper: run stopped early: {result.log.stop_reason}", file=sys.stderr)
        return EXIT_FAILED
    return EXIT_OK

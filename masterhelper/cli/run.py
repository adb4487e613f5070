"""``masterhelper run SCENARIO``: simulate, print the summary, write the outputs."""

from __future__ import annotations

import argparse
import sys

from ..app.prerun import UnmetForecast
from ..app.runner import run as run_scenario
from .common import (
    EXIT_FAILED,
    EXIT_OK,
    add_output_arguments,
    add_scenario_arguments,
    allocator_help,
    check_allocator,
    load_scenario,
    on_trajectory,
    run_progress,
)
from .summary import format_summary

HELP = ("simulate a scenario; print the verdict and a summary; write summary.json, log.npz, "
        "plots and replay.html. The planned reference is checked against the joint velocity "
        "and position limits first (a warning line per crossing; the run proceeds), and the "
        "allocator on it at the scenario's mass (one warning line where torque would be "
        "unmet; both skipped with control.time_scaling = \"online\"). A plant "
        "that crosses a limit ends the run if limits.on_violation = \"stop\", else the run "
        "goes on and its verdict says not followed. Exit 0 when complete (followed or not), "
        "1 when stopped early or (--strict) not followed")


def add_parser(sub) -> argparse.ArgumentParser:
    p = add_scenario_arguments(sub.add_parser("run", help=HELP, description=HELP))
    add_output_arguments(p, "the scenario's output.dir, else runs/<scenario name>")
    p.add_argument("--strict", action="store_true",
                   help="exit 1 when the run is not followed (summary.json followed: false), "
                   "and before simulating (nothing written) when the allocator would leave "
                   "torque unmet on the planned reference")
    p.add_argument("--allocator", metavar="NAME", help=allocator_help())
    p.add_argument("--no-plots", action="store_true", help="skip the PNG plots")
    p.add_argument("--no-replay", action="store_true", help="skip replay.html")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    return p


def run(args: argparse.Namespace) -> int:
    check_allocator(args.allocator)
    sc = load_scenario(args)

    def warn(line: str) -> None:
        print(f"masterhelper: warning: {line}", file=sys.stderr)

    try:
        with on_trajectory(sc):
            result = run_scenario(sc, args.out, args.allocator,
                                  progress=None if args.quiet else run_progress(sc.name),
                                  plots=False if args.no_plots else None,
                                  replay=False if args.no_replay else None,
                                  overwrite=args.overwrite,
                                  command=getattr(args, "command_line", None), warn=warn,
                                  strict=args.strict)
    except UnmetForecast as exc:  # --strict: a check failed, before anything ran
        print(f"masterhelper: error: {exc}", file=sys.stderr)
        return EXIT_FAILED
    print(format_summary(result.summary))
    print(f"results in {result.out_dir}/: " + ", ".join(f.name for f in result.files))
    if not result.log.complete:
        print(f"masterhelper: run stopped early: {result.log.stop_reason}", file=sys.stderr)
        return EXIT_FAILED
    if args.strict and not result.summary["followed"]:
        print("masterhelper: run not followed (--strict): "
              + "; ".join(result.summary["followed_reasons"]), file=sys.stderr)
        return EXIT_FAILED
    return EXIT_OK

"""``masterhelper compare SCENARIO``: every allocator on the scenario, side by side."""

from __future__ import annotations

import argparse
from pathlib import Path

from ..app.compare import compare, format_table
from ..app.outputs import check_fresh, check_writable
from .common import (
    EXIT_OK,
    add_output_arguments,
    add_scenario_arguments,
    check_allocator,
    live_progress,
    load_scenario,
    on_trajectory,
)

HELP = "run every allocator on a scenario; print a table; write compare.json and compare.png"


def add_parser(sub) -> argparse.ArgumentParser:
    p = add_scenario_arguments(sub.add_parser("compare", help=HELP, description=HELP))
    add_output_arguments(p, "runs/<name>-compare")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.add_argument("--replay", nargs="?", const="master-helper,master-only", metavar="A,B",
                   help="also write compare_replay.html: these allocators' runs side by side "
                   "on one timeline (default master-helper,master-only)")
    return p


def run(args: argparse.Namespace) -> int:
    sc = load_scenario(args)
    out = Path(args.out) if args.out else Path("runs") / f"{sc.name}-compare"
    replay = [n.strip() for n in args.replay.split(",")] if args.replay else None
    for name in replay or ():
        check_allocator(name)
    check_writable(out)  # fail before every allocator has run
    check_fresh(out, args.overwrite)
    progress = None if args.quiet else live_progress(f"{sc.name} compare")
    with on_trajectory(sc):
        rows, files = compare(sc, out, progress=progress, replay=replay,
                              command=getattr(args, "command_line", None))
    print(format_table(rows))
    followed = sum(r["followed"] for r in rows)
    print(f"{followed} of {len(rows)} allocators followed the motion"
          + ("" if followed == len(rows) else " (see followed_reasons in compare.json)"))
    print(f"results in {out}/: " + ", ".join(f.name for f in files))
    return EXIT_OK

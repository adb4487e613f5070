"""``masterhelper retime SCENARIO``: the fastest timing of the scenario's path per allocator
(the method is :mod:`masterhelper.app.retime`, the report :mod:`masterhelper.app.retime_report`)."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from ..app.interrupt import Interrupt
from ..app.outputs import check_fresh, check_writable, staged_dir, write_json
from ..app.provenance import provenance
from ..app.retime import DEFAULT_GRID, DEFAULT_MARGIN, TIGHT_FACTOR
from ..app.retime_report import check_options, evaluate, format_table, write_plot
from ..errors import IKError, ScenarioError
from .common import (
    EXIT_FAILED,
    EXIT_OK,
    add_output_arguments,
    add_scenario_arguments,
    load_scenario,
)

HELP = ("the fastest timing of the scenario's path per allocator (its placements kept, its "
        "timing replaced): every arm within its torque limits, nothing unmet and every joint "
        "within its velocity limit on the planned reference, by TOPP-RA (toppra) on each "
        "allocator's feasible (s̈, ṡ²) per grid point, then proven at every control instant "
        "of the retimed reference (tightened where it fails). Writes retime.json (per "
        "allocator: duration_s, limiting {arm, joint, s, kind}, the profile s, sd = ṡ(s) and "
        "its limit curve limit_sd) and retime.png (ṡ(s) against each limit curve). "
        "trajectory.timing = \"fastest\" in a scenario makes run and check use it")


def add_parser(sub) -> argparse.ArgumentParser:
    p = add_scenario_arguments(sub.add_parser("retime", help=HELP, description=HELP))
    p.add_argument("--allocators", nargs="+", metavar="NAME",
                   help="allocators to retime, or \"all\" (default: the scenario's)")
    p.add_argument("--grid", type=int, default=DEFAULT_GRID, metavar="N",
                   help=f"grid points along the path (default {DEFAULT_GRID})")
    p.add_argument("--margin", type=float, default=DEFAULT_MARGIN, metavar="F",
                   help="keep every torque and velocity limit scaled by 1 - F, room for the "
                   f"closed loop's tracking (default {DEFAULT_MARGIN:g})")
    add_output_arguments(p, "runs/<name>-retime")
    return p


def run(args: argparse.Namespace) -> int:
    """0 when every allocator has a proven timing, 1 when one has none (beyond the team's
    static capacity: one line naming arm, joint and s) or on Ctrl-C, 2 on bad input."""
    sc = load_scenario(args)
    allocators = check_options(args.allocators, args.grid, args.margin, sc.allocator)
    out = Path(args.out) if args.out else Path("runs") / f"{sc.name}-retime"
    check_writable(out)
    check_fresh(out, args.overwrite)
    try:
        with Interrupt() as stop:
            report = evaluate(sc, allocators, grid=args.grid, margin=args.margin,
                              should_stop=lambda: stop.flag)
    except IKError as exc:  # the path leaves an arm's workspace (its time is s here)
        xyz = [round(float(x), 4) for x in sc.trajectory.path(exc.time)[0].translation]
        raise ScenarioError(str(sc.path), "trajectory",
                            f"{exc} (t is the path parameter s); object at xyz = {xyz} m"
                            ) from None
    data = report.as_json()
    data["provenance"] = provenance(sc, getattr(args, "command_line", None))
    with staged_dir(out) as tmp:
        files = [write_json(tmp / "retime.json", data), write_plot(tmp / "retime.png", report)]
    print(format_table(report))
    print(f"limiting: what fails first with the profile {100 * (TIGHT_FACTOR - 1):g} % faster; "
          f"in {report.wall_time_s:.1f} s; results in {out}/: "
          + ", ".join(f.name for f in files))
    failed = [r.failure() for r in report.results.values() if r.failure()]
    for line in failed:
        print(f"masterhelper: {line}", file=sys.stderr)
    if report.interrupted:
        print("masterhelper: interrupted; the allocators retimed so far are written",
              file=sys.stderr)
    sys.stdout.flush()
    return EXIT_FAILED if failed or report.interrupted else EXIT_OK

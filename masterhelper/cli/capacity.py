"""``masterhelper capacity SCENARIO``: the largest payload each allocator carries (the
library part is :mod:`masterhelper.app.capacity`)."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from ..app.capacity import (
    CapacityError,
    check_allocators,
    evaluate,
    format_table,
    write_margin_plot,
)
from ..app.outputs import check_fresh, check_writable, staged_dir, write_json
from ..app.provenance import provenance
from .common import (
    EXIT_OK,
    add_output_arguments,
    add_scenario_arguments,
    load_scenario,
    on_trajectory,
)


def add_parser(subparsers) -> argparse.ArgumentParser:
    """Register ``masterhelper capacity`` on the CLI's subparsers."""
    help_ = ("the largest payload each allocator carries along the reference (no simulation: "
             "allocators evaluated on the planned states, mass bisected to 0.1 %%); "
             "write capacity.json and capacity_margin.png")
    # argparse %-formats a subcommand's help (its line in `masterhelper --help`) but
    # not its description.
    p = add_scenario_arguments(subparsers.add_parser("capacity", help=help_,
                                                     description=help_ % {}))
    p.add_argument("--allocator", action="extend", nargs="+", metavar="NAME",
                   help="allocators to evaluate (default: every registered one)")
    p.add_argument("--order", metavar="auto",
                   help="\"auto\": first choose the cascade order with the largest "
                   "master-helper capacity (every order for m <= 5, pairwise-swap local "
                   "search beyond)")
    p.add_argument("--json", metavar="FILE", help="also write the JSON here")
    p.add_argument("--no-plots", action="store_true",
                   help="skip capacity_margin.png (the PNG of each allocator's torque "
                   "margins at its capacity)")
    add_output_arguments(p, "runs/<name>-capacity")
    return p


def run(args: argparse.Namespace) -> int:
    """``masterhelper capacity``: 0 on success, 2 on bad input."""
    allocators = check_allocators(args.allocator)
    if args.order is not None and args.order != "auto":
        raise CapacityError("--order", args.order, "expected \"auto\" (or leave it out for "
                            "the scenario's order)")
    sc = load_scenario(args)
    out = Path(args.out) if args.out else Path("runs") / f"{sc.name}-capacity"
    check_writable(out)
    check_fresh(out, args.overwrite)
    if args.json:
        check_writable(args.json, folder=False)
    with on_trajectory(sc):
        report = evaluate(sc, allocators, order=args.order)
    data = report.as_json()
    data["provenance"] = provenance(sc, getattr(args, "command_line", None))
    with staged_dir(out) as tmp:
        files = [write_json(tmp / "capacity.json", data)]
        if not args.no_plots:
            files.append(write_margin_plot(tmp / "capacity_margin.png", report))
    report.files = [out / f.name for f in files]
    if args.json:
        Path(args.json).resolve().parent.mkdir(parents=True, exist_ok=True)
        report.files.append(write_json(args.json, data))
    print(format_table(report))
    print(f"in {report.wall_time_s:.1f} s; results in {out}/: "
          + ", ".join(f.name for f in files) + (f", {args.json}" if args.json else ""))
    sys.stdout.flush()
    return EXIT_OK

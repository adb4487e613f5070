"""``masterhelper sweep SCENARIO --grid ...``: a parameter sweep on a Dask cluster (the
library part is :mod:`masterhelper.app.sweep`)."""

from __future__ import annotations

import argparse
import contextlib
import os
import shlex
import sys
from pathlib import Path

from ..app.interrupt import Interrupt
from ..app.outputs import check_writable
from ..app.sweep import SEED_KEY, GridError, local_cluster, plan_sweep, resume_rows, sweep
from ..app.sweep_point import one_line
from ..errors import MasterHelperError
from .common import (
    EXIT_FAILED,
    EXIT_OK,
    add_output_arguments,
    add_scenario_arguments,
    live_progress,
    parse_set,
)


def add_parser(subparsers) -> argparse.ArgumentParser:
    """Register ``masterhelper sweep`` on the CLI's subparsers."""
    help_ = ("run the product of grids x seeds x allocators on a Dask cluster; write "
             "results.csv, sweep.json and sweep.png")
    p = subparsers.add_parser("sweep", help=help_, description=help_ + ". Re-running the same "
                              "command in the same --out resumes: finished points are kept.")
    add_scenario_arguments(p)
    p.add_argument("--grid", action="append", default=[],
                   metavar="KEY=V1,V2,...|KEY=START:STOP:N",
                   help="a swept key (any --set key): listed values, or N evenly spaced "
                   "numbers from START to STOP inclusive (repeatable; the product is run)")
    p.add_argument("--seeds", type=int, metavar="N",
                   help=f"run every point for seeds 0..N-1 (sets {SEED_KEY})")
    p.add_argument("--allocator", action="extend", nargs="+", metavar="NAME",
                   help="allocators to run at every point, or 'all' (default: the scenario's)")
    add_output_arguments(p, "runs/<name>-sweep",
                         "discard the results already in --out and compute every point (else "
                         "the same sweep resumes and another sweep's folder is refused)")
    p.add_argument("--workers", type=int, metavar="N",
                   help=f"local cluster's worker processes (default: cores, {os.cpu_count()})")
    p.add_argument("--scheduler", metavar="ADDRESS",
                   help="use an existing Dask cluster, e.g. tcp://127.0.0.1:8786")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    return p


def _command(args) -> str:
    parts = ["masterhelper", "sweep", str(args.scenario)]
    for g in args.grid:
        parts += ["--grid", g]
    for s in args.set:
        parts += ["--set", s]
    if args.seeds is not None:
        parts += ["--seeds", str(args.seeds)]
    if args.allocator:
        parts += ["--allocator", *args.allocator]
    for opt in ("out", "workers", "scheduler"):
        if getattr(args, opt) is not None:
            parts += [f"--{opt}", str(getattr(args, opt))]
    return shlex.join(parts)


def run(args: argparse.Namespace) -> int:
    """``masterhelper sweep``: 0 when every point has a row (some may have stopped
    early: see ``complete``), 1 when interrupted (finished rows kept), 2 bad input."""
    if args.workers is not None and args.scheduler:
        raise GridError("--workers", "not with --scheduler (the cluster has its own workers)")
    if args.workers is not None and args.workers < 1:
        raise GridError(f"--workers {args.workers}", "must be >= 1")
    quiet = args.quiet
    plan = plan_sweep(args.scenario, args.grid, sets=parse_set(args.set), seeds=args.seeds,
                      allocators=args.allocator,
                      progress=None if quiet else live_progress("validating", "points"))
    out = Path(args.out) if args.out else Path("runs") / f"{plan.name}-sweep"
    check_writable(out)
    resume_rows(out, plan, args.overwrite)  # another sweep's folder: fail before a cluster
    from distributed import Client  # dask.distributed loads on use (a second)

    with Interrupt() as stop, contextlib.ExitStack() as stack:
        if args.scheduler:
            try:
                client = stack.enter_context(Client(args.scheduler, timeout="10s"))
            except (OSError, TimeoutError) as exc:
                raise MasterHelperError(f"--scheduler {args.scheduler!r}: cannot connect "
                                        f"({one_line(str(exc)) or type(exc).__name__})") from None
        else:
            cluster = stack.enter_context(local_cluster(args.workers or os.cpu_count() or 1))
            client = stack.enter_context(Client(cluster))
        workers = len(client.scheduler_info().get("workers", {}))
        if not quiet:
            print(f"sweep: {len(plan.points)} points on {workers} Dask worker(s) at "
                  f"{client.scheduler_info().get('address')}", file=sys.stderr)
        result = sweep(args.scenario, args.grid, client=client, out_dir=out, plan=plan,
                       progress=None if quiet else live_progress(f"{plan.name} sweep",
                                                                 "points"),
                       should_stop=lambda: stop.flag, command=_command(args),
                       overwrite=args.overwrite)
    names = ", ".join(f.name for f in result.files)
    print(f"sweep: {len(result.rows)} of {len(plan.points)} points in {result.out_dir}/ "
          f"({result.computed} computed now, {result.reused} reused) in "
          f"{result.wall_time_s:.1f} s on {workers} worker(s); {result.not_followed} not "
          f"followed (see followed, followed_reasons), {result.incomplete} stopped early or "
          f"failed (see complete, stop_reason)")
    print(f"results in {result.out_dir}/: {names}")
    if result.interrupted:
        print(f"masterhelper: sweep stopped early: interrupted; {len(result.rows)} finished "
              "point(s) kept; run the same command again to resume", file=sys.stderr)
        return EXIT_FAILED
    return EXIT_OK

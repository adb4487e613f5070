"""Parameter sweeps on a Dask cluster: grids x seeds x allocators, one full run per point.

``masterhelper sweep SCENARIO --grid KEY=V1,V2,... --grid KEY=START:STOP:N`` runs
the product of the grids (any ``--set`` key), the seeds and the allocators, each
point a full :func:`masterhelper.app.runner.run` without plots or replay, as tasks
on ``dask.distributed``: a :class:`distributed.LocalCluster` on this machine by
default, or an existing cluster (``--scheduler ADDRESS``). Dask does the
distribution: scheduling, and rescheduling the points of a worker that dies.

Outputs in the sweep's folder, each file written whole (temporary file and
rename): ``results.csv`` (one row per point, rewritten as points complete, so a
stopped sweep keeps what it finished), ``sweep.json`` (command, grids,
versions, cluster) and ``sweep.png`` (the main metrics over the swept keys).
Re-running the same command in the same folder computes only the points
missing from results.csv.

Every point's scenario is loaded (validated) before anything runs
(:mod:`.sweep_plan`); a bad grid is one line and exit code 2. One point is
:mod:`.sweep_point`, the rows :mod:`.sweep_results`, the figure
:mod:`.sweep_plots`; the command line is :mod:`masterhelper.cli.sweep`.
"""

from __future__ import annotations

import os
import time
from collections.abc import Callable, Sequence
from pathlib import Path

from .outputs import check_writable, write_bytes, write_json
from .sweep_plan import (
    SEED_KEY,
    Grid,
    GridError,
    Plan,
    Point,
    cell,
    parse_grid,
    plan_sweep,
)
from .sweep_point import flatten, run_point, task
from .sweep_results import (
    LOST,
    POINT_COLUMNS,
    SweepResult,
    csv_bytes,
    read_results,
    resume_rows,
    row_of,
    versions,
)

__all__ = ["LOST", "POINT_COLUMNS", "SEED_KEY", "Grid", "GridError", "Plan",
           "Point", "SweepResult", "cell", "flatten", "local_cluster", "parse_grid",
           "plan_sweep", "read_results", "resume_rows", "row_of", "run_point", "sweep"]


def sweep(scenario: str | os.PathLike, grids: Sequence[str | Grid], *, client,
          out_dir: str | os.PathLike | None = None, sets: dict | None = None,
          seeds: int | None = None, allocators: Sequence[str] | None = None,
          plan: Plan | None = None, progress: Callable[[int, int], None] | None = None,
          should_stop: Callable[[], bool] | None = None, command: str = "") -> SweepResult:
    """Run every point of a sweep on a Dask cluster; write results.csv, sweep.json, sweep.png.

    Args:
        scenario, grids, sets, seeds, allocators: As in :func:`plan_sweep`.
        client: A connected :class:`distributed.Client` (local or remote cluster).
        out_dir: Output folder; runs/<scenario name>-sweep if None.
        plan: An already validated plan (skips :func:`plan_sweep`).
        progress: Called as ``progress(done, todo)`` after each point computed now.
        should_stop: Polled while waiting; True cancels the points not finished
            and keeps the finished rows (``interrupted``).
        command: The command line, recorded in sweep.json.

    Returns:
        The :class:`SweepResult`. Points already in ``out_dir/results.csv`` (from
        an earlier run of the same sweep) are reused, not recomputed, except
        points lost with their workers.
    """
    from distributed import as_completed  # dask.distributed loads on use (a second)

    start = time.perf_counter()
    plan = plan or plan_sweep(scenario, grids, sets=sets, seeds=seeds, allocators=allocators)
    out = Path(out_dir) if out_dir is not None else Path("runs") / f"{plan.name}-sweep"
    check_writable(out, create=True)
    previous = resume_rows(out, plan)
    out.mkdir(exist_ok=True)
    keys = plan.keys
    by_ident = {p.ident: p for p in plan.points}
    rows: dict[tuple, dict[str, str]] = {}
    extra: list[dict[str, str]] = []  # earlier rows that are not points of this sweep
    for r in previous:
        ident = tuple(r.get(k, "") for k in keys) + (r.get("seed", ""), r.get("allocator", ""))
        if ident not in by_ident:
            extra.append(r)
        elif not r.get("stop_reason", "").startswith(LOST):
            rows[ident] = r
    reused = len(rows)
    todo = [p for p in plan.points if p.ident not in rows]
    leading = keys + list(POINT_COLUMNS)
    info = {
        "command": command,
        "scenario": plan.scenario,
        "sets": plan.sets,
        "grids": {g.key: list(g.values) for g in plan.grids},
        "seeds": plan.seeds,
        "seed_key": SEED_KEY if plan.seeds is not None else None,
        "allocators": plan.allocators,
        "points": len(plan.points),
        "identity": plan.identity(),
        "cluster": {"scheduler": client.scheduler_info().get("address"),
                    "workers": len(client.scheduler_info().get("workers", {}))},
        "versions": versions(),
        "status": "running",
    }
    write_json(out / "sweep.json", info)

    def write_csv() -> None:
        ordered = [rows[p.ident] for p in plan.points if p.ident in rows] + extra
        write_bytes(out / "results.csv", csv_bytes(ordered, leading))

    interrupted = False
    futures = {}
    for p in todo:
        fut = client.submit(task, plan.scenario, p.overrides(plan.sets), p.allocator,
                            pure=False)
        futures[fut] = p
    pending = set(futures)
    computed, last_write, dirty = 0, 0.0, False
    try:
        ac = as_completed(futures)
        while not ac.is_empty():
            if should_stop is not None and should_stop():
                interrupted = True
                break
            batch = ac.next_batch(block=False)
            if not batch:
                if dirty and time.monotonic() - last_write > 0.5:
                    write_csv()
                    last_write, dirty = time.monotonic(), False
                time.sleep(0.05)
                continue
            for fut in batch:
                p = futures[fut]
                rows[p.ident] = row_of(fut, p, keys)
                pending.discard(fut)
                computed += 1
                dirty = True
                if progress is not None:
                    progress(computed, len(todo))
            if time.monotonic() - last_write > 0.5:
                write_csv()
                last_write, dirty = time.monotonic(), False
    finally:
        if pending:
            client.cancel(list(pending))
        write_csv()  # the finished rows, whatever happened
    ordered = [rows[p.ident] for p in plan.points if p.ident in rows] + extra
    files = [out / "results.csv"]
    if not interrupted:
        from .sweep_plots import write_plots  # matplotlib takes a second to import: on use

        files += write_plots(ordered, plan, out)
    info.update({"status": "interrupted" if interrupted else "complete",
                 "done": len(rows), "computed": computed, "reused": reused,
                 "incomplete_points": sum(r.get("complete") != "true" for r in ordered),
                 "wall_time_s": time.perf_counter() - start})
    files.append(write_json(out / "sweep.json", info))
    return SweepResult(out, ordered, files, computed, reused, interrupted,
                       info["wall_time_s"], info)



def local_cluster(workers: int):
    """A :class:`distributed.LocalCluster` of ``workers`` processes, one thread each,
    listening on 127.0.0.1 only, dashboard off (its HTTP health routes on a free port)."""
    from distributed import LocalCluster

    return LocalCluster(n_workers=workers, threads_per_worker=1, processes=True,
                        host="127.0.0.1", dashboard_address=None,
                        scheduler_kwargs={"dashboard_address": "127.0.0.1:0"})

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

Every point's scenario is loaded (validated) before anything runs; a bad grid
is one line and exit code 2.

Length: about 820 lines, over the house's 400: grid parsing, the plan and
its validation, the Dask loop with resume, results.csv, sweep.json, the plots
and the CLI form one command whose parts share the plan's point keys.
"""

from __future__ import annotations

import contextlib
import csv
import io
import itertools
import json
import math
import os
import platform
import re
import shlex
import sys
import tempfile
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path

from ..errors import MasterHelperError, close_matches
from .outputs import OutputError, check_writable, write_bytes, write_json

#: Override that carries a point's seed: the seed of the plant's measurement noise.
SEED_KEY = "plant.seed"

#: Columns every row has, after the swept keys.
POINT_COLUMNS = ("seed", "allocator", "complete", "stop_reason", "wall_time_s", "worker")

#: Metrics drawn in sweep.png: (column, label).
PLOT_METRICS = (
    ("tracking.max_position_error_m", "max position error [m]"),
    ("unmet_deficit.max_norm", "max unmet torque [N m]"),
    ("internal_wrench.max_tension_N", "max tension (virtual linkage) [N]"),
    ("sum_sq_torque", "effort ∫Σ|τ|² dt [N² m² s]"),
)

#: stop_reason prefix of a point lost with its workers (recomputed on resume).
LOST = "worker lost: "

_SUMMARY_COLUMNS_SKIPPED = ("scenario", "allocator", "complete", "stop_reason", "wall_time_s")


class GridError(MasterHelperError):
    """A ``--grid`` (or another sweep option) that cannot be swept.

    Attributes:
        grid: The option as given, e.g. ``"payload.mass=1:2:0"``.
        reason: What is wrong with it.
    """

    def __init__(self, grid: str, reason: str):
        self.grid, self.reason = grid, reason
        super().__init__(f"{grid}: {reason}")


# ------------------------------------------------------------------- grids
@dataclass(frozen=True)
class Grid:
    """One swept key and its values (in sweep order)."""

    key: str
    values: tuple
    text: str = ""


_RANGE = re.compile(r"^([^:,\"'\[\]{}]+):([^:,\"'\[\]{}]+):([^:,\"'\[\]{}]+)$")


def _toml_value(text: str):
    """A value as ``--set`` reads it: TOML, else a bare string."""
    try:
        import tomllib
    except ModuleNotFoundError:  # Python 3.10
        import tomli as tomllib  # type: ignore[no-redef]
    try:
        return tomllib.loads(f"v = {text}")["v"]
    except tomllib.TOMLDecodeError:
        return text


def _split_top_level(text: str) -> list[str]:
    """``text`` split at commas outside brackets, braces and quotes."""
    parts, depth, quote, start = [], 0, "", 0
    for i, ch in enumerate(text):
        if quote:
            quote = "" if ch == quote else quote
        elif ch in "\"'":
            quote = ch
        elif ch in "[{":
            depth += 1
        elif ch in "]}":
            depth -= 1
        elif ch == "," and depth == 0:
            parts.append(text[start:i])
            start = i + 1
    parts.append(text[start:])
    return [p.strip() for p in parts]


def parse_grid(text: str) -> Grid:
    """A ``--grid`` option: ``KEY=V1,V2,...`` or ``KEY=START:STOP:N``.

    Values are read as ``--set`` reads them (TOML values; bare words are
    strings; lists such as ``[1e7, 1e4]`` are one value). ``START:STOP:N`` gives
    N evenly spaced numbers from START to STOP inclusive (``numpy.linspace``),
    integers when START and STOP are integers and the step is whole.

    Raises:
        GridError: no ``=``, no key, an empty value, N < 1, a non-numeric range,
            or a value given twice.
    """
    import numpy as np

    where = f"--grid {text!r}"
    key, sep, rest = text.partition("=")
    key = key.strip()
    if not sep or not key or not re.fullmatch(r"[A-Za-z0-9_.\[\]-]+", key):
        raise GridError(where, "expected KEY=V1,V2,... or KEY=START:STOP:N, "
                        "e.g. payload.mass=8,10,12")
    rest = rest.strip()
    found = _RANGE.match(rest)
    if found:
        start, stop, n = (_toml_value(g.strip()) for g in found.groups())
        numeric = all(isinstance(x, (int, float)) and not isinstance(x, bool)
                      for x in (start, stop))
        if not numeric or isinstance(n, bool) or not isinstance(n, int):
            raise GridError(where, "START:STOP:N needs numbers START, STOP and an integer N")
        if n < 1:
            raise GridError(where, f"N = {n}: the range is empty; N must be >= 1")
        if not (math.isfinite(start) and math.isfinite(stop)):
            raise GridError(where, "START and STOP must be finite")
        values = [float(v) for v in np.linspace(start, stop, n)]
        if isinstance(start, int) and isinstance(stop, int) and \
                (n == 1 or (stop - start) % (n - 1) == 0):
            values = [int(round(v)) for v in values]
    else:
        items = _split_top_level(rest)
        if any(not item for item in items):
            raise GridError(where, "empty value; expected KEY=V1,V2,... e.g. payload.mass=8,10")
        values = [_toml_value(item) for item in items]
    cells = [_cell(v) for v in values]
    for i, c in enumerate(cells):
        if c in cells[:i]:
            raise GridError(where, f"value {c} appears twice")
    return Grid(key, tuple(values), text)


# ------------------------------------------------------------------ points
@dataclass(frozen=True)
class Point:
    """One run of the sweep: swept values, seed and allocator."""

    values: tuple  # ((key, value), ...) in grid order
    seed: int | None
    allocator: str

    def overrides(self, sets: dict) -> dict:
        """The ``--set`` overrides of this point: the fixed ones, its values, its seed."""
        out = dict(sets)
        out.update(self.values)
        if self.seed is not None:
            out[SEED_KEY] = self.seed
        return out

    @property
    def ident(self) -> tuple[str, ...]:
        """The point as the cells of its results.csv columns (resume matches on these)."""
        return tuple(_cell(v) for _, v in self.values) + (_cell(self.seed), self.allocator)

    def describe(self) -> str:
        parts = [f"{k}={_cell(v)}" for k, v in self.values]
        if self.seed is not None:
            parts.append(f"{SEED_KEY}={self.seed}")
        return ", ".join(parts + [f"allocator {self.allocator}"])


@dataclass
class Plan:
    """A validated sweep: what runs, before anything runs."""

    scenario: str  # what workers load: an absolute path, or a bundled name
    name: str
    sets: dict
    grids: list[Grid]
    seeds: int | None
    allocators: list[str]
    points: list[Point]

    @property
    def keys(self) -> list[str]:
        return [g.key for g in self.grids]

    def identity(self) -> dict:
        """What must match for a folder's results to be reused."""
        return {"scenario": self.scenario, "sets": {k: _cell(v) for k, v in self.sets.items()},
                "grid_keys": self.keys, "seeded": self.seeds is not None}


def plan_sweep(scenario: str | os.PathLike, grids: Sequence[str | Grid], *,
               sets: dict | None = None, seeds: int | None = None,
               allocators: Sequence[str] | None = None,
               progress: Callable[[int, int], None] | None = None) -> Plan:
    """Check a sweep and list its points; load (validate) every point's scenario.

    Args:
        scenario: Scenario file or bundled name.
        grids: ``--grid`` texts (or parsed :class:`Grid`), in sweep order.
        sets: Fixed ``--set`` overrides applied to every point.
        seeds: Run each point for seeds 0..seeds-1 (override :data:`SEED_KEY`); None: no seed.
        allocators: Allocator names (``"all"`` for every one); None: the scenario's.
        progress: Called as ``progress(k, n)`` while the points are validated.

    Returns:
        The plan; points in product order (grids, then seeds, then allocators).

    Raises:
        GridError, ScenarioError: the first problem, in one line, before anything runs.
    """
    from ..control.allocator import allocator_names
    from .scenario import load

    known = allocator_names()

    sets = dict(sets or {})
    grids = [g if isinstance(g, Grid) else parse_grid(g) for g in grids]
    seen: set[str] = set()
    for g in grids:
        if g.key in seen:
            raise GridError(f"--grid {g.text!r}", f"key {g.key!r} is swept twice; "
                            "give all its values in one --grid")
        if g.key in sets:
            raise GridError(f"--grid {g.text!r}", f"key {g.key!r} is also given by --set")
        seen.add(g.key)
    if seeds is not None:
        if isinstance(seeds, bool) or not isinstance(seeds, int) or seeds < 1:
            raise GridError(f"--seeds {seeds!r}", "must be an integer >= 1")
        if SEED_KEY in seen or SEED_KEY in sets:
            raise GridError(f"--seeds {seeds}", f"{SEED_KEY} is also given by --grid or --set")
    names = list(allocators or [])
    if "all" in names:
        names = list(known)
    for name in names:
        if name not in known:
            hint = close_matches(name, known)
            sug = f"did you mean {hint[0]!r}?" if hint else \
                f"expected one of {', '.join(known)}"
            raise GridError(f"--allocator {name!r}", f"unknown; {sug}")
    if len(set(names)) != len(names):
        raise GridError("--allocator", f"a name is given twice: {names}")
    if names and "control.allocator" in seen | set(sets):
        raise GridError("--allocator", "control.allocator is set too; give one of the two")

    base = load(scenario, sets)  # a bad scenario or --set fails here, in one line
    path = Path(scenario)
    scenario_arg = str(path.resolve()) if path.is_file() else str(scenario)

    combos = list(itertools.product(*[[(g.key, v) for v in g.values] for g in grids]))
    seed_list = list(range(seeds)) if seeds is not None else [None]
    points, total = [], len(combos) * len(seed_list)
    for k, (values, seed) in enumerate(itertools.product(combos, seed_list)):
        probe = Point(values, seed, "")
        try:
            sc = load(scenario, probe.overrides(sets))
        except MasterHelperError as exc:
            where = ", ".join(probe.describe().split(", ")[:-1]) or "the scenario"
            raise GridError(f"sweep point {where}", str(exc)) from None
        if progress is not None:
            progress(k + 1, total)
        for name in names or [sc.allocator]:
            points.append(Point(values, seed, name))
    return Plan(scenario_arg, base.name, sets, grids, seeds, names or [base.allocator], points)


# ------------------------------------------------------------ one point
def flatten(obj, prefix: str = "") -> dict:
    """Numbers of a summary.json, under dotted names.

    Tables nest with dots (``tracking.max_position_error_m``); lists of named
    tables (``arms``) are keyed by name (``arms.left.max_limit_violation``);
    other lists get one column per element (``arms.left.peak_abs_torque.3``).
    Strings and nulls are left out (``torque_limit = null``: no column).
    """
    out: dict = {}
    if isinstance(obj, dict):
        for k, v in obj.items():
            out.update(flatten(v, f"{prefix}{k}."))
    elif isinstance(obj, (list, tuple)):
        if obj and all(isinstance(x, dict) and "name" in x for x in obj):
            for x in obj:
                out.update(flatten({k: v for k, v in x.items() if k != "name"},
                                   f"{prefix}{x['name']}."))
        else:
            for i, x in enumerate(obj):
                out.update(flatten(x, f"{prefix}{i}."))
    elif isinstance(obj, bool):
        out[prefix[:-1]] = obj
    elif isinstance(obj, (int, float)):
        out[prefix[:-1]] = obj
    return out


def run_point(scenario: str | os.PathLike, overrides: dict, allocator: str | None) -> dict:
    """One full run, as ``masterhelper run SCENARIO --set ... --no-plots --no-replay``.

    The run's files go to a temporary folder that is removed; what is kept is
    the flat row.

    Args:
        scenario: Scenario file or bundled name.
        overrides: ``--set`` overrides (dotted keys, TOML values).
        allocator: Allocator name; the scenario's if None.

    Returns:
        ``{"allocator", "complete", "stop_reason", "wall_time_s", **flatten(summary)}``:
        ``wall_time_s`` is the point's whole time (load, plan, simulate, write)
        [s]; a point that fails (a bad value, IK) has ``complete`` False, its
        reason in ``stop_reason`` and no summary numbers.
    """
    from .runner import run
    from .scenario import load

    start = time.perf_counter()
    try:
        sc = load(scenario, overrides)
        with tempfile.TemporaryDirectory(prefix="masterhelper-point-") as tmp:
            summary = run(sc, Path(tmp) / "run", allocator, plots=False, replay=False).summary
    except MasterHelperError as exc:
        return {"allocator": allocator or "", "complete": False,
                "stop_reason": _one_line(f"{type(exc).__name__}: {exc}"),
                "wall_time_s": time.perf_counter() - start}
    row = {"allocator": summary["allocator"], "complete": bool(summary["complete"]),
           "stop_reason": summary.get("stop_reason", ""),
           "wall_time_s": time.perf_counter() - start}
    row.update(flatten({k: v for k, v in summary.items() if k not in _SUMMARY_COLUMNS_SKIPPED}))
    return row


def _task(scenario: str, overrides: dict, allocator: str) -> dict:
    """The Dask task of one point: :func:`run_point` and the worker that ran it."""
    from distributed import get_worker

    row = run_point(scenario, overrides, allocator)
    row["worker"] = get_worker().address
    return row


# --------------------------------------------------------------- results
def _cell(v) -> str:
    """A value as a results.csv cell; floats round-trip exactly (``repr``)."""
    if v is None:
        return ""
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, float):
        return repr(float(v))
    if isinstance(v, (int, str)):
        return str(v)
    return json.dumps(v)


def _one_line(text: str) -> str:
    return " ".join(text.split())


def _csv_bytes(rows: list[dict[str, str]], leading: list[str]) -> bytes:
    columns = list(leading)
    seen = set(columns)
    for r in rows:
        for k in r:
            if k not in seen:
                seen.add(k)
                columns.append(k)
    buf = io.StringIO()
    writer = csv.DictWriter(buf, fieldnames=columns, restval="", lineterminator="\n")
    writer.writeheader()
    writer.writerows(rows)
    return buf.getvalue().encode()


def read_results(path: str | os.PathLike) -> list[dict[str, str]]:
    """The rows of a results.csv, as cells (strings); [] if there is none."""
    path = Path(path)
    if not path.is_file():
        return []
    with path.open(newline="") as fh:
        return list(csv.DictReader(fh))


@dataclass
class SweepResult:
    """What :func:`sweep` produced."""

    out_dir: Path
    rows: list[dict[str, str]]  # results.csv's rows, as cells
    files: list[Path]
    computed: int  # points run by this call
    reused: int  # points found in results.csv
    interrupted: bool
    wall_time_s: float
    info: dict = field(default_factory=dict)  # sweep.json

    @property
    def incomplete(self) -> int:
        return sum(r.get("complete") != "true" for r in self.rows)


def _row_of(future, point: Point, keys: list[str]) -> dict[str, str]:
    """A finished future as a results.csv row (cells); a failure is a row with its reason."""
    from distributed import KilledWorker

    row: dict = dict(zip(keys, (v for _, v in point.values)))
    row["seed"] = point.seed
    if future.status == "finished":
        out = future.result()
    else:
        try:
            exc = future.exception()
        except Exception as err:  # cancelled: the scheduler lost it
            exc = err
        lost = isinstance(exc, KilledWorker) or type(exc).__name__ == "CancelledError"
        reason = f"{type(exc).__name__}: {exc}"
        out = {"complete": False, "stop_reason": _one_line((LOST if lost else "") + reason)}
    row.update({k: out.get(k, "") for k in POINT_COLUMNS if k != "seed"})
    row["allocator"] = point.allocator
    row.update({k: v for k, v in out.items() if k not in row})
    return {k: _cell(v) for k, v in row.items()}


def _versions() -> dict:
    from importlib import metadata

    out = {"python": platform.python_version(), "platform": platform.platform()}
    for dist in ("masterhelper", "pin", "numpy", "dask", "distributed", "matplotlib"):
        try:
            out[dist] = metadata.version(dist)
        except metadata.PackageNotFoundError:
            out[dist] = None
    return out


def _resume_rows(out: Path, plan: Plan) -> list[dict[str, str]]:
    """Rows of a previous run of this sweep in ``out`` (fails if it holds another sweep)."""
    info_path, csv_path = out / "sweep.json", out / "results.csv"
    if not csv_path.is_file():
        return []
    try:
        old = json.loads(info_path.read_text()).get("identity")
    except (OSError, ValueError):
        old = None
    if old != plan.identity():
        raise OutputError(str(out), "holds results of another sweep (scenario, --set, grid "
                          "keys or --seeds differ, or no sweep.json); choose another --out")
    return read_results(csv_path)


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
    from distributed import as_completed

    start = time.perf_counter()
    plan = plan or plan_sweep(scenario, grids, sets=sets, seeds=seeds, allocators=allocators)
    out = Path(out_dir) if out_dir is not None else Path("runs") / f"{plan.name}-sweep"
    check_writable(out, create=True)
    previous = _resume_rows(out, plan)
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
        "versions": _versions(),
        "status": "running",
    }
    write_json(out / "sweep.json", info)

    def write_csv() -> None:
        ordered = [rows[p.ident] for p in plan.points if p.ident in rows] + extra
        write_bytes(out / "results.csv", _csv_bytes(ordered, leading))

    interrupted = False
    futures = {}
    for p in todo:
        fut = client.submit(_task, plan.scenario, p.overrides(plan.sets), p.allocator,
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
                rows[p.ident] = _row_of(fut, p, keys)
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
        files += write_plots(ordered, plan, out)
    info.update({"status": "interrupted" if interrupted else "complete",
                 "done": len(rows), "computed": computed, "reused": reused,
                 "incomplete_points": sum(r.get("complete") != "true" for r in ordered),
                 "wall_time_s": time.perf_counter() - start})
    files.append(write_json(out / "sweep.json", info))
    return SweepResult(out, ordered, files, computed, reused, interrupted,
                       info["wall_time_s"], info)


# ------------------------------------------------------------------- plots
def _number(cell: str) -> float:
    try:
        return float(cell)
    except (TypeError, ValueError):
        return math.nan


def write_plots(rows: list[dict[str, str]], plan: Plan, out: Path) -> list[Path]:
    """sweep.png: the main metrics over the swept keys (mean over seeds).

    One swept key: a panel per metric, a line per allocator (an ``x`` marks
    points that stopped early or failed). Two keys: a heat map per metric and
    allocator. Other counts of keys: no plot (returns []).
    """
    import numpy as np
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    grids = plan.grids
    if len(grids) not in (1, 2) or not rows:
        return []
    keys = plan.keys
    axes_vals = [[_cell(v) for v in g.values] for g in grids]
    shape = tuple(len(a) for a in axes_vals)
    index = [{c: i for i, c in enumerate(a)} for a in axes_vals]

    def table(alloc: str, metric: str) -> tuple[np.ndarray, np.ndarray]:
        total, count = np.zeros(shape), np.zeros(shape)
        bad = np.zeros(shape, bool)
        for r in rows:
            if r.get("allocator") != alloc:
                continue
            try:
                at = tuple(index[d][r[k]] for d, k in enumerate(keys))
            except KeyError:
                continue
            value = _number(r.get(metric, ""))
            bad[at] |= r.get("complete") != "true"
            if math.isfinite(value):
                total[at] += value
                count[at] += 1
        with np.errstate(invalid="ignore", divide="ignore"):
            return np.where(count > 0, total / np.maximum(count, 1), np.nan), bad

    seeds = f", mean over {plan.seeds} seeds" if plan.seeds else ""
    numeric = [all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in g.values)
               for g in grids]
    if len(grids) == 1:
        fig = Figure(figsize=(11, 7), dpi=100)
        FigureCanvasAgg(fig)
        x = np.array(grids[0].values, float) if numeric[0] else np.arange(shape[0])
        for k, (metric, label) in enumerate(PLOT_METRICS):
            ax = fig.add_subplot(2, 2, k + 1)
            for alloc in plan.allocators:
                y, bad = table(alloc, metric)
                (line,) = ax.plot(x, y, "o-", ms=4, label=alloc)
                if bad.any():
                    ax.plot(x[bad], np.nan_to_num(y[bad]), "x", ms=9, color=line.get_color())
            if not numeric[0]:
                ax.set_xticks(x, axes_vals[0], rotation=20, fontsize=8)
            drawn = np.concatenate([table(a, metric)[0] for a in plan.allocators])
            drawn = drawn[np.isfinite(drawn)]
            positive = drawn[drawn > 0]
            if positive.size and positive.max() / positive.min() > 100:
                if (drawn <= 0).any():  # zeros stay on the plot: linear below the smallest
                    ax.set_yscale("symlog", linthresh=float(positive.min()))
                    if (drawn >= 0).all():
                        ax.set_ylim(bottom=0.0)
                else:
                    ax.set_yscale("log")
            ax.set_xlabel(keys[0], fontsize=9)
            ax.set_title(label, fontsize=10)
            ax.grid(alpha=0.3)
            if k == 0:
                ax.legend(fontsize=8)
    else:
        cols = len(plan.allocators)
        fig = Figure(figsize=(3.4 * cols + 1, 2.8 * len(PLOT_METRICS) + 0.6), dpi=100)
        FigureCanvasAgg(fig)
        for k, (metric, label) in enumerate(PLOT_METRICS):
            for j, alloc in enumerate(plan.allocators):
                ax = fig.add_subplot(len(PLOT_METRICS), cols, k * cols + j + 1)
                z, bad = table(alloc, metric)
                img = ax.imshow(z, origin="lower", aspect="auto", cmap="viridis")
                fig.colorbar(img, ax=ax, fraction=0.046)
                for (a, b) in zip(*np.nonzero(bad)):
                    ax.text(b, a, "x", ha="center", va="center", color="red", fontsize=9)
                ax.set_xticks(range(shape[1]), axes_vals[1], rotation=30, fontsize=7)
                ax.set_yticks(range(shape[0]), axes_vals[0], fontsize=7)
                ax.set_xlabel(keys[1], fontsize=8)
                ax.set_ylabel(keys[0], fontsize=8)
                ax.set_title(f"{alloc}: {label}", fontsize=8)
    fig.suptitle(f"{plan.name}: sweep over {' x '.join(keys)}{seeds}"
                 " (x: stopped early or failed)", fontsize=11)
    fig.tight_layout()
    buf = io.BytesIO()
    fig.savefig(buf, format="png")
    return [write_bytes(out / "sweep.png", buf.getvalue())]


# --------------------------------------------------------------------- CLI
def add_parser(subparsers) -> None:
    """Register ``masterhelper sweep`` on the CLI's subparsers."""
    help_ = ("run the product of grids x seeds x allocators on a Dask cluster; write "
             "results.csv, sweep.json and sweep.png")
    p = subparsers.add_parser("sweep", help=help_, description=help_ + ". Re-running the same "
                              "command in the same --out resumes: finished points are kept.")
    p.add_argument("scenario", metavar="SCENARIO", help="scenario file or bundled name")
    p.add_argument("--grid", action="append", default=[],
                   metavar="KEY=V1,V2,...|KEY=START:STOP:N",
                   help="a swept key (any --set key): listed values, or N evenly spaced "
                   "numbers from START to STOP inclusive (repeatable; the product is run)")
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                   help="override a scenario key at every point (repeatable)")
    p.add_argument("--seeds", type=int, metavar="N",
                   help=f"run every point for seeds 0..N-1 (sets {SEED_KEY})")
    p.add_argument("--allocator", action="extend", nargs="+", metavar="NAME",
                   help="allocators to run at every point, or 'all' (default: the scenario's)")
    p.add_argument("--out", metavar="DIR", help="output folder (default runs/<name>-sweep)")
    p.add_argument("--workers", type=int, metavar="N",
                   help=f"local cluster's worker processes (default: cores, {os.cpu_count()})")
    p.add_argument("--scheduler", metavar="ADDRESS",
                   help="use an existing Dask cluster, e.g. tcp://127.0.0.1:8786")
    p.add_argument("--quiet", action="store_true", help="no progress bar")


def local_cluster(workers: int):
    """A :class:`distributed.LocalCluster` of ``workers`` processes, one thread each,
    listening on 127.0.0.1 only, dashboard off (its HTTP health routes on a free port)."""
    from distributed import LocalCluster

    return LocalCluster(n_workers=workers, threads_per_worker=1, processes=True,
                        host="127.0.0.1", dashboard_address=None,
                        scheduler_kwargs={"dashboard_address": "127.0.0.1:0"})


def _points_progress(label: str, quiet: bool) -> Callable[[int, int], None] | None:
    """A progress bar over points on stderr (a redrawn line on a terminal, else a
    line per point, at most 100 lines)."""
    if quiet:
        return None
    tty = sys.stderr.isatty()
    state = {"start": time.perf_counter(), "shown": -1}

    def report(k: int, n: int) -> None:
        elapsed = time.perf_counter() - state["start"]
        frac = k / max(n, 1)
        if tty:
            sys.stderr.write(f"\r{label} [{'#' * int(30 * frac):<30}] {k}/{n} points "
                             f"{elapsed:6.1f} s")
            if k == n:
                sys.stderr.write("\n")
        else:
            step = int(100 * frac) if n > 100 else k
            if step == state["shown"]:
                return
            state["shown"] = step
            sys.stderr.write(f"{label}: {k}/{n} points ({elapsed:.1f} s)\n")
        sys.stderr.flush()

    return report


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


def cmd_sweep(args) -> int:
    """``masterhelper sweep``: 0 when every point has a row (some may have stopped
    early: see ``complete``), 1 when interrupted (finished rows kept), 2 bad input."""
    from .cli import _parse_set
    from .runner import _Interrupt

    if args.workers is not None and args.scheduler:
        raise GridError("--workers", "not with --scheduler (the cluster has its own workers)")
    if args.workers is not None and args.workers < 1:
        raise GridError(f"--workers {args.workers}", "must be >= 1")
    quiet = args.quiet
    plan = plan_sweep(args.scenario, args.grid, sets=_parse_set(args.set), seeds=args.seeds,
                      allocators=args.allocator,
                      progress=_points_progress("validating", quiet or not sys.stderr.isatty()))
    out = Path(args.out) if args.out else Path("runs") / f"{plan.name}-sweep"
    check_writable(out)
    _resume_rows(out, plan)  # another sweep's folder: fail before starting a cluster
    from distributed import Client

    with _Interrupt() as stop, contextlib.ExitStack() as stack:
        if args.scheduler:
            try:
                client = stack.enter_context(Client(args.scheduler, timeout="10s"))
            except (OSError, TimeoutError) as exc:
                raise MasterHelperError(f"--scheduler {args.scheduler!r}: cannot connect "
                                        f"({_one_line(str(exc)) or type(exc).__name__})") from None
        else:
            cluster = stack.enter_context(local_cluster(args.workers or os.cpu_count() or 1))
            client = stack.enter_context(Client(cluster))
        workers = len(client.scheduler_info().get("workers", {}))
        if not quiet:
            print(f"sweep: {len(plan.points)} points on {workers} Dask worker(s) at "
                  f"{client.scheduler_info().get('address')}", file=sys.stderr)
        result = sweep(args.scenario, args.grid, client=client, out_dir=out, plan=plan,
                       progress=_points_progress(f"{plan.name} sweep", quiet),
                       should_stop=lambda: stop.flag, command=_command(args))
    names = ", ".join(f.name for f in result.files)
    print(f"sweep: {len(result.rows)} of {len(plan.points)} points in {result.out_dir}/ "
          f"({result.computed} computed now, {result.reused} reused) in "
          f"{result.wall_time_s:.1f} s on {workers} worker(s); {result.incomplete} stopped "
          f"early or failed (see complete, stop_reason)")
    print(f"results in {result.out_dir}/: {names}")
    if result.interrupted:
        print(f"masterhelper: sweep stopped early: interrupted; {len(result.rows)} finished "
              "point(s) kept; run the same command again to resume", file=sys.stderr)
        return 1
    return 0

"""A sweep's results: results.csv's rows (written whole, read back to resume),
what a finished Dask future becomes, and the versions recorded in sweep.json."""

from __future__ import annotations

import csv
import io
import json
import os
import platform
from dataclasses import dataclass, field
from pathlib import Path

from .outputs import OutputError
from .sweep_plan import Plan, Point, cell
from .sweep_point import one_line

#: Columns every row has, after the swept keys.
POINT_COLUMNS = ("seed", "allocator", "complete", "stop_reason", "wall_time_s", "worker")

#: stop_reason prefix of a point lost with its workers (recomputed on resume).
LOST = "worker lost: "


def csv_bytes(rows: list[dict[str, str]], leading: list[str]) -> bytes:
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


def row_of(future, point: Point, keys: list[str]) -> dict[str, str]:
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
        out = {"complete": False, "stop_reason": one_line((LOST if lost else "") + reason)}
    row.update({k: out.get(k, "") for k in POINT_COLUMNS if k != "seed"})
    row["allocator"] = point.allocator
    row.update({k: v for k, v in out.items() if k not in row})
    return {k: cell(v) for k, v in row.items()}


def versions() -> dict:
    from importlib import metadata

    out = {"python": platform.python_version(), "platform": platform.platform()}
    for dist in ("masterhelper", "pin", "numpy", "dask", "distributed", "matplotlib"):
        try:
            out[dist] = metadata.version(dist)
        except metadata.PackageNotFoundError:
            out[dist] = None
    return out


def resume_rows(out: Path, plan: Plan) -> list[dict[str, str]]:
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

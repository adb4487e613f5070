"""One point of a sweep: a full run in a temporary folder, kept as a flat row."""

from __future__ import annotations

import os
import tempfile
import time
from pathlib import Path

from ..errors import MasterHelperError
from ..motion.planning import plan_once
from .runner import run
from .scenario import load

_SUMMARY_COLUMNS_SKIPPED = ("scenario", "allocator", "complete", "stop_reason", "wall_time_s")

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
    start = time.perf_counter()
    try:
        sc = load(scenario, overrides)
        # Points that share a reference (plant, allocator, payload keys) plan it once
        # per worker process.
        with tempfile.TemporaryDirectory(prefix="masterhelper-point-") as tmp, plan_once():
            summary = run(sc, Path(tmp) / "run", allocator, plots=False, replay=False).summary
    except MasterHelperError as exc:
        return {"allocator": allocator or "", "complete": False,
                "stop_reason": one_line(f"{type(exc).__name__}: {exc}"),
                "wall_time_s": time.perf_counter() - start}
    row = {"allocator": summary["allocator"], "complete": bool(summary["complete"]),
           "stop_reason": summary.get("stop_reason", ""),
           "wall_time_s": time.perf_counter() - start}
    row.update(flatten({k: v for k, v in summary.items() if k not in _SUMMARY_COLUMNS_SKIPPED}))
    return row


def task(scenario: str, overrides: dict, allocator: str) -> dict:
    """The Dask task of one point: :func:`run_point` and the worker that ran it."""
    from distributed import get_worker

    row = run_point(scenario, overrides, allocator)
    row["worker"] = get_worker().address
    return row


def one_line(text: str) -> str:
    return " ".join(text.split())

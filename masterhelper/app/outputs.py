"""Run outputs: summary.json, log.npz, and folders that appear whole or not at all.

Every file is written to a temporary name and renamed into place; a run's
folder is assembled under a temporary name beside its destination and renamed
when complete, so a reader never sees half a result.
"""

from __future__ import annotations

import contextlib
import io
import json
import os
import shutil
import tempfile
import zipfile
from collections.abc import Iterator
from pathlib import Path

import numpy as np

from ..errors import MasterHelperError
from ..model.team import Team
from ..sim.log import Log
from .internal import internal_summary


class OutputError(MasterHelperError):
    """An output folder or file that cannot be written."""

    def __init__(self, path: str, reason: str):
        self.path, self.reason = path, reason
        super().__init__(f"output {path!r}: {reason}")


# ------------------------------------------------------------ atomic writes
def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


def _publish_mode(path: str | os.PathLike, directory: bool = False) -> None:
    """Give a temporary file or folder the mode a plain open()/mkdir() would
    (mkstemp/mkdtemp make them private)."""
    os.chmod(path, (0o777 if directory else 0o666) & ~_umask())


def write_bytes(path: str | os.PathLike, data: bytes) -> Path:
    """Write ``data`` to ``path`` through a temporary file and a rename."""
    path = Path(path)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    try:
        with os.fdopen(fd, "wb") as fh:
            fh.write(data)
        _publish_mode(tmp)
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(OSError):
            os.unlink(tmp)
        raise
    return path


def write_json(path: str | os.PathLike, obj) -> Path:
    """Write ``obj`` as indented JSON, atomically."""
    return write_bytes(path, (json.dumps(obj, indent=2) + "\n").encode())


def check_writable(dest: str | os.PathLike, *, create: bool = False,
                   folder: bool = True) -> Path:
    """The destination's parent folder; fails early if it cannot be created or written.

    The check creates the missing parents and a probe folder in the parent (a
    permission test that also holds for root and read-only file systems), and
    removes what it created unless ``create``.

    Args:
        dest: The folder (or, with ``folder=False``, the file) to be written.
        create: Keep the parent folders created.
        folder: ``dest`` is to be a folder (else a file).
    """
    dest = Path(dest)
    parent = dest.resolve().parent
    missing = []
    existing = parent
    while not existing.exists() and existing != existing.parent:
        missing.append(existing)
        existing = existing.parent
    if not existing.is_dir():
        raise OutputError(str(dest), f"{str(existing)!r} is a file, not a folder")
    if folder and dest.exists() and not dest.is_dir():
        raise OutputError(str(dest), "exists and is not a folder")
    if not folder and dest.is_dir():
        raise OutputError(str(dest), "is a folder, not a file")
    try:
        parent.mkdir(parents=True, exist_ok=True)
        os.rmdir(tempfile.mkdtemp(prefix=f".{dest.name}.", suffix=".probe", dir=parent))
    except OSError as exc:
        what = "create the parent folder" if missing else f"write in {str(parent)!r}"
        raise OutputError(str(dest), f"cannot {what}: {exc.strerror}") from None
    finally:
        if not create:
            for p in missing:  # deepest first
                with contextlib.suppress(OSError):
                    p.rmdir()
    return parent


def check_fresh(dest: str | os.PathLike, overwrite: bool) -> None:
    """Refuse to replace results: ``dest`` must not be a folder holding files,
    unless ``overwrite``.

    Raises:
        OutputError: ``dest`` holds files and ``overwrite`` is False.
    """
    dest = Path(dest)
    if overwrite or not dest.is_dir():
        return
    held = sorted(p.name for p in dest.iterdir() if not p.name.startswith("."))
    if held:
        shown = ", ".join(held[:4]) + (", ..." if len(held) > 4 else "")
        raise OutputError(str(dest), f"already holds results ({shown}); give --overwrite to "
                          "replace them, or another --out")


@contextlib.contextmanager
def staged_dir(dest: str | os.PathLike) -> Iterator[Path]:
    """A temporary folder that replaces ``dest`` when the block ends normally.

    On an exception the temporary folder is removed and ``dest`` is untouched.
    """
    dest = Path(dest)
    parent = check_writable(dest, create=True)
    tmp = Path(tempfile.mkdtemp(prefix=f".{dest.name}.", suffix=".tmp", dir=parent))
    _publish_mode(tmp, directory=True)
    try:
        yield tmp
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    old = None
    if dest.exists():
        old = Path(tempfile.mkdtemp(prefix=f".{dest.name}.", suffix=".old", dir=parent))
        os.replace(dest, old / dest.name)
    os.replace(tmp, dest)
    if old is not None:
        shutil.rmtree(old, ignore_errors=True)


# ----------------------------------------------------------------- summary
def summarize(*, scenario: str, allocator: str, team: Team, log: Log, control_dt: float,
              sim_dt: float, wall_time_s: float, squeeze_N=None,
              wrench_source: str = "plant") -> dict:
    """The run's summary.json content.

    Torques are reported in the coordinates each arm's limits use; the limit
    violation is that of the commanded torques or of those the plant reports it
    applied, whichever is larger; internal forces as
    :func:`masterhelper.app.internal.internal_summary` says (``squeeze_N``: the
    commanded squeeze, per member [N], or None; ``wrench_source``: where the log's
    wrenches come from, a key of :data:`masterhelper.app.internal.WRENCH_SOURCES`).
    """
    arms = []
    for i, arm in enumerate(team.arms):
        applied = log.tau_limited[i]
        required = log.required_limited[i]
        violation = 0.0
        if arm.torque_limit is not None and len(applied):
            by_plant = log.applied[i] @ arm.limit_map.T if log.applied else applied
            violation = float(max(0.0, np.max(np.abs(applied) - arm.torque_limit),
                                  np.max(np.abs(by_plant) - arm.torque_limit)))
        arms.append({
            "name": arm.name,
            "role": "master" if i == 0 else "helper",
            "torque_limit": None if arm.torque_limit is None else _floats(arm.torque_limit),
            "peak_abs_torque": _floats(_peak(applied, arm.nv)),
            "peak_abs_required_torque": _floats(_peak(required, arm.nv)),
            "saturated_time_s": _floats(log.saturated[i].sum(axis=0) * control_dt),
            "max_limit_violation": violation,
        })
    effort = sum(float(np.sum(t * t)) for t in log.tau) * control_dt
    return {
        "scenario": scenario,
        "allocator": allocator,
        "complete": bool(log.complete),
        "duration_s": float(len(log.t) * control_dt),
        "control_dt_s": float(control_dt),
        "sim_dt_s": float(sim_dt),
        "wall_time_s": float(wall_time_s),
        "arms": arms,
        "tracking": {
            "max_position_error_m": _max(log.position_error),
            "max_orientation_error_rad": _max(log.orientation_error),
            "rms_position_error_m": float(np.sqrt(np.mean(log.position_error**2)))
            if len(log.t) else 0.0,
        },
        "constraint": {
            "max_position_residual_m": _max(log.residual_position),
            "max_orientation_residual_rad": _max(log.residual_orientation),
        },
        **internal_summary(team, log, squeeze_N, wrench_source),
        "unmet_deficit": {"max_norm": _max(log.unmet)},
        "sum_sq_torque": effort,
    }


def _peak(x: np.ndarray, n: int) -> np.ndarray:
    return np.abs(x).max(axis=0) if len(x) else np.zeros(n)


def _max(x: np.ndarray) -> float:
    return float(np.max(x)) if len(x) else 0.0


def _floats(x) -> list[float]:
    return [float(v) for v in np.asarray(x).reshape(-1)]


# --------------------------------------------------------------------- log
def save_log(path: str | os.PathLike, log: Log, team: Team, *, scenario_path: str,
             allocator: str) -> Path:
    """Write the log as a compressed .npz, atomically.

    Keys: ``t``, per arm ``<name>/q``, ``/v``, ``/q_d``, ``/tau``, ``/applied``, ``/required``,
    ``/zero_payload``, ``/deficit``, ``/tau_limited``, ``/required_limited``,
    ``/saturated``, ``/handed_on`` (the wrench the arm hands on, at the next tool),
    and team-wide ``object_error`` (N, 6) (the pose error the next two are norms of),
    ``position_error``, ``orientation_error``,
    ``residual_position``, ``residual_orientation``, ``wrenches`` (N, m, dim),
    ``force_imbalance``, ``torque_imbalance`` (load sharing,
    :func:`masterhelper.sim.log.load_share_norms`),
    ``tensions`` (N, n_members) (virtual-linkage member tensions [N]),
    ``squeeze`` (N, n_members) (the model's tension with the commanded squeeze [N];
    the plant's are ``tensions``),
    ``unmet``, ``object_poses`` (N, 4, 4), the sensors' readings and truths and
    the object feedback's arrays where a run has them (:attr:`Log.sensors`), the
    time scaling's ``time_scaling/s``, ``/ds``, ``/dds`` where it ran (:attr:`Log.timing`), plus
    ``meta`` (JSON text: scenario path,
    allocator, arm names, member names ``members`` in the tension columns' order,
    completeness).
    """
    arrays = {"t": log.t}
    per_arm = ("q", "v", "q_d", "tau", "applied", "required", "zero_payload", "deficit",
               "tau_limited", "required_limited", "saturated", "handed_on")
    for i, arm in enumerate(team.arms):
        for key in per_arm:
            if getattr(log, key):
                arrays[f"{arm.name}/{key}"] = getattr(log, key)[i]
    for key in ("position_error", "orientation_error", "residual_position",
                "residual_orientation", "wrenches", "force_imbalance", "torque_imbalance",
                "unmet", "object_poses"):
        arrays[key] = getattr(log, key)
    n = len(log.t)
    if log.object_error is not None:
        arrays["object_error"] = log.object_error
    for key in ("tensions", "squeeze"):
        value = getattr(log, key)
        arrays[key] = value if value is not None else np.zeros((n, 0))
    arrays.update(log.sensors)
    arrays.update(log.timing)
    meta = {"scenario_path": str(scenario_path), "allocator": allocator,
            "arms": [a.name for a in team.arms], "members": list(log.members),
            "complete": bool(log.complete),
            "stop_reason": log.stop_reason}
    arrays["meta"] = np.array(json.dumps(meta))
    buf = io.BytesIO()
    np.savez_compressed(buf, **arrays)
    return write_bytes(path, buf.getvalue())


def load_log(path: str | os.PathLike) -> tuple[dict, dict[str, np.ndarray]]:
    """``(meta, arrays)`` of a saved log."""
    path = Path(path)
    if not path.is_file():
        raise OutputError(str(path), "no such log file (run `masterhelper run` first)")
    try:
        with np.load(path, allow_pickle=False) as data:
            arrays = {k: data[k] for k in data.files}
        meta = json.loads(str(arrays.pop("meta")))
    except (OSError, ValueError, KeyError, zipfile.BadZipFile) as exc:
        why = "not an .npz archive" if not zipfile.is_zipfile(path) else \
            f"{type(exc).__name__}: {str(exc).splitlines()[0] if str(exc) else 'unreadable'}"
        raise OutputError(str(path), f"not a run log ({why})") from None
    return meta, arrays

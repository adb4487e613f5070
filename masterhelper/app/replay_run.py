"""The ``replay`` command's work: a finished run's folder to its page, still or live view.

:func:`load_view` reads ``DIR/log.npz`` (and ``DIR/summary.json`` for the
plant) and reloads the run's scenario for its team; :func:`replay_duration` is
the span ``--at`` may name; :func:`write_still` writes the page to a temporary
folder and renders it at one instant (:mod:`masterhelper.app.replay_still`).
"""

from __future__ import annotations

import json
import os
import tempfile
from pathlib import Path

from ..errors import MasterHelperError
from .outputs import OutputError, load_log
from .replay import RunView, write_run_replay
from .replay_still import render_still
from .replay_story import run_arrays


def load_view(run_dir: str | os.PathLike) -> RunView:
    """The run in ``run_dir`` (a ``masterhelper run`` output folder) as the replay shows it.

    Raises:
        OutputError: no folder, or no readable ``log.npz`` in it.
        MasterHelperError: the scenario's arms no longer match the log's.
    """
    from .scenario import load

    run_dir = Path(run_dir)
    if not run_dir.is_dir():
        raise OutputError(str(run_dir), "no such run folder")
    meta, arrays = load_log(run_dir / "log.npz")
    sc = load(meta["scenario_path"])
    names = [a.name for a in sc.team.arms]
    if names != meta["arms"]:
        raise MasterHelperError(f"{run_dir}: the log's arms {meta['arms']} no longer match "
                                f"the scenario's {names}")
    if arrays["t"].size == 0:
        raise OutputError(str(run_dir / "log.npz"), "the log has no step to replay")
    plant = sc.plant.engine
    summary = run_dir / "summary.json"
    if summary.is_file():
        try:
            plant = json.loads(summary.read_text())["plant"]["engine"]
        except (OSError, ValueError, KeyError, TypeError):
            pass
    return RunView(sc.team, run_arrays(sc.team, arrays), sc.name, meta.get("allocator", "?"),
                   plant, control_dt=sc.control_dt)


def replay_duration(view: RunView) -> float:
    """How long the run lasts [s]: from its first sample to the end of its last step."""
    t = view.run.t
    dt = view.control_dt or (float(t[1] - t[0]) if t.size > 1 else 0.0)
    return float(t[-1] - t[0]) + dt


def write_still(view: RunView, at: float, png: str | os.PathLike,
                html: str | os.PathLike | None = None) -> Path:
    """Render the run's page paused at ``at`` [s] to ``png``; the page goes to ``html``,
    or to a temporary folder (removed) if None."""
    if html is not None:
        page = write_run_replay(html, [view])
        return render_still(page, at, png)
    with tempfile.TemporaryDirectory(prefix="masterhelper-still-") as tmp:
        page = write_run_replay(Path(tmp) / "replay.html", [view])
        return render_still(page, at, png)

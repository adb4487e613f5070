"""``masterhelper retime``'s report: every allocator's fastest timing of one path, as
``retime.json``, ``retime.png`` and a console table (the method is :mod:`.retime`,
the command line :mod:`masterhelper.cli.retime`)."""

from __future__ import annotations

import io
import math
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..control.allocator import allocator_names
from ..errors import MasterHelperError, close_matches
from ..motion.path_table import plan_path
from .outputs import write_bytes
from .retime import DEFAULT_GRID, DEFAULT_MARGIN, Retime, retime
from .retime_proof import position_crossings
from .scenario import Scenario

#: ``--grid`` bounds (points along s).
GRID_RANGE = (5, 2001)
#: ``--margin`` must lie in [0, MAX_MARGIN).
MAX_MARGIN = 0.5


class RetimeOptionError(MasterHelperError):
    """A ``retime`` option that cannot be used (``--allocators``, ``--grid``, ``--margin``)."""

    def __init__(self, option: str, value: object, reason: str):
        self.option, self.value, self.reason = option, value, reason
        super().__init__(f"{option} {value!r}: {reason}")


def check_options(allocators: Sequence[str] | None, grid: int, margin: float,
                  default: str) -> list[str]:
    """The allocators to retime (``["all"]``: every registered one; none: ``default``),
    with ``grid`` and ``margin`` checked.

    Raises:
        RetimeOptionError: an unknown allocator (with the closest name), a grid or a
            margin out of range.
    """
    known = allocator_names()
    if not GRID_RANGE[0] <= grid <= GRID_RANGE[1]:
        raise RetimeOptionError("--grid", grid, f"expected {GRID_RANGE[0]} to {GRID_RANGE[1]} "
                                "points along the path")
    if not (math.isfinite(margin) and 0.0 <= margin < MAX_MARGIN):
        raise RetimeOptionError("--margin", margin, f"expected 0 <= margin < {MAX_MARGIN} "
                                "(a fraction of every limit)")
    if not allocators:
        return [default]
    if list(allocators) == ["all"]:
        return list(known)
    out = []
    for n in allocators:
        if n not in known:
            hint = close_matches(n, (*known, "all"))
            sug = f"did you mean {hint[0]!r}?" if hint else f"expected one of {', '.join(known)}"
            raise RetimeOptionError("--allocators", n, f"unknown allocator; {sug} (or \"all\")")
        if n not in out:
            out.append(n)
    return out


@dataclass
class RetimeReport:
    """What ``masterhelper retime`` computed."""

    scenario: str
    file_duration_s: float
    mass_kg: float
    results: dict[str, Retime]
    grid: int
    margin: float
    wall_time_s: float = 0.0
    #: The path's joint position limit crossings (no timing removes them).
    position_crossings: list = field(default_factory=list)
    #: The file's own timing as ṡ(s): ``(s, ṡ)`` at 400 instants.
    file_profile: tuple[np.ndarray, np.ndarray] | None = None
    #: Ctrl-C or SIGTERM came before every allocator was retimed.
    interrupted: bool = False

    def as_json(self) -> dict:
        return {"scenario": self.scenario, "file_duration_s": self.file_duration_s,
                "payload_mass_kg": self.mass_kg, "grid_points": self.grid,
                "margin": self.margin,
                "allocators": {n: r.as_json() for n, r in self.results.items()},
                "position_limits": [c.as_json() for c in self.position_crossings],
                "interrupted": self.interrupted, "wall_time_s": self.wall_time_s}


def evaluate(scenario: Scenario, allocators: Sequence[str], *, grid: int = DEFAULT_GRID,
             margin: float = DEFAULT_MARGIN,
             should_stop: Callable[[], bool] | None = None) -> RetimeReport:
    """Every allocator's fastest timing of the scenario's path (one path table for all).

    Args:
        scenario: The scenario (path, team, payload, control rate).
        allocators: Names (checked: :func:`check_options`).
        grid: Grid points along s.
        margin: Torque and velocity limits are kept scaled by ``1 - margin``.
        should_stop: Polled before each allocator; once True the rest are skipped
            (``interrupted`` is set and what was computed is kept).
    """
    start = time.perf_counter()
    table = plan_path(scenario.team, scenario.trajectory, np.linspace(0.0, 1.0, grid))
    results, interrupted = {}, False
    for a in allocators:
        if should_stop is not None and should_stop():
            interrupted = True
            break
        results[a] = retime(scenario, a, margin=margin, table=table)
    traj = scenario.trajectory
    ts = np.linspace(0.0, traj.duration, 400)
    prof = np.array([traj.timing.at(float(t))[:2] for t in ts])
    return RetimeReport(scenario.name, float(traj.duration), float(scenario.team.payload.mass),
                        results, grid, margin, time.perf_counter() - start,
                        position_crossings(scenario, traj), (prof[:, 0], prof[:, 1]),
                        interrupted)


def format_table(report: RetimeReport) -> str:
    """The fastest durations as a table a person can read."""
    lines = [f"{report.scenario}: fastest timing of the path at {report.mass_kg:g} kg "
             f"(file: {report.file_duration_s:g} s; limits kept with a "
             f"{100 * report.margin:g} % margin, {report.grid} grid points)",
             f"  {'allocator':<16} {'fastest [s]':>11} {'vs file':>8}  "
             f"{'limiting (what fails 3 % faster)':<48} proven"]
    for name, r in report.results.items():
        if r.duration_s is None or not r.proven:
            lines.append(f"  {name:<16} {'—':>11} {'—':>8}  {r.failure()}")
            continue
        ratio = report.file_duration_s / r.duration_s
        lim = "—" if r.limiting is None else r.limiting.describe()
        lines.append(f"  {name:<16} {r.duration_s:>11.4f} {ratio:>7.2f}x  {lim:<48} "
                     f"yes ({r.rounds} round{'s' if r.rounds != 1 else ''})")
        lines += [f"  {'':<16} {note}" for note in r.notes]
    for c in report.position_crossings:
        lines.append(f"  the path crosses a position limit (no timing removes it): "
                     f"{c.describe()}")
    return "\n".join(lines)


def write_plot(path: Path, report: RetimeReport) -> Path:
    """``retime.png``: each allocator's ṡ(s) against its limit curve (the largest ṡ its
    torques and the velocity limits allow at each s), and the file's own timing."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=(8.5, 4.8))
    FigureCanvasAgg(fig)
    ax = fig.subplots()
    top = 0.0
    for i, (name, r) in enumerate(report.results.items()):
        color = f"C{i % 10}"
        if r.sd is None:
            continue
        ax.plot(r.ss, r.sd, color=color, lw=1.6, label=f"{name}: {r.duration_s:.3f} s")
        ax.plot(r.ss, r.limit_sd, color=color, lw=0.9, ls="--")
        top = max(top, float(np.max(r.sd)))
    if report.file_profile is not None:
        s, sd = report.file_profile
        ax.plot(s, sd, color="k", lw=1.2, ls=":",
                label=f"file's timing: {report.file_duration_s:g} s")
        top = max(top, float(np.max(sd)))
    ax.set_ylim(0.0, 1.6 * top if top > 0 else 1.0)
    ax.set_xlim(0.0, 1.0)
    ax.set_xlabel("path parameter s")
    ax.set_ylabel("path speed ṡ [1/s]")
    ax.set_title(f"{report.scenario} at {report.mass_kg:g} kg: fastest ṡ(s) per allocator "
                 "(dashed: its limit curve)", fontsize=10)
    ax.legend(fontsize=8, loc="upper right")
    fig.tight_layout()
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=110)
    return write_bytes(path, buf.getvalue())

"""Figures of a run, after Gao & Cheng (1991), Figs. 7-9.

:func:`write_plots` turns a :class:`~masterhelper.simulator.Log` into PNG files:

* ``master_torques.png`` (Fig. 7): per master joint, the applied and the
  required torque against the limits, clipped intervals shaded;
* ``helper_torques.png`` (Fig. 8): per helper joint, the applied torque and the
  helper's own zero-payload torque; the gap between them is the help it gives;
* ``tracking.png`` (Fig. 9): the object's position and orientation errors, and
  the tool-grasp constraint residual;
* ``loads.png``: each virtual-linkage member's tension over time (positive:
  the arms pull the object apart; negative: they squeeze it), the load-share
  imbalance (each arm's wrench at O minus an equal share: unequal sharing, not
  squeezing), and the unmet torque.

Torques are drawn in the coordinates each arm's limits use (``Arm.limit_map``:
joint torques, or absolute-angle torques as in the paper). Figures are built
with the object-oriented API on the Agg canvas (no pyplot, no display, no
global state) and each file is written atomically.

The axes helpers the figures share are :mod:`masterhelper.figures`.
"""

from __future__ import annotations

import os
from collections.abc import Sequence
from pathlib import Path

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure
from matplotlib.lines import Line2D
from matplotlib.patches import Patch

from ..errors import ShapeError
from ..figures import (
    HEAD_HEIGHT,
    ROW_HEIGHT,
    WIDTH,
    auto_scale,
    column,
    finish_time_axis,
    heading,
    note,
    png_bytes,
    set_time_limits,
    titled,
)
from ..model.team import Team
from ..sim.log import Log
from .outputs import write_bytes


def save(fig: Figure, path: Path) -> Path:
    """Write ``fig`` to ``path`` atomically (rendered in memory, then renamed in)."""
    return write_bytes(path, png_bytes(fig))

#: Up to this many helpers, the helper figure is a grid (a column per helper, a
#: row per joint); with more, one row per helper with its joints overlaid.
MAX_GRID_HELPERS = 3
#: An unmet torque norm below this [N m] is round-off: the team met the demand.
UNMET_ROUNDOFF = 1e-6


APPLIED = dict(color="C0", lw=1.8)
REQUIRED = dict(color="C3", lw=1.2, ls="--")
ZERO_PAYLOAD = dict(color="0.35", lw=1.2, ls="--")
LIMIT = dict(color="k", lw=0.9, ls=":")
SATURATED = dict(color="C1", alpha=0.18, lw=0)
HELP = dict(color="C2", alpha=0.25, lw=0)
ONSET = dict(color="0.15", lw=0.9, ls="-.")
#: At most this many master saturation onsets are marked on the helper figure.
MAX_ONSETS = 6


def write_plots(log: Log, team: Team, out_dir: str | os.PathLike, *,
                title: str = "") -> list[Path]:
    """Write the run's figures as PNG files.

    Args:
        log: The run's log (per-arm lists in cascade order, arm 0 the master).
        team: The team that produced it (names, limits, limit coordinates).
        out_dir: Folder to write into; created if missing.
        title: Prefix of every figure's title, e.g. ``"paper - master-helper"``.

    Returns:
        The written files: ``master_torques.png``, ``helper_torques.png`` (only
        if the team has helpers), ``tracking.png`` and ``loads.png``.

    Raises:
        ShapeError: the log does not hold one entry per arm of the team.
    """
    if len(log.tau) != team.m:
        raise ShapeError("log.tau", (team.m,), (len(log.tau),))
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    head = title.strip()
    if not log.complete:
        head = f"{head} (run stopped: {log.stop_reason})" if head else \
            f"run stopped: {log.stop_reason}"
    figures = [("master_torques.png", _master_figure(log, team, head))]
    if team.m > 1:
        figures.append(("helper_torques.png", _helper_figure(log, team, head)))
    figures.append(("tracking.png", _tracking_figure(log, head)))
    figures.append(("loads.png", _loads_figure(log, head)))
    paths = []
    for name, fig in figures:
        paths.append(save(fig, out / name))
    return paths


# ------------------------------------------------------------------ figures
def _master_figure(log: Log, team: Team, head: str) -> Figure:
    arm = team.arms[0]
    t = log.t
    fig, axes = column(arm.nv)
    for j, ax in enumerate(axes):
        saturated = log.saturated[0][:, j]
        _shade(ax, t, saturated)
        ax.plot(t, log.tau_limited[0][:, j], **APPLIED)
        ax.plot(t, log.required_limited[0][:, j], **REQUIRED, zorder=3)
        _limits(ax, arm.torque_limit, j, LIMIT)
        ax.set_ylabel(_tau_label(arm.limit_coordinates, j))
        if arm.torque_limit is not None:
            note(ax, _saturation_text(t, saturated))
    finish_time_axis(axes, t)
    handles = [Line2D([], [], **APPLIED, label="applied"),
               Line2D([], [], **REQUIRED, label="required (carrying the object alone)")]
    if arm.torque_limit is not None:
        handles += [Line2D([], [], **LIMIT, label="± limit"),
                    Patch(**SATURATED, label="at the limit (clipped)")]
    fig.legend(handles=handles, loc="outside lower center", ncol=len(handles), frameon=False)
    fig.suptitle(titled(head, f"master arm '{arm.name}': torques "
                               f"{_coordinates(arm.limit_coordinates)} against its limits"))
    return fig


def _helper_figure(log: Log, team: Team, head: str) -> Figure:
    helpers = list(range(1, team.m))
    if len(helpers) <= MAX_GRID_HELPERS:
        fig = _helper_grid(log, team, helpers)
    else:
        fig = _helper_rows(log, team, helpers)
    fig.suptitle(titled(head, "helpers: applied torque and own zero-payload torque; "
                              "the gap is the help given"))
    return fig


def _helper_grid(log: Log, team: Team, helpers: Sequence[int]) -> Figure:
    """A column per helper, a row per joint."""
    t = log.t
    rows, cols = max(team.arms[i].nv for i in helpers), len(helpers)
    fig = Figure(figsize=(max(WIDTH, 4.3 * cols), HEAD_HEIGHT + ROW_HEIGHT * rows),
                 layout="constrained")
    FigureCanvasAgg(fig)
    grid = fig.subplots(rows, cols, sharex=True, squeeze=False)
    any_limit = False
    for c, i in enumerate(helpers):
        arm = team.arms[i]
        tau, own = log.tau_limited[i], _in_limit_coordinates(arm, log.zero_payload[i])
        for j in range(rows):
            ax = grid[j, c]
            if j >= arm.nv:
                ax.set_visible(False)
                continue
            if arm.torque_limit is not None:
                any_limit = True
                _shade(ax, t, log.saturated[i][:, j])
                _limits(ax, arm.torque_limit, j, LIMIT)
                if log.saturated[i][:, j].any():
                    ax.plot(t, log.required_limited[i][:, j], **REQUIRED, zorder=3)
            ax.fill_between(t, own[:, j], tau[:, j], **HELP)
            ax.plot(t, tau[:, j], **APPLIED)
            ax.plot(t, own[:, j], **ZERO_PAYLOAD, zorder=3)
            ax.set_ylabel(_tau_label(arm.limit_coordinates, j))
            note(ax, f"max help {np.abs(tau[:, j] - own[:, j]).max(initial=0.0):.3g} N m")
            ax.grid(alpha=0.3)
        heading(grid[0, c], f"helper {c + 1}: '{arm.name}'")
        grid[arm.nv - 1, c].set_xlabel("t [s]")
        grid[arm.nv - 1, c].xaxis.set_tick_params(labelbottom=True)
    set_time_limits(grid.ravel(), t)
    handles = [Line2D([], [], **APPLIED, label="applied"),
               Line2D([], [], **ZERO_PAYLOAD, label="own zero-payload torque"),
               Patch(**HELP, label="help (the deficit handed on)")]
    if _mark_master_onsets(log, team, [ax for ax in grid.ravel() if ax.get_visible()],
                           grid[0, 0]):
        handles.append(Line2D([], [], **ONSET, label="a master joint reaches its limit"))
    if any_limit:
        handles += [Line2D([], [], **REQUIRED, label="required"),
                    Line2D([], [], **LIMIT, label="± limit"),
                    Patch(**SATURATED, label="at the limit")]
    fig.legend(handles=handles, loc="outside lower center", ncol=min(len(handles), 3),
               frameon=False)
    return fig


def _helper_rows(log: Log, team: Team, helpers: Sequence[int]) -> Figure:
    """A row per helper, its joints overlaid in distinct colours."""
    t = log.t
    n = max(team.arms[i].nv for i in helpers)
    fig, axes = column(len(helpers), width=WIDTH + 1.6, row_height=2.1)
    for ax, i in zip(axes, helpers):
        arm = team.arms[i]
        tau, own = log.tau_limited[i], _in_limit_coordinates(arm, log.zero_payload[i])
        for j in range(arm.nv):
            color = _joint_color(j)
            ax.fill_between(t, own[:, j], tau[:, j], color=color, alpha=0.15, lw=0)
            ax.plot(t, tau[:, j], color=color, lw=1.5)
            ax.plot(t, own[:, j], color=color, lw=1.0, ls="--")
            _limits(ax, arm.torque_limit, j, dict(color=color, lw=0.8, ls=":"))
        ax.set_ylabel(f"'{arm.name}'\n{_tau_label(arm.limit_coordinates, None)}")
        help_ = np.abs(tau - own).max(initial=0.0)
        text = f"max help {help_:.3g} N m"
        if arm.torque_limit is not None and log.saturated[i].any():
            text += f"; at a limit {100 * log.saturated[i].any(axis=1).mean():.0f} % of the time"
        note(ax, text)
    finish_time_axis(axes, t)
    onsets = _mark_master_onsets(log, team, axes, axes[0])
    joints = [Line2D([], [], color=_joint_color(j), lw=1.5, label=f"joint {j + 1}")
              for j in range(n)]
    styles = [Line2D([], [], color="0.3", lw=1.5, label="applied"),
              Line2D([], [], color="0.3", lw=1.0, ls="--", label="own zero-payload"),
              Patch(color="0.3", alpha=0.15, lw=0, label="help"),
              Line2D([], [], color="0.3", lw=0.8, ls=":", label="± limit")]
    if onsets:
        styles.append(Line2D([], [], **ONSET, label="master joint\nreaches its limit"))
    fig.legend(handles=joints + styles, loc="outside right upper", frameon=False)
    return fig


def _mark_master_onsets(log: Log, team: Team, axes, label_ax) -> bool:
    """Vertical lines where a master joint starts to saturate (after t_0), so the
    helpers' share can be read against the master's limits. Skipped if the
    master chatters on and off its limits (more than :data:`MAX_ONSETS`)."""
    t = log.t
    onsets = [(t[a], j) for j in range(team.arms[0].nv)
              for a, _ in _runs(log.saturated[0][:, j]) if a > 0]
    if not onsets or len(onsets) > MAX_ONSETS:
        return False
    coordinates = team.arms[0].limit_coordinates
    for ax in axes:
        for when, _ in onsets:
            ax.axvline(when, **ONSET)
    for when, j in onsets:
        label_ax.annotate(f"master {_tau_label(coordinates, j).split(' ')[0]}", (when, 1.0),
                          xycoords=("data", "axes fraction"), xytext=(3, -3),
                          textcoords="offset points", ha="left", va="top", fontsize=8,
                          color=ONSET["color"])
    return True


def _tracking_figure(log: Log, head: str) -> Figure:
    t = log.t
    fig, (top, bottom) = column(2, row_height=2.6)
    pos_mm, rot_mrad = 1e3 * log.position_error, 1e3 * log.orientation_error
    top.plot(t, pos_mm, color="C0", lw=1.5, label="position error ‖p − p_d‖ [mm]")
    top.plot(t, rot_mrad, color="C3", lw=1.5, ls="--",
             label="orientation error ‖log(R_dᵀR)‖ [mrad]")
    auto_scale(top, pos_mm, rot_mrad)
    top.set_ylabel("object error [mm], [mrad]")
    heading(top, "object tracking error")
    top.legend(loc="lower right", fontsize=8)
    note(top, f"max {_peak(pos_mm):.3g} mm, {_peak(rot_mrad):.3g} mrad")

    bottom.plot(t, log.residual_position, color="C2", lw=1.5)
    auto_scale(bottom, log.residual_position)
    bottom.set_ylabel("constraint residual [m]")
    heading(bottom, "closed-chain residual: largest tool–grasp gap")
    note(bottom, f"max {_peak(log.residual_position):.3g} m "
                  f"(orientation gap max {_peak(log.residual_orientation):.3g} rad)")
    finish_time_axis([top, bottom], t)
    fig.suptitle(titled(head, "object tracking"))
    return fig


def _loads_figure(log: Log, head: str) -> Figure:
    t = log.t
    fig, axes = column(4, row_height=2.0)
    _tension_axes(axes[0], log)
    series = [(log.force_imbalance, "imbalance F [N]", "C0",
               "load share: largest force departure from an equal share over the arms"),
              (log.torque_imbalance, "imbalance T [N m]", "C4",
               "load share: largest torque departure from an equal share"),
              (log.unmet, "unmet torque ‖·‖ [N m]", "C3",
               "torque the team could not supply (norm over all arms)")]
    for ax, (y, label, color, what) in zip(axes[1:], series):
        roundoff = y is log.unmet and _peak(y) < UNMET_ROUNDOFF
        ax.plot(t, y, color=color, lw=0.7 if roundoff else 1.5)
        ax.set_ylabel(label)
        heading(ax, what)
        unit = label[label.index("[") + 1:-1]
        if roundoff:
            note(ax, f"max {_peak(y):.2g} {unit}: round-off, every demand was met")
        else:
            note(ax, f"max {_peak(y):.3g} {unit}")
    auto_scale(axes[3], log.unmet, force_log=True)
    finish_time_axis(axes, t)
    fig.suptitle(titled(head, "internal forces and unmet torque"))
    return fig


#: Members drawn with a legend at most; more are drawn thin, without one.
MAX_LEGEND_MEMBERS = 6


def _tension_axes(ax, log: Log) -> None:
    """Each member's tension (virtual linkage), with the zero line."""
    tensions = log.tensions if log.tensions is not None else np.zeros((len(log.t), 0))
    ax.set_ylabel("tension [N]")
    heading(ax, "virtual-linkage member tension (> 0 pulls apart, < 0 squeezes)")
    if not tensions.shape[1]:
        note(ax, "no members (one grasp, or grasps without a linkage)")
        return
    ax.axhline(0.0, color="0.5", lw=0.8)
    labels = [f"member {x}" for x in log.members] or \
        [f"member {k}" for k in range(tensions.shape[1])]
    many = tensions.shape[1] > MAX_LEGEND_MEMBERS
    for k in range(tensions.shape[1]):
        ax.plot(log.t, tensions[:, k], color=f"C{k % 10}", lw=0.8 if many else 1.5,
                label=labels[k])
    if not many:
        ax.legend(fontsize=7, loc="upper left", ncols=min(3, tensions.shape[1]))
    note(ax, f"range {tensions.min():.3g} … {tensions.max():.3g} N"
          if tensions.size else "no samples")


# ------------------------------------------------------------------ helpers






def _shade(ax, t: np.ndarray, mask: np.ndarray) -> None:
    """Shade the intervals where ``mask`` holds; sample k covers [t_k, t_k + dt)."""
    dt = float(np.median(np.diff(t))) if len(t) > 1 else 0.0
    for start, stop in _runs(mask):
        ax.axvspan(t[start], t[stop - 1] + dt, **SATURATED)


def _runs(mask: np.ndarray) -> list[tuple[int, int]]:
    """``(start, stop)`` index pairs of the runs of True in a 1-D bool array."""
    edges = np.flatnonzero(np.diff(np.concatenate(([0], np.asarray(mask, int), [0]))))
    return list(zip(edges[::2].tolist(), edges[1::2].tolist()))


def _saturation_text(t: np.ndarray, mask: np.ndarray) -> str:
    runs = _runs(mask)
    if not runs:
        return "never at the limit"
    share = f"{100 * np.mean(mask):.0f} % of the time"
    if len(runs) > 3:
        return f"at the limit {share} ({len(runs)} intervals)"
    dt = float(np.median(np.diff(t))) if len(t) > 1 else 0.0
    spans = ", ".join(f"{t[a]:.2f}–{t[b - 1] + dt:.2f} s" for a, b in runs)
    return f"at the limit {spans} ({share})"


def _limits(ax, limit: np.ndarray | None, j: int, style: dict) -> None:
    if limit is not None and np.isfinite(limit[j]):
        ax.axhline(limit[j], **style)
        ax.axhline(-limit[j], **style)


def _in_limit_coordinates(arm, tau: np.ndarray) -> np.ndarray:
    """Joint torques, shape (N, nv), in the arm's limit coordinates."""
    return np.asarray(tau) @ arm.limit_map.T


def _tau_label(coordinates: str, j: int | None) -> str:
    index = "j" if j is None else str(j + 1)
    if coordinates == "absolute":
        return rf"$\tau_{{\mathrm{{abs}},{index}}}$ [N m]"
    return rf"$\tau_{{{index}}}$ [N m]"


def _coordinates(coordinates: str) -> str:
    if coordinates == "absolute":
        return "in absolute link-angle coordinates"
    return "in joint coordinates"


def _joint_color(j: int) -> str:
    return f"C{j % 10}"






def _peak(y: np.ndarray) -> float:
    y = np.asarray(y, float)
    y = y[np.isfinite(y)]
    return float(np.abs(y).max()) if y.size else 0.0








"""sweep.png: a sweep's main metrics over its swept keys."""

from __future__ import annotations

import io
import math
from pathlib import Path

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

from .outputs import write_bytes
from .sweep_plan import Plan, cell

#: Metrics drawn in sweep.png: (column, label).
PLOT_METRICS = (
    ("tracking.max_position_error_m", "max position error [m]"),
    ("unmet_deficit.max_norm", "max unmet torque [N m]"),
    ("internal_wrench.max_tension_N", "max tension (virtual linkage) [N]"),
    ("sum_sq_torque", "effort ∫Σ|τ|² dt [N² m² s]"),
)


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
    grids = plan.grids
    if len(grids) not in (1, 2) or not rows:
        return []
    keys = plan.keys
    axes_vals = [[cell(v) for v in g.values] for g in grids]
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

"""Every allocator on one scenario, side by side: tracking, limits, squeezing, effort, cost.

Each allocator drives the same closed chain along the same reference;
``compare`` writes ``compare.json`` and ``compare.png`` and returns one row each.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from pathlib import Path

import numpy as np

from ..control.allocator import allocator_names
from .outputs import staged_dir, summarize, write_bytes, write_json
from .provenance import provenance
from .replay import RunView, write_run_replay
from .replay_story import pad_run, run_arrays
from .runner import reference_crossings, reference_for, simulator_for
from .scenario import Scenario
from .time_scaling import scaled_reference_for
from .verdict import add_verdict

COLUMNS = [
    ("allocator", "allocator", "{}"),
    ("followed", "followed", "{}"),
    ("max_position_error_m", "max pos err [mm]", "{:.3g}"),
    ("max_limit_violation_Nm", "over limit [N m]", "{:.3g}"),
    ("saturated_time_s", "saturated [s]", "{:.3g}"),
    ("max_tension_N", "tension [N]", "{:.1f}"),
    ("max_compression_N", "compression [N]", "{:.1f}"),
    ("max_internal_moment_Nm", "int. moment [N m]", "{:.1f}"),
    ("max_force_imbalance_N", "load imbalance [N]", "{:.1f}"),
    ("sum_sq_torque", "effort [N² m² s]", "{:.4g}"),
    ("unmet_max_norm_Nm", "unmet [N m]", "{:.3g}"),
    ("us_per_step", "µs/step", "{:.0f}"),
    ("status", "status", "{}"),
]


def compare(scenario: Scenario, out_dir: str | Path, *, allocators=None,
            progress: Callable[[int, int], None] | None = None,
            replay: Sequence[str] | None = None, command: str | None = None
            ) -> tuple[list[dict], list[Path]]:
    """Run each allocator on the scenario; write compare.json and compare.png.

    Args:
        scenario: The scenario.
        out_dir: Folder for compare.json and compare.png (written whole).
        allocators: Names to run; every registered allocator if None.
        progress: Called as ``progress(k, n)`` over every allocator's control steps
            together (one line for the whole comparison); None (or False): none.
        replay: Allocators (two, say) whose runs also go side by side, on one
            timeline, into ``compare_replay.html`` (:func:`side_by_side_views`);
            each is run if ``allocators`` does not hold it.
        command: The command line, recorded in compare.json's ``provenance``.

    Returns:
        ``(rows, files)``: one dict per allocator (keys as in :data:`COLUMNS`, plus
        ``followed_reasons``: the verdict, :mod:`masterhelper.app.verdict`),
        and the files written. A run stopped early (e.g. an infeasible QP) has
        ``status`` saying why; its numbers cover the time before the stop.
    """
    ref = reference_for(scenario)
    planned = reference_crossings(scenario, ref)
    rows, logs = [], {}
    names = list(allocators or allocator_names())
    runs = names + [r for r in (replay or ()) if r not in names]
    for i, name in enumerate(runs):
        report = None
        if progress:
            def report(k: int, n: int, i: int = i) -> None:
                progress(i * n + k, len(runs) * n)
        # control.time_scaling = "online": each allocator's own time-scaled reference
        source = scaled_reference_for(scenario, name) if scenario.time_scaling.active else ref
        log = simulator_for(scenario, name).run(source, progress=report)
        logs[name] = log
        if name not in names:
            continue
        s = summarize(scenario=scenario.name, allocator=name, team=scenario.team, log=log,
                      control_dt=scenario.control_dt, sim_dt=scenario.sim_dt, wall_time_s=0.0,
                      squeeze_N=scenario.squeeze_N)
        if not log.complete:
            s["stop_reason"] = log.stop_reason
        verdict = add_verdict(s, scenario.team, log, tolerance_m=scenario.tolerance_m,
                              unmet_tolerance_Nm=scenario.unmet_tolerance_Nm,
                              on_violation=scenario.on_violation, reference_crossings=planned)
        steps = max(len(log.t), 1)
        rows.append({
            "allocator": name,
            "followed": verdict.followed,
            "followed_reasons": verdict.reasons,
            "max_position_error_m": s["tracking"]["max_position_error_m"],
            "max_limit_violation_Nm": max(a["max_limit_violation"] for a in s["arms"]),
            "saturated_time_s": max(max(a["saturated_time_s"]) for a in s["arms"]),
            **_internal_columns(s),
            "sum_sq_torque": s["sum_sq_torque"],
            "unmet_max_norm_Nm": s["unmet_deficit"]["max_norm"],
            "us_per_step": 1e6 * log.controller_seconds / steps,
            "status": "complete" if log.complete else f"stopped: {log.stop_reason}",
        })
    files = []
    with staged_dir(out_dir) as tmp:
        files.append(write_json(tmp / "compare.json", {
            "scenario": scenario.name, "rows": rows,
            "reference_limits": [c.as_json() for c in planned],
            "provenance": provenance(scenario, command)}))
        files.append(_plot(rows, tmp / "compare.png", scenario.name))
        if replay:
            files.append(write_run_replay(tmp / "compare_replay.html",
                                          side_by_side_views(scenario, {r: logs[r]
                                                                        for r in replay})))
    return rows, [Path(out_dir) / f.name for f in files]


def side_by_side_views(scenario: Scenario, logs: dict) -> list[RunView]:
    """The runs (allocator name -> :class:`~masterhelper.sim.log.Log`) as replay views on
    one timeline (a run that stopped early holds its last pose)."""
    runs = {name: run_arrays(scenario.team, log) for name, log in logs.items()}
    longest = max(runs.values(), key=lambda r: r.t.size).t
    return [RunView(scenario.team, pad_run(run, longest), scenario.name, name,
                    scenario.plant.engine, control_dt=scenario.control_dt)
            for name, run in runs.items()]


def _internal_columns(s: dict) -> dict:
    """A summary's internal forces as compare columns (NaN where the team has no linkage)."""
    w, nan = s["internal_wrench"], float("nan")
    out = {key: w.get(key, nan) for key in ("max_tension_N", "max_compression_N",
                                            "max_internal_moment_Nm")}
    if "max_normal_force_N" in w:
        out["max_normal_force_N"] = w["max_normal_force_N"]
    out["max_force_imbalance_N"] = s["load_share"]["max_force_imbalance_N"]
    out["max_torque_imbalance_Nm"] = s["load_share"]["max_torque_imbalance_Nm"]
    if s["squeeze"]["set_N"] is not None:
        out["squeeze_set_N"] = s["squeeze"]["set_N"]
        out["squeeze_max_deviation_N"] = s["squeeze"]["max_deviation_N"]
    return out


def format_table(rows: list[dict], markdown: bool = False) -> str:
    """The rows as a plain-text (or Markdown) table."""
    head = [c[1] for c in COLUMNS]
    body = []
    for r in rows:
        cells = []
        for key, _, fmt in COLUMNS:
            value = r[key]
            if key == "max_position_error_m":
                value = 1e3 * value
            if key == "followed":
                value = "yes" if value else "NO"
            cells.append(fmt.format(value))
        body.append(cells)
    if markdown:
        lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
        lines += ["| " + " | ".join(c) + " |" for c in body]
        return "\n".join(lines)
    widths = [max(len(h), *(len(c[i]) for c in body)) for i, h in enumerate(head)]
    fmt_row = lambda cells: "  ".join(c.ljust(w) for c, w in zip(cells, widths))  # noqa: E731
    return "\n".join([fmt_row(head)] + [fmt_row(c) for c in body])


def _plot(rows: list[dict], path: Path, title: str) -> Path:
    """Bar charts, one panel per metric, log scale where values span decades."""
    import io

    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    metrics = [("max_position_error_m", "max position error [m]"),
               ("max_tension_N", "max tension (virtual linkage) [N]"),
               ("max_compression_N", "max compression (virtual linkage) [N]"),
               ("max_internal_moment_Nm", "max internal moment (virtual linkage) [N m]"),
               ("sum_sq_torque", "effort ∫Σ|τ|² dt [N² m² s]"),
               ("us_per_step", "controller cost [µs/step]")]
    fig = Figure(figsize=(11, 9.5), dpi=110)
    FigureCanvasAgg(fig)
    names = [r["allocator"] for r in rows]
    colors = ["#1f77b4", "#d62728", "#2ca02c", "#9467bd", "#ff7f0e", "#8c564b"]
    for k, (key, label) in enumerate(metrics):
        ax = fig.add_subplot(3, 2, k + 1)
        values = np.array([r[key] for r in rows], dtype=float)
        ax.bar(range(len(rows)), values, color=colors[: len(rows)])
        ax.set_xticks(range(len(rows)), names, rotation=20, fontsize=8)
        ax.set_title(label, fontsize=10)
        positive = values[values > 0]
        if positive.size and positive.max() / positive.min() > 100:
            ax.set_yscale("log")
        for i, r in enumerate(rows):
            if r["status"] != "complete":
                ax.annotate("stopped", (i, 0), ha="center", va="bottom", fontsize=7,
                            color="black")
        ax.grid(axis="y", alpha=0.3)
    fig.suptitle(f"{title}: allocators side by side", fontsize=12)
    fig.tight_layout()
    buf = io.BytesIO()
    fig.savefig(buf, format="png")
    return write_bytes(path, buf.getvalue())

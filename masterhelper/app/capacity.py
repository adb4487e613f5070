"""What can this team carry: the largest payload mass per allocator, and the best cascade order.

``masterhelper capacity SCENARIO`` answers, for each allocator, how heavy the
payload may be (its rotational inertia scaled with the mass, centre of mass and
shape kept) for the team to follow the scenario's reference with no arm over
its limits and no torque unmet: the capacity is the largest mass up to which
every lighter mass is carried too. No simulation: with exact tracking the state
*is* the reference, where the feedback is zero, so the allocator is evaluated
(``allocate``) on the planned reference states (:func:`runner.reference_for`,
the planner and controller ``run`` uses) and the mass is bisected.

The search is in :mod:`.capacity_search` (the method) and :mod:`.capacity_eval`
(one step at one mass), the best cascade order in :mod:`.order`; this module
evaluates every allocator and writes the report (the command line is
:mod:`masterhelper.cli.capacity`).
"""

from __future__ import annotations

import io
import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..control.allocator import allocator_names
from ..errors import close_matches
from ..model.limits import LimitCrossing, motion_limits
from ..motion.planning import Reference, plan_once
from .assemble import reference_for
from .capacity_eval import (
    LIMIT_TOL,
    TOLERANCE,
    UNMET_TOL,
    CapacityError,
    Evaluator,
    Violation,
    joint_names,
)
from .capacity_search import Capacity, capacity, subsample
from .order import OrderSearch, best_order, reordered, resolve_order
from .outputs import write_bytes
from .scenario import Scenario
from .verdict import capacity_verdict

__all__ = ["LIMIT_TOL", "TOLERANCE", "UNMET_TOL", "Capacity", "CapacityError", "CapacityReport",
           "Evaluator", "OrderSearch", "Violation", "best_order", "capacity", "check_allocators",
           "evaluate", "format_table", "joint_names", "reordered", "resolve_order", "subsample",
           "write_margin_plot"]

@dataclass
class CapacityReport:
    """What ``masterhelper capacity`` computed."""

    scenario: str
    tolerance: float
    order: list[str]
    results: dict[str, Capacity]
    search: OrderSearch | None = None
    wall_time_s: float = 0.0
    files: list[Path] = field(default_factory=list)
    #: The scenario's payload mass [kg] (what ``followed`` is judged at).
    mass_kg: float = 0.0
    #: The planned reference's joint velocity and position limit crossings.
    reference_crossings: list[LimitCrossing] = field(default_factory=list)

    def verdicts(self) -> dict:
        """Per allocator, the predicted verdict of a run at the scenario's mass."""
        out = {}
        for n, c in self.results.items():
            where = "" if c.limiting is None else \
                f"first failing above it at t = {c.limiting.t:.4g} s, {c.limiting.arm}, " \
                f"{c.limiting.joint}"
            out[n] = capacity_verdict(self.mass_kg, c.max_payload_kg, where,
                                      self.reference_crossings)
        return out

    def velocity_crossing(self) -> LimitCrossing | None:
        """The planned reference's first joint velocity limit crossing, if any: the
        limiting cause at the scenario's timing whatever the mass (only a slower
        timing removes it, e.g. ``retime``'s)."""
        crossed = [c for c in self.reference_crossings if c.kind == "velocity"]
        return min(crossed, key=lambda c: c.first_t) if crossed else None

    def as_json(self) -> dict:
        verdicts = self.verdicts()
        fast = self.velocity_crossing()
        cause = None if fast is None else {**fast.as_json(), "kind": "velocity",
                                           "at_any_mass": True}
        out = {"scenario": self.scenario, "tolerance": self.tolerance,
               "scenario_mass_kg": self.mass_kg,
               "allocators": {n: {**c.as_json(), "followed": verdicts[n].followed,
                                  "followed_reasons": verdicts[n].reasons,
                                  "limiting_cause": cause or (
                                      None if c.limiting is None else {
                                          "kind": "torque", "arm": c.limiting.arm,
                                          "joint": c.limiting.joint, "t": c.limiting.t})}
                              for n, c in self.results.items()},
               "reference_limits": [c.as_json() for c in self.reference_crossings],
               "order": list(self.order)}
        if self.search is not None:
            out["order_search"] = self.search.as_json()
        return out


def check_allocators(names: Sequence[str] | None) -> list[str]:
    """The allocators to evaluate: ``names`` checked against the registry, or all.

    Raises:
        CapacityError: an unknown name (with the closest one).
    """
    known = allocator_names()
    if not names:
        return list(known)
    out = []
    for n in names:
        if n not in known:
            hint = close_matches(n, known)
            sug = f"did you mean {hint[0]!r}?" if hint else f"expected one of {', '.join(known)}"
            raise CapacityError("--allocator", n, f"unknown allocator; {sug}")
        if n not in out:
            out.append(n)
    return out


def evaluate(scenario: Scenario, allocators: Sequence[str] | None = None, *,
             order: str | None = None, tolerance: float = TOLERANCE,
             ref: Reference | None = None) -> CapacityReport:
    """Every allocator's capacity on the scenario (the file order, or the best one).

    Args:
        scenario: The scenario.
        allocators: Names; every registered allocator if None.
        order: "auto" to choose the cascade order first (also when the scenario
            says ``control.order = "auto"``); None for the scenario's order.
        tolerance: Relative bisection tolerance.
        ref: The planned reference, if already computed.
    """
    start = time.perf_counter()
    names = check_allocators(allocators)
    if order not in (None, "auto"):
        raise CapacityError("--order", order, "expected \"auto\" (or leave it out for "
                            "the scenario's order)")
    if ref is None:
        with plan_once():
            ref = reference_for(scenario)
    search = None
    if order == "auto" or getattr(scenario, "order_auto", False):
        search = best_order(scenario, ref, tolerance=tolerance)
        chosen = search.best.order
    else:
        chosen = [a.name for a in scenario.team.arms]
    results = {n: capacity(scenario, ref, n, chosen, tolerance=tolerance) for n in names}
    crossings = []
    for i, arm in enumerate(scenario.team.arms):
        crossings += motion_limits(arm, ref.times, ref.q[i], ref.v[i])[1]
    return CapacityReport(scenario.name, tolerance, list(chosen), results, search,
                          time.perf_counter() - start, mass_kg=float(scenario.team.payload.mass),
                          reference_crossings=crossings)


def format_table(report: CapacityReport) -> str:
    """The capacities as a table a person can read."""
    lines = [f"{report.scenario}: payload capacity along the reference, cascade order "
             f"{' > '.join(report.order)} (tolerance {100 * report.tolerance:g} %)",
             f"  {'allocator':<16} {'max payload [kg]':>16}  {'limiting (t, arm, joint)':<44}  "
             f"followed at {report.mass_kg:g} kg",
             ]
    verdicts = report.verdicts()
    for name, c in report.results.items():
        kg = "unbounded" if c.max_payload_kg is None else f"{c.max_payload_kg:.4g}"
        lim = "—" if c.limiting is None else \
            f"t = {c.limiting.t:.3f} s, {c.limiting.arm}, {c.limiting.joint}"
        lines.append(f"  {name:<16} {kg:>16}  {lim:<44}  "
                     f"{'yes' if verdicts[name].followed else 'NO'}")
    for crossing in report.reference_crossings:
        lines.append(f"  the planned reference crosses a limit: {crossing.describe()}")
    fast = report.velocity_crossing()
    if fast is not None:
        lines.append(f"  limiting at this timing, for every allocator and mass: the joint "
                     f"velocity limit of {fast.arm}, {fast.joint} from t = {fast.first_t:.3f} "
                     "s (`masterhelper retime` gives a timing within it)")
    s = report.search
    if s is not None:
        def kg(x):
            return "unbounded" if x is None else f"{x:.4g} kg"
        lines.append(f"  order (master-helper): file {' > '.join(s.file.order)}: "
                     f"{kg(s.file.max_payload_kg)}; auto {' > '.join(s.best.order)}: "
                     f"{kg(s.best.max_payload_kg)} ({s.method}: {s.orders_evaluated} orders, "
                     f"{s.orders_bisected} bisected, {s.evaluations} allocator evaluations, "
                     f"{s.wall_time_s:.1f} s)")
    return "\n".join(lines)


def write_margin_plot(path: Path, report: CapacityReport) -> Path:
    """Each allocator's torque margin along the reference at its capacity: per limited
    arm, ``min_j (limit_j - |tau_j|) / limit_j`` in the limits' coordinates."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    rows = list(report.results.values())
    fig = Figure(figsize=(9.0, 1.3 + 1.9 * len(rows)))
    FigureCanvasAgg(fig)
    axes = fig.subplots(len(rows), 1, sharex=True, squeeze=False)[:, 0]
    for ax, c in zip(axes, rows):
        if c.margins is None:
            ax.text(0.5, 0.5, f"{c.allocator}: no capacity to draw ({c.reason[:90]})",
                    ha="center", va="center", transform=ax.transAxes, fontsize=8)
            ax.set_yticks([])
            continue
        for i, name in enumerate(c.order):
            if np.all(np.isnan(c.margins[i])):
                continue
            ax.plot(c.times, c.margins[i], lw=1.4, label=name)
        if c.limiting is not None:
            ax.axvline(c.limiting.t, color="k", lw=0.8, ls=":")
        ax.axhline(0.0, color="k", lw=0.6)
        ax.set_ylim(-0.05, 1.05)
        ax.set_ylabel("margin", fontsize=8)
        ax.set_title(f"{c.allocator} at its capacity {c.max_payload_kg:.4g} kg "
                     "(dotted: first failure just above)", fontsize=9)
        ax.legend(fontsize=7, loc="upper right")
    axes[-1].set_xlabel("t [s]")
    fig.suptitle(f"{report.scenario}: torque margin min_j (limit - |tau|) / limit per arm, "
                 f"order {' > '.join(report.order)}", fontsize=10)
    # Fixed margins [in] rather than tight_layout (a second full draw: about half
    # the plot's time): room for the y labels, the titles and the x label.
    w, h = fig.get_size_inches()
    fig.subplots_adjust(left=0.7 / w, right=1.0 - 0.15 / w, bottom=0.5 / h,
                        top=1.0 - 0.65 / h, hspace=0.32)
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=110, pil_kwargs={"compress_level": 1})
    return write_bytes(path, buf.getvalue())

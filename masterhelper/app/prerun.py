"""Before a run: would the allocator leave torque unmet on the planned reference?

``run`` evaluates the allocator on every planned reference state, at the
scenario's payload mass, as ``capacity`` does (:class:`~masterhelper.app.capacity_eval.Evaluator`:
each step history-free, feedback zero; the compiled cascade's step for
master-helper). Where torque would be unmet (or over a limit, or the QP
infeasible), the run prints one warning line saying when, which arm and which
joint, and that ``retime`` or online time scaling would help; ``run --strict``
makes it an error before anything is simulated (:class:`UnmetForecast`). With
``control.time_scaling = "online"`` the check is skipped: the scaler itself keeps
the reference within what the team can give.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

from ..errors import InfeasibleAllocation, MasterHelperError
from ..motion.planning import Reference
from .capacity_eval import Evaluator, Violation
from .scenario import Scenario


@dataclass(frozen=True)
class Forecast:
    """The allocator on the planned reference, every instant.

    Attributes:
        scenario: Its name (for the suggested command).
        allocator: The allocator evaluated.
        instants: Instants evaluated.
        seconds: Wall time the evaluation took [s].
        first: The first failing instant (None: every instant carried).
        worst: The failing instant with the largest amount.
        failing: How many instants fail.
        last_t: The last failing instant's time [s].
    """

    scenario: str
    allocator: str
    instants: int
    seconds: float
    first: Violation | None = None
    worst: Violation | None = None
    failing: int = 0
    last_t: float = 0.0

    @property
    def unmet(self) -> bool:
        return self.first is not None

    def line(self) -> str:
        """The warning, in one line."""
        w, f = self.worst, self.first
        where = (f"arm {w.arm!r}, joint {w.joint}" if w.arm is not None
                 else "the allocation is infeasible")
        first = ("" if f is w or f.arm is None or (f.arm, f.joint) == (w.arm, w.joint)
                 else f"; first at arm {f.arm!r}, joint {f.joint}")
        return (f"on the planned reference, {self.allocator} would leave torque {w.kind} from "
                f"t = {f.t:.4g} s to {self.last_t:.4g} s ({self.failing} of {self.instants} "
                f"instants; worst {w.amount:.4g} N m at t = {w.t:.4g} s, {where}{first}): "
                f"`masterhelper retime {self.scenario}` or control.time_scaling = \"online\" "
                "would help")

    def as_json(self) -> dict:
        def one(v: Violation | None):
            return None if v is None else {"t": v.t, "arm": v.arm, "joint": v.joint,
                                           "kind": v.kind, "amount_Nm": v.amount}
        return {"checked": True, "instants": self.instants, "seconds": self.seconds,
                "unmet": self.unmet, "failing_instants": self.failing, "first": one(self.first),
                "worst": one(self.worst), "last_t_s": self.last_t if self.unmet else None}


class UnmetForecast(MasterHelperError):
    """``run --strict``: the planned reference would leave torque unmet (nothing run)."""

    def __init__(self, forecast: Forecast):
        self.forecast = forecast
        super().__init__(f"{forecast.line()} (--strict: not run)")


def forecast(scenario: Scenario, ref: Reference, allocator: str) -> Forecast:
    """Evaluate ``allocator`` on every instant of ``ref`` at the scenario's mass."""
    tic = time.perf_counter()
    ev = Evaluator(scenario, ref, allocator)
    ctrl = ev.controller(float(scenario.team.payload.mass))
    first = worst = None
    failing, last_t = 0, 0.0
    for k in range(len(ev.times)):
        try:
            bad = ev.violation(ev.step(ctrl, k), k)
        except InfeasibleAllocation as exc:
            bad = Violation(k, float(ev.times[k]), None, None, "infeasible", float(exc.deficit))
        if bad is None:
            continue
        failing += 1
        last_t = bad.t
        first = first or bad
        if worst is None or bad.amount > worst.amount:
            worst = bad
    return Forecast(scenario.name, allocator, len(ev.times), time.perf_counter() - tic,
                    first, worst, failing, last_t)

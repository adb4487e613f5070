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

import numpy as np

from ..control.compiled import CompiledCascade
from ..errors import InfeasibleAllocation, MasterHelperError
from ..motion.planning import Reference
from .capacity_eval import LIMIT_TOL, UNMET_TOL, Evaluator, Violation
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
        """The summary's ``prerun`` (without :attr:`seconds`: a summary reproduces its run)."""
        def one(v: Violation | None):
            return None if v is None else {"t": v.t, "arm": v.arm, "joint": v.joint,
                                           "kind": v.kind, "amount_Nm": v.amount}
        return {"checked": True, "instants": self.instants, "unmet": self.unmet,
                "failing_instants": self.failing, "first": one(self.first),
                "worst": one(self.worst), "last_t_s": self.last_t if self.unmet else None}


class UnmetForecast(MasterHelperError):
    """``run --strict``: the planned reference would leave torque unmet (nothing run)."""

    def __init__(self, forecast: Forecast):
        self.forecast = forecast
        super().__init__(f"{forecast.line()} (--strict: not run)")


def forecast(scenario: Scenario, ref: Reference, allocator: str) -> Forecast:
    """Evaluate ``allocator`` on every instant of ``ref`` at the scenario's mass.

    The compiled cascade's steps are taken on flat arrays and judged all at once
    (:func:`compiled_violations`, the criteria of :meth:`Evaluator.violation`); any
    other allocator's through :meth:`Evaluator.step` and :meth:`Evaluator.violation`.
    """
    tic = time.perf_counter()
    ev = Evaluator(scenario, ref, allocator)
    ctrl = ev.controller(float(scenario.team.payload.mass))
    if isinstance(ctrl, CompiledCascade):
        found = compiled_violations(ev, ctrl)
    else:
        found = [_violation(ev, ctrl, k) for k in range(len(ev.times))]
    first = worst = None
    failing, last_t = 0, 0.0
    for bad in found:
        if bad is None:
            continue
        failing += 1
        last_t = bad.t
        first = first or bad
        if worst is None or bad.amount > worst.amount:
            worst = bad
    return Forecast(scenario.name, allocator, len(ev.times), time.perf_counter() - tic,
                    first, worst, failing, last_t)


def _violation(ev: Evaluator, ctrl, k: int) -> Violation | None:
    try:
        return ev.violation(ev.step(ctrl, k), k)
    except InfeasibleAllocation as exc:
        return Violation(k, float(ev.times[k]), None, None, "infeasible", float(exc.deficit))


def compiled_violations(ev: Evaluator, ctrl: CompiledCascade) -> list[Violation | None]:
    """:meth:`Evaluator.violation` of every instant, for the compiled cascade: each step
    history-free (``reset`` first) on the flat reference arrays, the unmet torques and
    the applied ones judged together afterwards (in the limits' coordinates, with
    :data:`UNMET_TOL` and :data:`LIMIT_TOL`)."""
    ref, perm = ev.ref, ev.perm
    n = len(ev.times)
    Q, V, A = (np.ascontiguousarray(np.concatenate([x[p] for p in perm], axis=1))
               for x in (ref.q, ref.v, ref.a))
    tau, unmet = np.empty((n, V.shape[1])), np.empty((n, V.shape[1]))
    for k in range(n):
        ctrl.reset()
        out = ctrl.compute_flat(Q[k], V[k], Q[k], V[k], A[k])
        tau[k], unmet[k] = out.tau, out.untransmitted
    ev.evaluations += n
    worst_amount = np.zeros(n)
    found: list[Violation | None] = [None] * n
    for i, (arm, cols) in enumerate(zip(ev.arms, ctrl.v_slices)):
        L = arm.limit_map
        # (amount, tolerance, kind): unmet torque, and the applied torque over the limit
        checks = [(np.abs(unmet[:, cols] @ L.T), UNMET_TOL, "unmet")]
        if arm.torque_limit is not None:
            checks.append((np.abs(tau[:, cols] @ L.T) - arm.torque_limit, LIMIT_TOL,
                           "over limit"))
        for value, tol, kind in checks:
            j = np.argmax(value, axis=1)
            amount = value[np.arange(n), j]
            for k in np.nonzero(amount > tol)[0]:
                if found[k] is None or amount[k] > worst_amount[k]:
                    found[k] = Violation(int(k), float(ev.times[k]), arm.name,
                                         ev.joints[i][j[k]], kind, float(amount[k]))
                    worst_amount[k] = amount[k]
    return found

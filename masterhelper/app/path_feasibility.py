"""Is a path state ``(s, s̈, ṡ²)`` within what one allocator can give the team?

A time-optimal path parameterization works in ``u = s̈`` and ``x = ṡ²``
(TOPP-RA, Pham & Pham 2018): at each s the joint reference is
``q(s)``, ``q'(s) sqrt(x)``, ``q'(s) u + q''(s) x`` (:class:`PathTable`), and a
state is feasible when the allocator, evaluated on it as
:class:`~masterhelper.app.capacity_eval.Evaluator` evaluates the planned
reference (history-free, measured state = reference, feedback zero), leaves
nothing unmet beyond ``UNMET_TOL``, no torque over its limit and raises no
``InfeasibleAllocation``.

- **Affine allocators** (:data:`AFFINE_ALLOCATORS`: the grasp-map baselines and
  master-only): every arm's torque *before clipping* (``ArmStep.required``) is
  affine in ``(u, x)`` at fixed s (inverse dynamics is affine in q̈ and in
  q̇ q̇ᵀ; their split of the object wrench is linear), and a state is feasible
  exactly when each lies within its limit. :meth:`PathFeasibility.affine`
  gives the coefficients from three evaluations; the s̈ interval is then exact.
- **Other allocators** (the QP, the master-helper cascade): :meth:`u_range`
  bisects :meth:`check` (see there for how finely).
- **Joint velocity limits** bound ``x`` alone: :meth:`x_velocity`.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from ..motion.path_table import PathTable
from .capacity_eval import Evaluator, Violation
from .scenario import Scenario

#: Allocators whose torques before clipping are affine in ``(u, x)`` at fixed s and
#: whose feasible states are exactly those with every such torque within its limit.
AFFINE_ALLOCATORS = ("pseudo-inverse", "erhart-hirche", "master-only")
#: Grid points :meth:`PathFeasibility.u_range` scans [lo, hi] with (non-affine allocators).
U_SCAN = 17
#: Bisection steps of each end of that interval: its width / 2**U_BISECT is the resolution.
U_BISECT = 30


@dataclass(frozen=True)
class AffineTorques:
    """Every limited joint's torque before clipping at one s, ``c0 + cu u + cx x``.

    Attributes:
        c0, cu, cx: Shape (n,) [N m; N m s²], one entry per limited joint of every arm
            (cascade order, limit coordinates).
        limit: That joint's limit (scaled by ``1 - margin``), shape (n,) [N m].
        arm, joint: Per entry, its arm's and joint's name.
    """

    c0: np.ndarray
    cu: np.ndarray
    cx: np.ndarray
    limit: np.ndarray
    arm: tuple
    joint: tuple

    def polygon(self) -> tuple[np.ndarray, np.ndarray]:
        """``(F, g)`` with the feasible ``(u, x)`` exactly ``F @ [u, x] <= g``,
        shapes (2n, 2) and (2n,)."""
        A = np.column_stack([self.cu, self.cx])
        return np.vstack([A, -A]), np.concatenate([self.limit - self.c0, self.limit + self.c0])


class PathFeasibility:
    """One allocator's feasible path states along a :class:`PathTable`.

    Args:
        scenario: The scenario (team, gains, allocator options, payload).
        allocator: A registered allocator name.
        table: The team's path (:func:`~masterhelper.motion.path_table.plan_path`),
            arms in the scenario's order.
        mass: Payload mass [kg] (inertia scaled with it); the scenario's if None.
        order: Cascade order, master first; the scenario's if None.
        margin: Torque limits scaled by ``1 - margin`` (0 <= margin < 1), for the
            allocator and the checks alike (:class:`Evaluator`'s ``derate``).

    Attributes:
        evaluator: The :class:`Evaluator` (on the table's reference: ``times`` = s).
        affine_allocator: Whether the allocator is in :data:`AFFINE_ALLOCATORS`.
    """

    def __init__(self, scenario: Scenario, allocator: str, table: PathTable, *,
                 mass: float | None = None, order: Sequence[str] | None = None,
                 margin: float = 0.0):
        self.scenario, self.table = scenario, table
        self.evaluator = Evaluator(scenario, table.reference, allocator, order, derate=margin)
        self.mass = float(scenario.team.payload.mass if mass is None else mass)
        self.ctrl = self.evaluator.controller(self.mass)
        self.margin = float(margin)
        self.affine_allocator = allocator in AFFINE_ALLOCATORS
        self.models = [a.model for a in scenario.team.arms]
        self.perm = self.evaluator.perm
        self._at: tuple | None = None

    # ------------------------------------------------------------- states
    def state(self, s: float, u: float, x: float):
        """The reference ``(q, v, a)`` at (s, u, x), per arm in cascade order."""
        s = float(s)
        if self._at is None or self._at[0] != s:  # the interpolation at s, kept for the next
            q, dq, ddq = self.table.at(s, self.models)
            p = self.perm
            self._at = (s, [q[i] for i in p], [dq[i] for i in p], [ddq[i] for i in p])
        _, q, dq, ddq = self._at
        x = max(float(x), 0.0)
        rate = math.sqrt(x)
        return q, [d * rate for d in dq], [d * float(u) + dd * x for d, dd in zip(dq, ddq)]

    def check(self, s: float, u: float, x: float) -> Violation | None:
        """The worst failure of the allocator at path state (s, u = s̈, x = ṡ²)
        (``Violation.s`` = s), or None if it is carried."""
        q, v, a = self.state(s, u, x)
        return self.evaluator.check_state(self.ctrl, q, v, a, s=float(s))

    def required(self, s: float, u: float, x: float) -> list[np.ndarray]:
        """Per arm (cascade order), the torques before clipping in limit coordinates,
        ``L tau_hat``, shape (nv_i,) [N m]."""
        step = self.evaluator.step_at(self.ctrl, *self.state(s, u, x))
        return [arm.limit_map @ st.required for arm, st in zip(self.evaluator.arms, step.arms)]

    def affine(self, s: float) -> AffineTorques:
        """The limited joints' torques before clipping as ``c0 + cu u + cx x`` at s,
        from three evaluations (at (0, 0), (1, 0), (0, 1)); exact for
        :data:`AFFINE_ALLOCATORS` (and only for them)."""
        r0, ru, rx = (np.concatenate(self.required(s, u, x))
                      for u, x in ((0.0, 0.0), (1.0, 0.0), (0.0, 1.0)))
        limit, arm, joint, rows = [], [], [], []
        offset = 0
        for i, a in enumerate(self.evaluator.arms):
            if a.torque_limit is not None:
                for j in range(a.nv):
                    if math.isfinite(a.torque_limit[j]):
                        rows.append(offset + j)
                        limit.append(a.torque_limit[j])
                        arm.append(a.name)
                        joint.append(self.evaluator.joints[i][j])
            offset += a.nv
        rows = np.asarray(rows, dtype=int)
        return AffineTorques(r0[rows], ru[rows] - r0[rows], rx[rows] - r0[rows],
                             np.asarray(limit, dtype=float), tuple(arm), tuple(joint))

    # ------------------------------------------------------------- bounds
    def u_range(self, s: float, x: float, lo: float, hi: float
                ) -> tuple[float, float] | None:
        """The feasible s̈ interval within [lo, hi] at (s, x = ṡ²), or None if none.

        Exact (from :meth:`affine`) for :data:`AFFINE_ALLOCATORS`. Otherwise
        :meth:`check` is scanned at :data:`U_SCAN` evenly spaced u in [lo, hi],
        and the outermost feasible scan points' outer neighbours are bisected
        :data:`U_BISECT` times, so each end is within ``(hi - lo) / (U_SCAN - 1)
        / 2**U_BISECT`` inside the true one; a feasible set narrower than the
        scan's spacing may be missed (None), and a gap between scan points is
        not seen (the interval is the span of the feasible scan points).
        """
        lo, hi = float(lo), float(hi)
        if self.affine_allocator:
            return self._affine_range(self.affine(s), x, lo, hi)
        us = np.linspace(lo, hi, U_SCAN)
        ok = [self.check(s, u, x) is None for u in us]
        if not any(ok):
            return None
        first = ok.index(True)
        last = len(ok) - 1 - ok[::-1].index(True)
        u_lo = us[first] if first == 0 else self._bisect(s, x, us[first], us[first - 1])
        u_hi = us[last] if last == len(us) - 1 else self._bisect(s, x, us[last], us[last + 1])
        return float(u_lo), float(u_hi)

    def _bisect(self, s: float, x: float, good: float, bad: float) -> float:
        for _ in range(U_BISECT):
            mid = 0.5 * (good + bad)
            if self.check(s, mid, x) is None:
                good = mid
            else:
                bad = mid
        return good

    @staticmethod
    def _affine_range(t: AffineTorques, x: float, lo: float, hi: float
                      ) -> tuple[float, float] | None:
        b = t.c0 + t.cx * x
        u_lo, u_hi = lo, hi
        tiny = 1e-12 * (1.0 + np.abs(b))
        for cu, bi, lim, eps in zip(t.cu, b, t.limit, tiny):
            if abs(cu) <= eps:
                if abs(bi) > lim:
                    return None
                continue
            a, c = (-lim - bi) / cu, (lim - bi) / cu
            u_lo, u_hi = max(u_lo, min(a, c)), min(u_hi, max(a, c))
        return (float(u_lo), float(u_hi)) if u_lo <= u_hi else None

    def x_velocity(self, s: float) -> float:
        """The largest ṡ² the joint velocity limits allow at s:
        ``min_j (vlim_j / |q'_j(s)|)²`` over every arm's joints (inf where q' = 0
        or the joint has no limit) [1/s²]."""
        _, dq, _ = self.table.at(s, self.models)
        best = math.inf
        for arm, d in zip(self.scenario.team.arms, dq):
            lim = getattr(arm, "velocity_limit", None)
            if lim is None:
                continue
            lim = np.asarray(lim, dtype=float)
            speed = np.abs(d)
            moving = (speed > 0) & np.isfinite(lim)
            if moving.any():
                best = min(best, float(np.min((lim[moving] / speed[moving]) ** 2)))
        return best

    def velocity_limiting(self, s: float) -> tuple[str, str] | None:
        """The arm and joint whose velocity limit sets :meth:`x_velocity` at s."""
        _, dq, _ = self.table.at(s, self.models)
        best, where = math.inf, None
        for arm, d in zip(self.scenario.team.arms, dq):
            lim = getattr(arm, "velocity_limit", None)
            if lim is None:
                continue
            lim = np.asarray(lim, dtype=float)
            with np.errstate(divide="ignore"):
                ratio = np.where(np.abs(d) > 0, lim / np.maximum(np.abs(d), 1e-300), np.inf)
            j = int(np.argmin(ratio))
            if ratio[j] < best:
                best, where = float(ratio[j]), (arm.name, arm.joint_names[j])
        return where

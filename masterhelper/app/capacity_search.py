"""The capacity of one allocator at one cascade order: the payload mass bisected on
the planned reference states (:func:`capacity`).

Method, per allocator and cascade order:

1. A subsample ``S`` of the control instants (:data:`SUBSAMPLE` evenly spread,
   first and last included) is used for the search; instants that failed are
   kept at the front of the list and checked first, so a heavier mass is
   usually rejected after one ``allocate``.
2. Bracket: from the scenario's mass ``m0``, double while feasible on ``S``
   (up to :data:`GROWTH_CAP` x ``m0``: then *unbounded*, ``null``) or halve
   while infeasible (down to ``m0`` / :data:`GROWTH_CAP`: then capacity 0).
3. Bisect (geometric midpoint) on ``S`` until ``hi / lo - 1 <=`` the tolerance
   (:data:`TOLERANCE`, 0.1 %, relative).
4. Lighter masses: a geometric grid of ratio :data:`SCAN_RATIO` from ``lo`` /
   :data:`SCAN_RANGE` up to ``lo`` is checked on ``S`` from the bottom; at the
   first failure the search resumes between it and the grid mass before it.
   The cascade needs this: with several clipping helpers its carried masses
   need not be an interval (``ur5_ring`` in the order arm6 > arm2 > ... > arm1
   carries 24-43 kg but not 15.9 kg). For :data:`INTERVAL_ALLOCATORS` the
   lightest grid mass stands for the grid.
5. Check ``lo`` on every instant. If an instant fails, it joins ``S`` and the
   search resumes below ``lo``; so the reported capacity is feasible on every
   instant and the next mass up (``hi``, at most 0.1 % heavier) fails on one.
6. ``limiting``: the first instant (in time) at which ``hi`` fails, the arm and
   joint (limit coordinates, ``Arm.limit_map``) with the largest unmet torque
   there; for ``qp``, which fails as a whole (:class:`InfeasibleAllocation`),
   the limit closest to binding at that instant at the capacity.

A step fails when any unmet torque exceeds :data:`UNMET_TOL` (in the limits'
coordinates), any applied torque exceeds its limit by more than
:data:`LIMIT_TOL`, or the allocator raises :class:`InfeasibleAllocation`.
Every step is history-free (:meth:`Allocator.reset` before it: the QP
cold-starts), so the answer does not depend on the order instants are visited.
For the clip-and-split baselines, master-only and the QP the carried masses
are an interval (torques affine in the mass, limits convex); for the cascade
they are not in general, and the grid of step 4 can miss a gap narrower than
its 15 % ratio, or one seen only between subsample instants.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from ..motion.planning import Reference
from .capacity_eval import (
    GROWTH_CAP,
    INTERVAL_ALLOCATORS,
    SCAN_RANGE,
    SCAN_RATIO,
    SUBSAMPLE,
    TOLERANCE,
    Evaluator,
    Violation,
)
from .scenario import Scenario


@dataclass
class Capacity:
    """One allocator's capacity at one cascade order.

    Attributes:
        allocator: Its name.
        order: Arm names, master first.
        max_payload_kg: The capacity [kg]; None when unbounded.
        limiting: What fails just above it (None when unbounded).
        reason: One line: what limits it, or why it is unbounded.
        margins: At the capacity, per arm, the torque margin over the reference,
            shape (m, N) (NaN: no limits); None when unbounded.
        times: The control instants, shape (N,) [s].
        evaluations: ``allocate`` calls spent.
    """

    allocator: str
    order: list[str]
    max_payload_kg: float | None
    limiting: Violation | None
    reason: str
    margins: np.ndarray | None = None
    times: np.ndarray | None = None
    evaluations: int = 0

    def as_json(self) -> dict:
        lim = None
        if self.limiting is not None:
            lim = {"arm": self.limiting.arm, "joint": self.limiting.joint,
                   "t": self.limiting.t}
        return {"max_payload_kg": self.max_payload_kg, "limiting": lim, "reason": self.reason}

    @property
    def value(self) -> float:
        """The capacity as a number for comparisons (inf when unbounded)."""
        return math.inf if self.max_payload_kg is None else self.max_payload_kg


def subsample(n: int, size: int = SUBSAMPLE) -> list[int]:
    """``size`` instants evenly spread over ``0..n-1``, first and last included."""
    return sorted({int(round(x)) for x in np.linspace(0, n - 1, min(size, n))})


class Search:
    """Feasibility on a subsample, failing instants checked first (shared across orders)."""

    def __init__(self, ev: Evaluator, sample: list[int], critical: list[int] | None = None):
        self.ev = ev
        self.sample = list(sample)
        self.critical = critical if critical is not None else []
        #: The failure that rejected each mass.
        self.rejections: dict[float, Violation] = {}
        #: Feasibility on the current sample, by mass.
        self.known: dict[float, bool] = {}

    def feasible(self, mass: float) -> bool:
        if mass in self.known:
            return self.known[mass]
        bad = self.ev.check(mass, self.sample, self.critical)
        self.known[mass] = bad is None
        if bad is not None:
            self.rejections[mass] = bad
            if bad.k in self.critical:
                self.critical.remove(bad.k)
            self.critical.insert(0, bad.k)
            return False
        return True

    def add(self, k: int) -> None:
        self.known = {m: ok for m, ok in self.known.items() if not ok}  # a new instant
        if k not in self.sample:
            self.sample.append(k)
        if k in self.critical:
            self.critical.remove(k)
        self.critical.insert(0, k)


def capacity(scenario: Scenario, ref: Reference, allocator: str,
             order: Sequence[str] | None = None, *, tolerance: float = TOLERANCE,
             sample: list[int] | None = None, critical: list[int] | None = None,
             margins: bool = True) -> Capacity:
    """The largest payload mass ``allocator`` carries along the reference (module doc).

    Args:
        scenario: The scenario.
        ref: Its planned reference (:func:`runner.reference_for`).
        allocator: A registered allocator name.
        order: Arm names, master first; the scenario's order if None.
        tolerance: Relative bisection tolerance, ``hi / lo - 1``.
        sample: The search's instants; :func:`subsample` of the reference if None.
        critical: Instants to check first (updated in place; share it across orders).
        margins: Compute the torque margins at the capacity (every instant once more).

    Returns:
        The :class:`Capacity`.
    """
    ev = Evaluator(scenario, ref, allocator, order)
    n = len(ev.times)
    search = Search(ev, sample if sample is not None else subsample(n), critical)
    m0 = float(scenario.team.payload.mass)
    cap_hi, cap_lo = m0 * GROWTH_CAP, m0 / GROWTH_CAP
    lo = hi = None
    islands: list[tuple[float, float]] = []  # (carried boundary dropped, lighter failure)
    if search.feasible(m0):
        lo = m0
    else:
        hi = m0
    while True:
        # Bracket [lo, hi]: lo feasible on the sample, hi not.
        while hi is None:
            m = 2.0 * lo
            if m > cap_hi:
                break
            if search.feasible(m):
                lo = m
            else:
                hi = m
        while lo is None:
            m = 0.5 * hi
            if m < cap_lo:
                break
            if search.feasible(m):
                lo = m
            else:
                hi = m
        if lo is None:  # not even m0 / 2^20
            bad = ev.check(hi, range(n))
            return _result(ev, 0.0, bad, f"not carried even at {hi:.3g} kg "
                           f"({m0:g} kg / 2^{int(math.log2(GROWTH_CAP))}): "
                           f"{_describe(bad)}", None)
        if hi is not None:
            while hi / lo - 1.0 > tolerance:
                mid = math.sqrt(lo * hi)
                if search.feasible(mid):
                    lo = mid
                else:
                    hi = mid
        # Every lighter mass must be carried too (the cascade's are not always).
        gap = _first_gap(search, allocator, min(m0, lo) / SCAN_RANGE, lo)
        if gap is not None:
            islands.append((lo, gap[1]))
            lo, hi = gap
            continue
        # lo must hold on every instant, not only on the sample.
        if margins:
            bad, series = ev.margins(lo, stop_at_failure=True)  # a failure: series unused
        else:
            bad, series = ev.check(lo, range(n)), None
        if bad is None:
            break
        search.add(bad.k)
        hi, lo = lo, None
    if hi is None:  # feasible at the cap on every instant
        unlimited = [a.name for a in ev.arms if a.torque_limit is None]
        why = (f"arm(s) {', '.join(repr(u) for u in unlimited)} without torque limits"
               if unlimited else "no limit binds")
        last = ev.arms[-1]
        if allocator in ("master-helper",) and last.torque_limit is None:
            why = (f"the cascade's last arm {last.name!r} has no torque limits and takes "
                   "whatever is handed on unclipped (Eq. 29)")
        return _result(ev, None, None, f"unbounded: carried at {lo:.4g} kg "
                       f"(2^{int(math.log2(GROWTH_CAP))} x the scenario's {m0:g} kg) on "
                       f"every instant; {why}", None)
    # What fails just above: the first instant in time at hi.
    bad = ev.check(hi, range(n)) or search.rejections.get(hi)
    if bad is not None and bad.arm is None:  # an infeasible QP: the limit closest at lo
        arm, joint = ev.tightest(lo, bad.k)
        bad = dataclasses.replace(bad, arm=arm, joint=joint)
    note = ""
    if islands:
        top, fail = max(islands)
        note = (f"; not an interval: carried up to {top:.4g} kg from the scenario's mass but "
                f"not at {fail:.4g} kg, so the capacity is the top of the lightest interval")
    return _result(ev, lo, bad, f"at {hi:.4g} kg (+{100 * (hi / lo - 1):.2g} %) "
                   f"{_describe(bad)}{note}", series)


def _first_gap(search: Search, allocator: str, bottom: float, top: float
               ) -> tuple[float | None, float] | None:
    """The lightest mass below ``top`` that is not carried, on the geometric grid of
    ratio :data:`SCAN_RATIO` from ``bottom``, with the grid mass before it (None if
    the first fails); None if every one is carried. For :data:`INTERVAL_ALLOCATORS`
    (carried masses provably an interval) only ``bottom`` is checked."""
    if allocator in INTERVAL_ALLOCATORS:
        grid = [bottom]
    else:
        steps = max(1, math.ceil(math.log(top / bottom) / math.log(SCAN_RATIO)))
        grid = [bottom * SCAN_RATIO ** i for i in range(steps)]
    prev = None
    for m in grid:
        if m >= top:
            break
        if not search.feasible(m):
            return prev, m
        prev = m
    return None


def _describe(bad: Violation | None) -> str:
    if bad is None:
        return "nothing fails on the full reference"
    where = f"arm {bad.arm!r} joint {bad.joint!r}" if bad.arm else "no arm located"
    if bad.kind == "infeasible":
        return (f"the QP is infeasible first at t = {bad.t:.4g} s (least limit excess "
                f"{bad.amount:.3g} N m); closest limit at the capacity: {where}")
    return f"{bad.kind} {bad.amount:.3g} N m first at t = {bad.t:.4g} s, {where}"


def _result(ev: Evaluator, mass, bad, reason, series) -> Capacity:
    return Capacity(ev.allocator, list(ev.order), mass, bad, reason, series, ev.times,
                    ev.evaluations)

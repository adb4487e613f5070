"""What can this team carry: the largest payload mass per allocator, and the best cascade order.

``masterhelper capacity SCENARIO`` answers, for each allocator, how heavy the
payload may be (its rotational inertia scaled with the mass, centre of mass and
shape kept) for the team to follow the scenario's reference with no arm over
its limits and no torque unmet: the capacity is the largest mass up to which
every lighter mass is carried too. No simulation: with exact tracking the state
*is* the reference, where the feedback is zero, so the allocator is evaluated
(``allocate``) on the planned reference states (:func:`runner.reference_for`,
the planner and controller ``run`` uses) and the mass is bisected.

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

Cascade order (``--order auto``, ``control.order = "auto"``): the order with
the largest master-helper capacity, over every order for m <= 5
(:data:`EXHAUSTIVE_MAX_ARMS`), else a best-improvement local search over
pairwise swaps from the file order. A candidate is first tested at the best
capacity so far times (1 + tolerance) on ``S``; only if it carries that does its
own capacity get bisected, so most orders cost one or a few ``allocate`` calls.
Ties keep the earlier order (the file order first), so auto is never below the
file order.

Length: about 800 lines, over the house's 400: the evaluator, the bisection
with its interval check, the order search, the report, its plot and the CLI
form one command; the search and its report share the violation records.
"""

from __future__ import annotations

import dataclasses
import io
import itertools
import math
import sys
import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..control.allocator import allocator_names, make_controller
from ..control.state import ReferenceSample, TeamState
from ..errors import InfeasibleAllocation, MasterHelperError
from ..model.payload import Payload
from ..model.team import Team
from ..motion.planning import Reference
from ..model.limits import LimitCrossing, motion_limits
from .outputs import check_fresh, check_writable, staged_dir, write_bytes, write_json
from .provenance import provenance
from .scenario import Scenario
from .verdict import capacity_verdict

#: Relative tolerance of the bisection on the mass: ``hi / lo - 1``.
TOLERANCE = 1e-3
#: Unmet torque [N m] (limit coordinates) above which a step counts as not carried.
UNMET_TOL = 1e-6
#: Applied torque above its limit by more than this [N m] counts as over the limit.
LIMIT_TOL = 1e-9
#: The bracket grows (or shrinks) by doubling up to this factor of the scenario's mass.
GROWTH_CAP = 2.0 ** 20
#: Instants in the bisection's subsample.
SUBSAMPLE = 200
#: Lighter masses are checked on a geometric grid of this ratio ...
SCAN_RATIO = 1.15
#: ... from the capacity (or the scenario's mass, if lighter) divided by this.
SCAN_RANGE = 100.0
#: Allocators whose carried masses are provably an interval (torques affine in the
#: mass and clipped or constrained per joint: the baselines, the QP, master-only), so
#: the lightest grid mass alone stands for the grid.
INTERVAL_ALLOCATORS = ("master-only", "pseudo-inverse", "erhart-hirche", "qp")
#: Up to this many arms, ``--order auto`` tries every order.
EXHAUSTIVE_MAX_ARMS = 5
#: The allocator whose capacity ``--order auto`` maximises.
ORDER_ALLOCATOR = "master-helper"


class CapacityError(MasterHelperError):
    """A capacity option that cannot be used (``--order``, ``--allocator``)."""

    def __init__(self, option: str, value: object, reason: str):
        self.option, self.value, self.reason = option, value, reason
        super().__init__(f"{option} {value!r}: {reason}")


# ------------------------------------------------------------ one order
@dataclass(frozen=True)
class Violation:
    """Why one step is not carried.

    Attributes:
        k: Control instant index.
        t: Its time [s].
        arm: Arm name (None for an infeasible QP until located).
        joint: Joint name, limit coordinate index order (None as ``arm``).
        kind: "unmet", "over limit" or "infeasible".
        amount: Unmet torque, excess over the limit, or the QP's deficit [N m].
    """

    k: int
    t: float
    arm: str | None
    joint: str | None
    kind: str
    amount: float


def joint_names(arm) -> list[str]:
    """Names of an arm's velocity coordinates (one per nv), in order."""
    model = arm.model
    names = []
    for jid in range(1, model.njoints):
        names += [model.names[jid]] * model.nvs[jid]
    return names


class Evaluator:
    """One allocator at one cascade order, evaluated on the planned reference states.

    Args:
        scenario: The scenario (its team, gains and allocator options).
        ref: The scenario's planned reference (:func:`runner.reference_for`), per arm
            in the scenario's cascade order.
        allocator: A registered allocator name.
        order: Arm names, master first; the scenario's order if None.

    Attributes:
        evaluations: ``allocate`` calls made so far.
    """

    def __init__(self, scenario: Scenario, ref: Reference, allocator: str,
                 order: Sequence[str] | None = None):
        team = scenario.team
        names = [a.name for a in team.arms]
        order = list(order) if order is not None else names
        self.perm = [names.index(n) for n in order]
        self.arms = [team.arms[p] for p in self.perm]
        self.grasps = [team.grasps[p] for p in self.perm]
        self.kp = [scenario.kp[p] for p in self.perm]
        self.kd = [scenario.kd[p] for p in self.perm]
        self.order = order
        self.payload = team.payload
        self.allocator = allocator
        self.options = scenario.allocator_options(allocator)
        self.ref = ref
        self.times = np.asarray(ref.times)
        self.evaluations = 0
        self.joints = [joint_names(a) for a in self.arms]

    def team(self, mass: float) -> Team:
        """The team carrying the payload scaled to ``mass`` [kg] (inertia scaled with it)."""
        p = self.payload
        scaled = Payload(mass, p.rotational_inertia * (mass / p.mass), p.shape, p.name, com=p.com)
        return Team(self.arms, scaled, self.grasps)

    def controller(self, mass: float):
        """The allocator for the team at ``mass``, with the scenario's gains and options."""
        return make_controller(self.team(mass), self.allocator, self.kp, self.kd, **self.options)

    def step(self, ctrl, k: int):
        """``allocate`` on reference instant k (state on the reference: feedback zero)."""
        ref = self.ref
        q = [ref.q[p][k] for p in self.perm]
        v = [ref.v[p][k] for p in self.perm]
        a = [ref.a[p][k] for p in self.perm]
        self.evaluations += 1
        ctrl.reset()
        return ctrl.allocate(TeamState(ctrl.team, q, v), ReferenceSample(q, v, a))

    def violation(self, step, k: int) -> Violation | None:
        """The worst failure of one step, or None if it is carried."""
        worst = None
        for i, arm in enumerate(self.arms):
            L = arm.limit_map
            unmet = np.abs(L @ step.unmet[i]) if i < len(step.unmet) else np.zeros(arm.nv)
            j = int(np.argmax(unmet))
            if unmet[j] > UNMET_TOL and (worst is None or unmet[j] > worst.amount):
                worst = Violation(k, float(self.times[k]), arm.name, self.joints[i][j],
                                  "unmet", float(unmet[j]))
            if arm.torque_limit is not None:
                over = np.abs(L @ step.arms[i].tau) - arm.torque_limit
                j = int(np.argmax(over))
                if over[j] > LIMIT_TOL and (worst is None or over[j] > worst.amount):
                    worst = Violation(k, float(self.times[k]), arm.name, self.joints[i][j],
                                      "over limit", float(over[j]))
        return worst

    def check(self, mass: float, instants: Sequence[int],
              first: Sequence[int] = ()) -> Violation | None:
        """The first failing instant at ``mass``, or None if every one is carried.

        ``first`` (instants that failed before) are checked before ``instants``.
        Every step is history-free (:meth:`Allocator.reset` before it: no warm
        start from another instant), so the answer does not depend on the order."""
        seen = set(first)
        return self._drive(self.controller(mass),
                           list(first) + [k for k in instants if k not in seen])

    def _drive(self, ctrl, instants: Sequence[int]) -> Violation | None:
        for k in instants:
            try:
                step = self.step(ctrl, k)
            except InfeasibleAllocation as exc:
                return Violation(k, float(self.times[k]), None, None, "infeasible",
                                 float(exc.deficit))
            bad = self.violation(step, k)
            if bad is not None:
                return bad
        return None

    def margins(self, mass: float) -> tuple[Violation | None, np.ndarray]:
        """Every instant at ``mass``: the first failure (None if all carried) and each
        arm's torque margin, ``min_j (limit_j - |L tau|_j) / limit_j``, shape (m, N)
        (NaN for an arm without limits, or where the step failed)."""
        ctrl = self.controller(mass)
        out = np.full((len(self.arms), len(self.times)), np.nan)
        first = None
        for k in range(len(self.times)):
            try:
                step = self.step(ctrl, k)
            except InfeasibleAllocation as exc:
                first = first or Violation(k, float(self.times[k]), None, None, "infeasible",
                                           float(exc.deficit))
                continue
            bad = self.violation(step, k)
            if bad is not None:
                first = first or bad
            for i, arm in enumerate(self.arms):
                if arm.torque_limit is not None:
                    lim = arm.torque_limit
                    out[i, k] = float(np.min((lim - np.abs(arm.limit_map @ step.arms[i].tau))
                                             / lim))
        return first, out

    def tightest(self, mass: float, k: int) -> tuple[str | None, str | None]:
        """The limited arm and joint closest to their limit at instant k at ``mass``."""
        try:
            step = self.step(self.controller(mass), k)
        except InfeasibleAllocation:
            return None, None
        best, where = math.inf, (None, None)
        for i, arm in enumerate(self.arms):
            if arm.torque_limit is None:
                continue
            margin = (arm.torque_limit - np.abs(arm.limit_map @ step.arms[i].tau)) \
                / arm.torque_limit
            j = int(np.argmin(margin))
            if margin[j] < best:
                best, where = float(margin[j]), (arm.name, self.joints[i][j])
        return where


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


class _Search:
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
    search = _Search(ev, sample if sample is not None else subsample(n), critical)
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
            bad, series = ev.margins(lo)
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


def _first_gap(search: _Search, allocator: str, bottom: float, top: float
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


# ------------------------------------------------------------ best order
@dataclass
class OrderSearch:
    """The result of ``--order auto``.

    Attributes:
        file: Master-helper capacity at the file (scenario) order.
        best: At the chosen order.
        method: "exhaustive" or "local search (pairwise swaps)".
        orders_evaluated: Orders tested (the file order included).
        orders_bisected: Orders whose capacity was bisected (passed the pruning test).
        evaluations: ``allocate`` calls spent in the search.
        wall_time_s: Its wall time [s].
    """

    file: Capacity
    best: Capacity
    method: str
    orders_evaluated: int
    orders_bisected: int
    evaluations: int
    wall_time_s: float

    def as_json(self) -> dict:
        return {"allocator": ORDER_ALLOCATOR, "method": self.method,
                "file_order": self.file.order, "file_max_payload_kg": self.file.max_payload_kg,
                "chosen": self.best.order, "max_payload_kg": self.best.max_payload_kg,
                "orders_evaluated": self.orders_evaluated,
                "orders_bisected": self.orders_bisected,
                "allocator_evaluations": self.evaluations, "wall_time_s": self.wall_time_s}


def best_order(scenario: Scenario, ref: Reference, *, tolerance: float = TOLERANCE,
               file_capacity: Capacity | None = None) -> OrderSearch:
    """The cascade order with the largest master-helper capacity (module doc).

    Args:
        scenario: The scenario; its cascade order is the file order.
        ref: Its planned reference.
        tolerance: The bisection's relative tolerance; a candidate must beat the
            best by more than it to replace it.
        file_capacity: The file order's capacity if already computed.
    """
    start = time.perf_counter()
    names = [a.name for a in scenario.team.arms]
    sample, critical = subsample(len(ref.times)), []
    evaluations = 0
    if file_capacity is None:
        file_capacity = capacity(scenario, ref, ORDER_ALLOCATOR, names, tolerance=tolerance,
                                 sample=sample, critical=critical, margins=False)
    evaluations += file_capacity.evaluations
    best = file_capacity
    tried, bisected = {tuple(names)}, 0

    def consider(order: tuple[str, ...]) -> bool:
        """Test one order; True if it became the best."""
        nonlocal best, evaluations, bisected
        tried.add(order)
        if best.max_payload_kg is None:
            return False
        ev = Evaluator(scenario, ref, ORDER_ALLOCATOR, order)
        ok = _Search(ev, sample, critical).feasible(best.max_payload_kg * (1 + tolerance))
        evaluations += ev.evaluations
        if not ok:
            return False
        bisected += 1
        cand = capacity(scenario, ref, ORDER_ALLOCATOR, order, tolerance=tolerance,
                        sample=sample, critical=critical, margins=False)
        evaluations += cand.evaluations
        if cand.value > best.value * (1 + tolerance):
            best = cand
            return True
        return False

    m = len(names)
    if m <= EXHAUSTIVE_MAX_ARMS:
        method = "exhaustive"
        for order in itertools.permutations(names):
            if order not in tried:
                consider(order)
    else:
        method = "local search (best-improvement pairwise swaps from the file order)"
        improved = True
        while improved and best.max_payload_kg is not None:
            improved = False
            centre = tuple(best.order)
            for i, j in itertools.combinations(range(m), 2):
                cand = list(centre)
                cand[i], cand[j] = cand[j], cand[i]
                if tuple(cand) not in tried and consider(tuple(cand)):
                    improved = True
    return OrderSearch(file_capacity, best, method, len(tried), bisected, evaluations,
                       time.perf_counter() - start)


def reordered(scenario: Scenario, order: Sequence[str]) -> Scenario:
    """The scenario with its arms in ``order`` (master first), gains following the arms,
    ``control.order = "auto"`` resolved."""
    names = [a.name for a in scenario.team.arms]
    perm = [names.index(n) for n in order]
    team = scenario.team
    new = Team([team.arms[p] for p in perm], team.payload, [team.grasps[p] for p in perm])
    return dataclasses.replace(scenario, team=new, kp=[scenario.kp[p] for p in perm],
                               kd=[scenario.kd[p] for p in perm], order_auto=False)


def resolve_order(scenario: Scenario, ref: Reference | None = None
                  ) -> tuple[Scenario, OrderSearch | None]:
    """``control.order = "auto"`` resolved: the scenario in its best master-helper order
    (and the search), or the scenario itself (and None) when its order is fixed."""
    if not getattr(scenario, "order_auto", False):
        return scenario, None
    if ref is None:
        from .runner import reference_for

        ref = reference_for(scenario)
    found = best_order(scenario, ref)
    return reordered(scenario, found.best.order), found


# ------------------------------------------------------------- report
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
        return {n: capacity_verdict(self.mass_kg, c.max_payload_kg, _describe(c.limiting),
                                    self.reference_crossings) for n, c in self.results.items()}

    def as_json(self) -> dict:
        verdicts = self.verdicts()
        out = {"scenario": self.scenario, "tolerance": self.tolerance,
               "scenario_mass_kg": self.mass_kg,
               "allocators": {n: {**c.as_json(), "followed": verdicts[n].followed,
                                  "followed_reasons": verdicts[n].reasons}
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
    from ..errors import close_matches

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
        from .runner import reference_for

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
    fig.tight_layout()
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=110)
    return write_bytes(path, buf.getvalue())


# ---------------------------------------------------------------- CLI
def add_parser(subparsers) -> None:
    """Register ``masterhelper capacity`` on the CLI's subparsers."""
    help_ = ("the largest payload each allocator carries along the reference (no simulation: "
             "allocators evaluated on the planned states, mass bisected to 0.1 %%); "
             "write capacity.json and capacity_margin.png")
    p = subparsers.add_parser("capacity", help=help_, description=help_)
    p.add_argument("scenario", metavar="SCENARIO", help="scenario file or bundled name")
    p.add_argument("--allocator", action="extend", nargs="+", metavar="NAME",
                   help="allocators to evaluate (default: every registered one)")
    p.add_argument("--order", metavar="auto",
                   help="\"auto\": first choose the cascade order with the largest "
                   "master-helper capacity (every order for m <= 5, pairwise-swap local "
                   "search beyond)")
    p.add_argument("--json", metavar="FILE", help="also write the JSON here")
    p.add_argument("--out", metavar="DIR", help="output folder (default runs/<name>-capacity)")
    p.add_argument("--overwrite", action="store_true",
                   help="replace the output folder's results (else a folder holding results "
                   "is refused)")
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                   help="override a scenario key (repeatable)")


def cmd_capacity(args) -> int:
    """``masterhelper capacity``: 0 on success, 2 on bad input."""
    from .cli import _load, _on_trajectory

    allocators = check_allocators(args.allocator)
    if args.order is not None and args.order != "auto":
        raise CapacityError("--order", args.order, "expected \"auto\" (or leave it out for "
                            "the scenario's order)")
    sc = _load(args)
    out = Path(args.out) if args.out else Path("runs") / f"{sc.name}-capacity"
    check_writable(out)
    check_fresh(out, args.overwrite)
    if args.json:
        check_writable(args.json, folder=False)
    with _on_trajectory(sc):
        report = evaluate(sc, allocators, order=args.order)
    data = report.as_json()
    data["provenance"] = provenance(sc, getattr(args, "command_line", None))
    with staged_dir(out) as tmp:
        files = [write_json(tmp / "capacity.json", data),
                 write_margin_plot(tmp / "capacity_margin.png", report)]
    report.files = [out / f.name for f in files]
    if args.json:
        Path(args.json).resolve().parent.mkdir(parents=True, exist_ok=True)
        report.files.append(write_json(args.json, data))
    print(format_table(report))
    print(f"in {report.wall_time_s:.1f} s; results in {out}/: "
          + ", ".join(f.name for f in files) + (f", {args.json}" if args.json else ""))
    sys.stdout.flush()
    return 0

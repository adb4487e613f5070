"""The cascade order with the largest master-helper capacity (``--order auto``,
``control.order = "auto"``), used by ``run`` and ``capacity``.

The order with
the largest master-helper capacity, over every order for m <= 5
(:data:`EXHAUSTIVE_MAX_ARMS`), else a best-improvement local search over
pairwise swaps from the file order. A candidate is first tested at the best
capacity so far times (1 + tolerance) on ``S``; only if it carries that does its
own capacity get bisected, so most orders cost one or a few ``allocate`` calls.
Ties keep the earlier order (the file order first), so auto is never below the
file order.
"""

from __future__ import annotations

import dataclasses
import itertools
import time
from collections.abc import Sequence
from dataclasses import dataclass

from ..model.team import Team
from ..motion.planning import Reference, plan_once
from .assemble import reference_for
from .capacity_eval import TOLERANCE, Evaluator
from .capacity_search import Capacity, Search, capacity, subsample
from .scenario import Scenario

#: Up to this many arms, ``--order auto`` tries every order.
EXHAUSTIVE_MAX_ARMS = 5
#: The allocator whose capacity ``--order auto`` maximises.
ORDER_ALLOCATOR = "master-helper"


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
        ok = Search(ev, sample, critical).feasible(best.max_payload_kg * (1 + tolerance))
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
        with plan_once():
            ref = reference_for(scenario)
    found = best_order(scenario, ref)
    return reordered(scenario, found.best.order), found

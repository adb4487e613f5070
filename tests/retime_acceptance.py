"""Shared part of the retime acceptance tests (tests/test_retime_runs_*.py): for one
bundled scenario and every allocator, the fastest timing simulated, and the same
timing 3 % faster evaluated on its planned reference.

Each allocator is retimed on a 41-point grid (the proof makes any grid's timing
feasible at every control instant; a coarser grid only costs a little duration).
"""

from __future__ import annotations

import dataclasses
from pathlib import Path

from masterhelper.app.capacity_eval import LIMIT_TOL
from masterhelper.app.retime import TIGHT_FACTOR, RetimeError, faster, fastest_scenario
from masterhelper.app.retime_proof import failures
from masterhelper.app.runner import run
from masterhelper.app.scenario import load
from masterhelper.control.allocator import allocator_names

GRID = 41
#: Unmet torque [N m] a followed run may show (the verdict's default tolerance).
RUN_UNMET_TOL = 1e-6


def retime_and_run(name: str, out: Path) -> dict:
    """Per allocator: ``("static", message)`` where retime reports the load beyond the
    team's static capacity, else ``("run", summary, result, faster_failures)``."""
    sc = load(name)
    results = {}
    for allocator in allocator_names():
        try:
            fast_sc, result = fastest_scenario(sc, allocator, grid=GRID)
        except RetimeError as exc:
            results[allocator] = ("static", str(exc))
            continue
        summary = run(dataclasses.replace(fast_sc, timing="auto"), out / allocator, allocator,
                      plots=False, replay=False).summary
        quicker = faster(result, sc.trajectory, TIGHT_FACTOR)
        results[allocator] = ("run", summary, result,
                              failures(sc, allocator, quicker, mass=sc.team.payload.mass,
                                       margin=result.margin, first=True))
    return results


def check_runs(results: dict) -> int:
    """Assert the acceptance on every allocator's entry; returns how many were run."""
    ran = 0
    for allocator, entry in results.items():
        if entry[0] == "static":
            line = entry[1]
            assert "\n" not in line and "static capacity" in line and " at s = " in line, line
            continue
        _, summary, result, quicker = entry
        ran += 1
        assert result.proven, (allocator, result.failure())
        assert summary["complete"], (allocator, summary.get("stop_reason"))
        assert summary["unmet_deficit"]["max_norm"] <= RUN_UNMET_TOL, allocator
        for arm in summary["arms"]:
            assert arm["max_limit_violation"] <= LIMIT_TOL, (allocator, arm["name"])
        # No joint velocity or position limit crossed, by the reference or the plant.
        assert not summary["limits"]["reference"] and not summary["limits"]["plant"], \
            (allocator, summary["limits"])
        assert summary["followed"], (allocator, summary["followed_reasons"])
        # Tight: the same timing 3 % faster fails somewhere the limits it was timed for
        # (derated by the margin it kept: a team timed at its limits' 99 % may carry
        # 3 % more speed on its full limits where statics dominate, as on ur5_ring).
        assert quicker, f"{allocator}: {TIGHT_FACTOR}x faster still carried everywhere"
    return ran

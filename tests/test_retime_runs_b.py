"""Acceptance of ``retime`` on panda_pair: for every allocator, the
simulated run at its fastest timing completes with nothing unmet and no limit
exceeded, and the same timing 3 % faster fails on its planned reference; the load
beyond the team's static capacity is reported, not run.

Behaviour tier (the other scenarios: test_retime_runs_a.py and _c.py, one file per
scenario group so that xdist spreads them over its workers).
"""

from __future__ import annotations

from retime_acceptance import check_runs, retime_and_run


def test_panda_pair_runs_at_its_fastest_timings(tmp_path):
    results = retime_and_run("panda_pair", tmp_path)
    assert check_runs(results) >= 3
    # Master-only cannot hold any bundled load at rest, even at margin 0.
    assert results["master-only"][0] == "static"

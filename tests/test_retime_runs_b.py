"""Acceptance of ``retime`` (issue #18) on panda_pair and ur5_ring: for every
allocator, the simulated run at its fastest timing completes with nothing unmet and
no limit exceeded, and the same timing 3 % faster fails on its planned reference;
the load beyond the team's static capacity is reported, not run.

Behaviour tier (the other scenarios: test_retime_runs_a.py).
"""

from __future__ import annotations

import pytest
from retime_acceptance import check_runs, retime_and_run


@pytest.mark.parametrize("name", ["panda_pair", "ur5_ring"])
def test_runs_at_the_fastest_timings(name, tmp_path):
    results = retime_and_run(name, tmp_path)
    assert check_runs(results) >= 3
    # Master-only cannot hold any bundled load at rest, even at margin 0.
    assert results["master-only"][0] == "static"

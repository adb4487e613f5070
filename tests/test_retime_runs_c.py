"""Acceptance of ``retime`` on ur5_ring, as test_retime_runs_b.py does on
panda_pair. The ring's cascade holds its 24 kg at rest with only 1.2 % to spare, so
retime lowers its 1 % margin (:func:`masterhelper.app.retime.margins_to_try`) and
says so; the run at that timing is still followed.

Behaviour tier.
"""

from __future__ import annotations

from retime_acceptance import check_runs, retime_and_run


def test_ur5_ring_runs_at_its_fastest_timings(tmp_path):
    results = retime_and_run("ur5_ring", tmp_path)
    assert check_runs(results) >= 4
    assert results["master-only"][0] == "static"
    cascade = results["master-helper"]
    assert cascade[0] == "run"
    result = cascade[2]
    assert 0.0 < result.margin < 0.01 and any("margin lowered" in n for n in result.notes)

"""Acceptance of ``retime`` on ur5_pair_box and the paper's planar pair:
for every allocator, the simulated run at its fastest timing completes with nothing
unmet (<= 1e-6 N m) and no torque, velocity or position limit exceeded, and the
same timing 3 % faster fails on its planned reference; where the load is beyond the
team's static capacity that is reported in one line, not run. ur5_pair_box at
12 kg: master-helper's fastest < 0.55 s and the QP's shorter still.

Behaviour tier. (The other bundled scenarios are in test_retime_runs_b.py, so that
the two files run on two workers.)
"""

from __future__ import annotations

import numpy as np
import pytest
from retime_acceptance import check_runs, retime_and_run

from masterhelper.app.scenario import load


@pytest.fixture(scope="module")
def ur5_pair_box(tmp_path_factory):
    return retime_and_run("ur5_pair_box", tmp_path_factory.mktemp("ur5_pair_box"))


@pytest.fixture(scope="module")
def paper_planar(tmp_path_factory):
    return retime_and_run("paper_planar", tmp_path_factory.mktemp("paper_planar"))


def test_ur5_pair_box_runs_at_its_fastest_timings(ur5_pair_box):
    assert check_runs(ur5_pair_box) >= 3


def test_ur5_pair_box_master_helper_and_qp(ur5_pair_box):
    """12 kg: master-helper's fastest is below 0.55 s (uniform scaling's
    reach) and the QP's is shorter than master-helper's."""
    mh, qp = ur5_pair_box["master-helper"][2], ur5_pair_box["qp"][2]
    assert mh.duration_s < 0.55
    assert qp.duration_s < mh.duration_s


def test_master_only_beyond_static_capacity_is_reported(ur5_pair_box):
    """At 12 kg the master alone cannot hold the box: reported with arm, joint and s."""
    kind, line = ur5_pair_box["master-only"]
    assert kind == "static"
    assert "left, wrist_1_joint" in line and "s = 0.000" in line


def test_paper_planar_runs_at_its_fastest_timings(paper_planar):
    assert check_runs(paper_planar) >= 3


def test_paper_planar_master_only_is_the_same_retime():
    """paper_planar_master_only differs from paper_planar only in its allocator, which
    retime does not read (it times every allocator it is given): the same path, team
    and payload, so the same timings (not simulated twice)."""
    a, b = load("paper_planar"), load("paper_planar_master_only")
    assert a.allocator != b.allocator
    raw_a = {k: v for k, v in a.raw.items() if k not in ("control", "name", "description")}
    raw_b = {k: v for k, v in b.raw.items() if k not in ("control", "name", "description")}
    assert raw_a == raw_b
    ctrl_a = {k: v for k, v in a.raw["control"].items() if k != "allocator"}
    ctrl_b = {k: v for k, v in b.raw["control"].items() if k != "allocator"}
    assert ctrl_a == ctrl_b


def test_sinusoid_path_has_a_tangent_at_both_ends():
    """The paper's sinusoid starts and ends at rest: its path is the straight segment,
    whose tangent does not vanish there (TOPP-RA needs it), and its sample is the
    closed form (path composed with the sine timing)."""
    traj = load("paper_planar").trajectory
    assert traj.straight
    for s in (0.0, 1.0):
        assert np.linalg.norm(traj.path(s)[1]) > 0.5

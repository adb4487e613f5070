"""The bundled scenarios: each checks, verifies against Pinocchio and runs within its
limits (issue #4's acceptance for the 6-DOF teams)."""

from __future__ import annotations

import numpy as np
import pytest

from masterhelper.app import scenario
from masterhelper.app.runner import VERIFY_TOLERANCE, run, verify
from masterhelper.cli import main

from conftest import ROOT

BUNDLED = sorted(p.stem for p in (ROOT / "scenarios").glob("*.toml"))


def test_every_bundled_scenario_is_listed(capsys):
    assert main(["scenarios"]) == 0
    listed = [line.split()[0] for line in capsys.readouterr().out.strip().splitlines()]
    assert listed == BUNDLED
    assert {"paper_planar", "paper_planar_master_only", "ur5_pair_box", "ur5_ring",
            "panda_pair"} <= set(BUNDLED)


@pytest.mark.parametrize("name", BUNDLED)
def test_check_passes_on_every_bundled_scenario(name, capsys):
    assert main(["check", str(ROOT / "scenarios" / f"{name}.toml")]) == 0
    assert ": ok" in capsys.readouterr().out


SIX_DOF = ["ur5_pair_box", "ur5_ring", "panda_pair"]


_RUNS: dict = {}


def _run(name, tmp_path_factory):
    """Each 6-DOF scenario is simulated once per session (replay for the pair only)."""
    if name not in _RUNS:
        sc = scenario.load(name)
        _RUNS[name] = run(sc, tmp_path_factory.mktemp(name), plots=False,
                          replay=name == "ur5_pair_box")
    return _RUNS[name]


@pytest.mark.parametrize("name", SIX_DOF)
def test_six_dof_teams_track_within_limits_with_a_saturated_master(name, tmp_path_factory):
    s = _run(name, tmp_path_factory).summary
    master = s["arms"][0]
    assert max(master["saturated_time_s"]) > 0, "the master must saturate"
    for arm in s["arms"]:
        assert arm["max_limit_violation"] <= 1e-9
    assert s["tracking"]["max_position_error_m"] <= 1e-3
    assert s["unmet_deficit"]["max_norm"] <= 1e-6
    assert s["complete"]


def test_ring_saturates_every_arm_but_the_last(tmp_path_factory):
    arms = _run("ur5_ring", tmp_path_factory).summary["arms"]
    assert len(arms) == 6 and all(a["torque_limit"] is not None for a in arms)
    assert all(max(a["saturated_time_s"]) > 0 for a in arms[:-1])
    assert max(arms[-1]["saturated_time_s"]) == 0


def test_pair_writes_a_small_replay(tmp_path_factory):
    page = _run("ur5_pair_box", tmp_path_factory).out_dir / "replay.html"
    assert page.is_file() and page.stat().st_size < 10e6


@pytest.mark.parametrize("name", SIX_DOF)
def test_six_dof_teams_verify(name):
    result = verify(scenario.load(name), states=50)
    assert result["saturated_states"] > 0
    assert result["max_joint_acc_error"] <= VERIFY_TOLERANCE
    assert result["max_object_acc_error"] <= VERIFY_TOLERANCE


def test_ring_size_is_a_key(capsys):
    assert main(["check", "ur5_ring", "--set", "ring.m=4"]) == 0
    assert "4 arm(s)" in capsys.readouterr().out


def test_panda_redundancy_hands_on_without_loss():
    """A saturated 7-DOF master gives up only what its tool can pass on: its
    deficit is J^T of the handed-on wrench, and nothing is lost."""
    from masterhelper.app.runner import controller_for, reference_for

    sc = scenario.load("panda_pair")
    ref = reference_for(sc, np.linspace(0.0, 1.0, 101))
    ctrl = controller_for(sc)
    k = 50
    q, v, a = ([ref.q[i][k] for i in range(2)], [ref.v[i][k] for i in range(2)],
               [ref.a[i][k] for i in range(2)])
    step = ctrl.compute(q, v, q, v, a)
    master, arm = step.arms[0], sc.team.arms[0]
    assert master.saturated.any()
    J = arm.tool_jacobian(q[0])
    np.testing.assert_allclose(J.T @ master.wrench_missing, master.deficit, atol=1e-8)
    assert np.all(np.abs(master.tau) <= arm.torque_limit * (1 + 1e-12))
    assert step.unmet_norm <= 1e-9

"""Runs that say whether they were followed, and what produced them.

The Panda case: two Pandas carrying 5 kg over a 0.2 s move (the bundled
panda_pair with ``--set payload.mass=5 --set trajectory.duration=0.2``).
"""

from __future__ import annotations

import json

import numpy as np
import pytest

from masterhelper.app import scenario
from masterhelper.app import sweep as sw
from masterhelper.app.runner import run
from masterhelper.cli import main
from masterhelper.model.arm import Arm
from masterhelper.motion import plan

from conftest import ROOT

PANDA = str(ROOT / "scenarios" / "panda_pair.toml")
FAST = ["--set", "payload.mass=5", "--set", "trajectory.duration=0.2"]
#: The first 0.12 s of it hold the unmet torque (from 4 ms) and the velocity crossings.
SHORT = ["--set", "simulation.duration=0.12"]
QUIET = ["--no-plots", "--no-replay", "--quiet"]


@pytest.fixture(scope="module")
def panda(tmp_path_factory):
    """The Panda case run through the CLI: (exit code, stdout, stderr, summary, folder)."""
    out = tmp_path_factory.mktemp("panda") / "run"
    capture = pytest.MonkeyPatch()
    import io
    import sys

    stdout, stderr = io.StringIO(), io.StringIO()
    capture.setattr(sys, "stdout", stdout)
    capture.setattr(sys, "stderr", stderr)
    try:
        code = main(["run", PANDA, *FAST, *SHORT, "--out", str(out), *QUIET])
    finally:
        capture.undo()
    summary = json.loads((out / "summary.json").read_text())
    return code, stdout.getvalue(), stderr.getvalue(), summary, out


def test_panda_case_is_not_followed_and_says_why(panda):
    code, stdout, stderr, summary, _ = panda
    assert code == 0 and summary["complete"] is True  # complete keeps its meaning
    assert summary["followed"] is False
    reasons = summary["followed_reasons"]
    assert any(r.startswith("torque unmet: ") and "arm 'right', joint panda_joint6" in r
               for r in reasons), reasons
    # Its velocity violation is named: arm, joint, time, value, limit.
    velocity = [r for r in reasons if "arm 'right' joint panda_joint4: velocity" in r]
    assert velocity and "beyond its limit 2.175 rad/s" in velocity[0]
    assert "at t = 0.1" in velocity[0]
    assert summary["arms"][1]["max_velocity_ratio"] > 1.5
    assert summary["arms"][0]["min_position_margin_rad"] > 0
    # The console prints the verdict first, in one line; the reference check warned first.
    first = stdout.splitlines()[0]
    assert first.startswith("verdict: NOT FOLLOWED: torque unmet: ")
    assert "warning: the planned reference crosses a joint limit: arm 'right' joint " \
           "panda_joint4: velocity" in stderr


def test_strict_exits_1_when_not_followed(tmp_path, capsys):
    # The plan already leaves torque unmet: --strict refuses before simulating (the
    # pre-run evaluation, masterhelper.app.prerun); a run that is simulated and not
    # followed exits 1 too (test_a_followed_run, with a tighter tolerance).
    assert main(["run", PANDA, *FAST, "--set", "simulation.duration=0.06", "--out",
                 str(tmp_path / "strict"), "--strict", *QUIET]) == 1
    err = capsys.readouterr().err
    assert "would leave torque unmet" in err and "(--strict: not run)" in err
    assert not (tmp_path / "strict").exists()


def test_a_followed_run(tmp_path, capsys):
    out = tmp_path / "paper"
    argv = ["run", str(ROOT / "scenarios" / "paper_planar.toml"), "--set",
            "simulation.duration=0.05", "--out", str(out), "--strict", *QUIET]
    assert main(argv) == 0
    assert capsys.readouterr().out.splitlines()[0] == "verdict: followed"
    summary = json.loads((out / "summary.json").read_text())
    assert summary["followed"] is True and summary["followed_reasons"] == []
    # A tolerance tighter than the run's error makes the same run not followed.
    err = summary["tracking"]["max_position_error_m"]
    assert 0 < err < summary["tracking"]["tolerance_m"]
    assert main([*argv, "--overwrite", "--set", f"tracking.tolerance_m={err / 2}"]) == 1
    tight = json.loads((out / "summary.json").read_text())
    assert tight["followed_reasons"][0].startswith("object error ")


def test_the_summary_reproduces_its_run(panda, tmp_path):
    """Loading the resolved scenario (here through the summary.json itself) gives the
    same summary: every number, the verdict, the limits."""
    _, _, _, first, out = panda
    resolved = first["provenance"]["scenario"]
    assert resolved["payload"]["mass"] == 5 and resolved["trajectory"]["duration"] == 0.2
    assert resolved["simulation"]["duration"] == 0.12 and "baumgarte" in resolved["simulation"]
    assert first["provenance"]["overrides"] == {"payload.mass": 5, "trajectory.duration": 0.2,
                                                "simulation.duration": 0.12}
    assert first["provenance"]["command"].startswith("masterhelper run ")
    versions = first["provenance"]["versions"]
    assert versions["pin"] == "4.1.0" and versions["numpy"] == np.__version__
    assert versions["masterhelper"] and "mujoco" in versions
    again = run(scenario.load(out / "summary.json"), tmp_path / "again", plots=False,
                replay=False).summary

    def body(s):
        return {k: v for k, v in s.items() if k not in ("wall_time_s", "provenance")}

    assert body(again) == body(first)
    assert again["provenance"]["scenario"] == resolved  # a fixed point


def test_a_sweep_row_carries_the_verdict(tmp_path):
    distributed = pytest.importorskip("distributed")
    with distributed.LocalCluster(n_workers=1, threads_per_worker=1, processes=False,
                                  dashboard_address=None) as cluster, \
            distributed.Client(cluster) as client:
        result = sw.sweep(PANDA, ["payload.mass=5"], client=client, out_dir=tmp_path / "sw",
                          sets={"trajectory.duration": 0.2, "simulation.duration": 0.12})
    (row,) = result.rows
    assert row["complete"] == "true" and row["followed"] == "false"
    assert "arm 'right' joint panda_joint4: velocity" in row["followed_reasons"]
    assert result.not_followed == 1 and result.info["not_followed_points"] == 1
    assert "provenance.command" not in row  # the resolved scenario is no column


def test_stop_on_violation_ends_the_run_at_the_crossing(tmp_path):
    sc = scenario.load(PANDA, {"payload.mass": 5, "trajectory.duration": 0.2,
                               "simulation.duration": 0.12, "limits.on_violation": "stop"})
    result = run(sc, tmp_path / "stop", plots=False, replay=False)
    s = result.summary
    assert s["complete"] is False and s["followed"] is False
    stopped = s["limits"]["stopped_by"]
    assert stopped["kind"] == "velocity" and abs(stopped["value"]) > stopped["limit"]
    assert s["stop_reason"].startswith(f"arm {stopped['arm']!r} joint {stopped['joint']}: "
                                       "velocity ")
    assert "limits.on_violation" in s["stop_reason"]
    # It stopped at the first crossing: every logged state is within the limits.
    assert max(a["max_velocity_ratio"] for a in s["arms"]) == pytest.approx(
        abs(stopped["value"]) / stopped["limit"])
    for i, arm in enumerate(sc.team.arms):
        assert np.all(np.abs(result.log.v[i]) <= arm.velocity_limit)
    np.testing.assert_allclose(result.log.t[-1] + sc.control_dt, stopped["t"], atol=1e-12)


# --------------------------------------------------------------- IK messages
def test_ik_start_without_seed_is_chosen_and_said(ur5_pair):
    """Without ik_seed the planner starts IK from the neutral posture if it converges
    there, else tries several starts and reports its choice."""
    import copy

    from masterhelper.motion.ik_start import choose_start

    team = copy.copy(ur5_pair.team)
    arm = copy.copy(team.arms[0])
    arm.ik_seed_given = False
    team.arms = [arm, *team.arms[1:]]
    ref = plan(team, ur5_pair.trajectory, np.arange(3) * 1e-3)
    choice = ref.starts[arm.name]
    assert (choice.label, choice.tried) == ("neutral", 1)
    assert choice.describe(arm.name).startswith(
        f"arm {arm.name!r} has no ik_seed: IK from 1 start(s); chose the neutral start")
    target = ref.object_poses[0] * team.grasps[0]
    assert arm.tool_placement(ref.q[0][0]).isApprox(target, 1e-10)
    # A target IK does not reach from the neutral posture (found by a seeded search):
    # several starts, the choice said, and its solution on the target.
    far = arm.tool_placement(np.array([1.177, -1.244, -2.991, 2.841, -1.21, -1.116]))
    choice = choose_start(arm, far)
    assert choice.tried > 1 and 1 <= choice.converged < choice.tried
    assert choice.label != "neutral" and "farthest from a singularity" in choice.describe("a")
    assert arm.tool_placement(choice.q).isApprox(far, 1e-10)


def test_ik_failure_within_reach_blames_the_start(ur5):
    from masterhelper.errors import IKError
    from masterhelper.motion import solve_ik

    target = ur5.tool_placement(ur5.ik_seed + np.array([1.5, -0.8, 0.9, 0.5, -1.0, 0.7]))
    with pytest.raises(IKError) as exc:
        solve_ik(ur5, target, ur5.ik_seed, max_iter=3)
    msg = str(exc.value)
    assert exc.value.cause == "start" and "give ik_seed" in msg and "within its reach" in msg
    assert f"residual {exc.value.residual_m:.3g} m, {exc.value.residual_rad:.3g} rad" in msg
    xyz = [round(float(x), 4) + 0.0 for x in target.translation]
    assert f"tool target xyz = {xyz} m" in msg


def test_panda_chain_end_frames():
    arm = Arm.from_robot_data("panda", tool_frame="panda_hand_tcp", with_visuals=False,
                              locked_joints=["panda_finger_joint1", "panda_finger_joint2"])
    assert arm.chain_end_frames()[:2] == ["panda_hand_tcp", "panda_hand"]
    assert not [f for f in arm.chain_end_frames() if "finger" in f]


def test_console_table_stays_aligned_for_large_numbers(panda):
    from masterhelper.cli.summary import format_summary

    _, _, _, summary, _ = panda
    big = json.loads(json.dumps(summary))
    big["arms"][0]["peak_abs_required_torque"] = [1.5e7] * 7
    big["arms"][1]["peak_abs_torque"] = [123456.0] * 7
    lines = format_summary(big).splitlines()
    head = next(i for i, ln in enumerate(lines) if ln.strip().startswith("arm "))
    table = lines[head:head + 3]
    for column in ("peak required", "saturated [s]", "viol"):
        start = table[0].index(column)
        for row in table[1:]:
            assert row[start - 1] == " " and row[start] != " ", (column, row)

"""Reference motion: trajectories and joint references against finite differences."""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest

from masterhelper.errors import IKError, InvalidValue
from masterhelper.motion import MinimumJerk, Sinusoid, plan, solve_ik

H = 1e-5


def _check_derivatives(traj, times):
    """Twist = d/dt of the pose (log6 on SE(3)); acceleration = d/dt of the twist (both LOCAL)."""
    for t in times:
        pose, twist, acc = traj.sample(t)
        plus, tw_p, _ = traj.sample(t + H)
        minus, tw_m, _ = traj.sample(t - H)
        ahead, behind = pin.log6(pose.actInv(plus)).vector, pin.log6(pose.actInv(minus)).vector
        fd_twist = (ahead - behind) / (2 * H)
        np.testing.assert_allclose(twist, fd_twist, atol=1e-7)
        np.testing.assert_allclose(acc, (tw_p - tw_m) / (2 * H), atol=1e-5)


def test_sinusoid_derivatives_and_paper_values():
    center = pin.SE3(np.eye(3), np.array([1.7, 0.5, 0.0]))
    traj = Sinusoid(center, [0.5, 0.5, 0.0], np.pi / 2, 1.0, 2.0)
    _check_derivatives(traj, np.linspace(0.1, 1.9, 7))
    start, v0, _ = traj.sample(0.0)
    np.testing.assert_allclose(start.translation, [1.2, 0.0, 0.0], atol=1e-12)
    np.testing.assert_allclose(v0, 0.0, atol=1e-12)  # the paper's motion starts at rest


def test_minimum_jerk_derivatives_and_ends():
    start = pin.SE3(pin.rpy.rpyToMatrix(0.1, 0.0, 0.2), np.array([0.5, 0.0, 0.3]))
    goal = pin.SE3(pin.rpy.rpyToMatrix(0.0, 0.3, -0.4), np.array([0.7, 0.2, 0.5]))
    traj = MinimumJerk(start, goal, 2.0)
    _check_derivatives(traj, np.linspace(0.1, 1.9, 7))
    end, v_end, a_end = traj.sample(2.0)
    assert end.isApprox(goal, 1e-12)
    np.testing.assert_allclose(v_end, 0.0, atol=1e-12)
    np.testing.assert_allclose(a_end, 0.0, atol=1e-12)


def test_bad_duration():
    with pytest.raises(InvalidValue, match=r"trajectory.duration = 0: duration must be > 0"):
        MinimumJerk(pin.SE3.Identity(), pin.SE3.Identity(), 0)


@pytest.mark.parametrize("which", ["paper", "ur5_pair"])
def test_joint_references_follow_the_chains(request, which):
    """Tools sit on their grasps; q̇_d and q̈_d are the time derivatives of q_d."""
    sc = request.getfixturevalue(which)
    dt = 1e-4
    for t in (0.5, 1.3):
        _check_arm_references(sc, t + dt * np.arange(-1, 2), dt)


def _check_arm_references(sc, times, dt):
    team = sc.team
    # Warm start along a coarse grid up to the times, as a run does.
    lead = np.arange(0.0, times[0] - dt / 2, 0.01)
    ref = plan(team, sc.trajectory, np.concatenate([lead, times]))
    n = len(lead)
    for i, arm in enumerate(team.arms):
        for k in range(len(lead) + len(times)):
            target = ref.object_poses[k] * team.grasps[i]
            err = pin.log6(arm.tool_placement(ref.q[i][k]).actInv(target)).vector
            np.testing.assert_allclose(err, 0.0, atol=1e-11)
        for k in (n + 1,):
            dq = pin.difference(arm.model, ref.q[i][k - 1], ref.q[i][k + 1]) / (2 * dt)
            np.testing.assert_allclose(ref.v[i][k], dq, atol=1e-6)
            np.testing.assert_allclose(ref.a[i][k], (ref.v[i][k + 1] - ref.v[i][k - 1]) / (2 * dt),
                                       atol=1e-4)


def test_ik_failure_names_time_and_residual(ur5):
    far = pin.SE3(np.eye(3), np.array([5.0, 0.0, 0.0]))
    with pytest.raises(IKError) as exc:
        solve_ik(ur5, far, ur5.ik_seed, time=0.25, max_iter=50)
    msg = str(exc.value)
    # The cause (out of reach, with the distance), the tool's target and the residual in units.
    assert msg.startswith("IK failed for arm 'ur5' at t = 0.25 s: the tool target xyz = [5.0, ")
    assert "\n" not in msg
    assert "out of its reach" in msg and exc.value.cause == "reach" and exc.value.residual > 1.0
    assert f"(residual {exc.value.residual_m:.3g} m, " in msg

"""The compiled planner (src/ik.cpp) against its Python specification, and plan once."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pinocchio as pin
import pytest

from masterhelper.app import scenario
from masterhelper.errors import IKError
from masterhelper.model.team import Team
from masterhelper.motion import PlanCache, Sinusoid, plan, plan_once
from masterhelper.motion.planning import arm_key, trajectory_key

ROOT = Path(__file__).resolve().parents[1]
BUNDLED = sorted(p.stem for p in (ROOT / "scenarios").glob("*.toml"))
#: Every STRIDE-th control instant of the first SPAN seconds: a short path with the
#: run's spacing, then a coarser stretch (warm starts from farther away).
SPAN, STRIDE = 0.05, 20
TOL = 1e-10


def _times(sc) -> np.ndarray:
    t = sc.sample_times()
    return np.concatenate([t[t < SPAN], t[t >= SPAN][::STRIDE]])


def _sample_diffs(a, b) -> np.ndarray:
    """Per sample, the largest absolute difference, shape (N,)."""
    return np.abs(np.asarray(a) - np.asarray(b)).reshape(len(a), -1).max(axis=1)


@pytest.fixture(scope="module", params=BUNDLED)
def planned(request):
    sc = scenario.load(ROOT / "scenarios" / f"{request.param}.toml")
    times = _times(sc)
    return sc, plan(sc.team, sc.trajectory, times), plan(sc.team, sc.trajectory, times,
                                                           compiled=False)


def test_compiled_plan_equals_the_python_one(planned):
    """q, v, a of every arm and the object's poses, twists, accelerations, at every
    sample, to 1e-10; for a redundant arm (more joints than task rows), except at
    isolated samples where the two IKs' stopping test |err| < 1e-13 falls the other
    way in round-off: there one more iteration moves the spare freedom by one
    null-space posture step, and the difference decays again within a few samples."""
    sc, compiled, python = planned
    np.testing.assert_array_equal(compiled.times, python.times)
    for a, b in zip(compiled.object_poses, python.object_poses):
        np.testing.assert_allclose(a.homogeneous, b.homogeneous, rtol=0, atol=TOL)
    np.testing.assert_allclose(compiled.object_twists, python.object_twists, rtol=0, atol=TOL)
    np.testing.assert_allclose(compiled.object_accelerations, python.object_accelerations,
                               rtol=0, atol=TOL)
    for i, arm in enumerate(sc.team.arms):
        diff = np.max([_sample_diffs(getattr(compiled, x)[i], getattr(python, x)[i])
                       for x in ("q", "v", "a")], axis=0)
        if arm.nv == len(arm.task_rows):
            assert diff.max() <= TOL, (arm.name, diff.max())
            continue
        off = np.flatnonzero(diff > TOL)
        assert len(off) <= max(2, len(diff) // 100), (arm.name, off)
        assert diff.max() < 1e-5, (arm.name, diff.max())
        for k in off:  # isolated: back within 1e-10 a few samples later
            assert np.any(diff[k + 1:k + 20] <= TOL) or k + 1 == len(diff), (arm.name, k)


def test_compiled_plan_tracks_the_grasps(planned):
    """The compiled q_d puts each tool on its grasp (not only equal to the Python)."""
    sc, compiled, _ = planned
    for i, arm in enumerate(sc.team.arms):
        for k in (0, len(compiled.times) // 2, len(compiled.times) - 1):
            target = compiled.object_poses[k] * sc.team.grasps[i]
            err = pin.log6(arm.tool_placement(compiled.q[i][k]).actInv(target)).vector
            assert np.linalg.norm(err[arm.task_rows]) < 1e-12


@pytest.mark.parametrize("compiled", [True, False])
def test_out_of_reach_raises_the_same_ik_error(ur5_pair, compiled):
    """The path leaves the workspace: the same arm, time and residual from both planners."""
    sc = ur5_pair
    center = sc.trajectory.sample(0.0)[0]
    far = Sinusoid(center, [3.0, 0.0, 0.0], np.pi / 2, 0.0, 1.0)
    times = np.arange(0.0, 1.0, 0.01)
    with pytest.raises(IKError) as exc:
        plan(sc.team, far, times, compiled=compiled)
    with pytest.raises(IKError) as ref:
        plan(sc.team, far, times, compiled=False)
    assert exc.value.arm == ref.value.arm == sc.team.arms[0].name
    assert exc.value.time == ref.value.time > 0.0
    assert exc.value.residual == pytest.approx(ref.value.residual, rel=1e-6)
    assert exc.value.residual > 1e-3
    assert str(exc.value).split("residual")[0] == str(ref.value).split("residual")[0]
    assert "tool target" in str(exc.value) and "reach" in str(exc.value)


def test_the_arms_planned_side_by_side_equal_each_planned_alone(ur5_pair):
    """plan() plans a team's arms in threads (the compiled planner releases the GIL
    over its loop): each arm's reference is, bit for bit, that arm's planned alone."""
    sc = ur5_pair
    times = sc.sample_times()[:500]
    both = plan(sc.team, sc.trajectory, times)
    for i, (arm, grasp) in enumerate(zip(sc.team.arms, sc.team.grasps)):
        alone = plan(Team([arm], sc.team.payload, [grasp]), sc.trajectory, times)
        for x in ("q", "v", "a"):
            np.testing.assert_array_equal(getattr(both, x)[i], getattr(alone, x)[0])


@pytest.mark.parametrize("compiled", [True, False])
def test_branch_jump_raises_the_same_ik_error(paper, compiled):
    sc = paper
    times = np.arange(0.0, 1.0, 0.05)
    with pytest.raises(IKError) as exc:
        plan(sc.team, sc.trajectory, times, max_joint_step=1e-3, compiled=compiled)
    with pytest.raises(IKError) as ref:
        plan(sc.team, sc.trajectory, times, max_joint_step=1e-3, compiled=False)
    assert str(exc.value) == str(ref.value)
    assert (exc.value.arm, exc.value.time, exc.value.residual) == \
        (ref.value.arm, ref.value.time, 0.0)
    assert "jumped" in str(exc.value)


def test_plan_once_reuses_each_arms_reference(paper):
    sc = paper
    times = np.arange(0.0, 0.3, 0.01)
    cache = PlanCache()
    with plan_once(cache):
        first = plan(sc.team, sc.trajectory, times)
        assert (cache.hits, cache.misses) == (0, 1 + sc.team.m)  # the path, then each arm
        first.q[0][:] = np.nan  # the caller's copy: the cache keeps its own
        again = plan(sc.team, sc.trajectory, times)
        assert (cache.hits, cache.misses) == (1 + sc.team.m, 1 + sc.team.m)
    fresh = plan(sc.team, sc.trajectory, times)
    for x in ("q", "v", "a"):
        for i in range(sc.team.m):
            np.testing.assert_array_equal(getattr(again, x)[i], getattr(fresh, x)[i])
    # Outside the block nothing is cached; another sample grid is another path.
    assert cache.hits == 1 + sc.team.m
    with plan_once(cache):
        plan(sc.team, sc.trajectory, times[:-1])
    assert cache.hits == 1 + sc.team.m


def test_what_the_reference_depends_on():
    """The keys ignore what planning ignores (payload, torque limits, the plant) and
    see what it reads (IK seed, grasps, trajectory, times)."""
    path = ROOT / "scenarios" / "paper_planar.toml"
    base = scenario.load(path)
    heavier = scenario.load(path, {"payload.mass": 9.0, "plant.link_mass_scale": 1.2})
    times = np.arange(0.0, 0.2, 0.01)
    for arm, grasp, other, other_grasp in zip(base.team.arms, base.team.grasps,
                                              heavier.team.arms, heavier.team.grasps):
        assert arm_key(arm, grasp) == arm_key(other, other_grasp)
    arm, grasp = base.team.arms[0], base.team.grasps[0]
    moved = pin.SE3(grasp.rotation, grasp.translation + np.array([1e-9, 0.0, 0.0]))
    assert arm_key(arm, moved) != arm_key(arm, grasp)
    assert arm_key(arm, grasp) != arm_key(base.team.arms[1], grasp)
    assert trajectory_key(base.trajectory, times) == trajectory_key(heavier.trajectory, times)
    assert trajectory_key(base.trajectory, times) != trajectory_key(base.trajectory, times[1:])
    later = scenario.load(path, {"trajectory.t0": 1.01})
    assert trajectory_key(later.trajectory, times) != trajectory_key(base.trajectory, times)


def test_sweep_points_share_one_plan():
    """Two sweep points that differ by the payload's mass plan the reference once, and
    the point served from the cache summarises exactly as one planned afresh."""
    from masterhelper.app.sweep import run_point
    from masterhelper.motion.planning import PLANS

    path = ROOT / "scenarios" / "paper_planar.toml"
    short = {"simulation.duration": 0.02}
    PLANS.clear()
    light, heavy = (run_point(path, {**short, "payload.mass": m}, None) for m in (20.0, 40.0))
    assert light["complete"] and heavy["complete"]
    assert (PLANS.hits, PLANS.misses) == (3, 3)  # the path and two arms, once each
    PLANS.clear()
    fresh = run_point(path, {**short, "payload.mass": 40.0}, None)
    assert PLANS.hits == 0
    skip = ("wall_time_s", "wall_time_per_sim_s", "controller_seconds")
    assert {k: v for k, v in heavy.items() if not k.startswith(skip)} == \
        {k: v for k, v in fresh.items() if not k.startswith(skip)}
    assert heavy != light


@pytest.mark.parametrize("fixture", ["paper", "ur5_pair"])
def test_damped_rates_equal_the_python_ones(request, fixture):
    """Where the rates are damped (a max_condition below the Jacobians' condition
    numbers, 4-11 on these paths) the compiled planner takes the SVD the Python's
    joint_rates takes, and agrees with it to 1e-10; the rates do change."""
    sc = request.getfixturevalue(fixture)
    times = sc.sample_times()[:30]
    kwargs = {"max_condition": 6.0}
    compiled = plan(sc.team, sc.trajectory, times, **kwargs)
    python = plan(sc.team, sc.trajectory, times, compiled=False, **kwargs)
    plain = plan(sc.team, sc.trajectory, times)
    for i in range(sc.team.m):
        for x in ("q", "v", "a"):
            np.testing.assert_allclose(getattr(compiled, x)[i], getattr(python, x)[i],
                                       rtol=0, atol=TOL)
    np.testing.assert_allclose(compiled.q[0], plain.q[0], rtol=0, atol=TOL)
    assert np.abs(compiled.v[0] - plain.v[0]).max() > 1e-6  # damped: not the exact rates


def _retimed(sc):
    from masterhelper.motion.timing import MinimumJerkTiming
    return sc.trajectory.retimed(MinimumJerkTiming(sc.trajectory.duration))


@pytest.mark.parametrize("fixture, make", [
    ("paper", lambda sc: sc.trajectory),  # the sinusoid's closed form
    ("paper", lambda sc: Sinusoid(sc.trajectory.center, [0.3, -0.2, 0.1], 3.0, 0.2, 2.0)),
    ("paper", _retimed),                  # path and timing composed, sample by sample
    ("ur5_pair", lambda sc: sc.trajectory),  # min-jerk: exp6 in one compiled call
], ids=["sinusoid", "curved-sinusoid", "retimed", "min-jerk"])
def test_batched_samples_equal_the_samples(request, fixture, make):
    """Trajectory.sample_many (the compiled planner's input) equals sample() at every
    time, before, during and after the motion."""
    trajectory = make(request.getfixturevalue(fixture))
    times = np.concatenate([[-0.5], np.linspace(0.0, trajectory.duration, 41),
                            [trajectory.duration + 0.5]])
    batch = trajectory.sample_many(times)
    for k, t in enumerate(times):
        pose, twist, acc = trajectory.sample(float(t))
        np.testing.assert_allclose(batch.pose(k).homogeneous, pose.homogeneous, rtol=0,
                                   atol=1e-14)
        np.testing.assert_allclose(batch.twists[k], twist, rtol=0, atol=1e-14)
        np.testing.assert_allclose(batch.accelerations[k], acc, rtol=0, atol=1e-14)
    poses = batch.poses()
    assert len(poses) == len(times) and all(isinstance(p, pin.SE3) for p in poses)
    np.testing.assert_array_equal(poses[3].homogeneous, batch.pose(3).homogeneous)
    assert np.abs(batch.twists).max() > 0.01  # it moves


def test_undamped_rates_through_either_conditioning_bound(ur5_pair):
    """At max_condition = 100 (threshold 0.25 * 100^2 on cond(J)^2) the UR5s' cheap
    bound trace(G)^6 / det(G) (G = J J^T) is above it and trace(G) trace(G^-1) below:
    the compiled planner skips the SVD on the second bound, and its rates are the
    undamped ones, as the Python's (cond(J) ~ 10 < 100)."""
    sc = ur5_pair
    times = sc.sample_times()[:30]
    compiled = plan(sc.team, sc.trajectory, times, max_condition=100.0)
    python = plan(sc.team, sc.trajectory, times, compiled=False, max_condition=100.0)
    plain = plan(sc.team, sc.trajectory, times)
    for i, arm in enumerate(sc.team.arms):
        J = arm.tool_jacobian(compiled.q[i][-1])[arm.task_rows]
        G = J @ J.T
        assert np.trace(G) ** 6 / np.linalg.det(G) > 0.25 * 100.0**2
        assert np.trace(G) * np.trace(np.linalg.inv(G)) < 0.25 * 100.0**2
        for x in ("q", "v", "a"):
            np.testing.assert_allclose(getattr(compiled, x)[i], getattr(python, x)[i],
                                       rtol=0, atol=TOL)
            np.testing.assert_allclose(getattr(compiled, x)[i], getattr(plain, x)[i],
                                       rtol=0, atol=TOL)

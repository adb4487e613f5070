"""The team's joint path in s (PathTable) and one allocator's feasible path states.

Unit tier: the table's interpolation (exact at grid points, derivatives by
finite differences in s), its composition with a timing against the planner on
the timed trajectory, the affinity of the affine allocators' torques in
(s̈, ṡ²), the ends of the s̈ intervals and of the velocity bound; the timings a
retimed path runs on (tabulated, on the control grid) and the sinusoid's paths.
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest

from masterhelper.app.path_feasibility import AFFINE_ALLOCATORS, PathFeasibility
from masterhelper.app.scenario import load
from masterhelper.errors import InvalidValue
from masterhelper.motion.path_table import plan_path
from masterhelper.motion.planning import plan
from masterhelper.motion.timing import TabulatedTiming, on_control_grid
from masterhelper.motion.trajectories import Sinusoid, Trajectory

GRID = np.linspace(0.0, 1.0, 61)


@pytest.fixture(scope="module")
def ur5():
    sc = load("ur5_pair_box")
    return sc, plan_path(sc.team, sc.trajectory, GRID)


def test_exact_at_grid_points(ur5):
    _, table = ur5
    for k in (0, 17, 60):
        q, dq, ddq = table.at(GRID[k])
        for i in range(table.m):
            np.testing.assert_allclose(q[i], table.reference.q[i][k], atol=1e-12)
            np.testing.assert_allclose(dq[i], table.reference.v[i][k], atol=1e-12)
            np.testing.assert_allclose(ddq[i], table.reference.a[i][k], atol=1e-12)


def test_derivatives_by_finite_differences(ur5):
    """Off the grid: d/ds of q(s) is q'(s) (to the interpolation's order) and d/ds of
    q'(s) is q''(s) (exactly: q'' is that interpolant's derivative)."""
    _, table = ur5
    h = 1e-6
    for s in (0.123, 0.5071, 0.91):
        q_p, dq_p, _ = table.at(s + h)
        q_m, dq_m, _ = table.at(s - h)
        _, dq, ddq = table.at(s)
        for i in range(table.m):
            scale = 1.0 + np.max(np.abs(dq[i]))
            assert np.max(np.abs((q_p[i] - q_m[i]) / (2 * h) - dq[i])) < 1e-4 * scale
            scale2 = 1.0 + np.max(np.abs(ddq[i]))
            assert np.max(np.abs((dq_p[i] - dq_m[i]) / (2 * h) - ddq[i])) < 1e-6 * scale2


def test_sample_composes_with_the_timing(ur5):
    """The table composed with the file's timing at (s(t), s̈, ṡ²) gives the planner's
    reference on the timed trajectory (two non-redundant UR5s, so q(s) is a path)."""
    sc, table = ur5
    times = np.linspace(0.05, 2.95, 7)
    ref = plan(sc.team, sc.trajectory, times)
    for k, t in enumerate(times):
        s, ds, dds = sc.trajectory.timing.at(float(t))
        q, v, a = table.sample(s, dds, ds * ds)
        for i in range(table.m):
            np.testing.assert_allclose(q[i], ref.q[i][k], atol=2e-6)
            np.testing.assert_allclose(v[i], ref.v[i][k], atol=2e-5)
            np.testing.assert_allclose(a[i], ref.a[i][k], atol=2e-4)


@pytest.mark.parametrize("allocator", AFFINE_ALLOCATORS)
def test_affine_allocators_are_affine(ur5, allocator):
    """Torques before clipping at random (u, x) equal c0 + cu u + cx x (three evaluations),
    and the exact s̈ interval's ends are feasible, just outside them not."""
    sc, table = ur5
    pf = PathFeasibility(sc, allocator, table)
    rng = np.random.default_rng(3)
    for s in (0.2, 0.65):
        coef = pf.affine(s)
        for u, x in rng.uniform([-30, 0], [30, 20], size=(3, 2)):
            rows = np.concatenate(pf.required(s, u, x))
            full = np.concatenate(pf.required(s, 0.0, 0.0))
            assert rows.shape == full.shape
            pred = coef.c0 + coef.cu * u + coef.cx * x
            # Every arm is limited in ur5_pair_box: the rows are all joints, in order.
            np.testing.assert_allclose(rows, pred, atol=1e-9 * (1 + np.max(np.abs(rows))))
        x = 4.0
        rng_u = pf.u_range(s, x, -200.0, 200.0)
        if rng_u is None:
            assert pf.check(s, 0.0, x) is not None
            continue
        lo, hi = rng_u
        assert pf.check(s, lo, x) is None and pf.check(s, hi, x) is None
        for end, step in ((lo, -1e-6), (hi, 1e-6)):
            if -200.0 < end < 200.0:
                assert pf.check(s, end + step * (1 + abs(end)), x) is not None


def test_bisected_range_of_the_cascade(ur5):
    """master-helper: the bisected ends are feasible, a little beyond them is not."""
    sc, table = ur5
    pf = PathFeasibility(sc, "master-helper", table, mass=14.0)
    s, x, lo, hi = 0.4, 2.0, -80.0, 80.0
    u_lo, u_hi = pf.u_range(s, x, lo, hi)
    res = (hi - lo) / 16 / 2**20
    assert pf.check(s, u_lo, x) is None and pf.check(s, u_hi, x) is None
    assert u_hi < hi  # the cascade runs out above some s̈ here
    assert pf.check(s, u_hi + res, x) is not None


def test_velocity_bound(ur5):
    """At x_velocity(s) one joint is exactly at its velocity limit and none beyond."""
    sc, table = ur5
    pf = PathFeasibility(sc, "pseudo-inverse", table)
    for s in (0.3, 0.5):
        x = pf.x_velocity(s)
        assert 0 < x < np.inf
        _, v, _ = table.sample(s, 0.0, x)
        ratio = max(float(np.max(np.abs(vi) / arm.velocity_limit))
                    for vi, arm in zip(v, sc.team.arms))
        assert ratio == pytest.approx(1.0, rel=1e-9)
        arm, joint = pf.velocity_limiting(s)
        assert arm in ("left", "right") and joint.endswith("_joint")


def test_bad_grid(ur5):
    sc, _ = ur5
    with pytest.raises(InvalidValue):
        plan_path(sc.team, sc.trajectory, [0.0, 0.5, 0.4])


# ------------------------------------------------------------- timings of a retimed path
def _finite_difference_checks(timing, times, h=1e-7):
    for t in times:
        s_p, sd_p, _ = timing.at(t + h)
        s_m, sd_m, _ = timing.at(t - h)
        s, sd, sdd = timing.at(t)
        assert (s_p - s_m) / (2 * h) == pytest.approx(sd, abs=1e-5)
        assert (sd_p - sd_m) / (2 * h) == pytest.approx(sdd, abs=1e-4 * (1 + abs(sdd)))


def test_tabulated_timing():
    """ṡ on a grid with constant s̈ between grid points: s(0) = 0, s(T) = 1, ṡ and s̈
    the derivatives of s and ṡ (finite differences inside intervals), the grid's speeds
    at the grid's times, at rest outside [0, T]."""
    ss = np.linspace(0.0, 1.0, 6)
    sd = np.array([0.0, 1.0, 1.5, 1.5, 0.8, 0.0])
    timing = TabulatedTiming(ss, sd)
    assert timing.at(0.0)[0] == 0.0 and timing.at(timing.duration)[0] == pytest.approx(1.0)
    for i, t in enumerate(timing.ts):
        assert timing.at(float(t))[:2] == pytest.approx((ss[i], sd[i]), abs=1e-12)
    mids = 0.5 * (timing.ts[1:] + timing.ts[:-1])
    _finite_difference_checks(timing, mids)
    assert timing.at(-1.0) == (0.0, 0.0, 0.0) and timing.at(timing.duration + 1) == (1.0, 0.0, 0.0)
    with pytest.raises(InvalidValue):
        TabulatedTiming(ss, np.zeros(6))  # never moves


def test_on_control_grid_switches_at_the_instants():
    """Resampled on a 1 ms grid: every grid time is a whole control instant, the duration
    a whole number of periods within one period of the original's, s ends at 1, and at
    a control instant s̈ is the coming period's (not the last one's, to round-off)."""
    timing = TabulatedTiming(np.linspace(0.0, 1.0, 11),
                             np.array([0.0, 3, 5, 6, 6, 6, 6, 5, 3, 2, 0.0]))
    dt = 1e-3
    grid = on_control_grid(timing, dt)
    k = np.round(grid.ts / dt)
    np.testing.assert_allclose(grid.ts, k * dt, atol=1e-12)
    assert timing.duration <= grid.duration < timing.duration + dt + 1e-12
    assert grid.at(grid.duration)[0] == pytest.approx(1.0)
    for i in (3, 17, 40):
        t = i * dt * (1 + 1e-15)  # round-off either side of the instant
        assert grid.at(t)[2] == pytest.approx(float(grid.us[i]))
        assert grid.at(i * dt * (1 - 1e-15))[2] == pytest.approx(float(grid.us[i]))
    # Its speed follows the original's (slowed by T / T' < 1 + dt / T).
    for t in (0.05, 0.1, 0.15):
        assert grid.at(t)[1] == pytest.approx(timing.at(t * timing.duration / grid.duration)[1]
                                              * timing.duration / grid.duration, rel=1e-3)


def test_sinusoid_paths():
    """Where sin is monotone over the motion (the paper's), the path is the straight
    segment with a constant tangent; otherwise the phase. Either way ``sample`` is the
    closed form, and equals the path composed with the timing."""
    center = pin.SE3(np.eye(3), np.array([1.0, 0.5, 0.0]))
    straight = Sinusoid(center, [0.5, 0.5, 0.0], np.pi / 2, 1.0, 2.0)  # the paper's
    turning = Sinusoid(center, [0.5, 0.5, 0.0], np.pi / 2, 1.0, 3.0)  # turns at t = 2 s
    assert straight.straight and not turning.straight
    np.testing.assert_allclose(straight.path(0.0)[1], straight.path(0.7)[1])
    assert np.linalg.norm(straight.path(0.0)[1]) > 0.5
    for traj in (straight, turning):
        for t in np.linspace(-0.1, traj.duration + 0.1, 13):
            pose, twist, acc = traj.sample(float(t))
            w = 0.5 * np.pi
            phase = w * (min(max(t, 0.0), traj.duration) - 1.0)
            moving = 0.0 <= t <= traj.duration
            np.testing.assert_allclose(pose.translation, center.translation
                                       + np.array([0.5, 0.5, 0]) * np.sin(phase), atol=1e-12)
            np.testing.assert_allclose(twist[:3], np.array([0.5, 0.5, 0]) * w * np.cos(phase)
                                       * moving, atol=1e-12)
            np.testing.assert_allclose(acc[:3], -np.array([0.5, 0.5, 0]) * w * w
                                       * np.sin(phase) * moving, atol=1e-12)
            composed = Trajectory.sample(traj, float(t))
            np.testing.assert_allclose(composed[1], twist, atol=1e-12)
            np.testing.assert_allclose(composed[2], acc, atol=1e-12)

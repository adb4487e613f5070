"""Waypoint paths and the path/timing split of every trajectory type."""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest

from masterhelper.app import scenario
from masterhelper.cli import main
from masterhelper.motion import MinimumJerk, Sinusoid, Trajectory, Waypoints
from masterhelper.motion.timing import LinearTiming, MinimumJerkTiming

from conftest import ROOT

H = 1e-5
POSES = [pin.SE3(pin.rpy.rpyToMatrix(0.1, 0.0, 0.2), np.array([0.5, 0.0, 0.3])),
         pin.SE3(pin.rpy.rpyToMatrix(0.3, 0.4, -0.5), np.array([0.6, 0.2, 0.4])),
         pin.SE3(pin.rpy.rpyToMatrix(-0.2, 0.9, 1.0), np.array([0.4, 0.3, 0.5])),
         pin.SE3(pin.rpy.rpyToMatrix(0.5, 0.2, 1.4), np.array([0.5, 0.1, 0.35]))]
TIMES = [0.0, 0.5, 1.2, 2.0]


def _check_derivatives(traj, times):
    """Twist = d/dt of the pose (log6 on SE(3)); acceleration = d/dt of the twist (LOCAL)."""
    for t in times:
        pose, twist, acc = traj.sample(t)
        plus, tw_p, _ = traj.sample(t + H)
        minus, tw_m, _ = traj.sample(t - H)
        fd = (pin.log6(pose.actInv(plus)).vector - pin.log6(pose.actInv(minus)).vector) / (2 * H)
        np.testing.assert_allclose(twist, fd, atol=1e-7)
        np.testing.assert_allclose(acc, (tw_p - tw_m) / (2 * H), atol=1e-5)


@pytest.mark.parametrize("times", [None, TIMES], ids=["min-jerk timing", "given times"])
def test_waypoints_derivatives_on_the_manifold(times):
    traj = Waypoints(POSES, 2.0, times)
    # Between knots and across them (0.5 and 1.2 s are knots with given times).
    _check_derivatives(traj, np.linspace(0.03, 1.97, 23))


def test_given_times_pass_each_waypoint_at_its_time_from_rest_to_rest():
    traj = Waypoints(POSES, 2.0, TIMES)
    assert isinstance(traj.timing, LinearTiming)
    for pose, t in zip(POSES, TIMES):
        assert traj.sample(t)[0].isApprox(pose, 1e-12)
    for t in (0.0, 2.0):
        np.testing.assert_allclose(traj.sample(t)[1], 0.0, atol=1e-12)


def test_chord_knots_pass_each_waypoint_and_end_at_rest():
    traj = Waypoints(POSES, 2.0)
    assert isinstance(traj.timing, MinimumJerkTiming)
    steps = np.diff(traj.knots)
    assert np.all(steps > 0) and traj.knots[0] == 0.0 and traj.knots[-1] == 1.0
    for pose, s in zip(POSES, traj.knots):
        assert traj.path(s)[0].isApprox(pose, 1e-12)
    for t in (0.0, 2.0):
        _, twist, acc = traj.sample(t)
        np.testing.assert_allclose(twist, 0.0, atol=1e-12)
        np.testing.assert_allclose(acc, 0.0, atol=1e-12)
    # A geometric path: its end tangents are not zero (a retiming needs that).
    assert np.linalg.norm(traj.path(0.0)[1]) > 0.1 and np.linalg.norm(traj.path(1.0)[1]) > 0.1


@pytest.mark.parametrize("times", [None, TIMES], ids=["min-jerk timing", "given times"])
def test_c2_across_the_knots_in_position_and_rotation(times):
    """The path's second derivative in s (both parts) is continuous at every inner knot."""
    traj = Waypoints(POSES, 2.0, times)
    eps = 1e-9
    for s in traj.knots[1:-1]:
        before, after = traj.path(s - eps), traj.path(s + eps)
        np.testing.assert_allclose(before[1], after[1], atol=1e-6)
        np.testing.assert_allclose(before[2], after[2], atol=1e-6)
    # ... and the rotation does change its second derivative somewhere (not trivially C²).
    d2 = np.array([traj.path(s)[2][3:] for s in np.linspace(0.0, 1.0, 9)])
    assert np.ptp(d2, axis=0).max() > 1e-2


def test_two_waypoints_are_the_min_jerk_move_of_a_translation():
    a = pin.SE3(np.eye(3), np.array([0.5, 0.0, 0.3]))
    b = pin.SE3(np.eye(3), np.array([0.6, 0.2, 0.4]))
    way, mj = Waypoints([a, b], 1.5), MinimumJerk(a, b, 1.5)
    for t in np.linspace(-0.1, 1.6, 18):
        (p1, v1, a1), (p2, v2, a2) = way.sample(t), mj.sample(t)
        assert p1.isApprox(p2, 1e-12)
        np.testing.assert_allclose(v1, v2, atol=1e-12)
        np.testing.assert_allclose(a1, a2, atol=1e-12)


@pytest.mark.parametrize("traj", [
    Sinusoid(pin.SE3(np.eye(3), np.array([1.7, 0.5, 0.0])), [0.5, 0.5, 0.0], np.pi / 2, 1.0, 2.0),
    MinimumJerk(POSES[0], POSES[2], 2.0)], ids=["sinusoid", "min-jerk"])
def test_existing_types_are_a_path_and_a_timing(traj):
    """Their own closed-form sample equals the composition path(s(t)) to round-off, before,
    during and after the motion; ``path`` has the derivatives its docstring states."""
    for t in np.linspace(-0.2, 2.2, 25):
        own = traj.sample(t)
        composed = Trajectory.sample(traj, t)
        assert own[0].isApprox(composed[0], 1e-12)
        np.testing.assert_allclose(own[1], composed[1], atol=1e-12)
        np.testing.assert_allclose(own[2], composed[2], atol=1e-12)
    for s in (0.2, 0.6):
        pose, d1, d2 = traj.path(s)
        plus, d1p, _ = traj.path(s + H)
        minus, d1m, _ = traj.path(s - H)
        fd = (pin.log6(pose.actInv(plus)).vector - pin.log6(pose.actInv(minus)).vector) / (2 * H)
        np.testing.assert_allclose(d1, fd, atol=1e-6)
        np.testing.assert_allclose(d2, (d1p - d1m) / (2 * H), atol=1e-4)


WAYPOINT_TRAJECTORY = """[trajectory]
type = "waypoints"
duration = 0.6
waypoints = [{ xyz = [0.6, 0.0, 0.3] }, { xyz = [0.6, 0.08, 0.4], rpy = [0.0, 0.0, 0.15] },
             { xyz = [0.6, 0.15, 0.45], rpy = [0.0, 0.0, 0.3] }]
"""


def test_a_waypoint_scenario_checks_and_runs(tmp_path, capsys):
    text = (ROOT / "scenarios" / "ur5_pair_box.toml").read_text()
    start, end = text.index("[trajectory]"), text.index("[control]")
    path = tmp_path / "way.toml"
    path.write_text(text[:start] + WAYPOINT_TRAJECTORY + "\n" + text[end:])
    sc = scenario.load(path)
    assert isinstance(sc.trajectory, Waypoints) and sc.trajectory.times is None
    assert main(["check", str(path)]) == 0
    assert "ok" in capsys.readouterr().out
    code = main(["run", str(path), "--out", str(tmp_path / "out"), "--no-plots", "--no-replay",
                 "--quiet", "--set", "simulation.duration=0.1", "--set", "payload.mass=4.0"])
    out = capsys.readouterr().out
    assert code == 0 and out.splitlines()[0] == "verdict: followed", out

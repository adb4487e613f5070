"""The commanded squeeze (``control.squeeze_N``): the member tension the object feels.

A squeeze replaces every allocator's own tension by the set-point
(:mod:`masterhelper.control.squeeze`). Measured here from the closed chain's
constraint forces (the log's wrenches, decomposed by the virtual linkage) after
the first 0.1 s, against the same run without it; on MuJoCo's soft welds from
its weld forces, with the loop on the wrist F/T readings closed
(:mod:`masterhelper.control.squeeze_feedback`).
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest

from masterhelper.app import scenario
from masterhelper.app.internal import SQUEEZE_SETTLE_S, internal_summary
from masterhelper.app.runner import reference_for, run, simulator_for, verify
from masterhelper.control.allocator import make_controller
from masterhelper.control.squeeze_feedback import SqueezeFeedback, SqueezeFeedbackParams
from masterhelper.control.state import ReferenceSample, TeamState
from masterhelper.model.linkage import VirtualLinkage

from conftest import ROOT

SET_N = -20.0
#: The squeeze the closed chain must show, from its constraint forces [N].
SQUEEZE_TOL_N = 1.0
#: ... and MuJoCo's soft welds with the squeeze feedback on, from its weld forces [N].
FEEDBACK_TOL_N = 2.0
#: verify's acceleration errors may move by this much with the squeeze [rad/s^2, m/s^2].
VERIFY_TOL = 1e-8
#: The tracking error may grow by this fraction with the squeeze.
TRACKING_RTOL = 0.10
ALLOCATORS = ("master-helper", "pseudo-inverse", "erhart-hirche", "qp")

# 0.5 s of ur5_pair_box at its own rates (1 kHz control, 10 plant steps per period):
# the squeeze's torques are held over the period while the arms move, so they use
# each tool Jacobian predicted to the period's middle (Allocator.squeeze_hold).
OVERRIDES = {"simulation.duration": 0.5}


def _load(squeeze=None, name: str = "ur5_pair_box", **more):
    over = {**OVERRIDES, **more}
    if squeeze is not None:
        over["control.squeeze_N"] = squeeze
    return scenario.load(ROOT / "scenarios" / f"{name}.toml", over)


def _late(log) -> np.ndarray:
    return log.t >= log.t[0] + SQUEEZE_SETTLE_S


@pytest.fixture(scope="module")
def runs():
    plain, squeezed = _load(), _load(SET_N)
    ref = reference_for(plain)
    out = {}
    for name in ALLOCATORS:
        out[name] = (simulator_for(plain, name).run(ref), simulator_for(squeezed, name).run(ref),
                     squeezed)
    return out


@pytest.mark.parametrize("name", ALLOCATORS)
def test_squeeze_is_the_tension_the_closed_chain_shows(runs, name):
    log0, log1, sc = runs[name]
    assert log0.complete and log1.complete
    link = VirtualLinkage.of(sc.team)
    assert link.n_members == 1
    felt = link.decompose(log1.wrenches).tensions[:, 0]
    late = _late(log1)
    saturated = np.any([s.any(axis=1) for s in log1.saturated], axis=0)
    if name == "master-helper":
        # The master's wrist (joint 4) is at its limit throughout: the squeeze is
        # rerouted around it through the internal moments, so even there the
        # closed chain holds the set-point.
        assert saturated.all()
    np.testing.assert_allclose(felt[late], SET_N, atol=SQUEEZE_TOL_N)
    # The controller's own account: the model's tension is the set-point.
    np.testing.assert_allclose(log1.squeeze[late], SET_N, atol=1e-6)
    s = internal_summary(sc.team, log1, sc.squeeze_N)["squeeze"]
    assert s["set_N"] == [SET_N] and s["source"] == "plant" and s["after_s"] == SQUEEZE_SETTLE_S
    assert s["max_deviation_N"] == pytest.approx(np.abs(felt[late] - SET_N).max(), rel=1e-12)
    assert s["max_deviation_N"] < SQUEEZE_TOL_N
    assert s["model_max_deviation_N"] < 1e-6
    # The object's motion is that without the squeeze.
    e0, e1 = log0.position_error.max(), log1.position_error.max()
    assert e1 <= (1 + TRACKING_RTOL) * e0, (e0, e1)
    assert abs(log1.unmet.max() - log0.unmet.max()) < 1e-9


def test_the_squeeze_replaces_the_allocators_own_tension(runs):
    """Absolute, not added: the qp's split squeezes the box by itself (its tension
    without a squeeze is far from zero), and with the squeeze the box feels the
    set-point, not the set-point on top of that."""
    log0, log1, sc = runs["qp"]
    late = _late(log1)
    own = log0.tensions[late, 0]
    assert np.abs(own).max() > 3 * SQUEEZE_TOL_N, np.abs(own).max()
    np.testing.assert_allclose(log1.tensions[late, 0], SET_N, atol=SQUEEZE_TOL_N)
    assert np.abs(log1.tensions[late, 0] - (own + SET_N)).max() > 2 * SQUEEZE_TOL_N


@pytest.mark.parametrize("name", ALLOCATORS)
def test_verify_is_unchanged_by_the_squeeze(name):
    plain = verify(_load(), name, states=12)
    squeezed = verify(_load(SET_N), name, states=12)
    for key in ("max_joint_acc_error", "max_object_acc_error"):
        assert squeezed[key] <= VERIFY_TOL
        assert abs(squeezed[key] - plain[key]) <= VERIFY_TOL


def test_squeeze_beyond_the_limits_is_reported():
    """-550 N on ur5_pair_box asks more of the helper's shoulder (joint 1) than its
    150 N m for a moment: then no internal moments keep the squeeze clear of the
    limits, the clips take part of it (the helper's clip is unmet) and the tension
    gives way. The summary says how far, from the plant; the model's account says
    it too; only steps where the helper is at a limit deviate in the model (the
    master's wrist is at its limit throughout, and is kept clear of)."""
    sc = _load(-550.0, **{"simulation.duration": 3.0, "control.rate_hz": 1000.0})
    log = simulator_for(sc).run(reference_for(sc))
    s = internal_summary(sc.team, log, sc.squeeze_N)["squeeze"]
    late = _late(log)
    model = np.abs(log.squeeze[:, 0] - (-550.0))
    felt = np.abs(log.tensions[:, 0] - (-550.0))
    assert s["model_max_deviation_N"] == pytest.approx(model[late].max(), rel=1e-12)
    assert s["max_deviation_N"] == pytest.approx(felt[late].max(), rel=1e-12)
    assert model.max() > 10.0 and s["max_deviation_N"] > 10.0
    assert log.unmet.max() > 1.0
    helper_at_limit = log.saturated[1].any(axis=1)
    assert np.all(helper_at_limit[model > 1e-6])
    assert log.saturated[0][:, 3].all()


def _mid_state(sc):
    ref = reference_for(sc)
    k = len(ref.times) // 2
    team = sc.team
    return (TeamState(team, [ref.q[i][k] for i in range(team.m)],
                      [ref.v[i][k] for i in range(team.m)]), ReferenceSample.of(ref, k))


def test_squeeze_wrenches_keep_clear_of_the_limits(ur5_pair):
    """Told which coordinates a plain step clipped, the squeeze has the set-point's
    tensions, no resultant, no torque on those coordinates, and keeps the others
    within their limits."""
    team = ur5_pair.team
    state, sample = _mid_state(ur5_pair)
    J = [state.task_jacobian(i) for i in range(team.m)]
    plain = make_controller(team, "pseudo-inverse").allocate(state, sample)
    plain.arms[0].saturated = np.array([False, False, False, True, False, True])
    plain.arms[1].saturated = np.array([True, False, False, False, False, False])
    ctrl = make_controller(team, "pseudo-inverse", squeeze_N=[-30.0])
    link = ctrl.linkage
    F = link.squeeze([-30.0])
    S = ctrl.squeeze_wrenches(J, plain, F)
    lf = link.decompose(S)
    np.testing.assert_allclose(lf.tensions, [-30.0], atol=1e-9)
    np.testing.assert_allclose(lf.resultant, 0.0, atol=1e-9)
    assert np.abs(lf.moments).max() > 1.0  # the internal moments paid for it
    for i, arm in enumerate(team.arms):
        extra = arm.limit_map @ J[i].T @ S[i]
        sat = plain.arms[i].saturated
        np.testing.assert_allclose(extra[sat], 0.0, atol=1e-7)
        after = arm.limit_map @ plain.arms[i].required + extra
        assert np.all(np.abs(after[~sat]) <= arm.torque_limit[~sat])
    # Nothing clipped and room everywhere: the pure member forces.
    fresh = make_controller(team, "pseudo-inverse").allocate(state, sample)
    assert not fresh.saturated
    np.testing.assert_array_equal(ctrl.squeeze_wrenches(J, fresh, F), F)


def test_no_squeeze_and_zero_squeeze(ur5_pair):
    """None commands nothing (the allocator's arithmetic exactly); 0 is a set-point
    like any other: the model's tension is zero, whatever the allocator's own was."""
    team = ur5_pair.team
    state, sample = _mid_state(ur5_pair)
    J = [state.task_jacobian(i) for i in range(team.m)]
    owns = {}
    for name in ALLOCATORS:
        a = make_controller(team, name).allocate(state, sample)
        b = make_controller(team, name, squeeze_N=None).allocate(state, sample)
        assert b.squeeze is None
        for x, y in zip(a.torques, b.torques):
            np.testing.assert_array_equal(x, y)
        # The reference (its rnea gives the master's carried payload).
        ctrl = make_controller(team, name, squeeze_N=0.0,
                               **({"reference": True} if name == "master-helper" else {}))
        c = ctrl.allocate(state, sample)
        np.testing.assert_allclose(c.squeeze, 0.0, atol=1e-9)
        carried = ctrl.carried_wrenches(state)
        own = ctrl.linkage.decompose(ctrl.own_wrenches(J, a, carried)).tensions
        owns[name] = float(own[0])
        np.testing.assert_allclose(
            ctrl.linkage.decompose(ctrl.own_wrenches(J, c, carried)).tensions, 0.0, atol=1e-6)
    # Some of them had a tension of their own (the cascade's master, the qp's split).
    assert max(abs(x) for x in owns.values()) > 1.0, owns


def test_compiled_cascade_takes_the_squeeze_as_the_reference():
    """The default cascade is the compiled one; with a squeeze its steps are the
    reference's (the kernel computes the squeeze as the reference does). At this state of ur5_ring
    five of the six arms are at a limit and no internal moments keep the squeeze
    clear of them: the step reports the tensions it realized instead."""
    sc = scenario.load(ROOT / "scenarios" / "ur5_ring.toml",
                       {"control.squeeze_N": -15.0, "simulation.duration": 0.05})
    team = sc.team
    fast = make_controller(team, "master-helper", squeeze_N=sc.squeeze_N)
    slow = make_controller(team, "master-helper", squeeze_N=sc.squeeze_N, reference=True)
    assert type(fast).__name__ == "CompiledCascade"
    ref = reference_for(sc)
    state = TeamState(team, [ref.q[i][3] for i in range(team.m)],
                      [ref.v[i][3] for i in range(team.m)])
    a = fast.allocate(state, ReferenceSample.of(ref, 3))
    b = slow.allocate(state, ReferenceSample.of(ref, 3))
    for x, y in zip(a.torques, b.torques):
        np.testing.assert_allclose(x, y, rtol=0, atol=1e-9)
    np.testing.assert_allclose(a.squeeze, b.squeeze, rtol=0, atol=1e-9)
    assert np.abs(a.squeeze - (-15.0)).max() > 1.0
    # Without the squeeze the compiled kernel's own step differs from it.
    plain = make_controller(team, "master-helper").allocate(state, ReferenceSample.of(ref, 3))
    assert max(np.abs(x - y).max() for x, y in zip(plain.torques, a.torques)) > 1e-3


# ------------------------------------------------------------ on soft welds
MUJOCO = {"plant.engine": "mujoco", "simulation.duration": 0.3}
#: A realistic sensor noise: 0.5 N / 0.05 N m on the F/T, 0.05 mm / 0.5 mrad on the pose.
FT = {"sensors.wrist_ft": {"sigma_force": 0.5, "sigma_torque": 0.05}}
POSE = {"sensors.object_pose": {"sigma_position": 5e-5, "sigma_orientation": 5e-4}}


@pytest.fixture(scope="module")
def soft(tmp_path_factory):
    pytest.importorskip("mujoco")
    out = {}
    for label, over in (("open", {}),
                        ("ft", {**FT, "control.squeeze_feedback": True}),
                        ("ft+pose", {**FT, **POSE, "control.squeeze_feedback": True})):
        sc = _load(SET_N, **MUJOCO, **over, **{"output.plots": False, "output.replay": False})
        out[label] = run(sc, tmp_path_factory.mktemp(label.replace("+", "-")))
    return out


def test_squeeze_feedback_holds_the_set_point_on_soft_welds(soft):
    """MuJoCo's default welds: open loop (as a run without feedback starts: no
    settle, the welds undeflected) the object does not feel the set-point (the
    squeeze's torques also move the arms against their joint feedback, and the
    welds deflect); the loop on the noisy F/T readings, with the noisy object pose
    to put them in the grasp frames, holds it within 2 N, measured from MuJoCo's
    own weld forces."""
    s_open, s_fb = soft["open"].summary, soft["ft+pose"].summary
    for s in (s_open, s_fb):
        assert s["complete"] and s["squeeze"]["source"] == "plant"
        assert s["plant"]["engine"] == "mujoco"
    assert s_open["squeeze"]["max_deviation_N"] > FEEDBACK_TOL_N
    assert s_fb["squeeze"]["max_deviation_N"] <= FEEDBACK_TOL_N
    assert s_fb["settle"]["ran"]  # a feedback on a compliant plant starts from rest
    report = s_fb["squeeze_feedback"]
    assert report["requires"] == ["wrist_ft"] and report["ki"] > 0
    log = soft["ft+pose"].log
    late = _late(log)
    measured = log.sensors["squeeze_feedback/measured"][late, 0]
    command = log.sensors["squeeze_feedback/command"][late, 0]
    # The loop commands more than the set-point to make the plant feel it.
    assert np.abs(command - SET_N).max() > 0.5
    # What it reads is noisy (0.5 N per F/T axis) around the plant's tension.
    assert 0.1 < np.std(measured - log.tensions[late, 0]) < 2.0


def test_squeeze_feedback_without_the_pose_reads_the_tool_frames(soft):
    """Without an object pose sensor the readings are decomposed as if the grasps
    were rigid: the master's grasp rotates ~40 mrad under the load, which turns part
    of it into tension; the loop holds the tension it reads, not the plant's."""
    s_ft, s_pose = soft["ft"].summary, soft["ft+pose"].summary
    log = soft["ft"].log
    late = _late(log)
    measured = log.sensors["squeeze_feedback/measured"][late, 0]
    assert abs(np.mean(measured) - SET_N) < 0.5
    assert log.residual_orientation.max() > 0.02  # the weld's rotation under load
    assert s_ft["squeeze"]["max_deviation_N"] > s_pose["squeeze"]["max_deviation_N"] + 1.0


def test_readings_move_into_the_grasp_frames(ur5_pair):
    """With the object where the master's tool puts it (rigid grasps) the readings
    stay as they are; with the object turned, each is moved by Pinocchio's dual
    action of the grasp frame seen from the tool."""
    team = ur5_pair.team
    state, _ = _mid_state(ur5_pair)
    ctrl = make_controller(team, "pseudo-inverse", squeeze_N=SET_N)
    fb = SqueezeFeedback(team, SqueezeFeedbackParams(True), 1e-3, [SET_N], ctrl)
    W = 10.0 * np.random.default_rng(7).standard_normal((team.m, team.dim))
    rigid = state.tool_placement(0) * team.grasps[0].inverse()
    np.testing.assert_allclose(fb.in_grasp_frames(W, state, rigid), W, rtol=0, atol=1e-6)
    turned = rigid * pin.exp6(np.array([1e-3, 0.0, 0.0, 0.0, 0.04, 0.0]))
    got = fb.in_grasp_frames(W, state, turned)
    for i, g in enumerate(team.grasps):
        grasp_M_tool = (turned * g).actInv(state.tool_placement(i))
        np.testing.assert_allclose(got[i], grasp_M_tool.toDualActionMatrix() @ W[i],
                                   rtol=0, atol=1e-9)
    # The loop moves the command against the error, and only by what it measured.
    link = ctrl.linkage
    reading = link.compose(np.zeros(team.dim), np.array([-18.0]), np.zeros(link.n_moments))
    command = fb.correct(reading)
    p = fb.params
    np.testing.assert_allclose(command, SET_N + p.kp * (-2.0) + p.ki * (-2.0) * fb.dt,
                               rtol=1e-12)
    np.testing.assert_allclose(ctrl.squeeze_target, command)

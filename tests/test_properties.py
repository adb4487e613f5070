"""Property tests of the cascade on random teams, grasps and states, and of the
damped inverse on random (rank-deficient, near-singular) Jacobians; and the
singular UR5 poses (wrist q5 = 0, elbow q3 = 0), exact and near.

Hypothesis profiles, chosen with ``MASTERHELPER_HYPOTHESIS`` (default ``ci``):
``dev`` 100 examples per property, ``ci`` 300 (``make test``: about 20 ms an
example, so 1000 took a sixth of the suite's time), ``thorough`` 10000. They are
registered under ``masterhelper-`` names and applied only to this module's
tests, so the rest of the suite (and Hypothesis's own ``ci`` profile) is untouched.
"""

from __future__ import annotations

import functools
import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pinocchio as pin
import pytest
from hypothesis import HealthCheck, Phase, find, given, settings
from hypothesis import strategies as st

from masterhelper.control.cascade import DEFAULT_MAX_CONDITION, MasterHelperController, transmit
from masterhelper.control.compiled import CompiledCascade
from masterhelper.model.arm import Arm
from masterhelper.model.payload import Payload
from masterhelper.model.team import Team

ROOT = Path(__file__).resolve().parent.parent

for _name, _n in (("dev", 100), ("ci", 300), ("thorough", 10000)):
    settings.register_profile(f"masterhelper-{_name}", max_examples=_n, deadline=None,
                              suppress_health_check=[HealthCheck.too_slow])
PROFILE = settings.get_profile(
    f"masterhelper-{os.environ.get('MASTERHELPER_HYPOTHESIS', 'ci')}")

EPS = np.finfo(float).eps


# ------------------------------------------------------------------ the pool
@dataclass(frozen=True)
class Kind:
    """An arm model in the pool (loaded once), with its tool frame."""

    model: pin.Model
    tool_frame: str


@functools.cache
def pool() -> dict[str, Kind]:
    ur5 = Arm.from_robot_data("ur5", tool_frame="tool0", with_visuals=False)
    panda = Arm.from_robot_data("panda", tool_frame="panda_hand_tcp", with_visuals=False,
                                locked_joints=["panda_finger_joint1", "panda_finger_joint2"])
    planar = Arm.from_urdf(ROOT / "robots" / "planar3.urdf", tool_frame="tool",
                           with_visuals=False, planar=True)
    return {"ur5": Kind(ur5.model, "tool0"), "panda": Kind(panda.model, "panda_hand_tcp"),
            "planar": Kind(planar.model, "tool")}


def _placement(rng: np.random.Generator, planar: bool, scale: float) -> pin.SE3:
    if planar:
        return pin.SE3(pin.utils.rotate("z", rng.uniform(-np.pi, np.pi)),
                       np.array([*rng.uniform(-scale, scale, 2), 0.0]))
    return pin.exp6(pin.Motion(rng.uniform(-scale, scale, 3), rng.uniform(-np.pi, np.pi, 3)))


# -------------------------------------------------------------- strategies
SINGULAR_JOINTS = {"ur5": (2, 4), "planar": (1,)}
limit_value = st.one_of(st.just(np.inf), st.floats(0.1, 300.0))


@st.composite
def cases(draw):
    """A random team with random grasps, limits and cascade order, its
    controller, and a random state and reference."""
    planar = draw(st.booleans())
    m = draw(st.integers(1, 4))
    kinds = ["planar"] * m if planar else draw(
        st.lists(st.sampled_from(["ur5", "panda"]), min_size=m, max_size=m))
    seed = draw(st.integers(0, 2**32 - 1))
    rng = np.random.default_rng(seed)
    gravity = [0.0, -9.81, 0.0] if planar else [0.0, 0.0, -9.81]
    arms, grasps = [], []
    for i, name in enumerate(kinds):
        kind = pool()[name]
        nv = kind.model.nv
        limit = draw(st.one_of(st.none(), st.lists(limit_value, min_size=nv, max_size=nv)))
        if limit is not None and not np.isfinite(limit).any():
            limit[draw(st.integers(0, nv - 1))] = draw(st.floats(0.1, 300.0))
        coords = draw(st.sampled_from(["joint", "absolute"])) if planar else "joint"
        arms.append(Arm(kind.model, name=f"{name}{i}", tool_frame=kind.tool_frame,
                        base_placement=_placement(rng, planar, 1.0), torque_limit=limit,
                        limit_coordinates=coords, planar=planar, gravity=gravity))
        grasps.append(_placement(rng, planar, 0.4))
    order = draw(st.permutations([a.name for a in arms]))
    mass = draw(st.floats(0.1, 50.0))
    team = Team(arms, Payload.box(mass, rng.uniform(0.05, 0.6, 3)), grasps, order)
    allocator = draw(st.sampled_from(["master-helper", "master-helper", "master-only"]))
    kp = [draw(st.floats(0.0, 200.0)) for _ in range(m)]
    kd = [draw(st.floats(0.0, 40.0)) for _ in range(m)]
    # Both implementations: the plain reference and the batched one `run` uses.
    cls = draw(st.sampled_from([MasterHelperController, CompiledCascade]))
    ctrl = cls(team, kp, kd, allocator=allocator)
    scale = draw(st.floats(0.0, 5.0))
    q, q_d = ([rng.uniform(-np.pi, np.pi, a.nq) for a in team.arms] for _ in range(2))
    for qi, name in zip(q, [a.name.rstrip("0123456789") for a in team.arms]):
        # Some arms at or near a singular pose: the UR5's wrist (q5 = 0) or elbow
        # (q3 = 0), the planar arm's elbow (q2 = 0).
        joints = SINGULAR_JOINTS.get(name, ())
        offset = draw(st.sampled_from([None, None, 0.0, 1e-9, -1e-6, 1e-3])) if joints else None
        if offset is not None:
            qi[draw(st.sampled_from(joints))] = offset
    v, v_d, a_d = ([scale * rng.normal(size=a.nv) for a in team.arms] for _ in range(3))
    return ctrl, (q, v, q_d, v_d, a_d)


# --------------------------------------------------------------- properties
def _limited(arm, tau):
    return arm.limit_map @ tau


@settings(PROFILE)
@given(case=cases())
def test_limited_arms_never_exceed_their_limits(case):
    ctrl, state = case
    step = ctrl.compute(*state)
    for arm, s in zip(ctrl.team.arms, step.arms):
        for name in ("tau", "required", "deficit", "help", "wrench_missing", "handed_on",
                     "untransmitted"):
            assert np.all(np.isfinite(getattr(s, name))), name
        assert s.condition >= 1.0  # never NaN; inf only for an exactly singular J
        if arm.torque_limit is not None:
            # tau is formed from the clipped values, so in joint coordinates it meets
            # the limits exactly; absolute coordinates map back through T^T, which
            # carries the round-off of the other (possibly unlimited, large) entries.
            limited = np.abs(_limited(arm, s.tau))
            roundoff = 0.0
            if arm.limit_coordinates != "joint":
                roundoff = 64 * EPS * np.abs(_limited(arm, s.required)).max()
            assert np.all(limited <= arm.torque_limit * (1 + 1e-9) + roundoff)
            # A coordinate is reported saturated only at its limit.
            at_limit = limited >= arm.torque_limit * (1 - 1e-9) - roundoff
            assert not np.any(s.saturated & ~at_limit)
    assert np.isfinite(step.unmet_norm)


@settings(PROFILE)
@given(case=cases())
def test_handed_on_wrenches_conserve_the_object_wrench(case):
    """Each arm applies its own dynamics plus J^T of a wrench on the object (what it
    could not transmit is reported), and those wrenches add up at the object to
    exactly what the payload's motion needs: the cascade loses and invents nothing."""
    ctrl, (q, v, q_d, v_d, a_d) = case
    team = ctrl.team
    step = ctrl.compute(q, v, q_d, v_d, a_d)
    arms, s = team.arms, step.arms
    rows = team.rows
    J = [a.tool_jacobian(qi)[rows] for a, qi in zip(arms, q)]
    G = [team.reduce(g.toDualActionMatrix()) for g in team.grasps]

    # The wrench the payload needs at the master's tool (Newton-Euler in O).
    master, oMg = arms[0], team.grasps[0]
    a0 = ctrl.feedback_acceleration(0, q[0], v[0], q_d[0], v_d[0], a_d[0])
    tool_twist = master.tool_twist(q[0], v[0])
    tool_acc = master.tool_drift(q[0], v[0]) + master.tool_jacobian(q[0]) @ a0
    world_M_object = master.tool_placement(q[0]) * oMg.inverse()
    wrench_in_object = team.payload.required_wrench(
        oMg.act(pin.Motion(tool_twist)).vector, oMg.act(pin.Motion(tool_acc)).vector,
        world_M_object.rotation.T @ team.gravity)
    f_payload = oMg.actInv(pin.Force(wrench_in_object)).vector[rows]
    own = [master.inverse_dynamics(q[0], v[0], a0)] + [si.zero_payload for si in s[1:]]

    size = 1.0 + max(max(np.abs(si.required).max() for si in s), np.abs(f_payload).max(),
                     np.abs(wrench_in_object).max())
    tol = 1e-9 * size
    # The master's model with the payload is its own dynamics plus J^T of that wrench.
    np.testing.assert_allclose(s[0].zero_payload - own[0], J[0].T @ f_payload, rtol=0, atol=tol)

    applied = []  # each arm's wrench on the object at its tool, in T_i
    for i in range(team.m):
        si = s[i]
        np.testing.assert_allclose(si.tau + si.deficit, si.required, rtol=0, atol=tol)
        np.testing.assert_allclose(si.required, si.zero_payload + si.help, rtol=0, atol=tol)
        np.testing.assert_allclose(si.deficit, J[i].T @ si.wrench_missing + si.untransmitted,
                                   rtol=0, atol=tol)
        np.testing.assert_array_equal(step.unmet[i], si.untransmitted)
        given_on = f_payload if i == 0 else s[i - 1].handed_on
        if i > 0:
            np.testing.assert_allclose(si.help, J[i].T @ given_on, rtol=0, atol=tol)
            # What arm i-1 missed, at the object, is what arm i is handed.
            np.testing.assert_allclose(G[i] @ given_on, G[i - 1] @ s[i - 1].wrench_missing,
                                       rtol=0, atol=tol)
        applied.append(given_on - si.wrench_missing)
        np.testing.assert_allclose(si.tau + si.untransmitted, own[i] + J[i].T @ applied[i],
                                   rtol=0, atol=tol)
    np.testing.assert_array_equal(s[-1].wrench_missing, 0.0)
    np.testing.assert_array_equal(s[-1].handed_on, 0.0)
    if ctrl.allocator == "master-only":
        for si in s:
            np.testing.assert_array_equal(si.handed_on, 0.0)
    # Summed through the grasp map, the applied wrenches are the payload's wrench.
    np.testing.assert_allclose(np.hstack(G) @ np.concatenate(applied), G[0] @ f_payload,
                               rtol=0, atol=tol)


@st.composite
def jacobians(draw):
    """``U diag(s) V^T`` with some singular values tiny or exactly zero; with
    ``aligned`` the factors are permutations, so a zero s is an exact zero."""
    d = draw(st.sampled_from([3, 6]))
    nv = d + draw(st.integers(0, 2))
    s0 = 10.0 ** draw(st.floats(-3.0, 3.0))
    ratios = draw(st.lists(st.one_of(st.just(0.0), st.floats(-20.0, 0.0).map(lambda e: 10**e)),
                           min_size=d - 1, max_size=d - 1))
    s = np.array([s0] + [s0 * r for r in ratios])
    rng = np.random.default_rng(draw(st.integers(0, 2**32 - 1)))
    if draw(st.booleans()):
        U, V = np.eye(d)[rng.permutation(d)], np.eye(nv)[rng.permutation(nv)]
    else:
        U = np.linalg.qr(rng.normal(size=(d, d)))[0]
        V = np.linalg.qr(rng.normal(size=(nv, nv)))[0]
    J = U @ np.diag(s) @ V[:d]
    deficit = rng.normal(size=nv) * 10.0 ** draw(st.floats(-3.0, 3.0))
    return J, deficit


@settings(PROFILE)
@given(problem=jacobians())
def test_damped_inverse_never_returns_nan(problem):
    J, deficit = problem
    f, lost, cond = transmit(J, deficit)
    assert np.all(np.isfinite(f)) and np.all(np.isfinite(lost))
    assert cond >= 1.0  # inf (not NaN) for an exactly rank-deficient J
    np.testing.assert_allclose(lost, deficit - J.T @ f, rtol=0, atol=1e-12 * (
        np.abs(deficit).max() + np.abs(J.T @ f).max() + 1e-300))
    s = np.linalg.svd(J, compute_uv=False)
    size = np.linalg.norm(deficit)
    if cond <= DEFAULT_MAX_CONDITION:
        # Least squares: the residual is orthogonal to every wrench's torque, J r = 0.
        assert np.linalg.norm(J @ lost) <= 100 * EPS * s[0] * cond * size + 1e-300
    else:
        # Damped: the wrench stays bounded, |f| <= max_condition / (2 s_max) |deficit|.
        assert np.linalg.norm(f) <= DEFAULT_MAX_CONDITION / (2 * s[0]) * size * (1 + 1e-6)
    # Either way nothing is amplified: J^T f and the lost part are no larger than
    # the deficit (a projection, or a shrunk one).
    assert np.linalg.norm(J.T @ f) <= size * (1 + 1e-3)
    assert np.linalg.norm(lost) <= size * (1 + 1e-3)


def test_the_strategies_reach_the_interesting_cases():
    """The team strategy does produce saturated masters handing on through long
    cascades, redundant arms handing on projected deficits, and arms at singular
    poses losing part of a deficit; the Jacobian strategy produces both damped
    and exact inverses."""
    quick = settings(max_examples=2000, database=None, deadline=None, phases=[Phase.generate])

    def saturated_chain(case):
        ctrl, state = case
        step = ctrl.compute(*state)
        return (ctrl.team.m >= 3 and ctrl.allocator == "master-helper"
                and step.arms[0].saturated.any() and np.abs(step.arms[1].help).max() > 1.0)

    def projected(case):
        ctrl, state = case
        step = ctrl.compute(*state)
        return any(p is not None and a.saturated.any() and not np.any(a.untransmitted)
                   and np.abs(a.deficit).max() > 1e-6
                   for p, a in zip(ctrl.projectors, step.arms))

    def damped(case):
        ctrl, state = case
        step = ctrl.compute(*state)
        return any(a.condition > DEFAULT_MAX_CONDITION and np.abs(a.untransmitted).max() > 1e-6
                   for a in step.arms[:-1])

    find(cases(), saturated_chain, settings=quick)
    find(cases(), projected, settings=quick)
    find(cases(), damped, settings=quick)
    find(jacobians(), lambda p: transmit(*p)[2] > DEFAULT_MAX_CONDITION, settings=quick)
    find(jacobians(), lambda p: 1e3 < transmit(*p)[2] <= DEFAULT_MAX_CONDITION, settings=quick)


# ------------------------------------------------------ singular UR5 poses
UR5_WRIST = np.array([0.3, -1.0, 1.5, -0.6, 0.0, 0.4])  # q5 = 0: wrist axes 4 and 6 aligned
UR5_ELBOW = np.array([0.3, -1.0, 0.0, -0.6, 1.2, 0.4])  # q3 = 0: elbow straight


@pytest.fixture(scope="module")
def ur5_pair():
    """Two UR5s, the master weak enough to saturate everywhere, the helper unlimited."""
    kind = pool()["ur5"]
    left = Arm(kind.model, name="left", tool_frame=kind.tool_frame, torque_limit=np.full(6, 2.0))
    right = Arm(kind.model, name="right", tool_frame=kind.tool_frame, torque_limit=None,
                base_placement=pin.SE3(pin.utils.rotate("z", np.pi), np.array([1.2, 0, 0])))
    grasps = [pin.SE3(pin.utils.rotate("y", np.pi / 2), np.array([-0.2, 0, 0])),
              pin.SE3(pin.utils.rotate("y", -np.pi / 2), np.array([0.2, 0, 0]))]
    return Team([left, right], Payload.box(12.0, [0.4, 0.25, 0.2]), grasps)


@pytest.mark.parametrize("pose, joint", [(UR5_WRIST, 4), (UR5_ELBOW, 2)], ids=["wrist", "elbow"])
@pytest.mark.parametrize("offset", [0.0, 1e-9, 1e-3], ids=["exact", "1e-9", "1e-3"])
def test_singular_ur5_pose_is_damped_and_reported(ur5_pair, pose, joint, offset):
    team = ur5_pair
    ctrl = MasterHelperController(team)
    q = [pose.copy(), np.array([0.0, -1.2, 1.8, -0.6, 1.57, 0.0])]
    q[0][joint] += offset
    rng = np.random.default_rng(7)
    v = [rng.normal(size=6), rng.normal(size=6)]
    step = ctrl.compute(q, v, q, v, [rng.normal(size=6) * 3, np.zeros(6)])
    master = step.arms[0]
    for s in step.arms:
        for name in ("tau", "required", "deficit", "help", "wrench_missing", "handed_on",
                     "untransmitted"):
            assert np.all(np.isfinite(getattr(s, name))), name
    assert master.saturated.any()
    J = team.arms[0].tool_jacobian(q[0])
    _, sv, Vt = np.linalg.svd(J)
    null = Vt[-1]  # the joint-torque direction no tool wrench can take over
    assert abs(null @ master.deficit) > 1e-2, "the test needs a deficit in the singular direction"
    # The step reports the condition number of the tool Jacobian.
    np.testing.assert_allclose(master.condition, sv[0] / sv[-1], rtol=1e-3)
    np.testing.assert_allclose(master.deficit, J.T @ master.wrench_missing
                               + master.untransmitted, atol=1e-9)
    if master.condition > DEFAULT_MAX_CONDITION:
        # Damped: the wrench handed on stays bounded, and the part of the deficit
        # along the singular direction is reported untransmitted, not hidden.
        assert offset < 1e-3
        bound = DEFAULT_MAX_CONDITION / (2 * sv[0]) * np.linalg.norm(master.deficit)
        assert np.linalg.norm(master.wrench_missing) <= bound * (1 + 1e-6)
        np.testing.assert_allclose(null @ master.untransmitted, null @ master.deficit,
                                   rtol=1e-6)
        np.testing.assert_allclose(step.unmet[0], master.untransmitted)
        assert step.unmet_norm >= abs(null @ master.deficit) * (1 - 1e-6)
    else:
        # Near but not at the singularity: the exact inverse, nothing lost.
        assert offset == 1e-3 and master.condition > 1e2
        assert np.linalg.norm(master.untransmitted) <= 1e-9 * np.linalg.norm(master.deficit)

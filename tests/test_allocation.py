"""Baseline allocators (pseudo-inverse, Erhart–Hirche, QP) against Pinocchio.

Teams: the paper's planar pair (Gao & Cheng 1991, Section 6), two UR5 carrying
a box with grasps symmetric about its centre, and the same UR5 pair with an
asymmetric grasp. Each geometry comes in limit variants that share one
planned reference (limits do not change the kinematics).

Tier 1 identities: every split meets ``G F = w_O``; ``w_O`` agrees with the
augmented master model's rnea at off-reference states; the torques are
``rnea + J^T f``. Tier 3 behaviour: on the reference, Pinocchio's closed-chain
dynamics under each baseline's torques follows the reference; the QP keeps
every limit, is the least-torque split, and raises InfeasibleAllocation with
the least limit excess when the team is overloaded; Erhart–Hirche does not
squeeze, the pseudo-inverse does.
"""

from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pinocchio as pin
import pytest

from masterhelper.control import (
    ErhartHircheController,
    MasterOnlyController,
    PseudoInverseController,
    QPController,
    allocator_names,
    make_controller,
)
from masterhelper.control.cascade import MasterHelperController
from masterhelper.control.compiled import CompiledCascade
from masterhelper.control.qp_compiled import CompiledQP
from masterhelper.errors import InfeasibleAllocation, InvalidValue, ShapeError
from masterhelper.model.arm import Arm
from masterhelper.model.payload import Payload
from masterhelper.model.team import Team
from masterhelper.motion import MinimumJerk, Reference, Sinusoid, plan
from masterhelper.sim import ClosedChain

PLANAR3 = Path(__file__).resolve().parents[1] / "robots" / "planar3.urdf"

BASELINES = ("pseudo-inverse", "erhart-hirche", "qp")
KP, KD = 100.0, 20.0  # [1/s^2], [1/s]
N_STATES = 8  # random states per test and team
Q_NOISE, V_NOISE = 0.01, 0.05  # [rad], [rad/s]

EQUALITY_TOL = 1e-9  # [N, N m]
TRACKING_TOL = 1e-8  # [rad/s^2, m/s^2]
LIMIT_TOL = 1e-7  # [N m]

UR5_LIMIT = [150.0, 150.0, 60.0, 28.0, 28.0, 28.0]  # [N m]
PLANAR_LIMIT = [350.0, 300.0, 150.0]  # [N m], absolute link angles (the paper's)


def Ry(a):
    return pin.utils.rotate("y", a)


def Rz(a):
    return pin.utils.rotate("z", a)


@dataclass
class Case:
    """One geometry: limit variants of its team, and its reference."""

    name: str
    unlimited: Team
    master_limited: Team  # master limited, helper unlimited (the paper's setting)
    all_limited: Team
    ref: Reference


def with_limits(team: Team, limits) -> Team:
    """The same arms, grasps and payload with other torque limits (None: unlimited)."""
    arms = [Arm(a.model, name=a.name, tool_frame=a.tool_frame, torque_limit=lim,
                limit_coordinates=a.limit_coordinates, planar=a.planar,
                gravity=a.model.gravity.linear, ik_seed=a.ik_seed)
            for a, lim in zip(team.arms, limits)]
    return Team(arms, team.payload, team.grasps)


def make_case(name: str, team: Team, limit, ref: Reference) -> Case:
    return Case(name, with_limits(team, [None, None]), with_limits(team, [limit, None]),
                with_limits(team, [limit, limit]), ref)


@pytest.fixture(scope="module")
def planar() -> Case:
    g = (0.0, -9.81, 0.0)
    common = dict(tool_frame="tool", planar=True, gravity=g, torque_limit=None,
                  limit_coordinates="absolute", with_visuals=False)
    master = Arm.from_urdf(PLANAR3, name="master", ik_seed=[1.2, -1.8, 0.6], **common)
    helper = Arm.from_urdf(PLANAR3, name="helper", ik_seed=[-1.2, 1.8, -0.6],
                           base_placement=pin.SE3(Rz(np.pi), np.array([3.4, 0.0, 0.0])),
                           **common)
    box = Payload(30.0, np.diag([1.0, 1.0, 2.5]), {"type": "box", "size": [1.0, 0.1, 0.1]})
    team = Team([master, helper], box, [pin.SE3(np.eye(3), np.array([-0.5, 0.0, 0.0])),
                                        pin.SE3(Rz(np.pi), np.array([0.5, 0.0, 0.0]))])
    traj = Sinusoid(pin.SE3(np.eye(3), np.array([1.7, 0.5, 0.0])), [0.5, 0.5, 0.0],
                    np.pi / 2, 1.0, 2.0)
    return make_case("planar", team, PLANAR_LIMIT, plan(team, traj, np.linspace(0, 2, 41)))


@pytest.fixture(scope="module")
def ur5_model() -> pin.Model:
    return Arm.from_robot_data("ur5", tool_frame="tool0", torque_limit=None,
                               with_visuals=False).model


def _ur5_case(name: str, model: pin.Model, grasps) -> Case:
    seed = np.array([0.0, -1.2, 1.8, -0.6, 1.57, 0.0])
    left = Arm(model, name="left", tool_frame="tool0", torque_limit=None, ik_seed=seed)
    right = Arm(model, name="right", tool_frame="tool0", torque_limit=None, ik_seed=seed,
                base_placement=pin.SE3(Rz(np.pi), np.array([1.2, 0.0, 0.0])))
    team = Team([left, right], Payload.box(20.0, [0.4, 0.2, 0.2]), grasps)
    traj = MinimumJerk(pin.SE3(np.eye(3), np.array([0.6, 0.0, 0.3])),
                       pin.SE3(Rz(0.3), np.array([0.6, 0.15, 0.45])), 2.0)
    return make_case(name, team, UR5_LIMIT, plan(team, traj, np.linspace(0, 2, 41)))


@pytest.fixture(scope="module")
def ur5(ur5_model) -> Case:
    return _ur5_case("ur5", ur5_model, [pin.SE3(Ry(np.pi / 2), np.array([-0.2, 0.0, 0.0])),
                                        pin.SE3(Ry(-np.pi / 2), np.array([0.2, 0.0, 0.0]))])


@pytest.fixture(scope="module")
def ur5_asymmetric(ur5_model) -> Case:
    """Right tool off the box's axis, tilted: the grasps are not symmetric about O."""
    return _ur5_case("ur5-asymmetric", ur5_model,
                     [pin.SE3(Ry(np.pi / 2), np.array([-0.2, 0.0, 0.0])),
                      pin.SE3(Ry(-np.pi / 2) @ Rz(0.4), np.array([0.2, 0.06, -0.05]))])


@pytest.fixture(params=["planar", "ur5", "ur5_asymmetric"])
def case(request) -> Case:
    return request.getfixturevalue(request.param)


# ------------------------------------------------------------------ helpers
def reference_args(ref: Reference, k: int, m: int):
    """``(q_d, v_d, a_d)`` per arm at sample k."""
    return ([ref.q[i][k] for i in range(m)], [ref.v[i][k] for i in range(m)],
            [ref.a[i][k] for i in range(m)])


def states(case: Case, seed: int, n: int = N_STATES):
    """Seeded ``(k, q, v)`` near the reference: q on the manifold, v perturbed."""
    rng = np.random.default_rng(seed)
    team, ref = case.unlimited, case.ref
    out = []
    for k in rng.choice(len(ref.times), size=n, replace=False):
        q = [pin.integrate(a.model, ref.q[i][k], Q_NOISE * rng.standard_normal(a.nv))
             for i, a in enumerate(team.arms)]
        v = [ref.v[i][k] + V_NOISE * rng.standard_normal(a.nv) for i, a in enumerate(team.arms)]
        out.append((int(k), q, v))
    return out


def limit_excess(team: Team, torques) -> np.ndarray:
    """Per limited coordinate, how far the torques lie outside the limits [N m]."""
    out = []
    for arm, tau in zip(team.arms, torques):
        if arm.torque_limit is not None:
            out.append(np.maximum(np.abs(arm.limit_map @ tau) - arm.torque_limit, 0.0))
    return np.concatenate(out)


def task_jacobian(arm: Arm, q) -> np.ndarray:
    return arm.tool_jacobian(q)[arm.task_rows]


def torque_cost(step) -> float:
    return float(sum(s.required @ s.required for s in step.arms))


# ------------------------------------------------------------ the split itself
@pytest.mark.parametrize("allocator", BASELINES)
def test_split_meets_object_wrench(case, allocator):
    team = case.master_limited
    ctrl = make_controller(team, allocator, KP, KD)
    G = team.grasp_map()
    for k, q, v in states(case, seed=1):
        q_d, v_d, a_d = reference_args(case.ref, k, team.m)
        step = ctrl.compute(q, v, q_d, v_d, a_d)
        F, w_O = ctrl.last_wrenches, ctrl.last_object_wrench
        assert F.shape == (team.m, team.dim) and w_O.shape == (team.dim,)
        np.testing.assert_allclose(G @ F.reshape(-1), w_O, rtol=0, atol=EQUALITY_TOL)
        assert len(step.arms) == len(step.unmet) == team.m
        for i, (arm, s) in enumerate(zip(team.arms, step.arms)):
            a_i = a_d[i] - KD * (v[i] - v_d[i]) - KP * pin.difference(arm.model, q_d[i], q[i])
            J = task_jacobian(arm, q[i])
            np.testing.assert_allclose(s.zero_payload, arm.inverse_dynamics(q[i], v[i], a_i),
                                       rtol=1e-12, atol=1e-9)
            np.testing.assert_allclose(s.help, J.T @ F[i], rtol=1e-12, atol=1e-9)
            np.testing.assert_allclose(s.required, s.zero_payload + s.help, rtol=0, atol=1e-9)
            np.testing.assert_allclose(s.tau + s.deficit, s.required, rtol=0, atol=1e-9)
            np.testing.assert_array_equal(step.unmet[i], s.deficit)
            np.testing.assert_array_equal(s.untransmitted, s.deficit)
            np.testing.assert_array_equal(s.wrench_missing, np.zeros(team.dim))
            np.testing.assert_array_equal(s.handed_on, np.zeros(team.dim))
            assert s.saturated.shape == (arm.nv,) and s.saturated.dtype == bool
            assert arm.limit_violation(s.tau) <= 1e-9
            assert np.isfinite(s.condition) and s.condition >= 1.0


def test_object_wrench_matches_augmented_model(case):
    """Off the reference, ``J_1^T (oMg_1*)^-1 w_O`` is what the payload costs the
    master: the augmented model's rnea minus the bare arm's, at the same a_1."""
    team = case.unlimited
    ctrl = PseudoInverseController(team, KP, KD)
    master = team.arms[0]
    augmented = team.augmented_model(0)
    data = augmented.createData()
    G1_inv = np.linalg.inv(team.reduce(team.grasps[0].toDualActionMatrix()))
    for k, q, v in states(case, seed=2):
        q_d, v_d, a_d = reference_args(case.ref, k, team.m)
        ctrl.compute(q, v, q_d, v_d, a_d)
        a_1 = ctrl.feedback_acceleration(0, q[0], v[0], q_d[0], v_d[0], a_d[0])
        payload_torque = (pin.rnea(augmented, data, q[0], v[0], a_1)
                          - master.inverse_dynamics(q[0], v[0], a_1))
        expected = task_jacobian(master, q[0]).T @ (G1_inv @ ctrl.last_object_wrench)
        np.testing.assert_allclose(expected, payload_torque, rtol=1e-10, atol=1e-9)


@pytest.mark.parametrize("allocator", BASELINES)
def test_unlimited_team_tracks_reference(case, allocator):
    """Pinocchio's closed chain under the baseline's torques follows the reference,
    and the constraint wrenches it finds are the split."""
    team = case.unlimited
    chain = ClosedChain(team, baumgarte=(0.0, 0.0))  # no drift correction on an exact state
    ctrl = make_controller(team, allocator, 0.0, 0.0)
    ref = case.ref
    for k in range(0, len(ref.times), 4):
        q, v = chain.state_on_reference(ref, k)
        step = ctrl.compute(chain.split(q, chain.q_slices), chain.split(v, chain.v_slices),
                            *reference_args(ref, k, team.m))
        assert not step.saturated
        a = chain.forward_dynamics(q, v, chain.full_torque(step.torques))
        for i in range(team.m):
            np.testing.assert_allclose(a[chain.v_slices[i]], ref.a[i][k], rtol=0,
                                       atol=TRACKING_TOL)
        np.testing.assert_allclose(a[chain.object_v], ref.object_accelerations[k][team.rows],
                                   rtol=0, atol=TRACKING_TOL)
        np.testing.assert_allclose(chain.arm_wrenches_on_object(), ctrl.last_wrenches,
                                   rtol=0, atol=1e-6 * np.abs(ctrl.last_wrenches).max())


# ------------------------------------------------------------------ the QP
def test_qp_respects_limits_and_tracks(case):
    """With every arm limited, the QP's torques (before clipping) keep every limit,
    the limits change the answer (the unconstrained optimum breaks them), and on
    the reference the closed chain still follows it."""
    team = case.all_limited
    qp = QPController(team, KP, KD)
    free = QPController(case.unlimited, KP, KD)
    pinv = PseudoInverseController(team, KP, KD)
    free_over = 0.0
    for k, q, v in states(case, seed=3):
        args = (q, v, *reference_args(case.ref, k, team.m))
        step = qp.compute(*args)
        assert limit_excess(team, [s.required for s in step.arms]).max() <= LIMIT_TOL
        assert step.unmet_norm <= LIMIT_TOL
        unconstrained = free.compute(*args)
        free_over = max(free_over,
                        limit_excess(team, [s.required for s in unconstrained.arms]).max())
        assert torque_cost(step) >= torque_cost(unconstrained) * (1 - 1e-9)
        # Least torque: never more than another split that happens to keep the limits.
        other = pinv.compute(*args)
        if limit_excess(team, [s.required for s in other.arms]).max() == 0.0:
            assert torque_cost(step) <= torque_cost(other) * (1 + 1e-9)
    assert free_over > 1.0, "no limit binds: the test does not exercise the constraints"

    chain = ClosedChain(team, baumgarte=(0.0, 0.0))
    ref, ctrl = case.ref, QPController(team, 0.0, 0.0)
    for k in range(0, len(ref.times), 4):
        q, v = chain.state_on_reference(ref, k)
        step = ctrl.compute(chain.split(q, chain.q_slices), chain.split(v, chain.v_slices),
                            *reference_args(ref, k, team.m))
        assert limit_excess(team, step.torques).max() == 0.0
        a = chain.forward_dynamics(q, v, chain.full_torque(step.torques))
        for i in range(team.m):
            np.testing.assert_allclose(a[chain.v_slices[i]], ref.a[i][k], rtol=0,
                                       atol=TRACKING_TOL)


def test_qp_unlimited_is_least_squared_torque(case):
    """Without limits the QP is the equality-constrained least squares, solved
    here independently from its KKT system."""
    team = case.unlimited
    ctrl = QPController(team, KP, KD, regularization=0.0)
    G = team.grasp_map()
    n, d = team.m * team.dim, team.dim
    for k, q, v in states(case, seed=4):
        q_d, v_d, a_d = reference_args(case.ref, k, team.m)
        step = ctrl.compute(q, v, q_d, v_d, a_d)
        # min sum |tau0_i + J_i^T f_i|^2  s.t.  G F = w_O
        B = np.zeros((sum(a.nv for a in team.arms), n))
        row = 0
        for i, arm in enumerate(team.arms):
            B[row:row + arm.nv, i * d:(i + 1) * d] = task_jacobian(arm, q[i]).T
            row += arm.nv
        tau0 = np.concatenate([s.zero_payload for s in step.arms])
        K = np.block([[B.T @ B, G.T], [G, np.zeros((d, d))]])
        F = np.linalg.solve(K, np.concatenate([-B.T @ tau0, ctrl.last_object_wrench]))[:n]
        np.testing.assert_allclose(ctrl.last_wrenches.reshape(-1), F, rtol=1e-7,
                                   atol=1e-7 * np.abs(F).max())


def test_qp_warm_start_matches_cold_start(ur5):
    """A controller warm-started along many steps gives the same split as a fresh one."""
    team = ur5.all_limited
    warm = QPController(team, KP, KD)
    for k, q, v in states(ur5, seed=5, n=20):
        warm.compute(q, v, *reference_args(ur5.ref, k, team.m))
        cold = QPController(team, KP, KD)
        cold.compute(q, v, *reference_args(ur5.ref, k, team.m))
        np.testing.assert_allclose(warm.last_wrenches, cold.last_wrenches, rtol=0,
                                   atol=1e-7 * np.abs(cold.last_wrenches).max())


def least_limit_excess(team: Team, tau0, J, w_O, iterations: int = 200) -> float:
    """Independent minimum of ``|excess|_2`` over splits with ``G F = w_O``.

    Gauss–Newton with backtracking on the convex piecewise quadratic
    ``phi(z) = sum_j max(|r_j(z)| - lim_j, 0)^2``, ``F = F_p + N z`` spanning
    the splits (``F_p`` a particular one, ``N`` a null-space basis of G).
    """
    G = team.grasp_map()
    n, d = G.shape[1], team.dim
    rows, offsets, limits = [], [], []
    for i, arm in enumerate(team.arms):
        block = np.zeros((arm.nv, n))
        block[:, i * d:(i + 1) * d] = J[i].T
        rows.append(arm.limit_map @ block)
        offsets.append(arm.limit_map @ tau0[i])
        limits.append(arm.torque_limit)
    C, c0, lim = np.vstack(rows), np.concatenate(offsets), np.concatenate(limits)
    F_p = np.linalg.lstsq(G, w_O, rcond=None)[0]
    N = np.linalg.svd(G)[2][d:].T
    A, b = C @ N, C @ F_p + c0

    def phi(z):
        return float(np.sum(np.maximum(np.abs(A @ z + b) - lim, 0.0) ** 2))

    z = np.zeros(N.shape[1])
    for _ in range(iterations):
        r = A @ z + b
        act = np.abs(r) > lim
        dz = np.linalg.lstsq(A[act], np.sign(r[act]) * lim[act] - r[act], rcond=None)[0]
        t, now = 1.0, phi(z)
        while phi(z + t * dz) > now and t > 1e-12:
            t /= 2
        z = z + t * dz
        if now - phi(z) <= 1e-15 * max(now, 1.0):
            break
    return np.sqrt(phi(z))


def test_qp_overloaded_team_raises_with_least_deficit(case):
    """Tiny limits: InfeasibleAllocation, one line, and its deficit is the least
    limit excess over all splits meeting w_O (found here independently), so no
    larger than that of the other baselines' splits."""
    base = case.unlimited
    tiny = with_limits(base, [np.ones(a.nv) for a in base.arms])  # 1 N m per joint
    qp = QPController(tiny, KP, KD)
    others = [PseudoInverseController(tiny, KP, KD), ErhartHircheController(tiny, KP, KD),
              ErhartHircheController(tiny, KP, KD, alpha=[0.8, 0.2])]
    for k, q, v in states(case, seed=6, n=3):
        args = (q, v, *reference_args(case.ref, k, tiny.m))
        with pytest.raises(InfeasibleAllocation) as info:
            qp.compute(*args)
        err = info.value
        assert err.allocator == "qp"
        assert "\n" not in str(err) and "'qp' infeasible" in str(err)
        assert err.deficit > 1.0
        steps = [other.compute(*args) for other in others]
        for step in steps:
            excess = np.linalg.norm(limit_excess(tiny, [s.required for s in step.arms]))
            assert err.deficit <= excess * (1 + 1e-6)
        J = [task_jacobian(arm, q[i]) for i, arm in enumerate(tiny.arms)]
        tau0 = [s.zero_payload for s in steps[0].arms]
        least = least_limit_excess(tiny, tau0, J, others[0].last_object_wrench)
        # Both are optimal values of iterative solves: they agree to solver accuracy.
        np.testing.assert_allclose(err.deficit, least, rtol=1e-4)


def test_qp_recovers_after_an_infeasible_step(ur5):
    """An infeasible step (huge feedback) neither poisons the warm start nor hides."""
    team = ur5.all_limited
    ctrl = QPController(team, KP, KD)
    (k, q, v), = states(ur5, seed=7, n=1)
    args = (q, v, *reference_args(ur5.ref, k, team.m))
    ctrl.compute(*args)
    expected = ctrl.last_wrenches.copy()
    far = [qi + 1.0 for qi in q]  # 1 rad off on every joint: ~100 rad/s^2 of feedback
    with pytest.raises(InfeasibleAllocation):
        ctrl.compute(far, v, *args[2:])
    ctrl.compute(*args)
    np.testing.assert_allclose(ctrl.last_wrenches, expected, rtol=0,
                               atol=1e-7 * np.abs(expected).max())


# ------------------------------------------------------- internal wrenches
def test_erhart_hirche_does_not_squeeze(case):
    team = case.master_limited
    equal = ErhartHircheController(team, KP, KD)
    shares = np.array([0.7, 0.3])
    unequal = ErhartHircheController(team, KP, KD, alpha=shares)
    for k, q, v in states(case, seed=8):
        args = (q, v, *reference_args(case.ref, k, team.m))
        equal.compute(*args)
        np.testing.assert_allclose(team.internal_wrench(equal.last_wrenches), 0.0, rtol=0,
                                   atol=EQUALITY_TOL)
        # Unequal shares: each arm's wrench, moved to O, is its share of w_O, so
        # no two arms push against each other (Team.internal_wrench measures
        # departures from *equal* shares, hence the direct check).
        unequal.compute(*args)
        w_O = unequal.last_object_wrench
        for i, (g, f) in enumerate(zip(team.grasps, unequal.last_wrenches)):
            np.testing.assert_allclose(team.reduce(g.toDualActionMatrix()) @ f, shares[i] * w_O,
                                       rtol=0, atol=EQUALITY_TOL)


@pytest.mark.parametrize("name", ["ur5", "ur5_asymmetric"])
def test_pseudo_inverse_squeezes_a_6d_team(request, name):
    """The Moore–Penrose split adds newtons to newton-metres: with grasps away
    from O it makes the arms twist against each other."""
    case = request.getfixturevalue(name)
    team = case.master_limited
    ctrl = PseudoInverseController(team, KP, KD)
    for k, q, v in states(case, seed=9, n=4):
        ctrl.compute(q, v, *reference_args(case.ref, k, team.m))
        internal = team.internal_wrench(ctrl.last_wrenches)
        assert np.abs(internal).max() > 1e-2 * np.abs(ctrl.last_object_wrench).max()


def test_baselines_clip_and_report_unmet(ur5):
    """With the master limited, the pseudo-inverse and Erhart–Hirche clip it and
    report the clipped torques as unmet (nothing is handed on)."""
    team = ur5.master_limited
    for cls in (PseudoInverseController, ErhartHircheController):
        ctrl = cls(team, KP, KD)
        clipped = 0
        for k, q, v in states(ur5, seed=10):
            step = ctrl.compute(q, v, *reference_args(ur5.ref, k, team.m))
            master = step.arms[0]
            assert team.arms[0].limit_violation(master.tau) <= 1e-9
            if master.saturated.any():
                clipped += 1
                assert step.unmet_norm > 0.0
                np.testing.assert_allclose(step.unmet_norm, np.linalg.norm(master.deficit))
        assert clipped > 0


# ------------------------------------------------------------- registry, options
def test_registry_builds_every_allocator(ur5):
    team = ur5.master_limited
    assert set(BASELINES) | {"master-helper", "master-only"} <= set(allocator_names())
    # The cascade's and the qp's default is the compiled one; reference=True gives the
    # plain one.
    kinds = {"pseudo-inverse": PseudoInverseController, "erhart-hirche": ErhartHircheController,
             "qp": CompiledQP, "master-helper": CompiledCascade,
             "master-only": CompiledCascade}
    for name, cls in kinds.items():
        ctrl = make_controller(team, name, KP, KD)
        assert type(ctrl) is cls and ctrl.allocator == name
    plain_kinds = {"master-helper": MasterHelperController, "master-only": MasterOnlyController,
                   "qp": QPController}
    for name, cls in plain_kinds.items():
        plain = make_controller(team, name, KP, KD, reference=True)
        assert type(plain) is cls and plain.allocator == name
    eh = make_controller(team, "erhart-hirche", KP, KD, alpha=[0.25, 0.75])
    np.testing.assert_array_equal(eh.alpha, [0.25, 0.75])


@pytest.mark.parametrize("alpha, error, words", [
    ([1.0], ShapeError, "expected shape (2,)"),
    ([0.5, 0.3, 0.2], ShapeError, "expected shape (2,)"),
    ([1.2, -0.2], InvalidValue, ">= 0"),
    ([0.6, 0.6], InvalidValue, "sum to 1"),
    ([np.nan, 1.0], InvalidValue, "finite"),
    ("half", InvalidValue, "one share per arm"),
])
def test_bad_alpha(ur5, alpha, error, words):
    with pytest.raises(error) as info:
        make_controller(ur5.master_limited, "erhart-hirche", alpha=alpha)
    text = str(info.value)
    assert "\n" not in text and text.startswith("alpha = ") and words in text


@pytest.mark.parametrize("allocator, options, words", [
    ("pseudoinverse", {}, "did you mean 'pseudo-inverse'"),
    ("lp", {}, "expected one of"),
    ("qp", {"alpha": [0.5, 0.5]}, "unknown option"),
    ("pseudo-inverse", {"alpha": [0.5, 0.5]}, "takes no options"),
    ("erhart-hirche", {"alpah": [0.5, 0.5]}, "did you mean 'alpha'"),
    ("qp", {"regularization": -1.0}, "regularization = -1.0"),
    ("qp", {"max_iter": 0}, "integer >= 1"),
    ("qp", {"accuracy": 0.0}, "> 0"),
])
def test_bad_allocator_or_option(ur5, allocator, options, words):
    with pytest.raises(InvalidValue) as info:
        make_controller(ur5.master_limited, allocator, **options)
    text = str(info.value)
    assert "\n" not in text and words in text

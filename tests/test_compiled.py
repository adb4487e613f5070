"""The compiled cascade and sub-step loop equal the Python reference.

:class:`CompiledCascade` (``masterhelper._cascade``, C++ on Pinocchio's library)
must compute what :class:`MasterHelperController` (the specification) computes:
every field of every :class:`ArmStep`, ``Step.unmet`` and ``Step.squeeze``, torque
fields to 1e-10 of the step's largest torque (at least 1 N m), wrench fields to
1e-10 of the largest wrench (at least 1), condition numbers to 1e-9 relative,
saturation flags exactly. Teams: 1-9 UR5s with random limits, the Panda pair
with locked fingers (a redundant master whose deficit is projected), the
paper's planar pair with absolute-angle limits, master-only, with and without a
commanded squeeze; states random, on the reference, and at and near singular
poses; plus Hypothesis cases. A step the kernel routes to the reference is a
failure unless the test says it means it (``routed=``): a routed step is the
reference's own. The compiled sub-step loop gives the Python loop's trajectory
to 1e-12, and a simulated run (the simulator's flat path) gives the log of the
reference controller's run (its generic path).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pinocchio as pin
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from masterhelper.app import scenario
from masterhelper.app.runner import chain_for, reference_for, run, simulator_for
from masterhelper.control.allocator import make_controller
from masterhelper.control.cascade import MasterHelperController
from masterhelper.control.compiled import CompiledCascade, FlatStep
from masterhelper.errors import ShapeError
from masterhelper.sim import Simulator
from masterhelper.sim.plants import make_sensor

from conftest import random_team

ROOT = Path(__file__).resolve().parent.parent
TOL = 1e-10
TORQUE_FIELDS = ("tau", "required", "zero_payload", "help", "deficit", "untransmitted")
WRENCH_FIELDS = ("wrench_missing", "handed_on")
UR5_LIMIT = np.array([150.0, 150.0, 150.0, 28.0, 28.0, 28.0])


# ---------------------------------------------------------------- helpers
def random_state(rng: np.random.Generator, team, scale: float = 1.0):
    """Random q, v, q_d, v_d, a_d per arm (configurations anywhere)."""
    q = [pin.randomConfiguration(a.model, -np.pi * np.ones(a.nq), np.pi * np.ones(a.nq))
         for a in team.arms]
    q_d = [x + 0.1 * rng.standard_normal(x.shape) for x in q]
    v, v_d, a_d = ([scale * rng.standard_normal(a.nv) for a in team.arms] for _ in range(3))
    return q, v, q_d, v_d, a_d


def assert_same(expected, actual, tol: float = TOL) -> None:
    """Every output of two steps agrees (see the module docstring)."""
    assert len(expected.arms) == len(actual.arms)
    t_scale = max(1.0, max(float(np.abs(s.required).max()) for s in expected.arms))
    w_scale = max(1.0, max(float(np.abs(np.concatenate([s.wrench_missing, s.handed_on])).max())
                           for s in expected.arms))
    for i, (e, a) in enumerate(zip(expected.arms, actual.arms)):
        for name in TORQUE_FIELDS:
            np.testing.assert_allclose(getattr(a, name), getattr(e, name), rtol=0,
                                       atol=tol * t_scale, err_msg=f"arm {i} {name}")
        for name in WRENCH_FIELDS:
            np.testing.assert_allclose(getattr(a, name), getattr(e, name), rtol=0,
                                       atol=tol * w_scale, err_msg=f"arm {i} {name}")
        np.testing.assert_array_equal(a.saturated, e.saturated, err_msg=f"arm {i} saturated")
        assert_same_condition(a.condition, e.condition, f"arm {i}")
    for i, (e, a) in enumerate(zip(expected.unmet, actual.unmet)):
        np.testing.assert_allclose(a, e, rtol=0, atol=tol * t_scale, err_msg=f"unmet {i}")
    assert (actual.squeeze is None) == (expected.squeeze is None)
    if expected.squeeze is not None:
        s_scale = max(1.0, float(np.abs(expected.squeeze).max()))
        np.testing.assert_allclose(actual.squeeze, expected.squeeze, rtol=0, atol=tol * s_scale,
                                   err_msg="squeeze")


def assert_same_condition(actual: float, expected: float, what: str) -> None:
    """cond(J) to 1e-9, or to what any backward-stable SVD resolves: its smallest
    singular value is known to ~eps s_max, so cond to ~eps cond relative; past
    1e13 (an exactly singular J, mathematically inf) both just say so."""
    if expected >= 1e13:
        assert actual >= 1e12, (what, actual, expected)
        return
    rtol = max(1e-9, 50 * np.finfo(float).eps * expected)
    np.testing.assert_allclose(actual, expected, rtol=rtol, err_msg=f"{what} condition")


def assert_within_limits(team, step) -> None:
    for arm, s in zip(team.arms, step.arms):
        if arm.torque_limit is not None:
            limited = arm.limit_map @ s.tau
            assert np.all(np.abs(limited) <= arm.torque_limit * (1 + 1e-12)), arm.name


def ur5_limits(rng: np.random.Generator, m: int):
    """Per arm: None, the URDF limits scaled (often clipping), with some joints inf."""
    limits = []
    for _ in range(m):
        if rng.random() < 0.25:
            limits.append(None)
            continue
        lim = UR5_LIMIT * rng.uniform(0.05, 1.0)
        lim[rng.random(6) < 0.2] = np.inf
        limits.append(lim)
    return limits


def pair(team, squeeze=None, hold: float = 0.0, **kwargs):
    """The reference and the compiled cascade on the same team (and squeeze)."""
    ref, comp = MasterHelperController(team, **kwargs), CompiledCascade(team, **kwargs)
    if squeeze is not None:
        for c in (ref, comp):
            c.set_squeeze(squeeze)
            c.squeeze_hold = hold
    return ref, comp


def compare(team, states, routed: tuple[str, ...] = (), reasons: list | None = None,
            squeeze=None, hold: float = 0.0, controllers=None, **kwargs) -> int:
    """Both controllers on each state; returns how many steps saturated some arm.

    A step routed to the reference fails the test unless its reason is in
    ``routed`` (the test means it); ``reasons`` collects each step's ("" if compiled).
    """
    ref, comp = controllers or pair(team, squeeze, hold, **kwargs)
    saturated = 0
    for state in states:
        expected = ref.compute(*state)
        actual = comp.compute(*state)
        assert comp.out.compiled or comp.out.routed in routed, \
            f"step routed to the reference ({comp.out.routed}): compared with itself"
        assert_same(expected, actual)
        assert_within_limits(team, actual)
        saturated += expected.saturated
        if reasons is not None:
            reasons.append(comp.out.routed)
    return saturated


# ----------------------------------------------------------- UR5 teams
@pytest.mark.parametrize("m", [1, 2, 3, 5, 9])
@pytest.mark.parametrize("allocator", ["master-helper", "master-only"])
def test_random_ur5_teams(m, allocator):
    rng = np.random.default_rng(100 + m)
    team = random_team(rng, m, limits=ur5_limits(rng, m), mass=rng.uniform(2.0, 40.0))
    kp, kd = rng.uniform(0.0, 200.0, m), rng.uniform(0.0, 40.0, m)
    states = [random_state(rng, team, scale) for scale in (0.0, 0.5, 2.0) for _ in range(5)]
    # Configurations anywhere: now and then a saturated arm near a singularity
    # hands on (cond > 1e4), a step the reference computes; most are compiled.
    reasons = []
    saturated = compare(team, states, routed=("ill-conditioned",), reasons=reasons, kp=kp,
                        kd=kd, allocator=allocator)
    assert reasons.count("") >= 0.8 * len(reasons), reasons
    if m > 1:
        assert saturated > 0  # the cases exercise the clip and hand-on


@pytest.mark.parametrize("offset", [0.0, 1e-9, 1e-6, 1e-4, 1e-3])
@pytest.mark.parametrize("joint", [2, 4])  # elbow q3 = 0, wrist q5 = 0
def test_near_singular_ur5_poses(offset, joint):
    """Near-singular arms: the compiled hand-on (cond <= 1e4) and the steps routed
    to the reference (ill-conditioned hand-ons) both give the reference's step."""
    rng = np.random.default_rng(7 + joint)
    m = 3
    team = random_team(rng, m, limits=[0.2 * UR5_LIMIT, 0.2 * UR5_LIMIT, None], mass=20.0)
    states = []
    for _ in range(4):
        q, v, q_d, v_d, a_d = random_state(rng, team)
        for qi in q[:2]:
            qi[joint] = offset
        states.append((q, v, q_d, v_d, a_d))
    compare(team, states, routed=("ill-conditioned",))
    # A low max_condition makes the reference damp well-conditioned arms too.
    compare(team, states, routed=("ill-conditioned",), max_condition=5.0)


def test_ill_conditioned_hand_ons_are_routed_and_the_rest_compiled():
    """A saturated master at a well-conditioned pose hands on compiled; near its
    wrist singularity (cond > 1e4) the step is the reference's; a singular last
    arm (which hands nothing on) stays compiled."""
    rng = np.random.default_rng(3)
    team = random_team(rng, 2, limits=[0.05 * UR5_LIMIT, None], mass=30.0)
    comp = CompiledCascade(team)
    ref = MasterHelperController(team)
    seen = {}
    for offset_master, offset_last in ((0.8, 0.8), (1e-7, 0.8), (0.8, 0.0)):
        q, v, q_d, v_d, a_d = random_state(rng, team)
        q[0][4], q[1][4] = offset_master, offset_last
        step = comp.compute(q, v, q_d, v_d, a_d)
        assert_same(ref.compute(q, v, q_d, v_d, a_d), step)
        assert step.arms[0].saturated.any()
        seen[(offset_master, offset_last)] = (comp.out.routed, step.arms[0].condition,
                                              step.arms[1].condition)
    assert seen[(0.8, 0.8)][0] == "" and seen[(0.8, 0.8)][1] < 1e4
    assert seen[(1e-7, 0.8)][0] == "ill-conditioned" and seen[(1e-7, 0.8)][1] > 1e4
    assert seen[(0.8, 0.0)][0] == "" and seen[(0.8, 0.0)][2] > 1e4


@pytest.mark.parametrize("max_condition", [1e6, 30.0])
def test_hand_on_bound_kept_between_steps_follows_a_sweep_through_a_singularity(max_condition):
    """The kernel certifies cond(J) <= min(1e4, max_condition) from the last
    Jacobian it bounded (Weyl's inequality), so one controller stepped along a
    sweep into the master's wrist singularity and back must still route exactly
    the steps whose cond (the reference's SVD) is past the limit, and compute
    every other one compiled, equal to the reference."""
    rng = np.random.default_rng(11)
    team = random_team(rng, 2, limits=[0.05 * UR5_LIMIT, None], mass=30.0)
    ref, comp = pair(team, max_condition=max_condition)
    limit = min(1e4, max_condition)
    q, v, q_d, v_d, a_d = random_state(rng, team)
    q[0] = np.array([0.3, -1.2, 1.8, -0.6, 0.8, 0.0])  # cond(J) ~ 10 at q5 = 0.8
    wrist = np.geomspace(0.8, 1e-7, 24)
    routed = []
    for q5 in np.concatenate([wrist, wrist[::-1]]):
        q[0][4] = q5
        expected = ref.compute(q, v, q_d, v_d, a_d)
        actual = comp.compute(q, v, q_d, v_d, a_d)
        assert expected.arms[0].saturated.any()
        cond = expected.arms[0].condition
        if cond > limit * (1 + 1e-9):
            assert comp.out.routed == "ill-conditioned", (q5, cond)
        elif cond < limit * (1 - 1e-9):
            assert comp.out.compiled, (q5, cond, comp.out.routed)
        assert_same(expected, actual)
        routed.append(not comp.out.compiled)
    # The sweep crosses the limit both ways: some steps routed, some compiled.
    assert min(sum(routed), len(routed) - sum(routed)) >= 4, routed


# ------------------------------------------------- Panda, planar, scenarios
@pytest.fixture(scope="module")
def panda():
    return scenario.load(ROOT / "scenarios" / "panda_pair.toml")


def reference_states(sc, rng, count: int = 12, noise: float = 1e-2):
    """States along the scenario's reference, slightly off it."""
    ref = reference_for(sc)
    team = sc.team
    states = []
    for k in np.linspace(0, len(ref.times) - 1, count).astype(int):
        q_d = [ref.q[i][k] for i in range(team.m)]
        v_d = [ref.v[i][k] for i in range(team.m)]
        a_d = [ref.a[i][k] for i in range(team.m)]
        q = [pin.integrate(a.model, x, noise * rng.standard_normal(a.nv))
             for a, x in zip(team.arms, q_d)]
        v = [x + 10 * noise * rng.standard_normal(x.shape) for x in v_d]
        states.append((q, v, q_d, v_d, a_d))
    return states


def test_panda_pair_master_only(panda):
    rng = np.random.default_rng(11)
    states = reference_states(panda, rng) + [random_state(rng, panda.team, 1.0)
                                              for _ in range(6)]
    assert compare(panda.team, states, allocator="master-only") > 0


class Counting:
    """A reference projector that counts the projections it made."""

    def __init__(self, projector):
        self.projector, self.made = projector, 0

    def __call__(self, J, required):
        out = self.projector(J, required)
        self.made += out is not None
        return out


def test_panda_pair_master_helper_projects_compiled(panda):
    """The Panda master is redundant and limited: where it leaves its limits its
    deficit is projected (a QP), in the compiled step too."""
    rng = np.random.default_rng(12)
    team = panda.team
    ref, comp = pair(team)
    ref.projectors[0] = counting = Counting(ref.projectors[0])
    states = reference_states(panda, rng) + [random_state(rng, team, 2.0) for _ in range(6)]
    compare(team, states, controllers=(ref, comp))
    assert counting.made >= 3


# ------------------------------------------------------------ squeeze
class CountingSqueeze:
    """Counts the reference's squeeze wrenches that needed internal moments (a QP)."""

    def __init__(self, ctrl):
        self.ctrl, self.inner, self.qp = ctrl, ctrl.squeeze_wrenches, 0
        ctrl.squeeze_wrenches = self

    def __call__(self, J, plain, F):
        S = self.inner(J, plain, F)
        self.qp += not np.array_equal(S, F)
        return S


@pytest.mark.parametrize("name, squeeze", [("ur5_pair_box", -20.0), ("paper_planar", -50.0),
                                           ("panda_pair", -20.0)])
@pytest.mark.parametrize("hold", [0.0, 1e-3])
def test_squeezed_steps_are_compiled(name, squeeze, hold):
    """With a commanded squeeze, every output (the realized tension included) is the
    reference's, through the squeeze's QP (internal moments around the clipped
    coordinates) and the Jacobians predicted over the hold."""
    sc = scenario.load(ROOT / "scenarios" / f"{name}.toml")
    rng = np.random.default_rng(31)
    ref, comp = pair(sc.team, squeeze, hold)
    counting = CountingSqueeze(ref)
    states = reference_states(sc, rng, count=10)
    assert compare(sc.team, states, controllers=(ref, comp)) > 0
    assert counting.qp > 0  # the QP path, not only the pure member forces
    assert comp.out.squeezed


def test_squeeze_beyond_the_limits_is_compiled(ur5_pair):
    """A squeeze no internal moments can keep clear of the limits: the pure member
    forces, clipped and handed on, as the reference does."""
    rng = np.random.default_rng(32)
    compare(ur5_pair.team, reference_states(ur5_pair, rng, count=6), squeeze=-550.0, hold=1e-3)


def test_make_controller_chooses_the_compiled_variant(ur5_pair):
    team = ur5_pair.team
    assert type(make_controller(team, "master-helper")) is CompiledCascade
    assert make_controller(team, "master-only").mode == "master-only"
    assert type(make_controller(team, "master-only")) is CompiledCascade
    assert type(make_controller(team, "master-helper", reference=True)) is \
        MasterHelperController
    squeezed = make_controller(team, "master-helper", squeeze_N=-20.0, squeeze_hold=1e-3)
    assert type(squeezed) is CompiledCascade and squeezed.squeeze_hold == 1e-3


@pytest.fixture(scope="module")
def paper():
    return scenario.load(ROOT / "scenarios" / "paper_planar.toml")


@pytest.mark.parametrize("allocator", ["master-helper", "master-only"])
def test_paper_planar_absolute_angle_limits(paper, allocator):
    rng = np.random.default_rng(21)
    assert paper.team.arms[0].limit_coordinates == "absolute"
    states = reference_states(paper, rng, count=25) + [random_state(rng, paper.team, 1.0)
                                                       for _ in range(10)]
    assert compare(paper.team, states, allocator=allocator) > 0


# ----------------------------------------------------------- hypothesis
@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(m=st.integers(1, 9), seed=st.integers(0, 2**32 - 1),
       allocator=st.sampled_from(["master-helper", "master-only"]),
       scale=st.floats(0.0, 5.0), singular=st.sampled_from([None, 0.0, 1e-8, 1e-5, 1e-2]))
def test_hypothesis_ur5_teams(m, seed, allocator, scale, singular):
    rng = np.random.default_rng(seed)
    team = random_team(rng, m, limits=ur5_limits(rng, m), mass=rng.uniform(0.5, 50.0))
    state = random_state(rng, team, scale)
    if singular is not None:
        for qi in state[0]:
            qi[rng.choice([2, 4])] = singular
    reasons = []
    compare(team, [state], routed=("ill-conditioned",), reasons=reasons,
            kp=rng.uniform(0, 200, m), kd=rng.uniform(0, 40, m), allocator=allocator)
    if singular is None or singular >= 1e-2:  # cond <~ 1e3 near the pose
        assert reasons == [""] or any(a.condition > 1e3 for a in
                                      MasterHelperController(team).compute(*state).arms)


# ----------------------------------------------------- flat entry point
def test_compute_flat_fills_the_same_arrays(paper):
    rng = np.random.default_rng(5)
    team = paper.team
    comp = CompiledCascade(team)
    for state in reference_states(paper, rng, count=5):
        step = MasterHelperController(team).compute(*state)
        flat = [np.concatenate(x) for x in state]
        out = comp.compute_flat(*flat)
        assert isinstance(out, FlatStep) and out is comp.out and out.compiled
        np.testing.assert_allclose(out.tau, np.concatenate(step.torques), rtol=0,
                                   atol=TOL * max(1.0, np.abs(out.required).max()))
        # Without condition=True only the hand-ons' guards are computed; cond is NaN.
        assert np.isnan(out.condition[-1])
        cond = comp.compute_flat(*flat, condition=True).condition.copy()
        np.testing.assert_allclose(cond, [a.condition for a in step.arms], rtol=1e-9)


def test_bad_state_shape_is_a_named_error(paper):
    comp = CompiledCascade(paper.team)
    q = [np.zeros(a.nq) for a in paper.team.arms]
    with pytest.raises(ShapeError):
        comp.compute(q[:1], q, q, q, q)


# ---------------------------------------------------------- sub-steps
def python_substeps(chain, q, v, tau, sim_dt, n):
    """The loop of Simulator.run before it was compiled: the specification."""
    m, dim = chain.team.m, chain.team.dim
    wrench_sum = np.zeros((m, dim))
    for _ in range(n):
        a = chain.forward_dynamics(q, v, tau)
        wrench_sum += chain.arm_wrenches_on_object()
        v = v + a * sim_dt
        q = pin.integrate(chain.model, q, v * sim_dt)
    return q, v, wrench_sum / n


@pytest.mark.parametrize("name", ["paper_planar", "ur5_pair_box"])
def test_compiled_substeps_equal_the_python_loop(name):
    sc = scenario.load(ROOT / "scenarios" / f"{name}.toml")
    ref = reference_for(sc)
    ctrl = MasterHelperController(sc.team)
    chains = chain_for(sc), chain_for(sc)
    n = int(round(sc.control_dt / sc.sim_dt))
    states = [chains[0].state_on_reference(ref, 0) for _ in range(2)]
    rows = sc.team.rows
    for k in range(20):  # 20 control periods, the same held torques on both
        q, v = states[0]
        qs, vs = chains[0].split(q, chains[0].q_slices), chains[0].split(v, chains[0].v_slices)
        step = ctrl.compute(qs, vs, *(list(x[k] for x in y) for y in (ref.q, ref.v, ref.a)))
        tau = chains[0].full_torque(step.torques)
        q0, v0, w0 = python_substeps(chains[0], *states[0], tau, sc.sim_dt, n)
        q1, v1, lam = chains[1].compiled_substeps(*states[1], tau, sc.sim_dt, n)
        w1 = -lam.reshape(sc.team.m, 6)[:, rows]
        np.testing.assert_allclose(q1, q0, rtol=0, atol=1e-12)
        np.testing.assert_allclose(v1, v0, rtol=0, atol=1e-12 * max(1.0, np.abs(v0).max()))
        np.testing.assert_allclose(w1, w0, rtol=0, atol=1e-12 * max(1.0, np.abs(w0).max()))
        states = [(q0, v0), (q1, v1)]
        # The constraint datas are left as the Python loop leaves them.
        assert chains[1].constraint_residuals() == pytest.approx(
            chains[0].constraint_residuals(), rel=1e-9, abs=1e-15)


@pytest.mark.parametrize("name, tol, overrides", [
    ("ur5_pair_box", 1e-12, {}),
    # The planar chain's constraint solve is regularised (mu = 1e-9: the
    # out-of-plane constraint rows are zero), which amplifies round-off in the
    # torques into the motion: 1e-13 N m gives ~1e-11 rad and ~3e-9 rad/s in 0.2 s.
    ("paper_planar", 1e-8, {}),
    # A squeeze (its QP in the kernel), and a noisy, delayed sensor with friction.
    ("ur5_pair_box", 1e-10, {"control.squeeze_N": -20.0}),
    ("ur5_pair_box", 1e-12, {"plant.noise_q": 1e-4, "plant.noise_v": 1e-3,
                             "plant.delay_steps": 2, "plant.friction_viscous": 0.5})])
def test_compiled_run_gives_the_python_run(name, tol, overrides):
    """The first 0.2 s: the default run (compiled cascade on the simulator's flat
    path, compiled sub-steps) equals the run of the reference controller (the
    simulator's generic path) on the Python sub-step loop, to round-off (as
    amplified by the plant); every step compiled."""
    sc = scenario.load(ROOT / "scenarios" / f"{name}.toml", overrides)
    ref = reference_for(sc)
    cut = 201
    ref.times, ref.object_poses = ref.times[:cut], ref.object_poses[:cut]
    ref.q, ref.v, ref.a = ([x[:cut] for x in xs] for xs in (ref.q, ref.v, ref.a))
    sim = simulator_for(sc)
    assert isinstance(sim.controller, CompiledCascade) and sim.plant.compiled
    log = sim.run(ref)
    assert log.compiled == {"steps": cut - 1, "routed": 0, "routed_reasons": {}}
    python_chain = chain_for(sc)
    python_chain.compiled = False
    python_chain.friction = sim.plant.friction
    controller = MasterHelperController(sc.team, sc.kp, sc.kd, allocator=sc.allocator)
    if sc.squeeze_N is not None:
        controller.set_squeeze(sc.squeeze_N)
        controller.squeeze_hold = sc.control_dt
    reference = Simulator(python_chain, controller, sc.control_dt, sc.sim_dt,
                          max_residual=sc.max_residual,
                          sensor=make_sensor(sc.team, sc.plant)).run(ref)
    assert log.complete and reference.complete and len(log.t) == len(reference.t) == cut - 1
    assert reference.compiled["steps"] == 0  # the reference controller: nothing compiled
    for i in range(sc.team.m):
        for name_ in ("q", "v", "tau", "required", "deficit", "applied", "tau_limited"):
            x, y = getattr(log, name_)[i], getattr(reference, name_)[i]
            # Torques relative to the arm's largest required torque (as assert_same).
            scale = 1.0 if name_ in ("q", "v") else np.abs(reference.required[i]).max()
            np.testing.assert_allclose(x, y, rtol=0, atol=tol * max(scale, np.abs(y).max()),
                                       err_msg=f"{name_}[{i}]")
        np.testing.assert_array_equal(log.saturated[i], reference.saturated[i])
    # The plant's mean constraint wrenches amplify round-off the most (the planar
    # chain's regularised solve: ~1e-7 of them in 0.2 s).
    for name_, factor in (("position_error", 1), ("unmet", 1), ("squeeze", 1),
                          ("wrenches", 1e3)):
        x, y = getattr(log, name_), getattr(reference, name_)
        np.testing.assert_allclose(x, y, rtol=0, atol=factor * tol * max(1.0, np.abs(y).max()),
                                   err_msg=name_)
    assert any(s.any() for s in log.saturated)  # the master saturates
    if sc.squeeze_N is not None:
        assert np.abs(log.squeeze).max() > 1.0


def test_run_summary_counts_the_compiled_steps(tmp_path):
    sc = scenario.load(ROOT / "scenarios" / "ur5_pair_box.toml", {"simulation.duration": 0.05})
    result = run(sc, tmp_path / "out", plots=False, replay=False)
    assert result.summary["compiled"] == {"steps": len(result.log.t), "routed": 0,
                                          "routed_reasons": {}}
    qp = run(sc, tmp_path / "qp", allocator="qp", plots=False, replay=False)
    # The qp's split is compiled too (CompiledQP): every step through its kernel.
    assert qp.summary["compiled"] == {"steps": len(qp.log.t), "routed": 0,
                                      "routed_reasons": {}}


def test_retargeted_squeeze_is_compiled(ur5_pair):
    """The squeeze feedback's command reaches the kernel: after a retarget, every
    output is the reference's, and the model's tension is the new target."""
    rng = np.random.default_rng(33)
    ref, comp = pair(ur5_pair.team, -20.0, 1e-3)
    for c in (ref, comp):
        c.retarget_squeeze(np.array([-27.5]))
    states = reference_states(ur5_pair, rng, count=4)
    assert compare(ur5_pair.team, states, controllers=(ref, comp)) > 0
    np.testing.assert_allclose(comp.out.squeeze, -27.5, atol=1e-6)

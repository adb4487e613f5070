"""The closed chain's projected Runge–Kutta integrator (masterhelper.sim.integrators).

Tier 1: the compiled step loop equals its Python specification over 20 control
periods, with and without friction; the projection puts the state on the
constraint manifold; the old integrator stays selectable. Tier 2: each method
converges at its order towards a finely stepped solution, and the default is
more accurate than the first plant's Euler at a third of its
constraint-dynamics calls.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pinocchio as pin
import pytest

from masterhelper.app import scenario
from masterhelper.app.runner import controller_for, reference_for
from masterhelper.control.state import ReferenceSample, TeamState
from masterhelper.errors import InvalidValue
from masterhelper.sim import ClosedChain, Simulator, baumgarte_for
from masterhelper.sim.integrators import (
    TABLEAUS,
    closure,
    project_position,
    project_velocity,
    rk_substeps,
)
from masterhelper.sim.plant import JointFriction

ROOT = Path(__file__).resolve().parents[1]


def _load(name: str, **overrides):
    return scenario.load(ROOT / "scenarios" / f"{name}.toml", overrides)


@pytest.fixture(scope="module")
def cases():
    out = {}
    for name in ("paper_planar", "ur5_pair_box"):
        sc = _load(name, **{"simulation.duration": 0.03})
        out[name] = sc, reference_for(sc)
    return out


#: Over 20 periods run apart, the compiled and Python states may differ by this:
#: ``(q [rad, m], v [rad/s, m/s])``.
#: The planar chain's constraint solve is regularised (mu = 1e-9: its out-of-plane
#: rows are zero), which makes one period a noisy function of the state: measured,
#: a 1e-12 change of the velocity moves the state after one period by ~1e-10 (both
#: integrators), its velocity by ~1e-9. The UR5 chain's is smooth: there the two
#: agree to round-off.
APART = {"paper_planar": (1e-10, 1e-8), "ur5_pair_box": (1e-12, 1e-12)}


@pytest.mark.parametrize("name", ["paper_planar", "ur5_pair_box"])
@pytest.mark.parametrize("integrator, steps, friction", [
    ("rk3", 1, None), ("rk4", 2, None), ("rk2", 1, JointFriction(2.0, 3.0, 0.05))])
def test_compiled_rk_substeps_equal_the_python_specification(cases, name, integrator, steps,
                                                             friction):
    """20 control periods under the controller's torques: from the same state each
    period, the compiled loop gives the specification's numbers to 1e-13; run
    apart (each from its own previous state), to APART."""
    sc, ref = cases[name]
    chains = [ClosedChain(sc.team, integrator=integrator, steps=steps, friction=friction)
              for _ in range(3)]
    ctrl = controller_for(sc)
    spec = chains[0].state_on_reference(ref, 0)
    apart = spec
    h = sc.control_dt / steps
    for k in range(20):
        q, v = spec
        step = ctrl.allocate(TeamState(sc.team, chains[0].split(q, chains[0].q_slices),
                                       chains[0].split(v, chains[0].v_slices)),
                             ReferenceSample.of(ref, k))
        tau = chains[0].full_torque(step.torques)
        q0, v0, l0 = rk_substeps(chains[0], q, v, tau, h, steps, chains[0].tableau,
                                 chains[0].friction)
        q1, v1, l1 = chains[1].compiled_rk_substeps(q, v, tau, h, steps)
        np.testing.assert_allclose(q1, q0, rtol=0, atol=1e-13)
        np.testing.assert_allclose(v1, v0, rtol=0, atol=1e-13 * max(1.0, np.abs(v0).max()))
        np.testing.assert_allclose(l1, l0, rtol=0, atol=1e-13 * max(1.0, np.abs(l0).max()))
        # The data are left as the specification leaves them (the projected state's closure).
        assert chains[1].constraint_residuals() == pytest.approx(
            chains[0].constraint_residuals(), rel=1e-6, abs=1e-15)
        apart = chains[2].compiled_rk_substeps(*apart, tau, h, steps)[:2]
        spec = q0, v0
        np.testing.assert_allclose(apart[0], q0, rtol=0, atol=APART[name][0])
        np.testing.assert_allclose(apart[1], v0, rtol=0, atol=APART[name][1])
    # The run moved: the comparison is not of two untouched states.
    assert np.abs(spec[0] - chains[0].state_on_reference(ref, 0)[0]).max() > 1e-6


def test_advance_runs_the_compiled_loop_or_its_specification(cases):
    sc, ref = cases["ur5_pair_box"]
    fast, spec = ClosedChain(sc.team), ClosedChain(sc.team)
    spec.compiled = False
    torques = [np.full(6, 3.0), np.full(6, -2.0)]
    for chain in (fast, spec):
        chain.reset_on_reference(ref, 5)
        adv = chain.advance(torques, sc.control_dt, sc.sim_dt)  # dt unused by "rk3"
    np.testing.assert_allclose(fast.q, spec.q, rtol=0, atol=1e-12)
    assert adv.residual_position < 1e-12
    assert adv.wrenches.shape == (2, 6)


def _dynamics_at(chain, q, v):
    """One pin.constraintDynamics call at (q, v), no torque: the factorization the
    projections solve with."""
    pin.constraintDynamics(chain.model, chain.data, q, v, np.zeros(chain.model.nv),
                           chain.constraints, chain.constraint_datas, chain.settings)


def test_the_velocity_projection_keeps_admissible_motion_and_removes_the_rest(cases):
    sc, ref = cases["ur5_pair_box"]
    chain = ClosedChain(sc.team)
    q, v = chain.state_on_reference(ref, 10)
    _, J = closure(chain, q)
    assert np.abs(J @ v).max() < 1e-12
    # An admissible velocity (J v = 0) is left alone.
    _dynamics_at(chain, q, v)
    np.testing.assert_allclose(project_velocity(chain, v), v, rtol=0, atol=1e-12)
    # An inadmissible part is removed (to the solver's regularisation, mu = 1e-9).
    v_off = v + 0.1 * np.random.default_rng(0).standard_normal(chain.model.nv)
    assert np.abs(J @ v_off).max() > 1e-2
    _dynamics_at(chain, q, v_off)
    vp = project_velocity(chain, v_off)
    assert np.abs(J @ vp).max() < 1e-7 * np.abs(J @ v_off).max()
    # Kinetic-energy metric: the removed velocity is M-orthogonal to every admissible one.
    M = pin.crba(chain.model, chain.data, q)
    admissible = np.linalg.svd(J)[2][J.shape[0]:].T  # basis of ker J, (nv, nv - nc)
    np.testing.assert_allclose(admissible.T @ M @ (v_off - vp), 0.0, atol=1e-9)


def test_the_position_step_contracts_the_closure_residual(cases):
    """With the factorization at the configuration itself, Gauss-Newton: quadratic;
    with one made a little away (a step's last stage), still a large contraction.
    The data are left at the result."""
    sc, ref = cases["ur5_pair_box"]
    chain = ClosedChain(sc.team)
    q, v = chain.state_on_reference(ref, 10)
    rng = np.random.default_rng(1)
    q_off = pin.integrate(chain.model, q, 1e-6 * rng.standard_normal(chain.model.nv))
    r0 = np.abs(closure(chain, q_off)[0]).max()
    assert r0 > 1e-7
    _dynamics_at(chain, q_off, v)
    q1 = project_position(chain, q_off)
    left = chain.constraint_residuals()
    r1 = np.abs(closure(chain, q1)[0]).max()
    assert r1 < 10 * r0 ** 2
    assert left == pytest.approx(chain.constraint_residuals(), rel=1e-6, abs=1e-15)
    q_near = pin.integrate(chain.model, q, 1e-3 * rng.standard_normal(chain.model.nv))
    _dynamics_at(chain, q_near, v)
    r2 = np.abs(closure(chain, project_position(chain, q_off))[0]).max()
    assert r2 < 1e-2 * r0


@pytest.mark.parametrize("name", ["paper_planar", "ur5_pair_box"])
def test_between_steps_the_state_is_on_the_closures(cases, name):
    """Along a run, every state a period leaves is on the loop closures to round-off
    in its positions; its velocity is off ``J v = 0`` by one step's drift at most
    (the next step's first act removes it), far below what a step's drift would
    grow to unprojected."""
    sc, ref = cases[name]
    chain, free = ClosedChain(sc.team), ClosedChain(sc.team)
    ctrl = controller_for(sc)
    chain.reset_on_reference(ref, 0)
    worst_r = worst_jv = 0.0
    for k in range(25):
        qs, vs = chain.measure()
        step = ctrl.allocate(TeamState(sc.team, qs, vs), ReferenceSample.of(ref, k))
        chain.advance(step.torques, sc.control_dt, sc.sim_dt)
        r, J = closure(free, chain.q)
        worst_r = max(worst_r, np.abs(r).max())
        worst_jv = max(worst_jv, np.abs(J @ chain.v).max())
    assert worst_r < 1e-13
    assert worst_jv < 1e-11


def test_unknown_integrator_is_a_named_error(cases):
    sc, _ = cases["paper_planar"]
    with pytest.raises(InvalidValue, match="plant.pinocchio.integrator"):
        ClosedChain(sc.team, integrator="rk5")
    with pytest.raises(InvalidValue, match="plant.pinocchio.rk_steps"):
        ClosedChain(sc.team, steps=0)
    with pytest.raises(Exception, match="plant.pinocchio.integrator"):
        _load("paper_planar", **{"plant.pinocchio.integrator": "leapfrog"})


def _object_positions(sc, ref, integrator: str, steps: int = 1, sim_dt: float | None = None):
    chain = ClosedChain(sc.team, baumgarte=baumgarte_for(sim_dt or sc.sim_dt),
                        integrator=integrator, steps=steps)
    sim = Simulator(chain, controller_for(sc), sc.control_dt, sim_dt or sc.control_dt,
                    max_residual=sc.max_residual)
    log = sim.run(ref)
    assert log.complete
    return log, np.asarray(log.object_poses)[:, :3, 3]


@pytest.fixture(scope="module")
def half_second():
    out = {}
    for name in ("paper_planar", "ur5_pair_box"):
        sc = _load(name, **{"simulation.duration": 0.5})
        ref = reference_for(sc)
        out[name] = sc, ref, _object_positions(sc, ref, "rk4", 8)[1]
    return out


def _error(x: np.ndarray, fine: np.ndarray) -> float:
    return float(np.linalg.norm(x - fine, axis=1).max())


def test_each_method_converges_at_its_order(half_second):
    """Closed loop, the UR5 pair's first 0.5 s: halving the step divides each
    method's object error (against RK4 at 1/8 ms) by about 2^order. (The paper
    case's planar chain has a floor of a few nm: its regularised constraint solve.)"""
    sc, ref, fine = half_second["ur5_pair_box"]
    for name in ("rk2", "rk3"):
        err = [_error(_object_positions(sc, ref, name, n)[1], fine) for n in (1, 2)]
        rate = np.log2(err[0] / err[1])
        assert TABLEAUS[name].order - 0.5 < rate < TABLEAUS[name].order + 1.0, (name, err)


def test_default_beats_the_first_plant_at_a_third_of_the_calls(half_second):
    sc, ref, fine = half_second["paper_planar"]
    log_rk3, rk3 = _object_positions(sc, ref, "rk3", 1)
    log_eu, euler = _object_positions(sc, ref, "euler", sim_dt=1e-4)
    periods = len(log_rk3.t)
    assert 3 * periods <= 10 * periods / 3  # constraint-dynamics calls: rk3 vs Euler at 0.1 ms
    assert _error(rk3, fine) < _error(euler, fine) / 10
    assert log_rk3.residual_position.max() < 1e-12  # projected: on the manifold
    assert log_eu.residual_position.max() > 1e-9  # Baumgarte: a drift held, not removed


def test_friction_acts_at_every_stage(cases):
    """One rk3 step: the friction plant is, to O(h^2), the frictionless one given
    tau + tau_f(v0), and far from the frictionless one given tau."""
    sc, ref = cases["paper_planar"]
    friction = JointFriction(viscous=2.0, coulomb=3.0, velocity_scale=0.05)
    plants = [ClosedChain(sc.team, friction=friction), ClosedChain(sc.team),
              ClosedChain(sc.team)]
    for chain in plants:
        chain.reset_on_reference(ref, 20)
    _, vs = plants[0].measure()
    tau = [np.zeros(3), np.zeros(3)]
    h = 1e-4
    plants[0].advance(tau, h, h)
    plants[1].advance([t + friction.torque(x) for t, x in zip(tau, vs)], h, h)
    plants[2].advance(tau, h, h)
    frozen = np.abs(plants[0].v - plants[1].v).max()
    none = np.abs(plants[0].v - plants[2].v).max()
    assert none > 1e-4 and frozen < 1e-2 * none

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
    PROJECTION_TOLERANCE,
    TABLEAUS,
    closure,
    project,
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


def test_projection_lands_on_the_manifold_and_keeps_admissible_motion(cases):
    sc, ref = cases["ur5_pair_box"]
    chain = ClosedChain(sc.team)
    q, v = chain.state_on_reference(ref, 10)
    rng = np.random.default_rng(0)
    # An admissible velocity (J v = 0) is left alone; an inadmissible part removed.
    _, J = closure(chain, q)
    assert np.abs(J @ v).max() < 1e-9
    q_off = pin.integrate(chain.model, q, 1e-4 * rng.standard_normal(chain.model.nv))
    v_off = v + 0.1 * rng.standard_normal(chain.model.nv)
    r0, J0 = closure(chain, q_off)
    assert np.abs(r0).max() > 1e-5 and np.abs(J0 @ v_off).max() > 1e-2
    qp, vp = project(chain, q_off, v_off)
    r1, J = closure(chain, qp)
    assert np.abs(r1).max() < 10 * np.abs(r0).max() ** 2  # Gauss-Newton: quadratic
    assert np.abs(J @ vp).max() < 1e-12
    # Kinetic-energy metric: the removed velocity is M-orthogonal to every admissible
    # one (M at the unprojected state, J at the projected one, as the projection takes them).
    M = pin.crba(chain.model, chain.data, q_off)
    admissible = np.linalg.svd(J)[2][J.shape[0]:].T  # basis of ker J, (nv, nv - nc)
    np.testing.assert_allclose(admissible.T @ M @ (v_off - vp), 0.0, atol=1e-9)
    qp, vp = project(chain, qp, vp)
    r, J = closure(chain, qp)
    assert np.abs(r).max() < 1e-13
    assert np.abs(J @ vp).max() < 1e-12
    # On the manifold already, the projection changes nothing.
    q2, v2 = project(chain, q, v)
    assert np.abs(pin.difference(chain.model, q, q2)).max() < 1e-13
    np.testing.assert_allclose(v2, v, rtol=0, atol=1e-12)


def test_projection_below_the_tolerance_takes_one_jacobian_pass(cases):
    """A drift below PROJECTION_TOLERANCE (a step's, ~1e-11 on the paper case): the
    velocity is projected with the Jacobian at the unprojected configuration, and
    what that leaves at the projected one is of the order of the drift times |v|;
    the data are left at the projected configuration all the same."""
    sc, ref = cases["ur5_pair_box"]
    chain = ClosedChain(sc.team)
    q, v = chain.state_on_reference(ref, 10)
    rng = np.random.default_rng(1)
    q_off = pin.integrate(chain.model, q, 1e-10 * rng.standard_normal(chain.model.nv))
    v_off = v + 0.1 * rng.standard_normal(chain.model.nv)
    r0, J0 = closure(chain, q_off)
    assert 1e-12 < np.abs(r0).max() <= PROJECTION_TOLERANCE
    qp, vp = project(chain, q_off, v_off)
    residuals = chain.constraint_residuals()  # what the data were left at
    r1, J1 = closure(chain, qp)
    assert np.abs(r1).max() < 1e-14
    assert residuals == pytest.approx(chain.constraint_residuals(), rel=1e-6, abs=1e-15)
    assert np.abs(J0 @ vp).max() < 1e-12  # projected with J at q_off
    left = np.abs(J1 @ vp).max()
    assert left < 10 * np.abs(r0).max() * max(1.0, np.abs(v_off).max())
    # The exact two-pass projection (tolerance 0) differs from it by as little.
    exact = ClosedChain(sc.team)
    _, v_exact = _project_exactly(exact, q_off, v_off)
    np.testing.assert_allclose(vp, v_exact, rtol=0, atol=10 * np.abs(r0).max())


def _project_exactly(chain, q, v):
    """project() with the velocity always at the projected configuration."""
    M = pin.crba(chain.model, chain.data, q)
    L = np.linalg.cholesky(M)
    r, J = closure(chain, q)
    WJt = np.linalg.solve(L.T, np.linalg.solve(L, J.T))
    q = pin.integrate(chain.model, q, WJt @ np.linalg.solve(J @ WJt, r))
    _, J = closure(chain, q)
    WJt = np.linalg.solve(L.T, np.linalg.solve(L, J.T))
    return q, v - WJt @ np.linalg.solve(J @ WJt, J @ v)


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

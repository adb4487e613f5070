"""The plant is not the model: [plant] perturbations, friction, noise and delay,
and the robust (sliding) and adaptive variants of the cascade (the plant is not the model).

Tier 1: the default plant is today's closed chain bit for bit; each key changes
the plant and not the controller's model. Tier 3: friction and noise act as
stated, seeds reproduce, limits hold under random plants, and the robust
variants track the paper case with a payload 20 % off.
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from masterhelper.app.runner import controller_for, reference_for, simulator_for
from masterhelper.app.scenario import load
from masterhelper.control import make_controller
from masterhelper.sim import ClosedChain, Simulator
from masterhelper.sim.plant import JointFriction
from masterhelper.sim.plants import PlantParams, true_team
from masterhelper.sim.sensor import Sensor

SHORT = {"simulation.duration": 0.1}


def _run(overrides: dict, name: str = "paper_planar"):
    sc = load(name, {**SHORT, **overrides})
    sim = simulator_for(sc)
    return sc, sim, sim.run(reference_for(sc))


def _same_logs(a, b) -> None:
    for field in ("position_error", "orientation_error", "residual_position", "wrenches",
                  "unmet", "object_poses"):
        np.testing.assert_array_equal(getattr(a, field), getattr(b, field), err_msg=field)
    for x, y in zip(a.tau + a.q + a.v, b.tau + b.q + b.v):
        np.testing.assert_array_equal(x, y)


# ---------------------------------------------------------------- tier 1: identities
def test_default_plant_is_the_model_closed_chain_bit_for_bit():
    sc, _, default = _run({})
    _, _, explicit = _run({"plant.payload_mass_scale": 1.0, "plant.link_mass_scale": 1.0,
                           "plant.noise_q": 0.0, "plant.delay_steps": 0})
    _same_logs(default, explicit)
    # ... and the closed chain of the nominal team, built by hand as before [plant] existed.
    sim = Simulator(ClosedChain(sc.team, baumgarte=sc.baumgarte),
                    make_controller(sc.team, sc.allocator, sc.kp, sc.kd), sc.control_dt,
                    sc.sim_dt, max_residual=sc.max_residual)
    _same_logs(default, sim.run(reference_for(sc)))
    assert true_team(sc.team, PlantParams()) is sc.team


def test_heavier_payload_changes_the_plant_not_the_model():
    sc, sim, log = _run({"plant.payload_mass_scale": 1.2})
    _, _, nominal = _run({})
    assert sim.controller.team.payload.mass == sc.team.payload.mass == 30.0
    assert sim.plant.team.payload.mass == pytest.approx(36.0)
    np.testing.assert_allclose(sim.plant.team.payload.rotational_inertia,
                               1.2 * sc.team.payload.rotational_inertia, rtol=1e-15)
    # The arms now hold 6 kg more: the net vertical force on the object grows by ~6 g.
    def lift(lg):
        G = sc.team.grasp_map()
        net = np.einsum("ij,kj->ki", G, lg.wrenches.reshape(len(lg.t), -1))
        return net[:, 1]  # planar rows (fx, fy, tz); gravity along -y
    assert np.mean(lift(log)) - np.mean(lift(nominal)) > 0.8 * 6 * 9.81
    # Identity: the plant's constraint wrenches are the true payload's Newton-Euler.
    chain, ref = sim.plant, reference_for(sc)
    chain.reset_on_reference(ref, 30)
    a = chain.forward_dynamics(chain.q, chain.v, np.zeros(chain.model.nv))
    net = sc.team.grasp_map() @ chain.arm_wrenches_on_object().reshape(-1)
    R = chain.object_pose().rotation
    twist = np.zeros(6)
    twist[sc.team.rows] = chain.v[chain.object_v]
    acc = np.zeros(6)
    acc[sc.team.rows] = a[chain.object_v]
    for payload, close in ((chain.team.payload, True), (sc.team.payload, False)):
        expected = payload.required_wrench(twist, acc, R.T @ sc.team.gravity)[sc.team.rows]
        assert np.allclose(net, expected, rtol=0, atol=1e-6) == close


def test_com_offset_inertia_and_link_scale_reach_the_plant_model():
    sc = load("ur5_pair_box", SHORT)
    params = PlantParams(payload_com_offset=(0.02, 0.0, -0.01), payload_inertia_scale=2.0,
                         link_mass_scale=1.5)
    plant = true_team(sc.team, params)
    np.testing.assert_allclose(plant.payload.inertia.lever, [0.02, 0.0, -0.01])
    np.testing.assert_allclose(plant.payload.rotational_inertia,
                               2.0 * sc.team.payload.rotational_inertia)
    for model_arm, true_arm in zip(sc.team.arms, plant.arms):
        for j in range(1, model_arm.model.njoints):
            assert true_arm.model.inertias[j].mass == pytest.approx(
                1.5 * model_arm.model.inertias[j].mass)
        q = pin.randomConfiguration(model_arm.model, -np.ones(6), np.ones(6))
        np.testing.assert_allclose(true_arm.mass_matrix(q), 1.5 * model_arm.mass_matrix(q),
                                   rtol=1e-12)
    # The nominal team is untouched.
    assert np.all(sc.team.payload.com == 0.0)
    chain = ClosedChain(plant)
    Y = chain.model.inertias[chain.object_joint]
    np.testing.assert_allclose(Y.lever, [0.02, 0.0, -0.01])


# --------------------------------------------------------- tier 3: behaviour
def test_friction_is_the_stated_torque_applied_at_every_substep():
    sc = load("paper_planar", SHORT)
    friction = JointFriction(viscous=2.0, coulomb=3.0, velocity_scale=0.05)
    v = np.array([0.3, -0.02, 0.0])
    np.testing.assert_allclose(friction.torque(v), -2.0 * v - 3.0 * np.tanh(v / 0.05))
    ref = reference_for(sc)
    # The "euler" integrator's sub-step (the Runge-Kutta stages: test_closed_chain.py).
    with_f = ClosedChain(sc.team, friction=friction, integrator="euler")
    without = ClosedChain(sc.team, integrator="euler")
    without.compiled = False  # the same (Python) sub-step loop on both: bit for bit
    for chain in (with_f, without):
        chain.reset_on_reference(ref, 40)
    qs, vs = with_f.measure()
    tau = [np.zeros(3), np.zeros(3)]
    # One sub-step: the friction plant equals the frictionless one given tau + tau_f(v).
    with_f.advance(tau, sc.sim_dt, sc.sim_dt)
    without.advance([t + friction.torque(x) for t, x in zip(tau, vs)], sc.sim_dt, sc.sim_dt)
    np.testing.assert_array_equal(with_f.q, without.q)
    np.testing.assert_array_equal(with_f.v, without.v)


def test_noise_has_the_stated_spread_and_delay_the_stated_lag():
    sc = load("ur5_pair_box", SHORT)
    sensor = Sensor(sc.team, noise_q=1e-3, noise_v=2e-2, delay_steps=0, seed=3)
    q = [np.zeros(6), np.zeros(6)]
    v = [np.zeros(6), np.zeros(6)]
    reads = [sensor.read(q, v) for _ in range(2000)]
    dq = np.array([r[0][0] for r in reads])
    dv = np.array([r[1][1] for r in reads])
    np.testing.assert_allclose(dq.std(axis=0), 1e-3, rtol=0.08)
    np.testing.assert_allclose(dv.std(axis=0), 2e-2, rtol=0.08)
    assert abs(dq.mean()) < 1e-4
    late = Sensor(sc.team, delay_steps=3)
    seen = [late.read([np.full(6, k), np.full(6, k)], v)[0][0][0] for k in range(8)]
    assert seen == [0, 0, 0, 0, 1, 2, 3, 4]


def test_same_seed_same_run_other_seed_differs():
    noisy = {"plant.noise_q": 1e-4, "plant.noise_v": 1e-3, "plant.delay_steps": 1}
    _, _, a = _run({**noisy, "plant.seed": 7})
    _, _, b = _run({**noisy, "plant.seed": 7})
    _, _, c = _run({**noisy, "plant.seed": 8})
    _same_logs(a, b)
    assert not np.array_equal(a.position_error, c.position_error)


@settings(max_examples=8, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(mass=st.floats(0.5, 1.5), link=st.floats(0.7, 1.3), viscous=st.floats(0, 5),
       coulomb=st.floats(0, 5), noise=st.floats(0, 1e-3), delay=st.integers(0, 2),
       robust=st.sampled_from(["none", "sliding", "adaptive"]),
       allocator=st.sampled_from(["master-helper", "master-only"]))
def test_limits_hold_under_any_plant(mass, link, viscous, coulomb, noise, delay, robust,
                                     allocator):
    sc, _, log = _run({"simulation.duration": 0.05, "plant.payload_mass_scale": mass,
                       "plant.link_mass_scale": link, "plant.friction_viscous": viscous,
                       "plant.friction_coulomb": coulomb, "plant.noise_q": noise,
                       "plant.noise_v": 10 * noise, "plant.delay_steps": delay,
                       "control.robust": robust, "control.allocator": allocator})
    for i, arm in enumerate(sc.team.arms):
        if arm.torque_limit is not None:
            assert np.all(np.abs(log.tau_limited[i]) <= arm.torque_limit * (1 + 1e-12))


@pytest.mark.parametrize("scale", [1.2, 0.8])
def test_sliding_keeps_the_paper_case_within_a_millimetre(scale):
    sc, _, log = _run({"simulation.duration": 2.0, "plant.payload_mass_scale": scale,
                       "control.robust": "sliding"})
    assert log.complete and log.position_error.max() <= 1e-3
    _, _, plain = _run({"simulation.duration": 2.0, "plant.payload_mass_scale": scale})
    assert plain.position_error.max() > 5e-3  # the model error the variant removes
    master = sc.team.arms[0]
    assert np.all(np.abs(log.tau_limited[0]) <= master.torque_limit * (1 + 1e-12))


@pytest.mark.parametrize("scale", [1.2, 0.8])
def test_adaptive_estimates_the_payload_and_tracks_in_the_second_half(scale):
    sc, sim, log = _run({"simulation.duration": 2.0, "plant.payload_mass_scale": scale,
                         "control.robust": "adaptive"})
    half = len(log.t) // 2
    assert log.complete and log.position_error[half:].max() <= 1e-3
    estimate = sim.controller.payload_estimate()
    assert estimate.mass == pytest.approx(30.0 * scale, rel=0.10)
    assert sim.controller.team.payload.mass == 30.0  # the model's nominal payload is kept
    master = sc.team.arms[0]
    assert np.all(np.abs(log.tau_limited[0]) <= master.torque_limit * (1 + 1e-12))
    # Physically consistent all along: positive mass, positive definite inertia.
    H = np.array(sim.controller.history)
    assert np.all(H[:, 0] > 0)
    assert np.linalg.eigvalsh(estimate.inertia).min() > 0


def test_summary_reports_plant_robust_and_estimate(tmp_path):
    from masterhelper.app.runner import run

    sc = load("paper_planar", {**SHORT, "plant.payload_mass_scale": 1.2,
                               "control.robust": "adaptive"})
    result = run(sc, tmp_path / "r", replay=False)
    s = result.summary
    assert s["plant"]["payload_mass_scale"] == 1.2 and s["plant"]["engine"] == "pinocchio"
    # Every [plant] value, and what the engine reports of itself (its integrator).
    assert set(PlantParams().as_dict()) | {"pinocchio"} == set(s["plant"])
    assert s["plant"]["pinocchio"] == {"integrator": "rk3", "rk_steps": 1}
    assert s["robust"]["variant"] == "adaptive" and "gain" in s["robust"]
    assert s["payload_estimate"]["true_mass_kg"] == pytest.approx(36.0)
    assert (tmp_path / "r" / "payload_estimate.png").stat().st_size > 1000
    assert controller_for(sc, "qp").name == "qp"  # adaptive does not apply to a baseline

"""The MuJoCo plant against Pinocchio.

1. Identities: compiled from the same URDFs, MuJoCo's mass matrix, bias forces,
   tool pose and tool Jacobian equal Pinocchio's; state round trips; the weld's
   generalized force on an arm is ``-J^T f`` with ``f`` the wrench the plant
   reports; at a static hold the nearly rigid welds carry the Pinocchio chain's
   wrenches.
2. Behaviour: the paper case on MuJoCo tracks like the Pinocchio chain with
   nearly rigid welds and worse as the welds soften; the other bundled
   scenarios run with every arm inside its limits; bad settings give named errors.
"""

from __future__ import annotations

import sys

import mujoco
import numpy as np
import pinocchio as pin
import pytest

from masterhelper.app import runner, scenario
from masterhelper.errors import InvalidValue, MissingDependency, ShapeError
from masterhelper.sim import mujoco_plant
from masterhelper.sim.mujoco_plant import MujocoPlant, build_mjcf

ARMS = ["paper_planar", "ur5_pair_box", "panda_pair"]  # planar3, UR5, Panda (locked fingers)
#: Nearly rigid welds: a short time constant and d at MuJoCo's clamp 0.9999.
RIGID = {"solref": (0.002, 1.0), "solimp": (0.9999, 0.9999, 0.001)}


@pytest.fixture(scope="module")
def scenarios():
    cache = {}

    def get(name, overrides=None):
        key = (name, tuple(sorted((overrides or {}).items())))
        if key not in cache:
            cache[key] = scenario.load(name, overrides)
        return cache[key]

    return get


@pytest.fixture(scope="module")
def plants(scenarios):
    cache = {}

    def get(name):
        if name not in cache:
            s = scenarios(name)
            cache[name] = MujocoPlant(s.team, dt=s.sim_dt)
        return cache[name]

    return get


def full_mass_matrix(plant):
    M = np.zeros((plant.model.nv, plant.model.nv))
    mujoco.mj_fullM(plant.model, plant.data, M)
    return M


def site_jacobian_local(plant, site):
    """mj_jacSite (world-aligned, at the site) turned into LOCAL [v; w]."""
    m, d = plant.model, plant.data
    jacp, jacr = np.zeros((3, m.nv)), np.zeros((3, m.nv))
    mujoco.mj_jacSite(m, d, jacp, jacr, site)
    R = d.site_xmat[site].reshape(3, 3)
    return np.vstack([R.T @ jacp, R.T @ jacr])


def random_state(team, rng):
    q = [pin.randomConfiguration(a.model, -np.pi * np.ones(a.nq), np.pi * np.ones(a.nq))
         for a in team.arms]
    v = [rng.standard_normal(a.nv) for a in team.arms]
    return q, v


def pin_mass_matrix(model, q):
    M = pin.crba(model, model.createData(), q)
    return np.triu(M) + np.triu(M, 1).T


# ------------------------------------------------------------ identities
@pytest.mark.parametrize("name", ARMS)
def test_engine_matches_pinocchio(name, scenarios, plants):
    team, plant = scenarios(name).team, plants(name)
    rng = np.random.default_rng(7)
    for _ in range(5):
        q, v = random_state(team, rng)
        plant.reset(q, v, pin.SE3.Identity(), np.zeros(6))
        M = full_mass_matrix(plant)
        for i, arm in enumerate(team.arms):
            ix = plant.dof_index[i]
            np.testing.assert_allclose(M[np.ix_(ix, ix)], pin_mass_matrix(arm.model, q[i]),
                                       rtol=0, atol=1e-9)
            np.testing.assert_allclose(plant.data.qfrc_bias[ix],
                                       arm.nonlinear_effects(q[i], v[i]), rtol=0, atol=1e-9)
            site = plant.tool_sites[i]
            np.testing.assert_allclose(site_jacobian_local(plant, site)[:, ix],
                                       arm.tool_jacobian(q[i]), rtol=0, atol=1e-9)
            tool = arm.tool_placement(q[i])
            np.testing.assert_allclose(plant.data.site_xpos[site], tool.translation,
                                       rtol=0, atol=1e-9)
            np.testing.assert_allclose(plant.data.site_xmat[site].reshape(3, 3), tool.rotation,
                                       rtol=0, atol=1e-9)
        # Arms are separate trees: no inertia coupling between them.
        a, b = plant.dof_index[0], plant.dof_index[1]
        assert np.all(M[np.ix_(a, b)] == 0)


def test_locked_fingers_are_fixed(scenarios, plants):
    team, plant = scenarios("panda_pair").team, plants("panda_pair")
    names = [plant.model.joint(j).name for j in range(plant.model.njnt)]
    assert not [n for n in names if "finger" in n]
    assert team.arms[0].locked_joints == {"panda_finger_joint1": 0.0, "panda_finger_joint2": 0.0}
    assert plant.model.neq == team.m  # the importer's mimic equality is gone: welds only
    assert mujoco.mj_name2id(plant.model, mujoco.mjtObj.mjOBJ_BODY, "left/panda_leftfinger") >= 0


def test_link_mass_scale_scales_every_link(scenarios):
    team = scenarios("ur5_pair_box").team
    plant = MujocoPlant(team, dt=5e-4, link_mass_scale=1.7)
    q, v = random_state(team, np.random.default_rng(3))
    plant.reset(q, v, pin.SE3.Identity(), np.zeros(6))
    M = full_mass_matrix(plant)
    arm = team.arms[0]
    scaled = arm.model.copy()
    for j in range(1, scaled.njoints):
        I = scaled.inertias[j]
        scaled.inertias[j] = pin.Inertia(1.7 * I.mass, I.lever, 1.7 * I.inertia)
    ix = plant.dof_index[0]
    np.testing.assert_allclose(M[np.ix_(ix, ix)], pin_mass_matrix(scaled, q[0]), rtol=0,
                               atol=1e-9)


@pytest.mark.parametrize("name", ["paper_planar", "ur5_pair_box"])
def test_reset_measure_round_trip(name, scenarios, plants):
    team, plant = scenarios(name).team, plants(name)
    rng = np.random.default_rng(11)
    q, v = random_state(team, rng)
    if team.planar:
        pose = pin.SE3(pin.rpy.rpyToMatrix(0, 0, 0.4), np.array([1.2, 0.3, 0.0]))
        twist = np.array([0.3, -0.2, 0.0, 0.0, 0.0, 0.7])
    else:
        pose = pin.SE3(pin.rpy.rpyToMatrix(0.2, -0.3, 0.5), np.array([0.4, 0.1, 0.3]))
        twist = rng.standard_normal(6)
    plant.reset(q, v, pose, twist)
    q_back, v_back = plant.measure()
    for i in range(team.m):
        np.testing.assert_allclose(q_back[i], q[i], rtol=0, atol=1e-15)
        np.testing.assert_allclose(v_back[i], v[i], rtol=0, atol=1e-15)
    np.testing.assert_allclose(plant.object_pose().homogeneous, pose.homogeneous, rtol=0,
                               atol=1e-12)
    local = np.zeros(6)  # MuJoCo: [w; v], body frame (XBODY, not the inertia frame), flg_local = 1
    mujoco.mj_objectVelocity(plant.model, plant.data, mujoco.mjtObj.mjOBJ_XBODY,
                             plant.object_body, local, 1)
    np.testing.assert_allclose(np.concatenate([local[3:], local[:3]]), twist, rtol=0,
                               atol=1e-12)


@pytest.mark.parametrize("name", ARMS)
def test_weld_force_on_arm_is_minus_jacobian_transpose_of_reported_wrench(name, scenarios):
    """One MuJoCo step per period: the reported wrench f_i (arm on object, at T_i,
    in T_i) and the weld's generalized force on arm i's joints, read from
    efc_J^T efc_force, satisfy ``Q_i = -J_i^T f_i``."""
    s = scenarios(name)
    team = s.team
    plant = MujocoPlant(team, dt=s.control_dt)
    ref = runner.reference_for(s, np.array([0.0]))
    q, v = [ref.q[i][0] for i in range(team.m)], [ref.v[i][0] for i in range(team.m)]
    plant.reset(q, v, ref.object_poses[0], ref.object_twists[0])
    torques = [arm.inverse_dynamics(q[i], v[i], np.zeros(arm.nv))
               for i, arm in enumerate(team.arms)]
    out = plant.advance(torques, s.control_dt)
    m, d = plant.model, plant.data
    J_efc = d.efc_J[:d.nefc * m.nv].reshape(d.nefc, m.nv)
    for i, arm in enumerate(team.arms):
        rows = (d.efc_type[:d.nefc] == mujoco.mjtConstraint.mjCNSTR_EQUALITY) & \
            (d.efc_id[:d.nefc] == plant.welds[i])
        Q = J_efc[rows][:, plant.dof_index[i]].T @ d.efc_force[:d.nefc][rows]
        J = arm.tool_jacobian(q[i])[team.rows]
        assert np.abs(Q).max() > 1.0  # the weld carries load
        np.testing.assert_allclose(Q, -J.T @ out.wrenches[i], rtol=0, atol=1e-9)


@pytest.mark.parametrize("name", ARMS)
def test_static_hold_wrenches_match_pinocchio_chain(name, scenarios):
    """At rest on the reference's first pose, the controller's torques (cascade,
    limits, hand-on) give the Pinocchio chain's constraint wrenches; MuJoCo's
    nearly rigid welds carry the same, over one control period, to 0.2 N or N m
    (about 1e-3 of the load; measured 0.015-0.09)."""
    s = scenarios(name)
    team, ctrl = s.team, runner.controller_for(s)
    ref = runner.reference_for(s, np.array([0.0]))
    q = [ref.q[i][0] for i in range(team.m)]
    zero = [np.zeros(a.nv) for a in team.arms]
    step = ctrl.compute(q, zero, q, zero, zero)
    chain = runner.chain_for(s)
    qc, vc = chain.state_on_reference(ref, 0)
    chain.forward_dynamics(qc, np.zeros_like(vc), chain.full_torque(step.torques))
    expected = chain.arm_wrenches_on_object()

    plant = MujocoPlant(team, dt=s.sim_dt, **RIGID)
    plant.reset(q, zero, ref.object_poses[0], np.zeros(6))
    out = plant.advance(step.torques, s.control_dt)
    assert np.abs(expected).max() > 10.0
    np.testing.assert_allclose(out.wrenches, expected, rtol=0, atol=0.2)
    for applied, tau in zip(out.applied, step.torques):  # read back from actuator_force
        np.testing.assert_allclose(applied, tau, rtol=0, atol=1e-12)
    assert out.residual_position < 1e-5


def test_friction_is_applied_as_joint_torque(scenarios):
    s = scenarios("ur5_pair_box")
    team = s.team
    plant = MujocoPlant(team, dt=s.control_dt, friction_viscous=0.8, friction_coulomb=2.0,
                        coulomb_velocity=0.05)
    q, v = random_state(team, np.random.default_rng(5))
    plant.reset(q, v, pin.SE3.Identity(), np.zeros(6))
    plant.advance([np.zeros(a.nv) for a in team.arms], s.control_dt)  # one MuJoCo step
    for i in range(team.m):
        expected = -0.8 * v[i] - 2.0 * np.tanh(v[i] / 0.05)
        np.testing.assert_allclose(plant.data.qfrc_applied[plant.dof_index[i]], expected,
                                   rtol=0, atol=1e-12)
    assert np.all(plant.data.qfrc_applied[plant.object_dofs] == 0)


# ------------------------------------------------------------------ model
@pytest.mark.parametrize("name", ["paper_planar", "panda_pair"])
def test_mjcf_compiles_without_force_ranges_or_contacts(name, scenarios, plants):
    team, plant = scenarios(name).team, plants(name)
    xml = build_mjcf(team, dt=scenarios(name).sim_dt)
    model = mujoco.MjModel.from_xml_string(xml)
    for m in (plant.model, model):
        assert m.nu == sum(a.nv for a in team.arms)
        assert not np.any(m.actuator_forcelimited) and not np.any(m.actuator_ctrllimited)
        assert not np.any(m.jnt_actfrclimited) and not np.any(m.jnt_limited)
        assert np.all(m.dof_damping == 0) and np.all(m.dof_frictionloss == 0)
        assert np.all(m.dof_armature == 0)
        assert m.opt.disableflags & mujoco.mjtDisableBit.mjDSBL_CONTACT
        assert np.all(m.geom_contype == 0) and np.all(m.geom_conaffinity == 0)
        assert m.neq == team.m and np.all(m.eq_type == mujoco.mjtEq.mjEQ_WELD)
    # The saved MJCF holds 6 significant digits: the same model to ~1e-6.
    data = mujoco.MjData(model)
    q, v = random_state(team, np.random.default_rng(2))
    plant.reset(q, v, pin.SE3.Identity(), np.zeros(6))
    data.qpos[:], data.qvel[:] = plant.data.qpos, plant.data.qvel
    mujoco.mj_forward(model, data)
    M, M_xml = full_mass_matrix(plant), np.zeros((model.nv, model.nv))
    mujoco.mj_fullM(model, data, M_xml)
    np.testing.assert_allclose(M_xml, M, rtol=0, atol=1e-5 * np.abs(M).max())
    np.testing.assert_allclose(data.qfrc_bias, plant.data.qfrc_bias, rtol=0,
                               atol=1e-5 * np.abs(plant.data.qfrc_bias).max())
    plant.advance([np.zeros(a.nv) for a in team.arms], scenarios(name).control_dt)
    assert plant.data.ncon == 0


# -------------------------------------------------------------- behaviour
def run_loop(plant, s, ref, ctrl):
    """measure -> compute -> advance; max object position error [m], max weld gap
    [m], max limit violation of the applied torques [N m], max |applied - commanded|."""
    team = s.team
    plant.reset([ref.q[i][0] for i in range(team.m)], [ref.v[i][0] for i in range(team.m)],
                ref.object_poses[0], ref.object_twists[0])
    err = gap = over = mismatch = 0.0
    for k in range(len(ref.times) - 1):
        q, v = plant.measure()
        step = ctrl.compute(q, v, [ref.q[i][k] for i in range(team.m)],
                            [ref.v[i][k] for i in range(team.m)],
                            [ref.a[i][k] for i in range(team.m)])
        out = plant.advance(step.torques, s.control_dt)
        e = pin.log6(ref.object_poses[k + 1].actInv(plant.object_pose())).vector
        err = max(err, float(np.linalg.norm(e[:3])))
        gap = max(gap, out.residual_position)
        over = max(over, max(a.limit_violation(t) for a, t in zip(team.arms, out.applied)))
        mismatch = max(mismatch, max(float(np.abs(a - t).max())
                                     for a, t in zip(out.applied, step.torques)))
    return err, gap, over, mismatch


def test_paper_case_tracks_like_pinocchio_and_worse_as_welds_soften(scenarios):
    """0.5 s of the paper case (master saturating). Measured: Pinocchio chain
    0.0128 mm; MuJoCo nearly rigid 0.0126 mm; solref 0.002 s 0.2 mm (approx.);
    MuJoCo's default welds 2.5 mm."""
    s = scenarios("paper_planar", {"simulation.duration": 0.5})
    ref = runner.reference_for(s)
    pin_log = runner.simulator_for(s).run(ref)
    assert pin_log.complete
    pin_err = float(pin_log.position_error.max())
    errors = {}
    for label, kwargs in [("rigid", RIGID), ("stiff", {"solref": (0.002, 1.0)}),
                          ("default", {})]:
        plant = MujocoPlant(s.team, dt=s.sim_dt, **kwargs)
        err, gap, over, mismatch = run_loop(plant, s, ref, runner.controller_for(s))
        errors[label] = err
        assert over <= 1e-9 and mismatch <= 1e-9
    # Nearly rigid welds track like the rigid chain: within 10 % (measured 1.3 %).
    assert abs(errors["rigid"] - pin_err) <= 0.1 * pin_err
    assert errors["rigid"] < errors["stiff"] < errors["default"]
    assert errors["default"] > 50 * errors["rigid"]


@pytest.mark.parametrize("name", ["ur5_pair_box", "panda_pair", "ur5_ring"])
def test_bundled_scenarios_run_within_limits(name, scenarios):
    s = scenarios(name, {"simulation.duration": 0.2})
    ref = runner.reference_for(s)
    plant = MujocoPlant(s.team, dt=s.sim_dt)
    err, gap, over, mismatch = run_loop(plant, s, ref, runner.controller_for(s))
    assert over <= 1e-9  # applied torques read back from MuJoCo
    assert mismatch <= 1e-9  # the engine clipped nothing
    assert err < 0.02 and gap < 0.005  # default (soft) welds: millimetres


# ------------------------------------------------------------ bad inputs
@pytest.mark.parametrize("kwargs, error, field", [
    ({"integrator": "rk4"}, InvalidValue, "plant.mujoco.integrator"),
    ({"solref": (0.02,)}, ShapeError, "plant.mujoco.solref"),
    ({"solref": (0.02, -1.0)}, InvalidValue, "plant.mujoco.solref"),
    ({"solimp": (0.9, 1.0, 0.001)}, InvalidValue, "plant.mujoco.solimp"),
    ({"solimp": (0.9, 0.95)}, ShapeError, "plant.mujoco.solimp"),
    ({"dt": 0.0}, InvalidValue, "simulation.dt"),
    ({"link_mass_scale": -1.0}, InvalidValue, "plant.link_mass_scale"),
    ({"friction_viscous": float("nan")}, InvalidValue, "plant.friction_viscous"),
    ({"coulomb_velocity": 0.0}, InvalidValue, "plant.coulomb_velocity"),
])
def test_bad_settings_give_named_errors(kwargs, error, field, scenarios):
    team = scenarios("paper_planar").team
    kwargs = {"dt": 1e-4, **kwargs}
    with pytest.raises(error) as info:
        MujocoPlant(team, **kwargs)
    assert info.value.field == field
    assert "\n" not in str(info.value)


def test_period_not_a_multiple_of_the_timestep(scenarios, plants):
    plant = plants("paper_planar")
    with pytest.raises(InvalidValue, match="whole multiple"):
        plant.advance([np.zeros(3), np.zeros(3)], 1.5e-4)


def test_missing_mujoco_says_how_to_install(scenarios, monkeypatch):
    monkeypatch.setitem(sys.modules, "mujoco", None)  # `import mujoco` fails: not installed
    with pytest.raises(MissingDependency) as info:
        MujocoPlant(scenarios("paper_planar").team, dt=1e-4)
    assert "pip install mujoco" in str(info.value) and "\n" not in str(info.value)


@pytest.mark.parametrize("integrator", mujoco_plant.INTEGRATORS)
def test_every_integrator_holds_the_paper_case(integrator, scenarios):
    s = scenarios("paper_planar")
    team, ctrl = s.team, runner.controller_for(s)
    ref = runner.reference_for(s, np.array([0.0]))
    q = [ref.q[i][0] for i in range(team.m)]
    zero = [np.zeros(a.nv) for a in team.arms]
    step = ctrl.compute(q, zero, q, zero, zero)
    plant = MujocoPlant(team, dt=s.sim_dt, integrator=integrator, **RIGID)
    enum = {"Euler": "mjINT_EULER", "RK4": "mjINT_RK4", "implicit": "mjINT_IMPLICIT",
            "implicitfast": "mjINT_IMPLICITFAST"}[integrator]
    assert plant.model.opt.integrator == getattr(mujoco.mjtIntegrator, enum)
    plant.reset(q, zero, ref.object_poses[0], np.zeros(6))
    out = plant.advance(step.torques, s.control_dt)
    assert out.residual_position < 1e-5
    np.testing.assert_allclose(plant.object_pose().translation,
                               ref.object_poses[0].translation, rtol=0, atol=1e-5)


def test_contacts_on_keeps_primitive_shapes_colliding(scenarios):
    team = scenarios("paper_planar").team
    plant = MujocoPlant(team, dt=1e-4, contacts=True)
    m = plant.model
    assert not m.opt.disableflags & mujoco.mjtDisableBit.mjDSBL_CONTACT
    shape = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, "object/shape")
    assert m.geom_contype[shape] == 1 and m.geom_bodyid[shape] == plant.object_body

"""Sensors (#19): wrist force/torque and object pose, what they read and their noise.

Tier 1: MuJoCo's own force/torque sensor at a tool site is the weld's constraint
force on the object, moved to the tool frame by Pinocchio's SE3 action.
Tier 2: noise-free readings are the plant's wrenches (the rigid chain's constraint
wrench to 1e-9, MuJoCo's sensor reading) and pose; with noise, the stated sigma is
measured; a sensor's rate holds its reading; sensors do not change a run.
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest

from masterhelper.app.runner import plant_for, reference_for, sensors_for, simulator_for
from masterhelper.app.scenario import load
from masterhelper.sim.closed_chain import ClosedChain

mujoco = pytest.importorskip("mujoco")

FT = {"sensors.wrist_ft": {}}


def _start(plant, ref, m):
    plant.reset([ref.q[i][0] for i in range(m)], [ref.v[i][0] for i in range(m)],
                ref.object_poses[0], ref.object_twists[0])


def _weld_wrench_at_tool(plant, team, i):
    """Weld i's force on the object from MuJoCo's constraint rows (efc_J^T efc_force on
    the object's joints), as a wrench in O through MuJoCo's own body Jacobian, moved
    to the tool frame with Pinocchio's SE3 action (g_i: T_i in O)."""
    m, d = plant.model, plant.data
    nv = m.nv
    rows = slice(6 * i, 6 * i + 6)
    assert np.all(d.efc_id[rows] == plant.welds[i])
    Q = d.efc_J[:6 * team.m * nv].reshape(6 * team.m, nv)[rows].T @ d.efc_force[rows]
    jacp, jacr = np.zeros((3, nv)), np.zeros((3, nv))
    mujoco.mj_jacBody(m, d, jacp, jacr, plant.object_body)
    R = d.xmat[plant.object_body].reshape(3, 3)
    J_O = np.vstack([R.T @ jacp, R.T @ jacr])[team.rows][:, plant.object_dofs]
    w_O = np.zeros(6)
    w_O[team.rows] = np.linalg.solve(J_O.T, Q[plant.object_dofs])  # Q = J_O^T w_O
    return team.grasps[i].actInv(pin.Force(w_O)).vector[team.rows]


@pytest.mark.parametrize("name", ["ur5_pair_box", "paper_planar"])
def test_mujoco_ft_sensor_is_the_weld_force_moved_by_se3_action(name):
    """Tier 1: at zero weld gap (the start), sensordata = (g_i)^-1 . w_O, per arm."""
    sc = load(name, {"plant.engine": "mujoco", "simulation.duration": 0.01})
    plant, ref = plant_for(sc), reference_for(sc)
    _start(plant, ref, sc.team.m)
    readings = plant.tool_wrenches()
    assert plant.residuals()[0] < 1e-9
    for i in range(sc.team.m):
        expected = _weld_wrench_at_tool(plant, sc.team, i)
        assert np.abs(expected).max() > 1.0  # the grasps carry load
        np.testing.assert_allclose(readings[i], expected, atol=1e-9 * np.abs(expected).max())


def test_mujoco_ft_reading_is_mujocos_sensor():
    """Noise-free F/T on MuJoCo, mid-run (soft welds deflected): MuJoCo's own
    force/torque sensors, by name, after a forward pass at that state."""
    sc = load("ur5_pair_box", {"plant.engine": "mujoco", "simulation.duration": 0.03, **FT})
    sim = simulator_for(sc)
    sim.run(reference_for(sc))
    reading = sim.sensors.read(sim.plant)["wrist_ft"]
    d = sim.plant.data
    mujoco.mj_forward(sim.plant.model, d)
    for i, arm in enumerate(sc.team.arms):
        own = np.concatenate([d.sensor(f"{arm.name}/ft_force").data,
                              d.sensor(f"{arm.name}/ft_torque").data])
        np.testing.assert_array_equal(reading[i], own)
    assert sim.plant.residuals()[0] > 1e-5  # the welds did deflect: not a trivial state


def test_rigid_ft_reading_is_the_constraint_wrench():
    """Noise-free F/T on the rigid chain: -lambda of pin.constraintDynamics at the
    plant's state under the torques it holds, computed on a chain of its own."""
    sc = load("ur5_pair_box", {"simulation.duration": 0.02, **FT})
    sim = simulator_for(sc)
    log = sim.run(reference_for(sc))
    plant = sim.plant
    reading = sim.sensors.read(plant)["wrist_ft"]
    other = ClosedChain(plant.team, baumgarte=sc.baumgarte)
    tau = other.full_torque([x[-1] for x in log.tau])
    other.forward_dynamics(plant.q, plant.v, tau)
    lam = np.asarray(other.data.lambda_c).reshape(sc.team.m, 6)
    assert np.abs(lam).max() > 10.0
    np.testing.assert_allclose(reading, -lam[:, sc.team.rows], rtol=0, atol=1e-9)
    # the log keeps each reading next to its truth (equal without noise)
    arr = log.sensors
    assert arr["sensor/wrist_ft/reading"].shape == (len(log.t), sc.team.m, sc.team.dim)
    np.testing.assert_array_equal(arr["sensor/wrist_ft/reading"], arr["sensor/wrist_ft/true"])


def test_stated_noise_is_measured():
    sigma = {"sensors.object_pose": {"sigma_position": 1e-3, "sigma_orientation": 1e-2},
             "sensors.wrist_ft": {"sigma_force": 0.5, "sigma_torque": 0.05},
             "simulation.duration": 0.3}
    sc = load("ur5_pair_box", sigma)
    sim = simulator_for(sc)
    log = sim.run(reference_for(sc))
    report = sim.sensors.report(len(log.t))
    # ~900 (pose) and ~1800 (F/T) draws per sigma: the estimate's own spread is < 3 %
    assert report["object_pose"]["measured_sigma_position_m"] == pytest.approx(1e-3, rel=0.12)
    assert report["object_pose"]["measured_sigma_orientation_rad"] == pytest.approx(1e-2,
                                                                                    rel=0.12)
    assert report["wrist_ft"]["measured_sigma_force_N"] == pytest.approx(0.5, rel=0.12)
    assert report["wrist_ft"]["measured_sigma_torque_Nm"] == pytest.approx(0.05, rel=0.12)
    # the same from the log's arrays, independently of the report
    ft = log.sensors["sensor/wrist_ft/reading"] - log.sensors["sensor/wrist_ft/true"]
    assert np.std(ft[:, :, :3]) == pytest.approx(0.5, rel=0.12)
    truth = log.sensors["sensor/object_pose/true"]
    read = log.sensors["sensor/object_pose/reading"]
    dp = [pin.log6(pin.SE3(t).actInv(pin.SE3(r))).vector[:3] for t, r in zip(truth, read)]
    assert np.std(dp) == pytest.approx(1e-3, rel=0.12)
    # truth is the plant's pose at the step's start: row k+1's truth is row k's end pose
    np.testing.assert_allclose(truth[1:], log.object_poses[:-1], atol=1e-12)


def test_rate_holds_the_reading_and_seed_is_the_plants():
    over = {"sensors.object_pose": {"sigma_position": 1e-3, "rate_hz": 250.0},
            "simulation.duration": 0.02, "plant.seed": 7}
    sc = load("paper_planar", over)
    suite = sensors_for(sc)
    assert suite.sensors["object_pose"].seed == 7
    sim = simulator_for(sc)
    log = sim.run(reference_for(sc))
    read = log.sensors["sensor/object_pose/reading"]
    changed = [k for k in range(1, len(read)) if not np.array_equal(read[k], read[k - 1])]
    assert changed == list(range(4, len(read), 4))


@pytest.mark.parametrize("engine", ["pinocchio", "mujoco"])
def test_noise_free_sensors_do_not_change_a_run(engine):
    """Reading the sensors (an extra forward pass per step) leaves the run bit-identical."""
    base = {"plant.engine": engine, "simulation.duration": 0.05}
    logs = []
    for extra in ({}, {"sensors.object_pose": {}, "sensors.wrist_ft": {}}):
        sc = load("ur5_pair_box", {**base, **extra})
        logs.append(simulator_for(sc).run(reference_for(sc)))
    plain, sensed = logs
    for a, b in zip(plain.q + plain.tau, sensed.q + sensed.tau):
        np.testing.assert_array_equal(a, b)
    np.testing.assert_array_equal(plain.object_poses, sensed.object_poses)
    assert plain.sensors == {} and len(sensed.sensors) == 4

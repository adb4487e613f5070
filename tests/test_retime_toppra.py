"""``retime`` against toppra's own TOPP-RA on one arm.

A single UR5 (m = 1, the left arm of ur5_pair_box, base at the world origin) carries
a 5 kg box alone along ur5_pair_box's min-jerk path. toppra times the same joint path
(a ``SplineInterpolator`` through the planned q(s)) with its own
``JointTorqueConstraint`` on ``pin.rnea`` of the arm's model with the box added to
its last body, and its own ``JointVelocityConstraint``; ``retime`` (no margin) times
it through the allocator. The two durations agree within 1 %.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pinocchio as pin
import pytest
import toppra

from masterhelper.app.retime import retime
from masterhelper.app.scenario import load
from masterhelper.motion.path_table import plan_path

SCENARIOS = Path(__file__).resolve().parent.parent / "scenarios"
GRID = 101


@pytest.fixture(scope="module")
def one_ur5(tmp_path_factory):
    text = (SCENARIOS / "ur5_pair_box.toml").read_text()
    right = text.index("[[arms]]", text.index("[[arms]]") + 1)
    text = text[:right] + text[text.index("[payload]"):]  # drop the right arm
    text = text.replace("mass = 12.0", "mass = 5.0")
    assert text.count("[[arms]]") == 1
    path = tmp_path_factory.mktemp("one_ur5") / "one_ur5.toml"
    path.write_text(text)
    return load(path)


def _toppra_duration(sc) -> float:
    arm, grasp, payload = sc.team.arms[0], sc.team.grasps[0], sc.team.payload
    assert arm.base_placement.isIdentity()  # the model's frame is the world's: same gravity
    model = arm.model.copy()
    frame = model.frames[arm.tool_frame_id]
    joint_M_object = frame.placement * grasp.inverse()  # grasp: the tool in the object
    model.inertias[frame.parentJoint] += joint_M_object.act(payload.inertia)
    data = model.createData()

    def inv_dyn(q, v, a):
        return pin.rnea(model, data, q, v, a)

    table = plan_path(sc.team, sc.trajectory, np.linspace(0.0, 1.0, 1001))
    path = toppra.SplineInterpolator(table.ss, table.reference.q[0])
    lim = np.asarray(arm.torque_limit, dtype=float)
    torque = toppra.constraint.JointTorqueConstraint(
        inv_dyn, np.column_stack([-lim, lim]), np.zeros(arm.nv),
        discretization_scheme=toppra.constraint.DiscretizationType.Interpolation)
    velocity = toppra.constraint.JointVelocityConstraint(np.asarray(arm.velocity_limit))
    instance = toppra.algorithm.TOPPRA([velocity, torque], path,
                                       gridpoints=np.linspace(0.0, 1.0, GRID),
                                       parametrizer="ParametrizeConstAccel")
    return float(instance.compute_trajectory(0.0, 0.0).duration)


@pytest.mark.parametrize("allocator", ["pseudo-inverse", "master-helper"])
def test_retime_equals_toppra_on_one_arm(one_ur5, allocator):
    reference = _toppra_duration(one_ur5)
    ours = retime(one_ur5, allocator, grid=GRID, margin=0.0)
    assert ours.proven, ours.failure()
    print(f"{allocator}: retime {ours.duration_s:.4f} s, toppra {reference:.4f} s")
    assert ours.duration_s == pytest.approx(reference, rel=0.01), (ours.duration_s, reference)

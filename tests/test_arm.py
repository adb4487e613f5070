"""Arm: Pinocchio quantities checked by finite differences, base placement, errors."""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest

from masterhelper.errors import FrameNotFound, InvalidValue, RobotNotFound, ShapeError, URDFError
from masterhelper.model.arm import Arm

from conftest import PLANAR_URDF, UR5_SEED

EPS = 1e-6


def _fd_jacobian(arm: Arm, q: np.ndarray) -> np.ndarray:
    """Central differences of log6(T(q)^-1 T(q + e_j)) on the manifold (LOCAL)."""
    T0 = arm.tool_placement(q)
    J = np.zeros((6, arm.nv))
    for j in range(arm.nv):
        dq = np.zeros(arm.nv)
        dq[j] = EPS
        plus = T0.actInv(arm.tool_placement(pin.integrate(arm.model, q, dq)))
        minus = T0.actInv(arm.tool_placement(pin.integrate(arm.model, q, -dq)))
        J[:, j] = (pin.log6(plus).vector - pin.log6(minus).vector) / (2 * EPS)
    return J


def test_tool_jacobian_matches_finite_differences(ur5):
    rng = np.random.default_rng(10)
    for _ in range(5):
        q = rng.uniform(-np.pi, np.pi, ur5.nq)
        np.testing.assert_allclose(ur5.tool_jacobian(q), _fd_jacobian(ur5, q), atol=1e-7)


def test_tool_drift_matches_finite_differences(ur5):
    """J̇ v: derivative of the LOCAL twist J(q(t)) v along q(t) = q + t v."""
    rng = np.random.default_rng(11)
    for _ in range(5):
        q = rng.uniform(-np.pi, np.pi, ur5.nq)
        v = rng.normal(size=ur5.nv)
        plus = ur5.tool_jacobian(pin.integrate(ur5.model, q, EPS * v)) @ v
        minus = ur5.tool_jacobian(pin.integrate(ur5.model, q, -EPS * v)) @ v
        np.testing.assert_allclose(ur5.tool_drift(q, v), (plus - minus) / (2 * EPS), atol=1e-6)


def test_mass_matrix_and_nonlinear_effects_are_rnea(ur5):
    rng = np.random.default_rng(12)
    q = rng.uniform(-np.pi, np.pi, ur5.nq)
    v, a = rng.normal(size=ur5.nv), rng.normal(size=ur5.nv)
    np.testing.assert_allclose(ur5.mass_matrix(q) @ a + ur5.nonlinear_effects(q, v),
                               ur5.inverse_dynamics(q, v, a), atol=1e-10)


def test_base_placement_is_baked_into_the_model():
    base = pin.SE3(pin.rpy.rpyToMatrix(0.3, 0.2, -1.0), np.array([1.0, 2.0, 0.5]))
    plain = Arm.from_robot_data("ur5", tool_frame="tool0", with_visuals=False)
    moved = Arm.from_robot_data("ur5", tool_frame="tool0", base_placement=base,
                                with_visuals=False)
    q = UR5_SEED
    np.testing.assert_allclose(moved.tool_placement(q).homogeneous,
                               (base * plain.tool_placement(q)).homogeneous, atol=1e-12)
    # The LOCAL Jacobian does not depend on where the base is.
    np.testing.assert_allclose(moved.tool_jacobian(q), plain.tool_jacobian(q), atol=1e-12)


def test_default_limits_are_the_urdf_effort_limits(ur5):
    np.testing.assert_allclose(ur5.torque_limit, [150, 150, 150, 28, 28, 28])
    unlimited = Arm(ur5.model, name="u", tool_frame="tool0", torque_limit=None)
    assert unlimited.torque_limit is None and unlimited.limit_violation(np.full(6, 1e6)) == 0.0


def test_absolute_limit_map_is_paper_coordinates():
    arm = Arm.from_urdf(PLANAR_URDF, tool_frame="tool", planar=True,
                        torque_limit=[350, 300, 150], limit_coordinates="absolute")
    T = np.tril(np.ones((3, 3)))
    tau_abs = np.array([1.0, -2.0, 3.0])
    tau_rel = T.T @ tau_abs  # generalized forces: tau_rel = T^T tau_abs
    np.testing.assert_allclose(arm.limited_torque(tau_rel), tau_abs, atol=1e-12)


# ------------------------------------------------------------------ errors
def test_unknown_frame_suggests_close_match():
    with pytest.raises(FrameNotFound) as exc:
        Arm.from_robot_data("ur5", tool_frame="tool_0", name="left", with_visuals=False)
    # The close match first, then the frames at the end of the chain.
    assert str(exc.value).startswith("frame 'tool_0' not found in arm 'left'; did you mean "
                                     "'tool0'?; frames at the end of the arm's chain: ")
    assert exc.value.name == "tool_0" and "tool0" in exc.value.available


def test_missing_urdf_file(tmp_path):
    with pytest.raises(RobotNotFound, match=r"robot '.*nope.urdf': URDF file not found"):
        Arm.from_urdf(tmp_path / "nope.urdf", tool_frame="tool")


def test_malformed_urdf(tmp_path):
    bad = tmp_path / "bad.urdf"
    bad.write_text("<robot name='x'><link name='a'></robot")
    with pytest.raises(URDFError) as exc:
        Arm.from_urdf(bad, tool_frame="tool")
    assert str(exc.value).startswith(f"URDF '{bad}': ") and "\n" not in str(exc.value)


def test_unknown_robot_name():
    with pytest.raises(RobotNotFound) as exc:
        Arm.from_robot_data("ur55", tool_frame="tool0")
    assert str(exc.value).startswith("robot 'ur55': not an example-robot-data robot; "
                                     "did you mean 'ur5'")


def test_limits_of_wrong_length(ur5):
    with pytest.raises(ShapeError) as exc:
        Arm(ur5.model, name="left", tool_frame="tool0", torque_limit=[1, 2, 3])
    assert str(exc.value) == ("arm 'left'.torque_limit = (3,): expected shape (6,), got (3,): "
                              "one value per joint (shoulder_pan_joint, shoulder_lift_joint, "
                              "elbow_joint, wrist_1_joint, wrist_2_joint, wrist_3_joint)")


@pytest.mark.parametrize("limit", [[10, 10, -1, 10, 10, 10], [10, 10, 0, 10, 10, 10]])
def test_negative_or_zero_limits(ur5, limit):
    with pytest.raises(InvalidValue, match=r"arm 'left'.torque_limit = \[.*\]: limits must be > 0"):
        Arm(ur5.model, name="left", tool_frame="tool0", torque_limit=limit)


def test_absolute_limits_need_a_planar_serial_arm(ur5):
    with pytest.raises(InvalidValue, match="'absolute' needs a planar serial arm"):
        Arm(ur5.model, name="left", tool_frame="tool0", limit_coordinates="absolute")

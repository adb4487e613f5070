"""Inverse kinematics of an arm's tool frame (damped Newton on SE(3))."""

from __future__ import annotations

import numpy as np
import pinocchio as pin

from ..errors import IKError
from ..model.arm import Arm

#: :func:`solve_ik`'s defaults, which the planner uses (Python and compiled alike):
#: stop below this task-row error ``|log6(T^-1 T_d)|`` ...
TOL = 1e-13
#: ... or after this many iterations; Levenberg–Marquardt damping (squared) ...
MAX_ITER = 200
DAMPING = 1e-10
#: ... and the largest joint step per iteration [rad].
MAX_STEP = 0.2


def solve_ik(arm: Arm, target: pin.SE3, q0: np.ndarray, *, tol: float = TOL,
             max_iter: int = MAX_ITER, damping: float = DAMPING, max_step: float = MAX_STEP,
             posture: np.ndarray | None = None, time: float = 0.0) -> np.ndarray:
    """Damped Newton inverse kinematics of the tool frame.

    Args:
        arm: The arm.
        target: Desired world placement of the tool frame.
        q0: Initial guess, shape (nq,) (warm start).
        tol: Stop when the task-row error ``|log6(T^-1 T_d)|`` is below this.
        max_iter: Iteration cap.
        damping: Levenberg–Marquardt damping (squared) [dimensionless].
        max_step: Largest joint step per iteration [rad].
        posture: Redundant arms: configuration the spare freedom drifts toward
            (``q0`` if None).
        time: Trajectory time, for the error message [s].

    Returns:
        Configuration, shape (nq,).

    Raises:
        IKError: no convergence (the target is out of reach).
    """
    model, data, rows = arm.model, arm.data, arm.task_rows
    q = np.array(q0, dtype=float)
    posture = q.copy() if posture is None else np.asarray(posture, dtype=float)
    # Stay within the URDF's joint position limits (absent ones are +-inf or huge).
    lower, upper = position_limits(model)
    err_norm = np.inf
    for _ in range(max_iter):
        pin.framesForwardKinematics(model, data, q)
        tool_M_target = data.oMf[arm.tool_frame_id].actInv(target)
        err = pin.log6(tool_M_target).vector
        err_norm = float(np.linalg.norm(err[rows]))
        if err_norm < tol:
            return q
        J = pin.computeFrameJacobian(model, data, q, arm.tool_frame_id, pin.LOCAL)
        # d log6(T^-1 T_d) / dq = -Jlog6(T_d^-1 T) J
        Je = (pin.Jlog6(tool_M_target.inverse()) @ J)[rows]
        step = Je.T @ np.linalg.solve(Je @ Je.T + damping * np.eye(len(rows)), err[rows])
        if arm.nv > len(rows):
            # Redundant: drift the spare freedom toward the seed (null space of Je).
            N = np.eye(arm.nv) - np.linalg.pinv(Je) @ Je
            step += N @ (0.5 * pin.difference(model, q, posture))
        norm = np.linalg.norm(step)
        if norm > max_step:  # long steps from a far guess wander to odd branches
            step *= max_step / norm
        q = np.clip(pin.integrate(model, q, step), lower, upper)
    raise IKError(arm.name, time, err_norm)


def position_limits(model: pin.Model) -> tuple[np.ndarray, np.ndarray]:
    """The joint position limits IK keeps to, shape (nq,) each: the URDF's, with
    absent ones (equal, crossed, or beyond 1e6) as -inf / +inf."""
    lower = np.array(model.lowerPositionLimit, dtype=float)
    upper = np.array(model.upperPositionLimit, dtype=float)
    unset = ~(lower < upper) | (np.abs(lower) > 1e6) | (np.abs(upper) > 1e6)
    lower[unset], upper[unset] = -np.inf, np.inf
    return lower, upper

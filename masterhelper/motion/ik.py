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
             posture: np.ndarray | None = None, time: float = 0.0,
             start: str = "") -> np.ndarray:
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
        start: What ``q0`` is, for the error message (e.g. "the previous sample's
            solution"); "" for the arm's ik_seed.

    Returns:
        Configuration, shape (nq,).

    Raises:
        IKError: no convergence; its message says whether the tool target lies
            beyond the arm's reach or the start was poor (:func:`ik_failure`).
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
    raise ik_failure(arm, target, q, time, start)


def reach(arm: Arm) -> tuple[np.ndarray, float]:
    """An upper bound on the arm's reach: ``(origin, radius)``.

    ``origin`` is the first joint's origin in the world, shape (3,) [m] (no joint
    moves it); ``radius`` [m] is the sum of the distances from joint to joint along
    the chain to the tool frame (the triangle inequality bounds any posture's
    distance by it; prismatic joints add their upper limit).
    """
    model = arm.model
    chain = []
    j = arm.tool_joint_id
    while j > 0:
        chain.append(j)
        j = model.parents[j]
    chain.reverse()
    data = model.createData()
    pin.forwardKinematics(model, data, pin.neutral(model))
    origin = data.oMi[chain[0]].translation.copy()
    radius = float(np.linalg.norm(model.frames[arm.tool_frame_id].placement.translation))
    for j in chain[1:]:
        radius += float(np.linalg.norm(model.jointPlacements[j].translation))
    for j in chain:
        if model.joints[j].shortname().startswith("JointModelP"):
            upper = model.upperPositionLimit[model.joints[j].idx_q]
            radius += float(upper) if np.isfinite(upper) and abs(upper) < 1e6 else np.inf
    return origin, radius


def ik_failure(arm: Arm, target: pin.SE3, q: np.ndarray, time: float, start: str = "") -> IKError:
    """The error for an IK that did not converge to ``target`` (ending at ``q``):
    the tool's target, the residual in m and rad, and the likely cause."""
    err = pin.log6(arm.tool_placement(q).actInv(target)).vector
    rows = arm.task_rows
    lin = float(np.linalg.norm(err[:3][np.isin(np.arange(3), rows)]))
    ang = float(np.linalg.norm(err[3:][np.isin(np.arange(3, 6), rows)]))
    xyz = [round(float(x), 4) + 0.0 for x in target.translation]
    rpy = [round(float(x), 4) + 0.0 for x in pin.rpy.matrixToRpy(target.rotation)]
    origin, radius = reach(arm)
    distance = float(np.linalg.norm((target.translation - origin)[:2] if arm.planar
                                    else target.translation - origin))
    where = f"tool target xyz = {xyz} m, rpy = {rpy} rad (residual {lin:.3g} m, {ang:.3g} rad)"
    if distance > radius:
        cause = "reach"
        reason = (f"the {where} is {distance:.3f} m from the arm's first joint, out of its "
                  f"reach (at most {radius:.3f} m): the path leaves the arm's workspace; move "
                  "the grasp, the base or the path")
    else:
        cause = "start"
        origin_text = start or "the arm's ik_seed (or the neutral posture)"
        reason = (f"no convergence from {origin_text} to the {where}, {distance:.3f} m from the "
                  f"arm's first joint, within its reach (at most {radius:.3f} m): a poor start "
                  "(give ik_seed, a posture near the target) or a joint limit in the way")
    exc = IKError(arm.name, time, float(np.linalg.norm(err[rows])), reason, cause=cause,
                  target=pin.SE3(target), residual_m=lin, residual_rad=ang)
    exc.q_end = np.array(q, dtype=float)  # where the iteration ended, shape (nq,)
    return exc


def position_limits(model: pin.Model) -> tuple[np.ndarray, np.ndarray]:
    """The joint position limits IK keeps to, shape (nq,) each: the URDF's, with
    absent ones (equal, crossed, or beyond 1e6) as -inf / +inf."""
    lower = np.array(model.lowerPositionLimit, dtype=float)
    upper = np.array(model.upperPositionLimit, dtype=float)
    unset = ~(lower < upper) | (np.abs(lower) > 1e6) | (np.abs(upper) > 1e6)
    lower[unset], upper[unset] = -np.inf, np.inf
    return lower, upper

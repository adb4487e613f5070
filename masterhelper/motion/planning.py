"""Planning each arm's joint reference q_d, q̇_d, q̈_d from the object's trajectory.

Each arm's joint reference follows from the chains (master-helper.md):

    W M T_i^d = W M O_d · oMg_i                      (inverse kinematics)
    q̇_i^d = J_i^+ (g_iMo).act(nu_O^d)
    q̈_i^d = J_i^+ ((g_iMo).act(a_O^d) - J̇_i q̇_i^d)

with ``J_i^+`` the inverse of the task rows of the LOCAL tool Jacobian (the
pseudo-inverse plus a null-space posture term for redundant arms).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import pinocchio as pin

from ..errors import IKError
from ..model.team import Team
from .ik import solve_ik
from .ik_start import choose_start
from .trajectories import Trajectory


@dataclass
class Reference:
    """A sampled reference for the whole team.

    Attributes:
        times: Sample times, shape (N,) [s].
        object_poses: World placement of O at each sample, list of N pin.SE3.
        object_twists: Shape (N, 6), in O.
        object_accelerations: Shape (N, 6), in O.
        q: Per arm (cascade order), desired configurations, shape (N, nq_i).
        v: Per arm, desired joint velocities, shape (N, nv_i).
        a: Per arm, desired joint accelerations, shape (N, nv_i).
    """

    times: np.ndarray
    object_poses: list
    object_twists: np.ndarray
    object_accelerations: np.ndarray
    q: list
    v: list
    a: list
    #: Arm name -> the start IK chose for an arm without ik_seed
    #: (:class:`~masterhelper.motion.ik_start.StartChoice`).
    starts: dict = field(default_factory=dict)

    def arm_sample(self, i: int, k: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``(q_d, v_d, a_d)`` of arm i at sample k."""
        return self.q[i][k], self.v[i][k], self.a[i][k]


def joint_rates(J: np.ndarray, task: np.ndarray, max_condition: float = 1e6) -> np.ndarray:
    """Least-norm joint vector ``x`` with ``J x = task``, damped near singularity.

    Args:
        J: Task rows of the LOCAL tool Jacobian, shape (d, nv), d <= nv.
        task: Task-space vector, shape (d,).
        max_condition: Above this condition number of J the inverse is damped
            (``J^T (J J^T + lambda^2 I)^-1``) so the result stays finite.
    """
    s = np.linalg.svd(J, compute_uv=False)
    lam2 = 0.0 if s[-1] * max_condition > s[0] else (s[0] / max_condition) ** 2
    return J.T @ np.linalg.solve(J @ J.T + lam2 * np.eye(J.shape[0]), task)


def plan(team: Team, trajectory: Trajectory, times: np.ndarray, *,
         max_joint_step: float = 0.5, posture_gain: float = 1.0) -> Reference:
    """Each arm's joint reference along the trajectory (IK warm-started sample to sample).

    Redundant arms (more joints than task rows) use the pseudo-inverse and hold
    their spare freedom with a null-space posture term ``N z``,
    ``z = -posture_gain (q_d ⊖ ik_seed)``, in the rates (``ż = -posture_gain q̇_d``
    in the accelerations), and carry it into the next sample's IK guess so that
    ``q_d`` follows its own rates. An arm without a given ``ik_seed`` starts
    from the best of several IK starts (:func:`~masterhelper.motion.ik_start.choose_start`,
    recorded in ``Reference.starts``), which then also serves as its posture.

    Args:
        team: The team (grasps give each tool's target).
        trajectory: The object's desired motion.
        times: Sample times, shape (N,) [s], increasing.
        max_joint_step: A larger change of any joint between two samples [rad]
            is reported as an IK branch jump.
        posture_gain: Null-space posture gain [1/s] for redundant arms.

    Returns:
        The sampled :class:`Reference`.

    Raises:
        IKError: a target is out of reach, or the solution jumps branch.
    """
    times = np.asarray(times, dtype=float)
    samples = [trajectory.sample(float(t)) for t in times]
    poses = [s[0] for s in samples]
    twists = np.array([s[1] for s in samples])
    accs = np.array([s[2] for s in samples])
    qs, vs, as_ = [], [], []
    starts = {}
    for i, arm in enumerate(team.arms):
        grasp, rows = team.grasps[i], arm.task_rows
        redundant = arm.nv > len(rows)
        seed = arm.ik_seed
        if not arm.ik_seed_given and len(times):  # several starts; the posture follows
            starts[arm.name] = choose_start(arm, poses[0] * grasp, float(times[0]))
            seed = starts[arm.name].q
        q_prev, null_rate = seed, np.zeros(arm.nv)
        Q = np.empty((len(times), arm.nq))
        V = np.empty((len(times), arm.nv))
        A = np.empty((len(times), arm.nv))
        for k, t in enumerate(times):
            guess = q_prev
            if k and redundant:
                guess = pin.integrate(arm.model, q_prev, (t - times[k - 1]) * null_rate)
            q = solve_ik(arm, poses[k] * grasp, guess, posture=seed, time=float(t),
                         start="the previous sample's solution" if k else "")
            jump = float(np.max(np.abs(pin.difference(arm.model, q_prev, q)))) if k else 0.0
            if jump > max_joint_step:
                raise IKError(arm.name, float(t), 0.0,
                              f"a joint jumped {jump:.3g} rad since the last sample (another "
                              "IK branch or a singularity); sample more finely or check ik_seed")
            J = arm.tool_jacobian(q)[rows]
            nu_tool = grasp.actInv(pin.Motion(twists[k])).vector
            a_tool = grasp.actInv(pin.Motion(accs[k])).vector
            v = joint_rates(J, nu_tool[rows])
            if redundant:
                N = np.eye(arm.nv) - np.linalg.pinv(J) @ J
                null_rate = N @ (-posture_gain * pin.difference(arm.model, seed, q))
                v = v + null_rate
            a = joint_rates(J, (a_tool - arm.tool_drift(q, v))[rows])
            if redundant:
                a = a + N @ (-posture_gain * v)
            Q[k], V[k], A[k] = q, v, a
            q_prev = q
        qs.append(Q)
        vs.append(V)
        as_.append(A)
    return Reference(times, poses, twists, accs, qs, vs, as_, starts)

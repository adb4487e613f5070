"""The closed chain: m arms and the object in one Pinocchio model (the default plant).

Each arm's model is appended (names prefixed ``<arm>/``) to one model, the
object hangs on a free-flyer joint (a planar joint for planar teams), and each
tool is welded to its grasp frame by a CONTACT_6D constraint. Forward dynamics
is ``pin.constraintDynamics``, integrated by a projected explicit Runge–Kutta
method (:mod:`~masterhelper.sim.integrators`; default "rk3", one step per
control period) or, as ``integrator="euler"``, by the first plant's
semi-implicit Euler with Baumgarte stabilisation at the simulation step.

Sign of the constraint forces: Pinocchio's dynamics read
``M q̈ + h = tau + J_c^T lambda`` with ``J_c`` the tool's Jacobian minus the
grasp frame's, both in the tool frame, so ``lambda_i`` is the wrench the object
applies on arm i at its tool (in T_i) and ``-lambda_i`` the arm's on the object.
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin

from ..errors import InvalidValue
from ..model.arm import prefixed
from ..model.team import Team
from ..motion.planning import Reference
from ..native import _cascade
from .integrators import (
    DEFAULT_INTEGRATOR,
    INTEGRATORS,
    TABLEAUS,
    residual_rows,
    rk_substeps,
)
from .plant import Advance, JointFriction, Plant


def baumgarte_for(sim_dt: float) -> tuple[float, float]:
    """Critically damped Baumgarte gains ``(omega^2, 2 omega)`` for a step size.

    ``omega = 1 / (50 sim_dt)`` corrects drift well inside the integrator's
    stability region (semi-implicit Euler) while keeping the residual small.
    """
    omega = 1.0 / (50.0 * sim_dt)
    return omega**2, 2.0 * omega


DEFAULT_SIM_DT = 1e-4
DEFAULT_BAUMGARTE = baumgarte_for(DEFAULT_SIM_DT)


class ClosedChain(Plant):
    """The team's arms and object as one constrained Pinocchio model.

    Args:
        team: The team.
        baumgarte: ``(Kp, Kd)`` of the constraints' Baumgarte stabilisation [1/s^2, 1/s].
        mu: Proximal regularisation of the constraint solver (planar teams need
            > 0: their out-of-plane constraint rows are identically zero).
        accuracy: Solver accuracy.
        max_iter: Solver iterations.
        friction: Joint friction on every arm joint, applied at every sub-step
            (every Runge–Kutta stage).
        integrator: One of :data:`~masterhelper.sim.integrators.INTEGRATORS`: a
            projected Runge–Kutta method ("rk3", "rk2", "rk4"; the constraints then
            carry no Baumgarte term and ``baumgarte`` is unused), or "euler".
        steps: Runge–Kutta steps per :meth:`advance` call (per control period); the
            "euler" integrator steps at :meth:`advance`'s ``dt`` instead.
    """

    def __init__(self, team: Team, baumgarte: tuple[float, float] = DEFAULT_BAUMGARTE,
                 mu: float = 1e-9, accuracy: float = 1e-12, max_iter: int = 10, *,
                 friction: JointFriction | None = None, integrator: str = DEFAULT_INTEGRATOR,
                 steps: int = 1):
        if integrator not in INTEGRATORS:
            raise InvalidValue("plant.pinocchio.integrator", integrator,
                               f"expected one of {', '.join(INTEGRATORS)}")
        if int(steps) != steps or steps < 1:
            raise InvalidValue("plant.pinocchio.rk_steps", steps, "expected a whole number >= 1")
        self.team = team
        #: The integrator's name, and its tableau (None for "euler").
        self.integrator = integrator
        self.tableau = TABLEAUS.get(integrator)
        #: Runge–Kutta steps per control period.
        self.steps = int(steps)
        if self.tableau is not None:
            baumgarte = (0.0, 0.0)  # the projection removes the drift
        #: Whether :meth:`advance` runs its sub-steps compiled (see there).
        self.compiled = True
        #: Joint friction of every arm (none if None), which no controller knows.
        self.friction = friction if friction is not None and friction.active else None
        model = pin.Model()
        self.q_slices, self.v_slices = [], []
        for arm in team.arms:
            nq0, nv0 = model.nq, model.nv
            model = pin.appendModel(model, prefixed(arm.model, arm.name + "/"), 0,
                                    pin.SE3.Identity())
            self.q_slices.append(slice(nq0, nq0 + arm.nq))
            self.v_slices.append(slice(nv0, nv0 + arm.nv))
        joint = pin.JointModelPlanar() if team.planar else pin.JointModelFreeFlyer()
        self.object_joint = model.addJoint(0, joint, pin.SE3.Identity(), "object")
        model.appendBodyToJoint(self.object_joint, team.payload.inertia, pin.SE3.Identity())
        model.addFrame(pin.Frame("object", self.object_joint, pin.SE3.Identity(),
                                 pin.FrameType.BODY))
        jm = model.joints[self.object_joint]
        self.object_q = slice(jm.idx_q, jm.idx_q + jm.nq)
        self.object_v = slice(jm.idx_v, jm.idx_v + jm.nv)
        model.gravity = pin.Motion(team.gravity, np.zeros(3))
        self.model, self.data = model, model.createData()

        self.constraints = pin.StdVec_RigidConstraintModel()
        for arm, grasp in zip(team.arms, team.grasps):
            frame = model.frames[model.getFrameId(arm.name + "/" + arm.tool_frame)]
            cm = pin.RigidConstraintModel(pin.ContactType.CONTACT_6D, model, frame.parentJoint,
                                          frame.placement, self.object_joint, grasp, pin.LOCAL)
            cm.setBaumgarteCorrectorParameters(pin.BaumgarteCorrectorParameters(*baumgarte))
            cm.name = arm.name
            self.constraints.append(cm)
        self.constraint_datas = pin.StdVec_RigidConstraintData()
        for cm in self.constraints:
            self.constraint_datas.append(cm.createData())
        pin.initConstraintDynamics(model, self.data, self.constraints, self.constraint_datas)
        self.settings = pin.ProximalSettings(accuracy, mu, max_iter)
        #: Indices of the arms' joint velocities in the full vector.
        self.arm_velocities = np.concatenate([np.arange(s.start, s.stop)
                                              for s in self.v_slices])
        #: Rows of the stacked 6-D closure residual that can be violated (task rows).
        self.closure_rows = residual_rows(team.rows, team.m)
        # The compiled loop's flat inputs, built once.
        if self.tableau is not None:
            self._rk_matrix = np.ascontiguousarray(self.tableau.matrix())
            self._rk_weights = np.ascontiguousarray(self.tableau.b, float)
        self._arm_velocities = np.ascontiguousarray(self.arm_velocities, np.int64)
        #: The full state (arms in cascade order, then the object).
        self.q, self.v = pin.neutral(model), np.zeros(model.nv)
        #: The full generalized force last held (zero before the first advance).
        self.tau_held = np.zeros(model.nv)

    # ------------------------------------------------------------ state
    def object_configuration(self, pose: pin.SE3) -> np.ndarray:
        """Object joint configuration for a world placement of O."""
        if self.team.planar:
            R = pose.rotation
            return np.array([pose.translation[0], pose.translation[1], R[0, 0], R[1, 0]])
        return pin.SE3ToXYZQUAT(pose)

    def object_velocity(self, twist: np.ndarray) -> np.ndarray:
        """Object joint velocity from its twist in O (LOCAL), shape (6,)."""
        return np.asarray(twist)[self.team.rows].copy()

    def object_pose_at(self, q: np.ndarray) -> pin.SE3:
        """World placement of O in the full configuration ``q``."""
        pin.forwardKinematics(self.model, self.data, q)
        return pin.SE3(self.data.oMi[self.object_joint])

    def state_on_reference(self, ref: Reference, k: int) -> tuple[np.ndarray, np.ndarray]:
        """Full ``(q, v)`` of the closed chain at reference sample k."""
        q = np.zeros(self.model.nq)
        v = np.zeros(self.model.nv)
        for i in range(self.team.m):
            q[self.q_slices[i]] = ref.q[i][k]
            v[self.v_slices[i]] = ref.v[i][k]
        q[self.object_q] = self.object_configuration(ref.object_poses[k])
        v[self.object_v] = self.object_velocity(ref.object_twists[k])
        return q, v

    def split(self, x: np.ndarray, slices) -> list[np.ndarray]:
        """Per-arm parts of a full vector."""
        return [x[s] for s in slices]

    def full_torque(self, torques) -> np.ndarray:
        """Full generalized force from per-arm torques (object unactuated)."""
        tau = np.zeros(self.model.nv)
        for s, t in zip(self.v_slices, torques):
            tau[s] = t
        return tau

    # ---------------------------------------------------------- dynamics
    def forward_dynamics(self, q: np.ndarray, v: np.ndarray, tau: np.ndarray) -> np.ndarray:
        """Constrained forward dynamics: ``q̈``, shape (nv,)."""
        return pin.constraintDynamics(self.model, self.data, q, v, tau, self.constraints,
                                      self.constraint_datas, self.settings).copy()

    def arm_wrenches_on_object(self) -> np.ndarray:
        """After :meth:`forward_dynamics`: each arm's wrench on the object, at its
        tool in T_i, task rows, shape (m, dim) [N; N m]."""
        lam = np.asarray(self.data.lambda_c).reshape(self.team.m, 6)
        return -lam[:, self.team.rows]

    def constraint_residuals(self) -> tuple[float, float]:
        """After :meth:`forward_dynamics`: max position [m] and orientation [rad]
        gap between a tool and its grasp frame."""
        pos, rot = 0.0, 0.0
        for cd in self.constraint_datas:
            err = pin.log6(cd.c1Mc2).vector
            pos = max(pos, float(np.linalg.norm(err[:3])))
            rot = max(rot, float(np.linalg.norm(err[3:])))
        return pos, rot

    # ------------------------------------------------------------- the plant
    def reset(self, q, v, object_pose: pin.SE3, object_twist: np.ndarray) -> None:
        self.q = np.zeros(self.model.nq)
        self.v = np.zeros(self.model.nv)
        for i in range(self.team.m):
            self.q[self.q_slices[i]] = q[i]
            self.v[self.v_slices[i]] = v[i]
        self.q[self.object_q] = self.object_configuration(object_pose)
        self.v[self.object_v] = self.object_velocity(object_twist)
        self.tau_held = np.zeros(self.model.nv)

    def tool_wrenches(self) -> np.ndarray:
        """See :meth:`Plant.tool_wrenches`: ``-lambda`` of the constrained forward
        dynamics at the current state under the torques last held (plus friction)."""
        tau = self.tau_held
        if self.friction is not None:
            tau = tau.copy()
            tau[self.arm_velocities] += self.friction.torque(self.v[self.arm_velocities])
        self.forward_dynamics(self.q, self.v, tau)
        return self.arm_wrenches_on_object()

    def reset_on_reference(self, ref: Reference, k: int) -> None:
        """Put the chain on reference sample k."""
        self.q, self.v = self.state_on_reference(ref, k)

    def measure(self):
        return ([self.q[s].copy() for s in self.q_slices],
                [self.v[s].copy() for s in self.v_slices])

    def advance(self, torques, duration: float, dt: float) -> Advance:
        """See :meth:`Plant.advance`. A Runge–Kutta integrator takes :attr:`steps`
        projected steps over ``duration`` (``dt`` unused) in one compiled call
        (:meth:`compiled_rk_substeps`), or with ``self.compiled = False`` in
        :func:`~masterhelper.sim.integrators.rk_substeps`, its specification. The
        "euler" integrator steps at ``dt``: without friction in one compiled call
        (:meth:`compiled_substeps`); with friction (a torque that changes every
        sub-step) and with ``self.compiled = False``, in the Python loop below, the
        specification the compiled one is tested against."""
        tau = self.full_torque(torques)
        self.tau_held = tau  # what tool_wrenches() reads the constraint under
        if self.tableau is not None:
            h = duration / self.steps
            if self.compiled:
                self.q, self.v, lam = self.compiled_rk_substeps(self.q, self.v, tau, h,
                                                                self.steps)
            else:
                self.q, self.v, lam = rk_substeps(self, self.q, self.v, tau, h, self.steps,
                                                  self.tableau, self.friction)
            wrenches = -lam.reshape(self.team.m, 6)[:, self.team.rows]
            res_p, res_r = self.constraint_residuals()
            return Advance([t.copy() for t in torques], wrenches, res_p, res_r)
        steps = int(round(duration / dt))
        if self.compiled and self.friction is None:
            self.q, self.v, lam = self.compiled_substeps(self.q, self.v, tau, dt, steps)
            wrenches = -lam.reshape(self.team.m, 6)[:, self.team.rows]
            res_p, res_r = self.constraint_residuals()
            return Advance([t.copy() for t in torques], wrenches, res_p, res_r)
        wrench_sum = np.zeros((self.team.m, self.team.dim))
        q, v = self.q, self.v
        arms = self.arm_velocities
        for _ in range(steps):
            if self.friction is None:
                a = self.forward_dynamics(q, v, tau)
            else:
                tau_f = tau.copy()
                tau_f[arms] += self.friction.torque(v[arms])
                a = self.forward_dynamics(q, v, tau_f)
            wrench_sum += self.arm_wrenches_on_object()
            v = v + a * dt
            q = pin.integrate(self.model, q, v * dt)
        self.q, self.v = q, v
        res_p, res_r = self.constraint_residuals()
        return Advance([t.copy() for t in torques], wrench_sum / max(steps, 1), res_p, res_r)

    def object_pose(self) -> pin.SE3:
        return self.object_pose_at(self.q)

    def compiled_substeps(self, q: np.ndarray, v: np.ndarray, tau: np.ndarray, dt: float,
                          n: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """n sub-steps in one compiled call: ``a = constraintDynamics(q, v, tau)``,
        ``v += a dt``, ``q = integrate(q, v dt)``, on this chain's own model, data,
        constraints and settings (left as the Python loop leaves them).

        Args:
            q: Full configuration, shape (nq,).
            v: Full velocity, shape (nv,).
            tau: Full generalized force, held, shape (nv,) [N m].
            dt: Sub-step [s].
            n: Number of sub-steps.

        Returns:
            ``(q, v, lambda_mean)``: the state after them (new arrays) and the mean of
            ``data.lambda_c``, shape (6 m,): per arm the wrench the object applies on
            the arm at its tool, in T_i.
        """
        q_out, v_out = np.empty(self.model.nq), np.empty(self.model.nv)
        lam = np.empty(6 * len(self.constraints))
        _cascade.substeps(self.model, self.data, self.constraints, self.constraint_datas,
                          self.settings, np.ascontiguousarray(q, float),
                          np.ascontiguousarray(v, float), np.ascontiguousarray(tau, float),
                          float(dt), int(n), q_out, v_out, lam)
        return q_out, v_out, lam

    def compiled_rk_substeps(self, q: np.ndarray, v: np.ndarray, tau: np.ndarray, h: float,
                             n: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """n projected Runge–Kutta steps of this chain's tableau in one compiled call:
        the numbers of :func:`~masterhelper.sim.integrators.rk_substeps` (with this
        chain's friction), on this chain's own model, data, constraints and settings
        (left as that function leaves them).

        Args:
            q: Full configuration, shape (nq,).
            v: Full velocity, shape (nv,).
            tau: Full generalized force, held, shape (nv,) [N m].
            h: Step [s].
            n: Number of steps.

        Returns:
            ``(q, v, lambda_mean)`` as :func:`~masterhelper.sim.integrators.rk_substeps`.
        """
        if self.tableau is None:
            raise InvalidValue("plant.pinocchio.integrator", self.integrator,
                               "not a Runge-Kutta method")
        f = self.friction if self.friction is not None else JointFriction()
        q_out, v_out = np.empty(self.model.nq), np.empty(self.model.nv)
        lam = np.empty(6 * len(self.constraints))
        _cascade.rk_substeps(self.model, self.data, self.constraints, self.constraint_datas,
                             self.settings, np.ascontiguousarray(q, float),
                             np.ascontiguousarray(v, float), np.ascontiguousarray(tau, float),
                             float(h), int(n), self._rk_matrix, self._rk_weights,
                             self._arm_velocities, f.viscous, f.coulomb, f.velocity_scale,
                             q_out, v_out, lam)
        return q_out, v_out, lam

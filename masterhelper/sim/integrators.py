"""Time stepping of the closed chain: explicit Runge–Kutta on the constraint manifold.

A step of size h from ``(q0, v0)`` under held joint torques integrates the exact
constrained dynamics (``pin.constraintDynamics``, no Baumgarte term) with an
explicit Runge–Kutta tableau written in the tangent space at ``q0``
(Runge–Kutta–Munthe-Kaas): stage i is at ``q_i = integrate(q0, h sum_j A_ij dq_j)``,
``v_i = v0 + h sum_j A_ij a_j``, where ``a_j`` is the stage's acceleration and
``dq_j = dDifference(q0, q_j) v_j`` its velocity carried back to ``q0``'s tangent
(Pinocchio's Jacobian of ``difference(q0, q)``: the inverse of ``integrate``'s, so
that the rotations of a free-flyer or planar object keep the tableau's order).
The step ends at ``q = integrate(q0, h sum_i b_i dq_i)``, ``v = v0 + h sum_i b_i a_i``.

The drift such a step leaves in the loop closures (of the order of the local
error) is then removed by projecting onto the constraint manifold in the
kinetic-energy metric (:func:`project`): Gauss–Newton on the closure residual
``log6(c1Mc2)`` with the constraint Jacobian (``pin.getConstraintsJacobian``),
then the velocity's component that violates ``J v = 0`` is removed, both by
solves with Pinocchio's sparse factorization of the KKT matrix. One ``pin.crba``
in the WORLD convention gives the mass matrix, the kinematics and the joint
Jacobians that the factorization needs; where the drift is below
:data:`PROJECTION_TOLERANCE` (every step of the bundled scenarios), the velocity
is projected with the Jacobian at the unprojected configuration, so that a step
takes one Jacobian pass instead of two.

These functions are the specification of the compiled step loop
(``_cascade.rk_substeps``, src/closed_chain.cpp).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pinocchio as pin

from .plant import JointFriction


@dataclass(frozen=True)
class Tableau:
    """An explicit Runge–Kutta method (Butcher tableau, strictly lower ``A``).

    Attributes:
        name: The ``plant.pinocchio.integrator`` name.
        order: Order of accuracy.
        A: Stage coefficients, row i has i entries.
        b: Weights, one per stage (also the weights of the mean constraint wrench).
    """

    name: str
    order: int
    A: tuple[tuple[float, ...], ...]
    b: tuple[float, ...]

    @property
    def stages(self) -> int:
        """Constraint-dynamics calls per step."""
        return len(self.b)

    def matrix(self) -> np.ndarray:
        """``A`` as a full (s, s) array (zeros on and above the diagonal)."""
        out = np.zeros((self.stages, self.stages))
        for i, row in enumerate(self.A):
            out[i, :len(row)] = row
        return out


#: Runge–Kutta methods by ``plant.pinocchio.integrator`` name. Ralston's second- and
#: third-order methods have the smallest error bounds of their families.
TABLEAUS: dict[str, Tableau] = {t.name: t for t in (
    Tableau("rk2", 2, ((), (2 / 3,)), (1 / 4, 3 / 4)),
    Tableau("rk3", 3, ((), (1 / 2,), (0.0, 3 / 4)), (2 / 9, 1 / 3, 4 / 9)),
    Tableau("rk4", 4, ((), (1 / 2,), (0.0, 1 / 2), (0.0, 0.0, 1.0)),
            (1 / 6, 1 / 3, 1 / 3, 1 / 6)),
)}
#: The Baumgarte-stabilised semi-implicit Euler of the first plant (one call per step).
EULER = "euler"
#: Every ``plant.pinocchio.integrator`` value; the first is the default.
INTEGRATORS = ("rk3", "rk2", "rk4", EULER)
DEFAULT_INTEGRATOR = INTEGRATORS[0]
#: Gauss–Newton iterations of the position projection per step, a fixed number (a
#: tolerance test on the positions would make the step a discontinuous function of
#: the state; the one of :data:`PROJECTION_TOLERANCE` moves only the velocity, by
#: ~tolerance x |v|). It converges quadratically: one takes a step's drift (1e-11
#: to 1e-14 at 1 ms on the bundled scenarios) to round-off, and a larger gap left
#: over shrinks again at the next step.
PROJECTION_ITERATIONS = 1
#: Largest closure residual (``max |log6(c1Mc2)|`` on the task rows, [m, rad]) at
#: which the velocity is projected with the constraint Jacobian at the unprojected
#: configuration. Above it the Jacobian is taken again at the projected one. The
#: velocity so projected satisfies ``J(q) v = 0`` at the projected ``q`` up to
#: about ``|r| |v|`` per unit length of the chain (the Jacobian's change over the
#: correction ``|dq| ~ |r|``): at most ~1e-9 m/s here; the bundled scenarios' drift
#: per step is 1e-11 (paper_planar) and 1e-14 (ur5_pair_box). The next step's
#: projection removes what that leaves in the positions (~1e-12 m per ms).
PROJECTION_TOLERANCE = 1e-9
#: Regularisation of the projection's KKT factorization: ``J W J^T + mu I`` [1/kg]
#: (a planar chain's out-of-plane constraint rows are zero: exactly decoupled, they
#: take no part in the solution). Of a velocity's violation ``J v`` it leaves
#: ``mu (J W J^T + mu I)^-1 J v``, ~1e-14 of it.
PROJECTION_MU = 1e-14


def residual_rows(rows: np.ndarray, constraints: int) -> np.ndarray:
    """Indices of the task rows of every 6-D constraint in the stacked residual."""
    return np.concatenate([6 * k + np.asarray(rows) for k in range(constraints)])


def closure(chain, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Loop-closure residual and constraint Jacobian at ``q`` (task rows only).

    Args:
        chain: The :class:`~masterhelper.sim.closed_chain.ClosedChain`; its data and
            constraint datas are updated (kinematics, ``c1Mc2``).
        q: Full configuration, shape (nq,).

    Returns:
        ``(r, J)``: ``r`` stacks ``log6(c1Mc2)`` of each constraint (the grasp frame
        in the tool frame, ``[linear; angular]``), shape (nc,) [m, rad]; ``J`` the
        constraint Jacobian (LOCAL, tool minus grasp frame), shape (nc, nv).
    """
    pin.computeJointJacobians(chain.model, chain.data, q)
    return closure_of_kinematics(chain)


def closure_of_kinematics(chain) -> tuple[np.ndarray, np.ndarray]:
    """:func:`closure` at the configuration whose placements (``data.oMi``) and
    joint Jacobians (``data.J``, WORLD) the chain's data already hold (after
    ``pin.computeJointJacobians`` or ``pin.crba`` in the WORLD convention)."""
    r = closure_residual(chain)
    J = pin.getConstraintsJacobian(chain.model, chain.data, chain.constraints,
                                   chain.constraint_datas)
    rows = chain.closure_rows
    return r[rows], J[rows]


def closure_residual(chain) -> np.ndarray:
    """``log6(c1Mc2)`` of every constraint, stacked, shape (6 m,) [m, rad], at the
    placements the chain's data hold (the constraint datas are updated)."""
    model, data = chain.model, chain.data
    for cm, cd in zip(chain.constraints, chain.constraint_datas):
        cm.calc(model, data, cd)
    return np.concatenate([pin.log6(cd.c1Mc2).vector for cd in chain.constraint_datas])


def project(chain, q: np.ndarray, v: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The state moved onto the constraint manifold, in the kinetic-energy metric.

    With ``W = M(q)^-1`` (M at the unprojected q), J the constraint Jacobian and
    ``S = J W J^T + mu I`` (``mu =`` :data:`PROJECTION_MU`), positions: Gauss–Newton
    on ``r(q) = log6(c1Mc2) = 0``: near closure ``dr = -J dq``, so
    ``q <- integrate(q, W J^T S^-1 r)``, ``PROJECTION_ITERATIONS`` times;
    velocities: ``v <- v - W J^T S^-1 J v``, the M-closest velocity with
    ``J v = mu S^-1 J v ~ 0``. J is taken at the projected q; or, where the residual
    before the last Gauss–Newton step was at most :data:`PROJECTION_TOLERANCE`, at
    the configuration before it (one Jacobian pass saved; ``J v`` at the projected
    q is then of the order of ``|r| |v|``). Both are solves with Pinocchio's sparse
    factorization of the KKT matrix ``[[-mu I, J], [J^T, M]]``
    (``pin.ConstraintCholeskyDecomposition``): ``[r; 0]`` gives ``(., W J^T S^-1 r)``
    and ``[0; M v]`` gives ``(., v - W J^T S^-1 J v)``.

    Args:
        chain: The closed chain (its data's placements and constraint datas are
            left at the result; ``chain.projection_kkt`` is the factorization).
        q: Full configuration, shape (nq,).
        v: Full velocity, shape (nv,).

    Returns:
        ``(q, v)``, new arrays.
    """
    model, data = chain.model, chain.data
    constraints, datas, kkt = chain.constraints, chain.constraint_datas, chain.projection_kkt
    M = pin.crba(model, data, q, pin.Convention.WORLD)  # and the kinematics, data.J at q
    r = closure_residual(chain)
    kkt.compute(model, data, constraints, datas, PROJECTION_MU)
    nc = r.size
    zeros_v = np.zeros(model.nv)
    at_q = True  # whether the data's kinematics (and kkt) are at the current q
    for it in range(PROJECTION_ITERATIONS):
        q = pin.integrate(model, q, kkt.solve(np.concatenate([r, zeros_v]))[nc:])
        at_q = False
        if (it == PROJECTION_ITERATIONS - 1
                and np.abs(r[chain.closure_rows]).max() <= PROJECTION_TOLERANCE):
            break  # the velocity with the Jacobian before this step
        pin.computeJointJacobians(model, data, q)
        r = closure_residual(chain)
        kkt.compute(model, data, constraints, datas, PROJECTION_MU)  # data.M: still M(q0)
        at_q = True
    v = kkt.solve(np.concatenate([np.zeros(nc), M @ v]))[nc:]
    if not at_q:  # the placements and c1Mc2 at the result
        pin.forwardKinematics(model, data, q)
        for cm, cd in zip(constraints, datas):
            cm.calc(model, data, cd)
    return q, v


def rk_substeps(chain, q: np.ndarray, v: np.ndarray, tau: np.ndarray, h: float, n: int,
                tableau: Tableau, friction: JointFriction | None = None
                ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """n projected Runge–Kutta steps of size h under held torques (the specification).

    Args:
        chain: The closed chain (its constraints must carry no Baumgarte gains).
        q: Full configuration, shape (nq,).
        v: Full velocity, shape (nv,).
        tau: Full generalized force, held, shape (nv,) [N m].
        h: Step [s].
        n: Number of steps.
        tableau: The method.
        friction: Joint friction added to the arms' torques at every stage's velocity.

    Returns:
        ``(q, v, lambda_mean)``: the state after them and the mean of ``data.lambda_c``
        over them (each step's stages weighted by ``b``), shape (6 m,): per arm the
        wrench the object applies on the arm at its tool, in T_i.
    """
    model, data = chain.model, chain.data
    A, b = tableau.A, tableau.b
    s = tableau.stages
    arms = chain.arm_velocities
    lam = np.zeros(6 * len(chain.constraints))

    def combination(weights, vectors) -> np.ndarray:
        # sum_j w_j x_j, term by term in stage order (as the compiled loop sums).
        out = np.zeros(model.nv)
        for w, x in zip(weights, vectors):
            out += w * x
        return out

    for _ in range(n):
        dq, acc = [], []
        for i in range(s):
            if i == 0:
                qi, vi = q, v
            else:
                qi = pin.integrate(model, q, h * combination(A[i], dq))
                vi = v + h * combination(A[i], acc)
            taui = tau
            if friction is not None:
                taui = tau.copy()
                taui[arms] += friction.torque(vi[arms])
            acc.append(pin.constraintDynamics(model, data, qi, vi, taui, chain.constraints,
                                              chain.constraint_datas, chain.settings).copy())
            lam += b[i] * np.asarray(data.lambda_c)
            dq.append(vi if i == 0 else pin.dDifference(model, q, qi, pin.ARG1) @ vi)
        q_end = pin.integrate(model, q, h * combination(b, dq))
        q, v = project(chain, q_end, v + h * combination(b, acc))
    return q, v, lam / n

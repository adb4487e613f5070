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
then the velocity's component that violates ``J v = 0`` is removed.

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
#: tolerance test would make the step a discontinuous function of the state). It
#: converges quadratically: one takes a step's drift (~1e-9 at 1 ms) to round-off,
#: and a larger gap left over shrinks again at the next step.
PROJECTION_ITERATIONS = 1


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
    model, data = chain.model, chain.data
    pin.computeJointJacobians(model, data, q)
    for cm, cd in zip(chain.constraints, chain.constraint_datas):
        cm.calc(model, data, cd)
    r = np.concatenate([pin.log6(cd.c1Mc2).vector for cd in chain.constraint_datas])
    J = pin.getConstraintsJacobian(model, data, chain.constraints, chain.constraint_datas)
    rows = chain.closure_rows
    return r[rows], J[rows]


def project(chain, q: np.ndarray, v: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The state moved onto the constraint manifold, in the kinetic-energy metric.

    Positions: Gauss–Newton on ``r(q) = log6(c1Mc2) = 0``: near closure ``dr = -J dq``,
    so ``q <- integrate(q, W J^T (J W J^T)^-1 r)`` with ``W = M(q)^-1`` (M at the
    unprojected q), ``PROJECTION_ITERATIONS`` times. Velocities: ``v <- v - W J^T (J W J^T)^-1 J v``
    with J at the projected q, so that ``J v = 0``.

    Args:
        chain: The closed chain (its data and constraint datas are left at the result).
        q: Full configuration, shape (nq,).
        v: Full velocity, shape (nv,).

    Returns:
        ``(q, v)``, new arrays.
    """
    M = pin.crba(chain.model, chain.data, q)
    L = np.linalg.cholesky(M)
    for it in range(PROJECTION_ITERATIONS + 1):
        r, J = closure(chain, q)
        WJt = np.linalg.solve(L.T, np.linalg.solve(L, J.T))
        S = J @ WJt
        if it == PROJECTION_ITERATIONS:
            break
        q = pin.integrate(chain.model, q, WJt @ np.linalg.solve(S, r))
    return q, v - WJt @ np.linalg.solve(S, J @ v)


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

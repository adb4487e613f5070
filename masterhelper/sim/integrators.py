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

The drift such steps leave in the loop closures (of the order of the local
error) is removed by projecting onto the constraint manifold in the
kinetic-energy metric, with no factorization of its own: each
``pin.constraintDynamics`` call factorizes the KKT matrix
``[[-mu I, J], [J^T, M]]`` at its configuration (``data.constraint_chol``, ``mu``
the solver settings'), and the projection solves with the factorization of the
call just made. A step starts by projecting its velocity onto ``J(q0) v = 0``
with its first stage's factorization, at ``q0`` itself
(:func:`project_velocity`): so the first stage's acceleration is the one at the
velocity before that projection, which differs from the projected one by the
previous step's velocity drift. It ends with one Gauss–Newton step on the
closure residual ``log6(c1Mc2)`` with its last stage's factorization
(:func:`project_position`), whose Jacobian is that of a configuration a fraction
of the step away: the step contracts the residual by about that fraction times
``h |v|`` instead of quadratically, from a step's drift (1e-11 m to 1e-14 m at
1 ms on the bundled scenarios) to round-off, and the next step takes what is left.
A state between steps is on the closures to round-off in its positions; its
velocity carries one step's drift off ``J v = 0``, which the next step removes
first.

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


def symmetric_mass_matrix(data) -> np.ndarray:
    """``data.M`` made whole: the dynamics algorithms fill its upper triangle."""
    M = np.triu(data.M)
    return M + np.triu(M, 1).T


def project_velocity(chain, v: np.ndarray) -> np.ndarray:
    """``v - W J^T S^-1 J v`` (``W = M^-1``, ``S = J W J^T + mu I``): the velocity
    M-closest to ``v`` with ``J v = mu S^-1 J v ~ 0``, at the configuration of the
    ``pin.constraintDynamics`` call just made on the chain's data (its M, its
    factorization ``data.constraint_chol``): one solve of ``[0; M v]``.

    Args:
        chain: The closed chain, right after a ``pin.constraintDynamics`` call.
        v: Full velocity, shape (nv,).

    Returns:
        The projected velocity, a new array, shape (nv,).
    """
    data = chain.data
    nc = 6 * len(chain.constraints)
    rhs = np.concatenate([np.zeros(nc), symmetric_mass_matrix(data) @ v])
    return data.constraint_chol.solve(rhs)[nc:]


def project_position(chain, q: np.ndarray) -> np.ndarray:
    """One Gauss–Newton step on ``r(q) = log6(c1Mc2) = 0`` in the kinetic-energy
    metric, ``q <- integrate(q, W J^T S^-1 r)``, with the factorization of the last
    ``pin.constraintDynamics`` call on the chain's data (``W``, ``J`` at that call's
    configuration); the data's placements and constraint datas are left at the result.

    Args:
        chain: The closed chain, after a ``pin.constraintDynamics`` call near ``q``.
        q: Full configuration, shape (nq,).

    Returns:
        The corrected configuration, a new array, shape (nq,).
    """
    model, data = chain.model, chain.data
    pin.forwardKinematics(model, data, q)
    r = closure_residual(chain)
    q = pin.integrate(model, q, data.constraint_chol.solve(
        np.concatenate([r, np.zeros(model.nv)]))[r.size:])
    pin.forwardKinematics(model, data, q)  # the placements and c1Mc2 at the result
    for cm, cd in zip(chain.constraints, chain.constraint_datas):
        cm.calc(model, data, cd)
    return q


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
        ``(q, v, lambda_mean)``: the state after them (``v`` as the last step leaves
        it: its projection is the next step's first act) and the mean of ``data.lambda_c``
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
            if i == 0:  # the step's velocity onto J(q) v = 0, with this call's factorization
                v = project_velocity(chain, v)
            dq.append(v if i == 0 else pin.dDifference(model, q, qi, pin.ARG1) @ vi)
        q_end = pin.integrate(model, q, h * combination(b, dq))
        v = v + h * combination(b, acc)
        q = project_position(chain, q_end)  # with the last stage's factorization
    return q, v, lam / n

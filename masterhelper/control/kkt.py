"""Polishing a QP solution on its active set: one direct KKT solve.

PROX-QP stops at a stated accuracy; solving the equality-constrained problem
on the active set it found brings the equalities and the active limits to
round-off. Shared by the QP allocator and the cascade's deficit projector.
"""

from __future__ import annotations

import numpy as np

#: A constraint row within ``ACTIVE_TOLERANCE (1 + |u - l|)`` of a bound at the
#: solver's point is taken as active for the polish.
ACTIVE_TOLERANCE = 1e-6


def polish(H: np.ndarray, g: np.ndarray, A: np.ndarray | None, b: np.ndarray | None,
           C: np.ndarray | None, l: np.ndarray | None, u: np.ndarray | None,
           upper: np.ndarray | None, lower: np.ndarray | None, *, tol: float = 1e-9,
           check: bool = True) -> np.ndarray | None:
    """``min 1/2 x^T H x + g^T x`` s.t. ``A x = b`` and the active rows of ``C x`` at their bounds.

    Args:
        H: Cost Hessian, shape (n, n).
        g: Cost gradient, shape (n,).
        A, b: Equalities, shapes (k, n) and (k,), or None.
        C, l, u: Inequalities ``l <= C x <= u``, shapes (p, n), (p,), (p,), or None.
        upper, lower: Which rows of C are held at ``u`` / ``l``, shape (p,) bool.
        tol: Tolerance of the checks (absolute, on the problem as scaled by the caller).
        check: Check the KKT residual, primal feasibility and the multipliers' signs;
            without it the least-squares solution is returned as it is.

    Returns:
        The polished ``x``, shape (n,), or None if the checks fail (keep the solver's).
    """
    n = H.shape[0]
    blocks, rhs = [], [-g]
    if A is not None:
        blocks.append(A)
        rhs.append(b)
    act = np.zeros(0, bool)
    if C is not None and C.shape[0]:
        act = upper | lower
        blocks.append(C[act])
        rhs.append(np.where(upper[act], u[act], l[act]))
    E = np.concatenate(blocks) if blocks else np.zeros((0, n))
    k = E.shape[0]
    if check and k > n:
        return None  # more equalities than unknowns: a degenerate active set
    K = np.zeros((n + k, n + k))  # [[H, E^T], [E, 0]]
    K[:n, :n] = H
    K[:n, n:] = E.T
    K[n:, :n] = E
    r = np.concatenate(rhs)
    try:
        sol = np.linalg.solve(K, r)
    except np.linalg.LinAlgError:  # a singular active set
        if check:
            return None  # keep the solver's point (a least-squares KKT is slow and unchecked)
        sol = np.linalg.lstsq(K, r, rcond=None)[0]
    x = sol[:n]
    if not check:
        return x
    if not np.isfinite(sol).all() or np.abs(K @ sol - r).max() > tol:
        return None
    if act.any():
        Cx = C @ x
        if (Cx > u + tol).any() or (Cx < l - tol).any():
            return None
        z = sol[n + (0 if A is None else A.shape[0]):]
        side = upper[act]
        if (z[side] < -tol).any() or (z[~side] > tol).any():
            return None
    return x

"""The smallest deficit a limited redundant arm can hand on (a QP on proxsuite)."""

from __future__ import annotations

import numpy as np

from .kkt import ACTIVE_TOLERANCE, polish


class DeficitProjector:
    """The smallest deficit a redundant arm can hand on that brings it within limits.

    A redundant arm's tool cannot pass on every joint-torque deficit: only
    ``J^T f`` for a tool wrench ``f``; the rest would act on its self-motion
    and be lost. Instead of clipping, such an arm gives up the smallest
    transmittable deficit that fits its limits:

        min_f |J^T f|^2   s.t.   -tau* <= C (tau_hat - J^T f) <= tau*

    (for a square Jacobian this is exactly the clip). A dense QP solved with
    proxsuite, then polished on its active set to round-off. If no such f
    exists the caller clips and reports what cannot be transmitted as unmet.

    Args:
        arm: A limited arm with ``nv`` > task dimension.
        dim: Task dimension (3 planar, 6 spatial).
    """

    def __init__(self, arm, dim: int):
        import proxsuite

        self.arm, self.dim = arm, dim
        self.limit = np.where(np.isfinite(arm.torque_limit), arm.torque_limit, 1e20)
        self.qp = proxsuite.proxqp.dense.QP(dim, 0, arm.nv)
        self.qp.settings.eps_abs = 1e-10
        self.qp.settings.eps_rel = 0.0
        self.qp.settings.max_iter = 1000
        self.qp.settings.verbose = False
        self._solved = proxsuite.proxqp.QPSolverOutput.PROXQP_SOLVED
        self._ready = False

    def __call__(self, J: np.ndarray, required: np.ndarray):
        """``(tau, deficit, saturated, f)``, or None if no transmittable deficit fits."""
        arm, lim = self.arm, self.limit
        A = arm.limit_map @ J.T  # (nv, d): limited-coordinate torque per unit tool wrench
        b = arm.limit_map @ required
        H = J @ J.T
        lo, hi = b - lim, b + lim
        if self._ready:
            self.qp.update(H, np.zeros(self.dim), None, None, A, lo, hi)
        else:
            self.qp.init(H, np.zeros(self.dim), None, None, A, lo, hi)
            self._ready = True
        self.qp.solve()
        if self.qp.results.info.status != self._solved:
            return None
        f = self._polish(H, A, lo, hi, np.array(self.qp.results.x))
        Af = A @ f
        if np.any(Af < lo - 1e-9 * (1 + np.abs(lo))) or np.any(Af > hi + 1e-9 * (1 + np.abs(hi))):
            return None
        limited = np.minimum(np.maximum(b - Af, -arm.torque_limit), arm.torque_limit)
        tau = arm.limit_map_inv @ limited
        saturated = np.abs(limited) >= arm.torque_limit * (1 - 1e-9)
        return tau, required - tau, saturated, f

    @staticmethod
    def _polish(H, A, lo, hi, f):
        """Re-solve the equality QP on the active set found by the solver."""
        Af = A @ f
        tol = ACTIVE_TOLERANCE * (1 + np.abs(hi - lo))
        at_lo, at_hi = np.abs(Af - lo) < tol, np.abs(Af - hi) < tol
        return polish(H, np.zeros(len(f)), None, None, A, lo, hi, at_hi & ~at_lo, at_lo,
                      check=False)

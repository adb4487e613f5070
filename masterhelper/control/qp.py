"""Torque-aware allocation: a QP on PROX-QP (Bambade et al., RSS 2022).

References:
    A. Bambade, S. El-Kazdadi, A. Taylor and J. Carpentier, "PROX-QP: Yet another
    Quadratic Programming Solver for Robotics and beyond", RSS 2022.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from ..errors import InfeasibleAllocation, InvalidValue
from ..model.team import Team
from .allocator import Option, register_allocator
from .baselines import BaselineController
from .feedback import Feedback
from .kkt import polish

#: Largest residual ``|G F - w_O|_inf`` [N, N m] the QP may leave before the
#: allocation counts as failed.
QP_EQUALITY_TOL = 1e-6

#: Lower bound on the relaxed (slack) QP's accuracy (relative, like ``accuracy``).
RELAXED_ACCURACY = 1e-9

#: Distance to a bound (relative) within which a limit counts as active.
ACTIVE_TOL = 1e-7

#: Tolerance (relative) of the KKT polish's residual, feasibility and dual signs.
POLISH_TOL = 1e-9


@register_allocator
class QPController(BaselineController):
    """Torque-aware allocation: the least squared joint torque that meets ``w_O``.

    Decision variables are the tool wrenches ``F = [f_1; ...; f_m]`` (dim m):

        minimise    sum_i |tau0_i + J_i^T f_i|^2 + eps |F|^2
        subject to  G F = w_O
                    |C_i (tau0_i + J_i^T f_i)| <= tau*_i   (every finite limit)

    with ``C_i`` the arm's ``limit_map``. This is the usual torque-aware QP load
    distribution of the cooperative-manipulation literature (actuator limits as
    constraints, an effort norm as cost), solved as a dense QP by PROX-QP
    (Bambade et al., RSS 2022). The solver is built once and warm-started from
    the previous step. Each step's data are divided by a scale (the largest of
    1, ``|w_O|`` and ``|tau0_i|``) so that the solver's absolute accuracy is a
    relative one; the solver's active set is then *polished* by one direct
    solve of the KKT system (kept only if it is primal and dual feasible), which
    brings ``G F = w_O`` and the active limits to round-off. Limits hold by
    construction; the result is still clipped to remove round-off, and what is
    clipped off is reported in ``Step.unmet``. The master plays no special role
    here besides setting the object's motion (see :class:`BaselineController`).

    **Infeasibility.** When the main QP fails (solver status not solved, or
    ``|G F - w_O|_inf >`` :data:`QP_EQUALITY_TOL`), a relaxed QP with one slack
    per limit,

        minimise    |s|^2 + eps (sum_i |tau_i|^2 + |F|^2)
        subject to  G F = w_O,   -tau*_i - s <= C_i tau_i <= tau*_i + s,

    gives the **deficit**: the least Euclidean norm, in the limits'
    coordinates [N m], of the torques' excess over the limits among all splits
    that meet ``w_O`` (zero if and only if the limits can be met). If it is at
    most ``deficit_tol`` the problem was feasible after all and that split is
    used (polished on the limits it touches); otherwise
    :class:`InfeasibleAllocation` is raised carrying it.

    Args:
        team: The team (master first).
        kp: Position gains [1/s^2], a number or one per arm.
        kd: Velocity gains [1/s], a number or one per arm.
        regularization: ``eps`` [m^2], a tiny weight on ``|F|^2`` that keeps the
            cost strictly convex when a Jacobian is singular, >= 0.
        accuracy: PROX-QP's absolute accuracy on the scaled problem, i.e.
            relative to the step's scale, > 0.
        max_iter: PROX-QP's iteration cap, an integer >= 1.
        deficit_tol: Deficit [N m] up to which a failed solve still counts as
            feasible, >= 0.

    Raises:
        InvalidValue: a bad option, or proxsuite is not installed.
    """

    name = "qp"
    summary = "least squared joint torque meeting the object wrench within every limit (PROX-QP)"
    OPTIONS = {
        "regularization": Option(1e-9, "tiny weight [m^2] on |F|^2 keeping the cost convex"),
        "accuracy": Option(1e-10, "PROX-QP's accuracy, relative to the step's scale, > 0"),
        "max_iter": Option(1000, "PROX-QP's iteration cap, an integer >= 1"),
        "deficit_tol": Option(1e-6, "limit excess [N m] up to which a failed solve counts "
                              "as feasible"),
        "reference": Option(False, "use this plain reference implementation, never the "
                            "compiled one"),
    }

    def __init__(self, team: Team, kp: float | Sequence[float] = 100.0,
                 kd: float | Sequence[float] = 20.0, regularization: float = 1e-9,
                 accuracy: float = 1e-10, max_iter: int = 1000, deficit_tol: float = 1e-6, *,
                 feedback: Feedback | None = None):
        super().__init__(team, kp, kd, feedback=feedback)
        try:
            from proxsuite import proxqp
        except ImportError:
            raise InvalidValue("allocator", self.name,
                               "needs proxsuite; install it with `pip install proxsuite`") from None
        self._proxqp = proxqp
        self._SOLVED = proxqp.QPSolverOutput.PROXQP_SOLVED
        self.regularization = _nonnegative("regularization", regularization)
        self.accuracy = _nonnegative("accuracy", accuracy)
        if self.accuracy == 0:
            raise InvalidValue("accuracy", accuracy, "solver accuracy must be > 0")
        if isinstance(max_iter, bool) or not isinstance(max_iter, (int, np.integer)) \
                or max_iter < 1:
            raise InvalidValue("max_iter", max_iter, "expected an integer >= 1")
        self.max_iter = int(max_iter)
        self.deficit_tol = _nonnegative("deficit_tol", deficit_tol)

        m, d = team.m, team.dim
        self.n = m * d
        self.cols = [slice(i * d, (i + 1) * d) for i in range(m)]
        # Per limited arm: (index, its limit_map's finite-limit rows, those limits,
        # their rows in C).
        self.limited = []
        n_in = 0
        for i, arm in enumerate(team.arms):
            if arm.torque_limit is None:
                continue
            rows = np.flatnonzero(np.isfinite(arm.torque_limit))
            if rows.size:
                self.limited.append((i, arm.limit_map[rows].copy(), arm.torque_limit[rows],
                                     slice(n_in, n_in + rows.size)))
                n_in += rows.size
        self.n_in = n_in
        self._H = np.zeros((self.n, self.n))
        self._g = np.zeros(self.n)
        self._C = np.zeros((n_in, self.n))
        self._l = np.zeros(n_in)
        self._u = np.zeros(n_in)
        self.qp = self._new_qp(self.n, d, n_in, self.accuracy)
        self._initialized = False
        # Relaxed QP (variables [F; s]), solved only when the main one fails; its
        # cost is dominated by |s|^2, so it gets a looser accuracy.
        self.relaxed = (self._new_qp(self.n + n_in, d, 2 * n_in,
                                     max(self.accuracy, RELAXED_ACCURACY)) if n_in else None)
        #: After :meth:`compute`: the main QP's solver status (``proxqp.QPSolverOutput``).
        self.last_status = None
        #: After :meth:`compute`: whether the KKT polish was kept.
        self.last_polished = False
        #: After :meth:`compute`: whether the split came from the relaxed QP.
        self.last_relaxed = False
        #: After :meth:`compute`: ``|G F - w_O|_inf`` of the split [N, N m].
        self.last_equality_residual = 0.0

    def reset(self) -> None:
        """Cold-start the next step's QP instead of warm-starting it from this one's."""
        self._initialized = False

    def _new_qp(self, n: int, n_eq: int, n_in: int, eps_abs: float):
        qp = self._proxqp.dense.QP(n, n_eq, n_in)
        qp.settings.eps_abs = eps_abs
        qp.settings.eps_rel = 0.0
        qp.settings.max_iter = self.max_iter
        qp.settings.verbose = False
        qp.settings.initial_guess = self._proxqp.InitialGuess.WARM_START_WITH_PREVIOUS_RESULT
        return qp

    def _torque_terms(self, tau0, J):
        """Fill H, g, C, l, u of the main QP (cost ``1/2 x^T H x + g^T x``, halved)."""
        H, g = self._H, self._g  # off-diagonal blocks stay zero
        for i, c in enumerate(self.cols):
            H[c, c] = J[i] @ J[i].T
            g[c] = J[i] @ tau0[i]
        H.flat[::self.n + 1] += self.regularization
        for i, L, lim, r in self.limited:
            self._C[r, self.cols[i]] = L @ J[i].T
            base = L @ tau0[i]
            self._l[r] = -lim - base
            self._u[r] = lim - base

    def split_terms(self, tau0, J):
        """The main QP's ``H, g, C, l, u`` (copies; see :meth:`_torque_terms`)."""
        self._torque_terms(tau0, J)
        return self._H.copy(), self._g.copy(), self._C.copy(), self._l.copy(), self._u.copy()

    @staticmethod
    def problem_scale(w_O: np.ndarray, tau0: list[np.ndarray]) -> float:
        """The step's QP is solved for ``F / scale`` (the solver's absolute accuracy
        becomes a relative one): the largest of 1, ``|w_O|_inf`` and ``|tau0_i|_inf``."""
        return max(1.0, float(np.abs(w_O).max()), max(float(np.abs(t).max()) for t in tau0))

    def scaled_problem(self, w_O: np.ndarray, tau0: list[np.ndarray], J: list[np.ndarray],
                       terms=None):
        """The step's QP data divided by its scale (the solver's absolute accuracy
        becomes a relative one): ``(g, b, l, u, scale)``, ``l = u = None`` without
        limits; H and C are left in ``self._H``, ``self._C``. ``terms``: as
        :meth:`split`'s."""
        if terms is None:
            self._torque_terms(tau0, J)
        else:  # the same numbers, computed once for this state and reference
            for buf, val in zip((self._H, self._g, self._C, self._l, self._u), terms):
                buf[...] = val
        scale = self.problem_scale(w_O, tau0)
        b, g = w_O / scale, self._g / scale
        l, u = self._l / scale, self._u / scale
        if not self.n_in:
            l = u = None
        return g, b, l, u, scale

    def split(self, w_O, tau0, J, terms=None):
        g, b, l, u, scale = self.scaled_problem(w_O, tau0, J, terms)
        C = self._C if self.n_in else None
        if self._initialized:
            qp = self.qp
            qp.update(H=self._H, g=g, b=b, C=C, l=l, u=u)
        else:
            # A new solver object: ``init`` on the old one keeps its previous result
            # (the warm start) and proximal parameters, so the step would depend on
            # the steps before it.
            qp = self.qp = self._new_qp(self.n, self.team.dim, self.n_in, self.accuracy)
            qp.init(self._H, g, self.G, b, C, l, u)
            self._initialized = True
        qp.solve()
        status = qp.results.info.status
        self.last_status, self.last_polished, self.last_relaxed = status, False, False
        x = qp.results.x.copy()
        if status == self._SOLVED:
            z = qp.results.z
            polished = self._polish(g, b, l, u, z > 0, z < 0)
            if polished is None and self.n_in:  # try the active set the primal shows
                Cx = self._C @ x
                polished = self._polish(g, b, l, u, Cx >= u - ACTIVE_TOL, Cx <= l + ACTIVE_TOL)
            if polished is not None:
                x, self.last_polished = polished, True
        residual = float(np.abs(self.G @ x - b).max()) * scale
        if status != self._SOLVED or residual > QP_EQUALITY_TOL:
            x, residual = self.relaxed_fallback(g, b, l, u, scale, status, residual)
        self.last_equality_residual = residual
        return (scale * x).reshape(self.team.m, self.team.dim)

    def relaxed_fallback(self, g, b, l, u, scale: float, status, residual: float):
        """After a failed main QP (``status`` not solved, or its split's ``residual``
        ``|G F - w_O|_inf`` [N, N m] above :data:`QP_EQUALITY_TOL`): the relaxed QP's
        split (scaled, shape (n,)) and its residual, from :meth:`scaled_problem`'s
        data. The next step's main QP cold-starts.

        Raises:
            InfeasibleAllocation: the least limit excess is above ``deficit_tol``.
        """
        self._initialized = False  # cold start next step, not from a failed iterate
        why = (status.name if status != self._SOLVED
               else f"|G F - w_O| = {residual:.3g} > {QP_EQUALITY_TOL:g}")
        reason = (f"the limits cannot supply w_O (PROX-QP: {why}); deficit = least-norm "
                  "limit excess over all splits meeting w_O")
        x = self._relaxed_split(g, b, l, u, scale, reason)
        self.last_relaxed = True
        return x, float(np.abs(self.G @ x - b).max()) * scale

    def _polish(self, g, b, l, u, upper, lower):
        """The KKT solution with the given active limits as equalities (scaled split,
        shape (n,)), or None if not primal and dual feasible (keep the solver's)."""
        C = self._C if self.n_in else None
        return polish(self._H, g, self.G, b, C, l, u, upper, lower, tol=POLISH_TOL)

    def _relaxed_split(self, g, b, l, u, scale: float, reason: str) -> np.ndarray:
        """The split with the least limit excess (scaled); raise unless that excess is ~0."""
        if self.relaxed is None:  # no limits: only the solver can have failed
            raise InfeasibleAllocation(self.name, 0.0, reason)
        n, k, d = self.n, self.n_in, self.team.dim
        eps = self.regularization
        H = np.zeros((n + k, n + k))
        H[:n, :n] = eps * self._H + eps * np.eye(n)  # tiny torque cost: F block convex
        H[n:, n:] = np.eye(k)
        gr = np.concatenate([eps * g, np.zeros(k)])
        A = np.hstack([self.G, np.zeros((d, k))])
        # C x - s <= u and C x + s >= l, as rows [C, -I] and [C, I].
        Cr = np.block([[self._C, -np.eye(k)], [self._C, np.eye(k)]])
        lr = np.concatenate([np.full(k, -np.inf), l])
        ur = np.concatenate([u, np.full(k, np.inf)])
        # A new solver object each time, as for the main QP: no history.
        self.relaxed = self._new_qp(n + k, d, 2 * k, max(self.accuracy, RELAXED_ACCURACY))
        self.relaxed.init(H, gr, A, b, Cr, lr, ur)
        self.relaxed.solve()
        x = self.relaxed.results.x[:n].copy()
        # The excess that split leaves (not the slack, which may be loose).
        Cx = self._C @ x
        deficit = float(np.linalg.norm(np.maximum(np.maximum(Cx - u, l - Cx), 0.0))) * scale
        if self.relaxed.results.info.status != self._SOLVED:
            raise InfeasibleAllocation(self.name, deficit,
                                       reason + " (relaxed QP unsolved: an upper bound)")
        if deficit > self.deficit_tol:
            raise InfeasibleAllocation(self.name, deficit, reason)
        polished = self._polish(g, b, l, u, Cx >= u - ACTIVE_TOL, Cx <= l + ACTIVE_TOL)
        return polished if polished is not None else x


def _nonnegative(field: str, value) -> float:
    try:
        x = float(value)
    except (TypeError, ValueError):
        raise InvalidValue(field, value, "expected a number >= 0") from None
    if not (np.isfinite(x) and x >= 0):
        raise InvalidValue(field, value, "expected a finite number >= 0")
    return x

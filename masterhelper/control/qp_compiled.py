"""The ``"qp"`` allocator with its split in one compiled call per step.

:class:`CompiledQP` is :class:`~masterhelper.control.qp.QPController` (the
readable reference, the specification) whose :meth:`~CompiledQP.split` runs in
``masterhelper._cascade`` (``src/qp_allocator.cpp``): the same PROX-QP problem,
scaled, built and warm-started as the reference builds it, solved through
proxsuite's C++ headers with the reference's settings, and polished on the
active set the solver found (the same two attempts as the reference: the duals'
signs, then the primal's bounds). Feedback, the zero-payload torques, ``w_O``
and the clip are the reference's own (inherited) code.

The polish makes the split unique to round-off, so it equals the reference's to
1e-10 although both solvers stop at their accuracy. Where it would not, the
step is **routed**: the reference's :meth:`QPController.split` computes it, and
:attr:`CompiledQP.routed` counts it by reason:

* ``"failed"``: the main QP failed (not solved, or ``|G F - w_O|`` above
  :data:`~masterhelper.control.qp.QP_EQUALITY_TOL`): the reference's
  :meth:`~masterhelper.control.qp.QPController.relaxed_fallback` gives the
  relaxed QP's split or the :class:`~masterhelper.errors.InfeasibleAllocation`
  with its deficit, exactly as after its own failed solve;
* ``"unpolished"``: no polish was kept (a degenerate or numerically singular
  active set), so the split would be the solver's point, known to its accuracy:
  the reference's whole split computes it, on a new solver object (it has not
  seen the steps before). In ``capacity`` every step is cold anyway (it resets
  before each, and a reset makes both sides solve on a new PROX-QP object, so a
  step does not depend on the steps before it); in a simulation such a step can
  differ from an all-Python run's by the solver's accuracy.

With ``terms`` (:meth:`QPController.split_terms`, made once per instant and
shared by every mass in ``capacity``), the kernel solves on those ``H, g, C, l,
u`` instead of building them from ``tau0`` and ``J``, as the reference does.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from ..model.team import Team
from ..native import _cascade
from .allocator import register_compiled
from .feedback import Feedback
from .qp import QPController

_ROUTED = {_cascade.QP_UNPOLISHED: "unpolished", _cascade.QP_FAILED: "failed"}


class CompiledQP(QPController):
    """The ``"qp"`` allocator, its split compiled (same arguments as
    :class:`~masterhelper.control.qp.QPController`).

    Attributes:
        routed: Steps the reference split, by reason (``"unpolished"``, ``"failed"``).
        compiled_steps: Steps split by the compiled kernel.
    """

    def __init__(self, team: Team, kp: float | Sequence[float] = 100.0,
                 kd: float | Sequence[float] = 20.0, regularization: float = 1e-9,
                 accuracy: float = 1e-10, max_iter: int = 1000, deficit_tol: float = 1e-6, *,
                 feedback: Feedback | None = None):
        super().__init__(team, kp, kd, regularization, accuracy, max_iter, deficit_tol,
                         feedback=feedback)
        nv = np.array([arm.nv for arm in team.arms], dtype=np.int64)
        self.kernel = _cascade.QPSplit(np.ascontiguousarray(self.G), nv,
                                       self.regularization, self.accuracy, self.max_iter)
        for i, L, lim, _ in self.limited:
            self.kernel.add_limit(i, np.ascontiguousarray(L), np.ascontiguousarray(lim))
        self._F = np.zeros(self.n)
        self.routed = {reason: 0 for reason in _ROUTED.values()}
        self.compiled_steps = 0

    def reset(self) -> None:
        """Cold-start the next step's QP on a new solver object (kernel and reference
        alike): the next step does not depend on the steps before it."""
        super().reset()
        self.kernel.reset()

    def split(self, w_O, tau0, J, terms=None):
        w = np.ascontiguousarray(w_O, dtype=float)
        if terms is None:
            t0 = np.concatenate(tau0) if len(tau0) > 1 else np.ascontiguousarray(tau0[0])
            Jall = (np.ascontiguousarray(np.hstack(J)) if len(J) > 1
                    else np.ascontiguousarray(J[0]))
            code = self.kernel.split(w, t0, Jall, self._F)
        else:  # QPController.split_terms of this state: H, g, C, l, u
            code = self.kernel.split_terms(w, self.problem_scale(w_O, tau0), *terms, self._F)
        if code == _cascade.QP_FAILED:  # the reference's own fallback after a failed solve
            self.routed["failed"] += 1
            g, b, l, u, scale = self.scaled_problem(w_O, tau0, J, terms)
            status = self._proxqp.QPSolverOutput(self.kernel.status)
            self.last_status, self.last_polished = status, self.kernel.polished
            x, residual = self.relaxed_fallback(g, b, l, u, scale, status,
                                                self.kernel.residual)
            self.last_equality_residual = residual
            return (scale * x).reshape(self.team.m, self.team.dim)
        if code != _cascade.QP_DONE:
            self.routed[_ROUTED[code]] += 1
            QPController.reset(self)  # the reference's solver starts cold
            return QPController.split(self, w_O, tau0, J, terms)
        self.compiled_steps += 1
        self.last_status, self.last_polished, self.last_relaxed = self._SOLVED, True, False
        self.last_equality_residual = self.kernel.residual
        return self._F.reshape(self.team.m, self.team.dim).copy()


@register_compiled("qp")
def compiled_qp(name: str, team: Team, kp, kd, *, feedback: Feedback | None = None,
                **options) -> CompiledQP:
    """The compiled variant of the ``"qp"`` allocator (any feedback: only the split
    is compiled)."""
    return CompiledQP(team, kp, kd, feedback=feedback, **options)


__all__ = ["CompiledQP", "compiled_qp"]

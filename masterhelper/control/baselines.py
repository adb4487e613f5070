"""The master–helper cascade's baselines: allocators that split the object wrench.

Every allocator has the interface of :class:`~masterhelper.control.allocator.Allocator`.
The baselines share one structure. Each arm runs the cascade's feedback
reference ``a_i`` and its own zero-payload computed torque
``tau0_i = rnea(arm i, q_i, q̇_i, a_i)``. The object wrench ``w_O`` is what the
object needs to follow the master's command: the master's tool acceleration
``J_1 a_1 + J̇_1 q̇_1`` (LOCAL) and twist ``J_1 q̇_1`` moved to O through the
grasp, gravity expressed in O from the master's tool placement
(``W M O = W M T_1 · (oMg_1)^-1``), then Newton–Euler
(:meth:`Payload.required_wrench`). An allocator splits ``w_O`` into per-arm tool
wrenches ``F = [f_1; ...; f_m]`` with ``G F = w_O`` (``G`` the grasp map, ``f_i``
the wrench arm i applies to the object at its tool, in T_i, task rows), and
arm i applies ``tau_i = tau0_i + J_i^T f_i``. With exact models, zero feedback
error and no clipping, every such split makes the closed chain follow the
reference; the allocators differ only in how they split.

* ``"pseudo-inverse"``: ``F = G^+ w_O`` (Moore–Penrose), then clip.
* ``"erhart-hirche"``: ``f_i = alpha_i G_i^-1 w_O``, the internal-force-free
  split of Erhart & Hirche (2015), then clip.
* ``"qp"`` (:mod:`~masterhelper.control.qp`): the torque-aware split.

A commanded squeeze (``control.squeeze_N``) replaces the split's own member
tensions by the set-point after the split, before the clip
(:meth:`BaselineController.clip_split`,
:meth:`~masterhelper.control.allocator.Allocator.apply_squeeze`): ``G`` maps the
change to zero, so ``G F = w_O`` still holds; the split itself (the qp's
included) is chosen without it, and its internal moments are kept.

References:
    S. Erhart and S. Hirche, "Internal force analysis and load distribution for
    cooperative multi-robot manipulation", IEEE Trans. Robotics 31(5), 2015.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import ClassVar

import numpy as np

from ..errors import InvalidValue, ShapeError
from ..model.team import Team
from .allocator import Allocator, Option, register_allocator
from .cascade import clip
from .feedback import Feedback
from .state import ReferenceSample, TeamState
from .step import ArmStep, Step, condition_number

#: Tolerance on ``sum(alpha) = 1`` for the Erhart–Hirche shares.
ALPHA_SUM_TOL = 1e-9


@dataclass(frozen=True)
class StepTerms:
    """A baseline step's terms that do not depend on the payload: the same for every
    payload of allocators with the same arms, grasps, gains and options, at the same
    state and reference (:meth:`BaselineController.step_terms`).

    Attributes:
        tau0: Per arm, zero-payload computed torque, shape (nv_i,) [N m].
        J: Per arm, task rows of the LOCAL tool Jacobian, shape (dim, nv_i).
        motion: The object's twist and acceleration in O (6,), gravity in O (3,)
            (:meth:`BaselineController.object_motion`).
        split: What the split computes from ``tau0`` and ``J`` alone
            (:meth:`BaselineController.split_terms`), or None.
    """

    tau0: list[np.ndarray]
    J: list[np.ndarray]
    motion: tuple[np.ndarray, np.ndarray, np.ndarray]
    split: object = None


class BaselineController(Allocator):
    """Common part of the baselines: feedback, zero-payload torques, ``w_O``, clipping.

    Subclasses implement :meth:`split` (and set :attr:`LINEAR_SPLIT` when it is a
    fixed matrix times ``w_O``). After each :meth:`compute` the split is
    kept for inspection in :attr:`last_wrenches` and :attr:`last_object_wrench`.

    Args:
        team: The team; ``team.arms[0]`` is the master, whose command sets the
            object's motion.
        kp: Position gains [1/s^2], a number or one per arm.
        kd: Velocity gains [1/s], a number or one per arm.
    """

    #: The split is ``F = S w_O`` for a fixed matrix ``S`` (see :attr:`mass_linear`).
    LINEAR_SPLIT: ClassVar[bool] = False

    def __init__(self, team: Team, kp: float | Sequence[float] = 100.0,
                 kd: float | Sequence[float] = 20.0, *, feedback: Feedback | None = None):
        super().__init__(team, kp, kd, feedback=feedback)
        #: Grasp map, shape (dim, dim m).
        self.G = team.grasp_map()
        #: After :meth:`compute`: each arm's wrench on the object at its tool, in
        #: T_i, task rows, shape (m, dim) [N; N m].
        self.last_wrenches = np.zeros((team.m, team.dim))
        #: After :meth:`compute`: the object wrench ``w_O`` in O, task rows,
        #: shape (dim,) [N; N m].
        self.last_object_wrench = np.zeros(team.dim)
        #: Compute each step's Jacobian condition numbers (``ArmStep.condition``, two
        #: SVDs per step); False leaves them NaN, for callers that never read them
        #: (``capacity``).
        self.conditions = True
        self._object_M_tool = team.grasps[0].toActionMatrix()
        self._tool_R_object = team.grasps[0].rotation.T.copy()

    def object_wrench(self, state: TeamState, a: np.ndarray) -> np.ndarray:
        """Net wrench the arms must apply for the object to follow the master.

        Args:
            state: The step's state; uses the master's tool placement, LOCAL
                Jacobian (6, nv_1) and drift ``J̇ q̇``.
            a: Master's feedback acceleration ``a_1``, shape (nv_1,) [rad/s^2].

        Returns:
            ``w_O`` in O, task rows, ``[force; torque]``, shape (dim,) [N; N m].
        """
        return self.payload_wrench(self.object_motion(state, a))

    def object_motion(self, state: TeamState, a: np.ndarray
                      ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The object's twist and spatial acceleration in O (6,) and gravity in O (3,)
        when it follows the master (:meth:`object_wrench`'s arguments; no payload in it)."""
        team = self.team
        J = state.tool_jacobian(0)
        tool_acc = J @ a + state.tool_drift(0)
        # T_1 and O are rigidly attached: twist and acceleration move with oMg_1's action.
        acc = self._object_M_tool @ tool_acc
        twist = self._object_M_tool @ (J @ state.v[0])
        # W M O = W M T_1 * (oMg_1)^-1, so R_WO = R_WT R_og^T.
        R_WO = state.tool_placement(0).rotation @ self._tool_R_object
        return twist, acc, R_WO.T @ team.gravity

    def payload_wrench(self, motion: tuple[np.ndarray, np.ndarray, np.ndarray]) -> np.ndarray:
        """``w_O`` (task rows, shape (dim,)) from :meth:`object_motion`'s output."""
        return self.team.payload.required_wrench(*motion)[self.team.rows]

    def split(self, w_O: np.ndarray, tau0: list[np.ndarray],
              J: list[np.ndarray], terms=None) -> np.ndarray:
        """Per-arm tool wrenches meeting ``G F = w_O``.

        Args:
            w_O: Object wrench in O, task rows, shape (dim,) [N; N m].
            tau0: Per arm, zero-payload computed torque, shape (nv_i,) [N m].
            J: Per arm, task rows of the LOCAL tool Jacobian, shape (dim, nv_i).
            terms: :meth:`split_terms` of ``tau0`` and ``J``, if already known; passed
                only by an allocator whose :meth:`split_terms` is not None, so a
                subclass without split terms may define ``split(w_O, tau0, J)``.

        Returns:
            Each arm's wrench on the object at its tool, in T_i, shape (m, dim).
        """
        raise NotImplementedError

    def step_terms(self, state: TeamState, ref: ReferenceSample) -> StepTerms:
        """The step's terms that do not depend on the payload (:class:`StepTerms`)."""
        team = self.team
        a = self.feedback.accelerations(state, ref)
        tau0 = [arm.inverse_dynamics(state.q[i], state.v[i], a[i])
                for i, arm in enumerate(team.arms)]
        J = [state.task_jacobian(i) for i in range(team.m)]
        return StepTerms(tau0, J, self.object_motion(state, a[0]), self.split_terms(tau0, J))

    def split_terms(self, tau0: list[np.ndarray], J: list[np.ndarray]):
        """What :meth:`split` computes from ``tau0`` and ``J`` alone (None here)."""
        return None

    def unclipped(self, state: TeamState, ref: ReferenceSample, terms: StepTerms | None = None
                  ) -> tuple[list[np.ndarray], list[np.ndarray], np.ndarray, np.ndarray]:
        """The step's terms before any clip: ``tau_i = tau0_i + J_i^T f_i``.

        Args:
            state: The step's state.
            ref: The step's reference.
            terms: This step's :meth:`step_terms`, if already known (from an allocator
                with the same arms, grasps, gains and options, at any payload).

        Returns:
            ``(tau0, J, w_O, F)``: per arm the zero-payload torque (nv_i,) [N m] and
            the task rows of the LOCAL tool Jacobian (dim, nv_i); the object wrench
            in O (dim,) [N; N m]; each arm's wrench on the object at its tool, in
            T_i, shape (m, dim).
        """
        if terms is None:
            terms = self.step_terms(state, ref)
        tau0, J = terms.tau0, terms.J
        w_O = self.payload_wrench(terms.motion)
        # Without split terms, split as a subclass that predates them may define it.
        F = (self.split(w_O, tau0, J) if terms.split is None
             else self.split(w_O, tau0, J, terms.split))
        return tau0, J, w_O, F

    @property
    def mass_linear(self) -> bool:
        """Whether each arm's torque before its clip is ``tau0_i + J_i^T f_i`` with
        ``F`` a fixed matrix times ``w_O`` (:attr:`LINEAR_SPLIT`), no squeeze and the
        plain PD feedback: then, with the payload's inertia scaled with its mass,
        ``J_i^T f_i`` is proportional to the mass and ``tau0_i`` does not depend on it."""
        return (self.LINEAR_SPLIT and self.squeeze_set is None
                and type(self.feedback) is Feedback)

    def allocate(self, state: TeamState, ref: ReferenceSample,
                 terms: StepTerms | None = None) -> Step:
        """One control step (see :meth:`Allocator.allocate`). Nothing is handed on
        (``wrench_missing`` and ``handed_on`` are zero); whatever an arm's limits
        clip off is unmet. Each ``ArmStep.condition`` is NaN unless
        :attr:`conditions` is True. ``terms``: as :meth:`unclipped`'s.

        Raises:
            InfeasibleAllocation: (``"qp"`` only) the limits cannot supply ``w_O``.
        """
        tau0, J, w_O, F = self.unclipped(state, ref, terms)
        self.last_object_wrench = w_O
        self.last_wrenches = F
        conditions = ([state.task_condition(i) for i in range(self.team.m)]
                      if self.conditions else [math.nan] * self.team.m)
        return self.apply_squeeze(
            J, lambda extra: self.clip_split(tau0, J, F, extra, conditions), state=state)

    def clip_split(self, tau0: list[np.ndarray], J: list[np.ndarray], F: np.ndarray,
                   extra: list[np.ndarray] | None = None,
                   conditions: list[float] | None = None) -> Step:
        """Every arm's ``tau0_i + J_i^T f_i`` (plus ``extra[i]``: the squeeze's
        ``J_i^T s_i``, :meth:`Allocator.apply_squeeze`), clipped at its limits;
        what is clipped off is unmet. ``conditions``: each ``J_i``'s condition number
        if known (:meth:`TeamState.task_condition`), else computed here."""
        team = self.team
        steps, unmet = [], []
        zero = np.zeros(team.dim)
        for i, arm in enumerate(team.arms):
            help_ = J[i].T @ F[i]
            if extra is not None:
                help_ = help_ + extra[i]
            required = tau0[i] + help_
            tau, deficit, saturated = clip(arm, required)
            unmet.append(deficit)
            steps.append(ArmStep(tau=tau, required=required, zero_payload=tau0[i], help=help_,
                                 deficit=deficit, wrench_missing=zero.copy(),
                                 handed_on=zero.copy(), saturated=saturated,
                                 untransmitted=deficit.copy(),
                                 condition=(condition_number(J[i]) if conditions is None
                                            else conditions[i])))
        return Step(steps, unmet)


@register_allocator
class PseudoInverseController(BaselineController):
    """Object wrench split with the Moore–Penrose inverse of the grasp map.

    ``F = G^+ w_O``, the least-norm ``F`` with ``G F = w_O``. Its norm adds
    newtons to newton-metres, so the split depends on the length unit and, for
    grasps away from O, squeezes the object: it has a nonzero internal wrench
    (:meth:`Team.internal_wrench`), the shortcoming Erhart & Hirche (2015)
    point out. Each arm is clipped at its limits afterwards; what is clipped
    off is reported in ``Step.unmet``.

    Args:
        team: The team (master first).
        kp: Position gains [1/s^2], a number or one per arm.
        kd: Velocity gains [1/s], a number or one per arm.
    """

    name = "pseudo-inverse"
    LINEAR_SPLIT = True
    summary = "object wrench split by the grasp map's Moore-Penrose inverse, then clipped"

    def __init__(self, team: Team, kp: float | Sequence[float] = 100.0,
                 kd: float | Sequence[float] = 20.0, *, feedback: Feedback | None = None):
        super().__init__(team, kp, kd, feedback=feedback)
        self.G_pinv = np.linalg.pinv(self.G)

    def split(self, w_O, tau0, J, terms=None):
        return (self.G_pinv @ w_O).reshape(self.team.m, self.team.dim)


@register_allocator
class ErhartHircheController(BaselineController):
    """Internal-force-free split ``f_i = alpha_i G_i^-1 w_O`` (Erhart & Hirche 2015).

    ``G_i`` is arm i's block of the grasp map (the dual action matrix of
    ``oMg_i``, task rows), so arm i's wrench moved to O is exactly
    ``alpha_i w_O``: every arm pushes along the same object wrench and no two
    arms push against each other. This is the load distribution by a
    non-squeezing generalized inverse of ``G`` that Erhart & Hirche (IEEE T-RO
    31(5), 2015) derive from their internal-force analysis; with equal shares
    it is the inverse behind :meth:`Team.internal_wrench` (which therefore
    reports ``(alpha_i - 1/m) w_O`` for unequal shares: a departure from equal
    shares, not a squeeze). Each arm is clipped at its limits afterwards; what
    is clipped off is reported in ``Step.unmet``.

    Args:
        team: The team (master first).
        kp: Position gains [1/s^2], a number or one per arm.
        kd: Velocity gains [1/s], a number or one per arm.
        alpha: Load shares per arm (cascade order), each >= 0, summing to 1,
            shape (m,); equal shares ``1/m`` if None.

    Raises:
        InvalidValue: ``alpha`` has the wrong length, is not finite, has a
            negative share, or does not sum to 1.
    """

    name = "erhart-hirche"
    LINEAR_SPLIT = True
    summary = "internal-force-free split with load shares alpha (Erhart & Hirche 2015)"
    OPTIONS = {"alpha": Option(None, "load shares per arm, >= 0, summing to 1 "
                               "(default: equal shares)")}

    def __init__(self, team: Team, kp: float | Sequence[float] = 100.0,
                 kd: float | Sequence[float] = 20.0, alpha: Sequence[float] | None = None, *,
                 feedback: Feedback | None = None):
        super().__init__(team, kp, kd, feedback=feedback)
        self.alpha = check_alpha(alpha, team.m)
        # Rows of F = blockdiag(alpha_i G_i^-1) stacked: one (dim m, dim) matrix.
        self.G_sharp = np.vstack([
            a * np.linalg.inv(dual) for a, dual in zip(self.alpha, team.grasp_duals)])

    def split(self, w_O, tau0, J, terms=None):
        return (self.G_sharp @ w_O).reshape(self.team.m, self.team.dim)


def check_alpha(alpha, m: int) -> np.ndarray:
    """Validated Erhart–Hirche shares, shape (m,); equal shares if None.

    Raises:
        InvalidValue: wrong length (a :class:`ShapeError`), not finite, a
            negative share, or a sum other than 1.
    """
    if alpha is None:
        return np.full(m, 1.0 / m)
    try:
        arr = np.asarray(alpha, dtype=float).reshape(-1)
    except (TypeError, ValueError):
        raise InvalidValue("alpha", alpha, f"expected {m} numbers, one share per arm") from None
    if arr.shape != (m,):
        raise ShapeError("alpha", (m,), arr.shape)
    if not np.all(np.isfinite(arr)):
        raise InvalidValue("alpha", arr.tolist(), "shares must be finite")
    if np.any(arr < 0):
        raise InvalidValue("alpha", arr.tolist(), "shares must be >= 0")
    if abs(arr.sum() - 1.0) > ALPHA_SUM_TOL:
        raise InvalidValue("alpha", arr.tolist(),
                           f"shares must sum to 1 (they sum to {arr.sum():.6g})")
    return arr

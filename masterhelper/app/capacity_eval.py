"""One allocator at one cascade order, evaluated on the planned reference states:
is a payload mass carried at an instant, and if not, why (:class:`Violation`).

A step fails when any unmet torque exceeds :data:`UNMET_TOL` (in the limits'
coordinates), any applied torque exceeds its limit by more than
:data:`LIMIT_TOL`, or the allocator raises :class:`InfeasibleAllocation`.
Every step is history-free (:meth:`Allocator.reset` before it: the QP
cold-starts), so the answer does not depend on the order instants are visited.

A step's kinematics (:class:`~masterhelper.control.state.TeamState`) does not depend
on the mass: it is made once per instant and shared by every mass. The compiled
cascade is stepped on the reference's flat rows (no per-arm lists), and a step's
torques are read as :attr:`Step.torques` (no per-arm objects); a baseline's terms
that do not depend on the payload (:class:`~masterhelper.control.baselines.StepTerms`:
feedback, zero-payload torques, Jacobians, the object's motion, the QP's matrices)
are made once per instant and shared by every mass, and the baselines skip their
condition numbers, which nothing here reads. For a clip-and-split allocator
whose torques are affine in the mass (``mass_linear``), the steps a mass surely
carries are not made (:mod:`.capacity_affine`): only the others are, so every
failure reported is a step's own and the answers are those of making every step.
"""

from __future__ import annotations

import copy
import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from ..control.allocator import make_controller
from ..control.baselines import BaselineController, StepTerms
from ..control.compiled import CompiledCascade
from ..control.state import ReferenceSample, TeamState
from ..errors import InfeasibleAllocation, MasterHelperError
from ..model.payload import Payload
from ..model.team import Team
from ..motion.planning import Reference
from .capacity_affine import AffineTorques, usable
from .scenario import Scenario

#: Relative tolerance of the bisection on the mass: ``hi / lo - 1``.
TOLERANCE = 1e-3
#: Unmet torque [N m] (limit coordinates) above which a step counts as not carried.
UNMET_TOL = 1e-6
#: Applied torque above its limit by more than this [N m] counts as over the limit.
LIMIT_TOL = 1e-9
#: The bracket grows (or shrinks) by doubling up to this factor of the scenario's mass.
GROWTH_CAP = 2.0 ** 20
#: Instants in the bisection's subsample.
SUBSAMPLE = 200
#: Lighter masses are checked on a geometric grid of this ratio ...
SCAN_RATIO = 1.15
#: ... from the capacity (or the scenario's mass, if lighter) divided by this.
SCAN_RANGE = 100.0
#: Allocators whose carried masses are provably an interval (torques affine in the
#: mass and clipped or constrained per joint: the baselines, the QP, master-only), so
#: the lightest grid mass alone stands for the grid.
INTERVAL_ALLOCATORS = ("master-only", "pseudo-inverse", "erhart-hirche", "qp")


class CapacityError(MasterHelperError):
    """A capacity option that cannot be used (``--order``, ``--allocator``)."""

    def __init__(self, option: str, value: object, reason: str):
        self.option, self.value, self.reason = option, value, reason
        super().__init__(f"{option} {value!r}: {reason}")


@dataclass(frozen=True)
class Violation:
    """Why one step is not carried.

    Attributes:
        k: Control instant index.
        t: Its time [s].
        arm: Arm name (None for an infeasible QP until located).
        joint: Joint name, limit coordinate index order (None as ``arm``).
        kind: "unmet", "over limit" or "infeasible".
        amount: Unmet torque, excess over the limit, or the QP's deficit [N m].
        s: For a step at a path state (:meth:`Evaluator.check_state`), its path
            parameter (``k`` is then -1 and ``t`` NaN); None otherwise.
    """

    k: int
    t: float
    arm: str | None
    joint: str | None
    kind: str
    amount: float
    s: float | None = None


def joint_names(arm) -> list[str]:
    """Names of an arm's velocity coordinates (one per nv), in order."""
    model = arm.model
    names = []
    for jid in range(1, model.njoints):
        names += [model.names[jid]] * model.nvs[jid]
    return names


def derated(arm, derate: float):
    """``arm`` with its torque limits scaled by ``1 - derate`` (a shallow copy; the
    arm itself if ``derate`` is 0 or it has no limits)."""
    if not derate or arm.torque_limit is None:
        return arm
    out = copy.copy(arm)
    out.torque_limit = np.asarray(arm.torque_limit, dtype=float) * (1.0 - float(derate))
    return out


class Evaluator:
    """One allocator at one cascade order, evaluated on the planned reference states.

    Args:
        scenario: The scenario (its team, gains and allocator options).
        ref: The scenario's planned reference (:func:`runner.reference_for`), per arm
            in the scenario's cascade order.
        allocator: A registered allocator name.
        order: Arm names, master first; the scenario's order if None.
        derate: Every arm's torque limits scaled by ``1 - derate`` (0 <= derate < 1),
            for the allocator and the checks alike (``retime``'s margin).

    Attributes:
        evaluations: ``allocate`` calls made so far (with the affine table's rows,
            one ``unclipped`` call each).
    """

    #: Skip the steps a mass surely carries for ``mass_linear`` allocators
    #: (:mod:`.capacity_affine`); False makes every step.
    AFFINE = True

    def __init__(self, scenario: Scenario, ref: Reference, allocator: str,
                 order: Sequence[str] | None = None, derate: float = 0.0):
        team = scenario.team
        names = [a.name for a in team.arms]
        order = list(order) if order is not None else names
        self.perm = [names.index(n) for n in order]
        self.derate = float(derate)
        self.arms = [derated(team.arms[p], self.derate) for p in self.perm]
        self.grasps = [team.grasps[p] for p in self.perm]
        self.kp = [scenario.kp[p] for p in self.perm]
        self.kd = [scenario.kd[p] for p in self.perm]
        self.order = order
        self.payload = team.payload
        self.allocator = allocator
        self.options = scenario.allocator_options(allocator)
        self.ref = ref
        self.times = np.asarray(ref.times)
        self.evaluations = 0
        self.joints = [joint_names(a) for a in self.arms]
        self._limits = [(a.name, a.limit_map, a.torque_limit, j)
                        for a, j in zip(self.arms, self.joints)]
        # Per instant, in this order: the reference's state side by side (the compiled
        # cascade's input) and the kinematics (any other allocator's), made on first use.
        self._flat = ref.side_by_side(self.perm)
        self._states: dict[int, TeamState] = {}
        self._terms: dict[int, StepTerms] = {}  # a baseline's payload-free terms
        self._affine: AffineTorques | None = None
        self._affine_ctrl = None  # the allocator at the scenario's mass, filling it

    def team(self, mass: float) -> Team:
        """The team carrying the payload scaled to ``mass`` [kg] (inertia scaled with it)."""
        p = self.payload
        scaled = Payload(mass, p.rotational_inertia * (mass / p.mass), p.shape, p.name, com=p.com)
        return Team(self.arms, scaled, self.grasps)

    def controller(self, mass: float):
        """The allocator for the team at ``mass``, with the scenario's gains and options
        (a baseline's condition numbers off: nothing here reads them)."""
        ctrl = make_controller(self.team(mass), self.allocator, self.kp, self.kd,
                               **self.options)
        if isinstance(ctrl, BaselineController):
            ctrl.conditions = False
        return ctrl

    def _state(self, ctrl, k: int) -> tuple[TeamState, ReferenceSample]:
        ref = self.ref
        q = [ref.q[p][k] for p in self.perm]
        v = [ref.v[p][k] for p in self.perm]
        a = [ref.a[p][k] for p in self.perm]
        state = self._states.get(k)
        if state is None:  # the arms' kinematics: the same at every mass
            state = self._states[k] = TeamState(ctrl.team, q, v)
        return state, ReferenceSample(q, v, a)

    def surely_carried(self, ctrl, mass: float, instants: Sequence[int]) -> np.ndarray | None:
        """Which of ``instants`` ``mass`` surely carries without making their steps
        (:mod:`.capacity_affine`), shape (len,) bool; None when ``ctrl`` is not
        ``mass_linear`` (or :attr:`AFFINE` is off, the scenario's mass is 0, or the
        limit maps' round-off could matter): then every step must be made."""
        if not (self.AFFINE and isinstance(ctrl, BaselineController) and ctrl.mass_linear
                and self.payload.mass > 0 and usable(self.arms, LIMIT_TOL)):
            return None
        if self._affine is None:
            self._affine = AffineTorques(self.arms, len(self.times), self.payload.mass,
                                         UNMET_TOL)
            self._affine_ctrl = self.controller(self.payload.mass)
        table, idx = self._affine, np.asarray(instants, dtype=int)
        for k in table.missing(idx):
            self.evaluations += 1
            ctrl0, k = self._affine_ctrl, int(k)
            state, sample = self._state(ctrl0, k)
            tau0, J, _, F = ctrl0.unclipped(state, sample,
                                            self._step_terms(ctrl0, k, state, sample))
            table.fill(k, tau0, J, F)
        return table.carried(mass, idx)

    def step(self, ctrl, k: int):
        """``allocate`` on reference instant k (state on the reference: feedback zero).

        ``ctrl`` comes from :meth:`controller` (any mass): a baseline's payload-free
        terms at instant k are made once and shared by all of them."""
        self.evaluations += 1
        ctrl.reset()
        if isinstance(ctrl, CompiledCascade):
            Q, V, A = self._flat
            return ctrl.compute(Q[k], V[k], Q[k], V[k], A[k])
        state, sample = self._state(ctrl, k)
        if isinstance(ctrl, BaselineController):
            return ctrl.allocate(state, sample, self._step_terms(ctrl, k, state, sample))
        return ctrl.allocate(state, sample)

    def _step_terms(self, ctrl: BaselineController, k: int, state: TeamState,
                    sample: ReferenceSample) -> StepTerms:
        """Instant k's payload-free terms: the same for every mass of this evaluator."""
        terms = self._terms.get(k)
        if terms is None:
            terms = self._terms[k] = ctrl.step_terms(state, sample)
        return terms

    def step_at(self, ctrl, q: Sequence[np.ndarray], v: Sequence[np.ndarray],
                a: Sequence[np.ndarray]):
        """``allocate`` (after :meth:`Allocator.reset`) with the measured state on an
        arbitrary reference ``(q, v, a)`` (feedback zero), not one of ``ref``'s instants.

        Args:
            ctrl: The allocator (:meth:`controller`).
            q, v, a: Per arm in this evaluator's cascade order, the reference
                configuration (nq_i,), velocity (nv_i,) and acceleration (nv_i,).
        """
        self.evaluations += 1
        ctrl.reset()
        return ctrl.allocate(TeamState(ctrl.team, q, v), ReferenceSample(q, v, a))

    def check_state(self, ctrl, q: Sequence[np.ndarray], v: Sequence[np.ndarray],
                    a: Sequence[np.ndarray], s: float | None = None,
                    limit_scale: float = 1.0) -> Violation | None:
        """One history-free step at an arbitrary reference state: its worst failure
        (``k = -1``, ``t`` NaN, ``s`` as given), or None if it is carried.

        Args:
            ctrl, q, v, a: As :meth:`step_at` (per arm in cascade order).
            s: The path parameter the state belongs to, recorded in the Violation.
            limit_scale: The torque limits are checked scaled by this factor.
        """
        try:
            step = self.step_at(ctrl, q, v, a)
        except InfeasibleAllocation as exc:
            return Violation(-1, math.nan, None, None, "infeasible", float(exc.deficit), s)
        return self.violation(step, -1, limit_scale=limit_scale, s=s)

    def violation(self, step, k: int, *, limit_scale: float = 1.0,
                  s: float | None = None) -> Violation | None:
        """The worst failure of one step, or None if it is carried.

        Args:
            step: The step (:meth:`step`).
            k: Its instant (-1 for a path state: ``t`` is then NaN).
            limit_scale: The torque limits are checked scaled by this factor.
            s: Path parameter recorded in the Violation.
        """
        worst = None
        t = float(self.times[k]) if k >= 0 else math.nan
        # Step.torques and Step.unmet, not Step.arms: a compiled step builds its ArmSteps
        # (condition numbers included) on first access, which costs more than the step.
        torques, unmets = step.torques, step.unmet
        for i, (name, L, lim, joints) in enumerate(self._limits):
            if i < len(unmets):
                unmet = np.abs(L @ unmets[i])
                j = int(unmet.argmax())
                if unmet[j] > UNMET_TOL and (worst is None or unmet[j] > worst.amount):
                    worst = Violation(k, t, name, joints[j], "unmet", float(unmet[j]), s)
            if lim is not None:
                over = np.abs(L @ torques[i]) - limit_scale * lim
                j = int(over.argmax())
                if over[j] > LIMIT_TOL and (worst is None or over[j] > worst.amount):
                    worst = Violation(k, t, name, joints[j], "over limit", float(over[j]), s)
        return worst

    def check(self, mass: float, instants: Sequence[int],
              first: Sequence[int] = ()) -> Violation | None:
        """The first failing instant at ``mass``, or None if every one is carried.

        ``first`` (instants that failed before) are checked before ``instants``.
        Every step is history-free (:meth:`Allocator.reset` before it: no warm
        start from another instant), so the answer does not depend on the order."""
        seen = set(first)
        return self._drive(self.controller(mass), mass,
                           list(first) + [k for k in instants if k not in seen])

    def _drive(self, ctrl, mass: float, instants: Sequence[int]) -> Violation | None:
        sure = self.surely_carried(ctrl, mass, instants)
        if sure is not None:
            instants = [k for k, ok in zip(instants, sure) if not ok]
        for k in instants:
            try:
                step = self.step(ctrl, k)
            except InfeasibleAllocation as exc:
                return Violation(k, float(self.times[k]), None, None, "infeasible",
                                 float(exc.deficit))
            bad = self.violation(step, k)
            if bad is not None:
                return bad
        return None

    def margins(self, mass: float, stop_at_failure: bool = False
                ) -> tuple[Violation | None, np.ndarray]:
        """Every instant at ``mass``: the first failure (None if all carried) and each
        arm's torque margin, ``min_j (limit_j - |L tau|_j) / limit_j``, shape (m, N)
        (NaN for an arm without limits, or where the step failed; with
        ``stop_at_failure``, also after the first failure, where it stops)."""
        ctrl = self.controller(mass)
        n = len(self.times)
        out = np.full((len(self.arms), n), np.nan)
        sure = self.surely_carried(ctrl, mass, range(n))
        first = None
        made = range(n) if sure is None else np.flatnonzero(~sure).tolist()
        for k in made:
            if first is not None and stop_at_failure:
                break
            try:
                step = self.step(ctrl, k)
            except InfeasibleAllocation as exc:
                first = first or Violation(k, float(self.times[k]), None, None, "infeasible",
                                           float(exc.deficit))
                continue
            bad = self.violation(step, k)
            if bad is not None:
                first = first or bad
            for i, arm in enumerate(self.arms):
                if arm.torque_limit is not None:
                    lim = arm.torque_limit
                    out[i, k] = float(np.min((lim - np.abs(arm.limit_map @ step.torques[i]))
                                             / lim))
        if sure is not None:  # the carried steps not made, up to the first failure
            end = first.k + 1 if first is not None and stop_at_failure else n
            idx = np.flatnonzero(sure[:end])
            out[:, idx] = self._affine.margins(mass, idx, len(self.arms))
        return first, out

    def tightest(self, mass: float, k: int) -> tuple[str | None, str | None]:
        """The limited arm and joint closest to their limit at instant k at ``mass``."""
        try:
            step = self.step(self.controller(mass), k)
        except InfeasibleAllocation:
            return None, None
        best, where = math.inf, (None, None)
        for i, arm in enumerate(self.arms):
            if arm.torque_limit is None:
                continue
            margin = (arm.torque_limit - np.abs(arm.limit_map @ step.torques[i])) \
                / arm.torque_limit
            j = int(np.argmin(margin))
            if margin[j] < best:
                best, where = float(margin[j]), (arm.name, self.joints[i][j])
        return where

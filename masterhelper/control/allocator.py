"""The allocator interface and its registry.

An allocator turns one control step's team state and reference into every
arm's joint torques (and the diagnostics the log keeps). Each is a class
derived from :class:`Allocator`, registered by name with
:func:`register_allocator`; the scenario schema, the CLI's ``--allocator``
help, ``compare``, ``capacity`` and the benchmark all read the registry, so a
new allocator is one module with one decorated class::

    from masterhelper.control import Allocator, Option, register_allocator

    @register_allocator
    class Greedy(Allocator):
        name = "greedy"
        summary = "each arm alone, clipped"
        OPTIONS = {"scale": Option(1.0, "extra factor on the payload torque")}

        def allocate(self, state, ref):
            ...  # return a Step

A commanded squeeze (``control.squeeze_N``, :meth:`Allocator.set_squeeze`) is
part of the interface, not of each allocator: the base class builds the
team's virtual linkage, turns the set-point into a grasp-map null-space wrench
(:meth:`masterhelper.model.linkage.VirtualLinkage.squeeze`), and
:meth:`Allocator.apply_squeeze` adds it, as joint torques ``J_i^T s_i``, to what
an allocator's own step function commands *before* its clip. Each allocator
family calls it once around its step (the baselines' split-and-clip, the
cascade's clip-and-hand-on); see :meth:`Allocator.apply_squeeze` for how the
set-point is held where the limits allow and what is reported where not.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import ClassVar

import numpy as np

from ..errors import InvalidValue, close_matches
from ..keys import Key
from ..model.linkage import VirtualLinkage, check_squeeze
from ..model.team import Team
from ..registry import Registry
from .feedback import Feedback
from .kkt import ACTIVE_TOLERANCE, polish
from .state import ReferenceSample, TeamState
from .step import Step

#: The squeeze keeps this fraction of each limit clear, so that solver round-off
#: cannot make a clip of it.
SQUEEZE_LIMIT_MARGIN = 1e-7

#: PROX-QP's accuracy for the squeeze's internal moments, relative to the set-point.
SQUEEZE_QP_ACCURACY = 1e-10



@dataclass(frozen=True)
class Option:
    """One allocator option: its default and meaning (the constructor validates it).

    The README's ``[control.options.<allocator>]`` tables are generated from these.
    """

    default: object
    doc: str

    def as_key(self) -> Key:
        """The option as a documented scenario key (its value is the constructor's to check)."""
        return Key("any", self.default, self.doc)


class Allocator(ABC):
    """Load sharing for a team: torques for every arm from one step's state and reference.

    Args:
        team: The team; ``team.arms[0]`` is the master.
        kp: Position gains [1/s^2], a number or one per arm.
        kd: Velocity gains [1/s], a number or one per arm.
        feedback: The feedback law (PD on ``kp``, ``kd`` if None); robust variants
            pass theirs.
        **options: The allocator's options, names from :attr:`OPTIONS`.
    """

    #: Registry name (``control.allocator`` in a scenario).
    name: ClassVar[str] = ""
    #: One line for ``--help`` and the README.
    summary: ClassVar[str] = ""
    #: Options the constructor accepts besides team, gains and feedback.
    OPTIONS: ClassVar[dict[str, Option]] = {}

    def __init__(self, team: Team, kp: float | Sequence[float] = 100.0,
                 kd: float | Sequence[float] = 20.0, *, feedback: Feedback | None = None):
        self.team = team
        self.feedback = feedback if feedback is not None else Feedback(team, kp, kd)
        self.kp, self.kd = self.feedback.kp, self.feedback.kd
        #: The commanded squeeze, one tension per linkage member [N], or None.
        self.squeeze_set: np.ndarray | None = None
        #: How long the squeeze's joint torques are held [s] (the control period;
        #: 0: computed for the instant of the state only).
        self.squeeze_hold = 0.0
        self._linkage: VirtualLinkage | None = None
        self._squeeze_F: np.ndarray | None = None
        self._squeeze_free: np.ndarray | None = None

    # ------------------------------------------------------------ squeeze
    @property
    def linkage(self) -> VirtualLinkage:
        """The team's virtual linkage (built on first use).

        Raises:
            DegenerateLinkage, CoincidentGrasps: grasps without a linkage.
        """
        if self._linkage is None:
            self._linkage = VirtualLinkage.of(self.team)
        return self._linkage

    def set_squeeze(self, squeeze_N) -> None:
        """Command a squeeze: tensions added along the linkage members to every step.

        Args:
            squeeze_N: One tension for every member, or one per member
                (:attr:`VirtualLinkage.members` order) [N]; negative squeezes.
                None or all zeros: no squeeze (the allocator's arithmetic is
                then exactly that without this call).

        Raises:
            InvalidValue: a bad set-point (field ``control.squeeze_N``).
        """
        if squeeze_N is None:
            self.squeeze_set = self._squeeze_F = self._squeeze_free = None
            return
        link = self.linkage
        t = check_squeeze(squeeze_N, link.n_members)
        if not np.any(t):
            self.squeeze_set = self._squeeze_F = self._squeeze_free = None
            return
        self.squeeze_set = t
        #: Pure member forces with these tensions, (m, dim) in T_i.
        self._squeeze_F = link.squeeze_wrenches(t)
        # The internal moments and normal forces: the null-space directions the
        # squeeze may add to keep clear of saturated coordinates, (n_free, m, dim).
        n_fixed = link.dim + link.n_members
        free = link.inverse[:, n_fixed:]
        self._squeeze_free = free.T.reshape(free.shape[1], link.m, link.dim)

    def squeeze_wrenches(self, J: Sequence[np.ndarray],
                         plain: Step | None = None) -> np.ndarray:
        """The squeeze's wrenches, kept clear of the limits where the limits allow.

        Without a step (or when the pure member forces fit) these are the pure
        member forces of the set-point (:meth:`VirtualLinkage.squeeze`). Otherwise
        internal moments (and, for coplanar 6-D teams, normal forces) ``z`` are
        added, the least ``|z|`` (PROX-QP) such that the squeeze's torque is zero
        on every coordinate ``plain`` clipped and keeps every other limited
        coordinate within its limit. Then no clip takes any of the squeeze, and
        the clips and deficits of ``plain`` are unchanged (so is whatever the
        cascade handed on): the tensions are the set-point, the internal moments
        pay for it. If no such ``z`` exists, the pure member forces are used and
        the clips take what they take. (Spreading the squeeze's torque over the
        clipped coordinates instead was tried on ``ur5_ring``: the least-squares
        ``z`` grew to kN m and, handed on down the cascade, saturated every arm.)

        Args:
            J: Per arm, task rows of the LOCAL tool Jacobian, shape (dim, nv_i).
            plain: The allocator's step without the squeeze (its ``required``
                torques and ``saturated`` coordinates), or None.

        Returns:
            Each arm's squeeze wrench on the object at its tool, in T_i, shape (m, dim).
        """
        F, E = self._squeeze_F, self._squeeze_free
        if plain is None or E is None or not E.shape[0]:
            return F
        eq_A, eq_b, in_A, lo, hi = [], [], [], [], []
        fits = True
        for i, arm in enumerate(self.team.arms):
            if arm.torque_limit is None:
                continue
            A = arm.limit_map @ J[i].T                       # (nv, dim): wrench -> limit coords
            base = plain.arms[i].required @ arm.limit_map.T   # plain required, limit coords
            sat = np.asarray(plain.arms[i].saturated, bool)
            lim = arm.torque_limit * (1.0 - SQUEEZE_LIMIT_MARGIN)
            Az, AF = A @ E[:, i].T, A @ F[i]                  # (nv, n_free), (nv,)
            if sat.any():
                eq_A.append(Az[sat])
                eq_b.append(-AF[sat])
                fits = False
            free = ~sat
            if free.any():
                in_A.append(Az[free])
                lo.append(-lim[free] - base[free] - AF[free])
                hi.append(lim[free] - base[free] - AF[free])
                fits = fits and bool(np.all(lo[-1] <= 0.0) and np.all(hi[-1] >= 0.0))
        if fits:
            return F
        z = _least_z(eq_A, eq_b, in_A, lo, hi, E.shape[0],
                     scale=max(1.0, float(np.abs(F).max())))
        return F + np.tensordot(z, E, axes=1)

    def apply_squeeze(self, J: Sequence[np.ndarray],
                      run: Callable[[list[np.ndarray] | None], Step],
                      state: TeamState | None = None) -> Step:
        """An allocator's step with the commanded squeeze in it.

        ``run(extra)`` is the allocator's own step with ``extra[i]`` joint torques
        added to arm i's required torque before its clip (None: no squeeze). The
        squeeze enters every allocator in the same place, so the clip and
        whatever the allocator does with a clipped deficit (the cascade hands it
        on as a wrench at the next tool; the baselines report it unmet) apply to
        it as to the rest of the command:

        1. a first pass without the squeeze gives the required torques and the
           clipped coordinates;
        2. the squeeze wrenches are chosen clear of the limits
           (:meth:`squeeze_wrenches`) and added as ``J_i^T s_i``; the step runs again.

        Where the limits allow, the squeeze then costs no clipped coordinate and
        takes none past its limit: the clips, deficits and hand-ons are those of
        step 1, and the closed chain's tensions move by exactly the set-point.
        Where they do not, a clip takes part of it: in the cascade that part is
        handed on as a wrench (the resultant, hence the object's motion, is kept
        and the tension gives way), at the last arm it is unmet, and in the
        baselines it is unmet. :attr:`Step.squeeze` reports the tension the
        applied torques realize either way.

        Args:
            J: Per arm, task rows of the LOCAL tool Jacobian, shape (dim, nv_i).
            run: The allocator's step, as above.
            state: The step's state; with :attr:`squeeze_hold` > 0 the squeeze's
                torques use each tool Jacobian predicted to the middle of the hold.

        Returns:
            The second pass's step, with :attr:`Step.squeeze` set (the first pass's,
            unchanged, without a squeeze).
        """
        if self._squeeze_F is None:
            return run(None)
        plain = run(None)
        # Joint torques held over a control period while the arms move: J^T s at the
        # period's middle (J + J̇ h/2) keeps the mean tool wrench at s to first order.
        J_held = J if state is None or not self.squeeze_hold else [
            J[i] + 0.5 * self.squeeze_hold * state.task_jacobian_rate(i)
            for i in range(self.team.m)]
        S = self.squeeze_wrenches(J_held, plain)
        step = run([J_held[i].T @ S[i] for i in range(self.team.m)])
        # Realized over the hold: the torque changes through the same Jacobians.
        step.squeeze = self.realized_squeeze(J_held, step, plain)
        return step

    def realized_squeeze(self, J: Sequence[np.ndarray], step: Step, plain: Step) -> np.ndarray:
        """Tension the squeezed step's applied torques add to the plain step's.

        Arm i's torque change ``tau_i - tau_plain_i`` is a change of its wrench on
        the object of ``J_i^T``'s least-squares inverse applied to it (exact for
        a full-rank square J); the linkage's tensions of those wrench changes are
        what the squeeze realizes, and equal the set-point where nothing of it was
        clipped.

        Returns:
            Shape (n_members,) [N].
        """
        dF = np.stack([np.linalg.lstsq(J[i].T, a.tau - b.tau, rcond=None)[0]
                       for i, (a, b) in enumerate(zip(step.arms, plain.arms))])
        return self.linkage.decompose(dF).tensions

    @classmethod
    def create(cls, team: Team, kp=100.0, kd=20.0, *, feedback: Feedback | None = None,
               **options) -> Allocator:
        """The allocator for this team: ``cls(...)``, or an equal faster variant that a
        class chooses by the team's size (the cascade does)."""
        return cls(team, kp, kd, feedback=feedback, **options)

    @property
    def allocator(self) -> str:
        """The registry name (kept for callers of the first version)."""
        return self.name

    def feedback_acceleration(self, i: int, q, v, q_d, v_d, a_d) -> np.ndarray:
        """Arm i's feedback reference acceleration, shape (nv_i,)."""
        return self.feedback.acceleration(i, q, v, q_d, v_d, a_d)

    def reset(self) -> None:
        """Forget what earlier steps left behind (a solver's warm start), so the next
        step is computed as the first one is. Allocators without memory do nothing."""
        return None

    @abstractmethod
    def allocate(self, state: TeamState, ref: ReferenceSample) -> Step:
        """One control step.

        Args:
            state: The measured state (and its kinematics, computed once).
            ref: Each arm's reference at this instant.

        Returns:
            The applied torques and their diagnostics.

        Raises:
            InfeasibleAllocation: the allocator found no split within the limits
                (those that report it rather than clip).
        """

    def compute(self, q: Sequence[np.ndarray], v: Sequence[np.ndarray],
                q_d: Sequence[np.ndarray], v_d: Sequence[np.ndarray],
                a_d: Sequence[np.ndarray]) -> Step:
        """:meth:`allocate` from per-arm lists (cascade order): measured ``q`` (nq_i,),
        ``v`` (nv_i,) and the reference ``q_d``, ``v_d``, ``a_d``."""
        return self.allocate(TeamState(self.team, q, v), ReferenceSample(q_d, v_d, a_d))


#: Registered allocator classes by name, in registration order.
REGISTRY: Registry[Allocator] = Registry("allocator", "control.allocator")


def register_allocator(cls: type[Allocator]) -> type[Allocator]:
    """Class decorator: make ``cls`` available under ``cls.name`` everywhere.

    Raises:
        DuplicateName: another allocator holds the name.
    """
    return REGISTRY.register(cls)


def allocator_names() -> tuple[str, ...]:
    """Every registered allocator's name."""
    return REGISTRY.names()


def allocator_class(name: str) -> type[Allocator]:
    """The class registered as ``name``.

    Raises:
        InvalidValue: no such allocator (with the closest names).
    """
    return REGISTRY.lookup(name, "allocator")


def check_options(name: str, options: dict) -> None:
    """Fail on an option the allocator does not take (values are its constructor's job).

    Raises:
        InvalidValue: unknown option, naming the close matches.
    """
    allowed = tuple(allocator_class(name).OPTIONS)
    for key in options:
        if key not in allowed:
            hint = close_matches(key, allowed)
            sug = f"did you mean {hint[0]!r}?" if hint else f"expected one of {allowed}"
            raise InvalidValue(f"allocator {name!r} option", key,
                               f"unknown option; {sug}" if allowed else
                               "this allocator takes no options")


#: Compiled variants by allocator name: ``factory(name, team, kp, kd, feedback=...,
#: **options)`` returning the variant, or None where it does not implement the
#: request (:func:`register_compiled`).
COMPILED: dict[str, Callable[..., Allocator | None]] = {}


def register_compiled(*names: str):
    """Decorator: ``factory`` builds the compiled variant of the allocators ``names``,
    equal to each one's reference to 1e-10, which :func:`make_controller` returns
    unless asked for the reference (option ``reference = true``)."""
    def register(factory: Callable[..., Allocator | None]):
        for name in names:
            allocator_class(name)  # a registered allocator
            if name in COMPILED:
                raise InvalidValue("compiled variant", name, "already registered")
            COMPILED[name] = factory
        return factory

    return register


def make_controller(team: Team, allocator: str = "master-helper",
                    kp: float | Sequence[float] = 100.0, kd: float | Sequence[float] = 20.0,
                    *, feedback: Feedback | None = None, squeeze_N=None,
                    squeeze_hold: float = 0.0,
                    **options) -> Allocator:
    """The registered allocator ``allocator`` for the team: its compiled variant
    (:func:`register_compiled`) where there is one that implements the request,
    else the allocator's own class.

    Args:
        team: The team.
        allocator: A registered name (:func:`allocator_names`).
        kp: Position gains [1/s^2], a number or one per arm.
        kd: Velocity gains [1/s], a number or one per arm.
        feedback: The feedback law; PD on ``kp``, ``kd`` if None.
        squeeze_N: The commanded squeeze (:meth:`Allocator.set_squeeze`), or None.
        squeeze_hold: How long its torques are held [s] (the control period), see
            :attr:`Allocator.squeeze_hold`.
        **options: The allocator's options (its :attr:`Allocator.OPTIONS`);
            ``reference = True`` (where the allocator declares it) asks for its own
            class, never the compiled variant.

    Raises:
        InvalidValue: unknown allocator or option, or a bad option value or squeeze.
    """
    cls = allocator_class(allocator)
    check_options(allocator, options)
    reference = options.pop("reference", False)
    if not isinstance(reference, bool):
        raise InvalidValue("reference", reference, "expected true or false")
    ctrl = None
    if not reference and allocator in COMPILED:
        ctrl = COMPILED[allocator](allocator, team, kp, kd, feedback=feedback, **options)
    if ctrl is None:
        ctrl = cls.create(team, kp, kd, feedback=feedback, **options)
    if squeeze_N is not None:
        ctrl.set_squeeze(squeeze_N)
        ctrl.squeeze_hold = float(squeeze_hold)
    return ctrl


def _least_z(eq_A, eq_b, in_A, lo, hi, n: int, scale: float) -> np.ndarray:
    """``argmin |z|`` s.t. ``A_eq z = b_eq``, ``lo <= A_in z <= hi`` (PROX-QP, in units
    of ``scale``); zero if no z meets them all."""
    # z = scale z': the same constraints on z', right-hand sides divided by scale.
    A = np.vstack(eq_A) if eq_A else np.zeros((0, n))
    b = np.concatenate(eq_b) / scale if eq_b else np.zeros(0)
    C = np.vstack(in_A) if in_A else np.zeros((0, n))
    l = np.concatenate(lo) / scale if lo else np.zeros(0)  # noqa: E741
    u = np.concatenate(hi) / scale if hi else np.zeros(0)
    z = _solve_qp(np.eye(n), np.zeros(n), A, b, C, l, u)
    return np.zeros(n) if z is None else scale * z


def _solve_qp(H, g, A, b, C, l, u) -> np.ndarray | None:  # noqa: E741
    """PROX-QP's ``argmin 1/2 z^T H z + g^T z`` s.t. ``A z = b``, ``l <= C z <= u``,
    or None unless solved and feasible to ``10 x`` :data:`SQUEEZE_QP_ACCURACY`."""
    from proxsuite import proxqp

    n = H.shape[0]
    qp = proxqp.dense.QP(n, A.shape[0], C.shape[0])
    qp.settings.eps_abs = SQUEEZE_QP_ACCURACY
    qp.settings.eps_rel = 0.0
    qp.settings.verbose = False
    qp.init(H, g, A if A.size else None, b if A.size else None,
            C if C.size else None, l if C.size else None, u if C.size else None)
    qp.solve()
    z = qp.results.x.copy()
    if qp.results.info.status != proxqp.QPSolverOutput.PROXQP_SOLVED or \
            not np.all(np.isfinite(z)):
        return None
    # Polished on the active set found: the solution to round-off (unique, H = I),
    # which the compiled step reproduces; the solver's point if the polish fails.
    if C.size:
        Cz, tol_act = C @ z, ACTIVE_TOLERANCE * (1 + np.abs(u - l))
        at_lo, at_hi = np.abs(Cz - l) < tol_act, np.abs(Cz - u) < tol_act
    else:
        at_lo = at_hi = np.zeros(0, bool)
    polished = polish(H, g, A if A.size else None, b if A.size else None,
                      C if C.size else None, l, u, at_hi & ~at_lo, at_lo)
    if polished is not None:
        z = polished
    tol = 10 * SQUEEZE_QP_ACCURACY * max(1.0, float(np.abs(z).max()))
    if A.size and np.abs(A @ z - b).max() > tol:
        return None
    if C.size and (np.any(C @ z < l - tol) or np.any(C @ z > u + tol)):
        return None
    return z

"""The commanded squeeze: the member tension the object feels (``control.squeeze_N``).

Part of the allocator interface, not of each allocator: :class:`Squeezing` is a
base of :class:`~masterhelper.control.allocator.Allocator`. The set-point is one
tension per member of the team's virtual linkage
(:class:`~masterhelper.model.linkage.VirtualLinkage`; negative squeezes), and it
is **absolute**: every allocator's own tension is replaced by it, so the object
feels the set-point whatever the allocator's split would have squeezed by itself.

How, in one step (:meth:`Squeezing.apply_squeeze`):

1. The allocator's plain step (no squeeze) gives each arm's torques. Its wrench
   on the object is what those torques add to the arm's own motion:
   ``f_i = lstsq(J_i^T, tau_i - tau_own_i) + c_i`` (:meth:`Squeezing.own_wrenches`)
   with ``tau_own_i`` the step's ``zero_payload`` torque and ``c_i`` whatever
   object wrench that torque already carries (the cascade's master carries the
   payload: :meth:`Squeezing.carried_wrenches`). The linkage decomposes these
   wrenches into resultant, tensions ``t_own`` and internal moments.
2. The squeeze adds the member forces of ``t_set - t_own`` (grasp-map null
   space, so the resultant and hence the motion are untouched), with the
   internal moments that keep them off every coordinate the plain step clipped
   and within every other limit where the limits allow (:meth:`Squeezing.squeeze_wrenches`,
   a small PROX-QP). The allocator's internal moments are kept: the set-point
   names tensions only.
3. The allocator runs again with ``J_i^T s_i`` added before its clip.

The model's account of the tension, ``t_own`` plus what the second pass's torques
add, is :attr:`Step.squeeze`. It is the controller's, not the plant's: the
summary reports what the plant's own wrenches show
(:func:`masterhelper.app.internal.internal_summary`). Where the plant is not the
model (soft grasps), a loop on the measured wrist wrenches closes the gap
(:mod:`masterhelper.control.squeeze_feedback`, through
:meth:`Squeezing.retarget_squeeze`).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence

import numpy as np
import pinocchio as pin

from ..model.linkage import VirtualLinkage, check_squeeze
from ..model.team import Team
from .kkt import ACTIVE_TOLERANCE, polish
from .state import TeamState
from .step import Step

#: The squeeze keeps this fraction of each limit clear, so that solver round-off
#: cannot make a clip of it.
SQUEEZE_LIMIT_MARGIN = 1e-7

#: PROX-QP's accuracy for the squeeze's internal moments, relative to the set-point;
#: the polish on the active set found then makes the point exact to round-off. Not
#: 1e-10: on ``ur5_pair_box`` at -550 N, 35 of its squeeze QPs (feasible to 3e-10)
#: ran PROX-QP's 10 000 iterations without reaching 1e-10 and the squeeze was dropped
#: there; at 1e-9 each converges in about 10.
SQUEEZE_QP_ACCURACY = 1e-9


def payload_wrench_at_tool(team: Team, model: pin.Model, data: pin.Data) -> np.ndarray:
    """The payload's part of the master's rnea, as the wrench on the object at its tool.

    After ``pin.rnea`` on ``model`` (the master with the payload appended at its
    tool joint, :meth:`Team.augmented_model`, or an estimate of it), the joint's
    body force is linear in its inertia; the payload's share is the joint
    inertia's excess over the arm's own link, ``I_p = I_model - I_arm``
    (dynamic parameters), with ``f_j = I_p a_j + v_j x* (I_p v_j)`` (``a_j``
    rnea's acceleration with gravity, ``data.a_gf``), moved to the tool frame.

    Args:
        team: The team; arm 0 is the master.
        model: The master's augmented model.
        data: Its data, after ``pin.rnea`` at the step's state.

    Returns:
        Wrench on the object at the master's tool, in T_1, task rows, shape (dim,)
        [N; N m].
    """
    arm = team.arms[0]
    j = arm.tool_joint_id
    params = model.inertias[j].toDynamicParameters() - arm.model.inertias[j].toDynamicParameters()
    inertia = pin.Inertia.FromDynamicParameters(params)
    v = data.v[j]
    f = inertia * data.a_gf[j] + inertia.vxiv(v)
    return arm.model.frames[arm.tool_frame_id].placement.actInv(f).vector[team.rows]


class Squeezing:
    """The squeeze part of the allocator interface (module docstring).

    Attributes:
        squeeze_set: The set-point, one tension per linkage member [N], or None.
        squeeze_target: The tensions each step makes the model's: the set-point,
            or what a feedback loop asks (:meth:`retarget_squeeze`) [N].
        squeeze_hold: How long the squeeze's joint torques are held [s] (the
            control period; 0: computed for the instant of the state only).
    """

    team: Team

    def init_squeeze(self) -> None:
        """No squeeze yet (called by the allocator's constructor)."""
        self.squeeze_set: np.ndarray | None = None
        self.squeeze_target: np.ndarray | None = None
        self.squeeze_hold = 0.0
        self._linkage: VirtualLinkage | None = None
        self._squeeze_free: np.ndarray | None = None
        self._model_tensions: np.ndarray | None = None

    @property
    def linkage(self) -> VirtualLinkage:
        """The team's virtual linkage (built on first use).

        Raises:
            DegenerateLinkage, CoincidentGrasps: grasps without a linkage.
        """
        if self._linkage is None:
            self._linkage = VirtualLinkage.of(self.team)
        return self._linkage

    def set_squeeze(self, squeeze_N: float | Sequence[float] | None) -> None:
        """Command a squeeze: every step's member tensions become these.

        Args:
            squeeze_N: One tension for every member, or one per member
                (:attr:`VirtualLinkage.members` order) [N]; negative squeezes;
                0 asks for no tension at all. None, or a team without members: no
                squeeze (the allocator's arithmetic is then exactly that without
                this call).

        Raises:
            InvalidValue: a bad set-point (field ``control.squeeze_N``).
        """
        if squeeze_N is None:
            self.squeeze_set = self.squeeze_target = self._squeeze_free = None
            return
        link = self.linkage
        t = check_squeeze(squeeze_N, link.n_members)
        if not t.size:
            self.squeeze_set = self.squeeze_target = self._squeeze_free = None
            return
        self.squeeze_set = t
        self.squeeze_target = t.copy()
        # The internal moments and normal forces: the null-space directions the
        # squeeze may add to keep clear of saturated coordinates, (n_free, m, dim).
        n_fixed = link.dim + link.n_members
        free = link.inverse[:, n_fixed:]
        self._squeeze_free = free.T.reshape(free.shape[1], link.m, link.dim)

    @property
    def squeeze_free_directions(self) -> np.ndarray | None:
        """The internal moments (and normal forces) the squeeze may add, as unit
        wrench patterns, shape (n_free, m, dim); None without a squeeze."""
        return self._squeeze_free

    def retarget_squeeze(self, tensions: np.ndarray) -> None:
        """The tensions the next steps make the model's (a feedback loop's command).

        Args:
            tensions: One per member, shape (n_members,) [N].
        """
        self.squeeze_target[:] = tensions

    def model_tensions(self) -> np.ndarray | None:
        """The model's tensions of the last squeezed step (:attr:`Step.squeeze`), shape
        (n_members,) [N]; None before one."""
        return self._model_tensions

    # ------------------------------------------------------------ one step
    def carried_wrenches(self, state: TeamState | None) -> np.ndarray | None:
        """Object wrenches the plain step's ``zero_payload`` torques already carry,
        per arm at its tool in T_i, shape (m, dim); None for none (the default)."""
        return None

    def own_wrenches(self, J: Sequence[np.ndarray], step: Step,
                     carried: np.ndarray | None = None) -> np.ndarray:
        """Each arm's wrench on the object that the step's torques make, in the model.

        ``lstsq(J_i^T, tau_i - zero_payload_i)``, plus ``carried`` (what the
        ``zero_payload`` torques already carry: the cascade master's payload).

        Args:
            J: Per arm, task rows of the LOCAL tool Jacobian, shape (dim, nv_i).
            step: A step of this allocator.
            carried: Shape (m, dim), or None.

        Returns:
            At each tool, in T_i, task rows, shape (m, dim) [N; N m].
        """
        F = np.stack([np.linalg.lstsq(J[i].T, a.tau - a.zero_payload, rcond=None)[0]
                      for i, a in enumerate(step.arms)])
        return F if carried is None else F + carried

    def squeeze_wrenches(self, J: Sequence[np.ndarray], plain: Step | None,
                         F: np.ndarray) -> np.ndarray:
        """The squeeze's wrenches, kept clear of the limits where the limits allow.

        Without a step (or when the pure member forces ``F`` fit) these are ``F``.
        Otherwise internal moments (and, for coplanar 6-D teams, normal forces)
        ``z`` are added, the least ``|z|`` (PROX-QP) such that the squeeze's
        torque is zero on every coordinate ``plain`` clipped and keeps every
        other limited coordinate within its limit. Then no clip takes any of the
        squeeze, and the clips and deficits of ``plain`` are unchanged (so is
        whatever the cascade handed on): the tensions are ``F``'s, the internal
        moments pay for it. If no such ``z`` exists, ``F`` is used and the clips
        take what they take. (Spreading the squeeze's torque over the clipped
        coordinates instead was tried on ``ur5_ring``: the least-squares ``z``
        grew to kN m and, handed on down the cascade, saturated every arm.)

        Args:
            J: Per arm, task rows of the LOCAL tool Jacobian, shape (dim, nv_i).
            plain: The allocator's step without the squeeze (its ``required``
                torques and ``saturated`` coordinates), or None.
            F: Pure member forces (:meth:`VirtualLinkage.squeeze_wrenches`), (m, dim).

        Returns:
            Each arm's squeeze wrench on the object at its tool, in T_i, shape (m, dim).
        """
        E = self._squeeze_free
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
        z = least_z(eq_A, eq_b, in_A, lo, hi, E.shape[0],
                    scale=max(1.0, float(np.abs(F).max())))
        return F + np.tensordot(z, E, axes=1)

    def apply_squeeze(self, J: Sequence[np.ndarray],
                      run: Callable[[list[np.ndarray] | None], Step],
                      state: TeamState | None = None) -> Step:
        """An allocator's step with the commanded squeeze in it (module docstring).

        ``run(extra)`` is the allocator's own step with ``extra[i]`` joint torques
        added to arm i's required torque before its clip (None: no squeeze). The
        squeeze enters every allocator in the same place, so the clip and
        whatever the allocator does with a clipped deficit (the cascade hands it
        on as a wrench at the next tool; the baselines report it unmet) apply to
        it as to the rest of the command. Where the limits allow, the second
        pass's clips, deficits and hand-ons are those of the plain pass and the
        model's tensions are :attr:`squeeze_target`; where they do not, a clip
        takes part of it (in the cascade that part is handed on as a wrench: the
        resultant, hence the object's motion, is kept and the tension gives
        way). :attr:`Step.squeeze` is the model's tension either way.

        Args:
            J: Per arm, task rows of the LOCAL tool Jacobian, shape (dim, nv_i).
            run: The allocator's step, as above.
            state: The step's state; with :attr:`squeeze_hold` > 0 the squeeze's
                torques use each tool Jacobian predicted to the middle of the hold.

        Returns:
            The second pass's step, with :attr:`Step.squeeze` set (the first pass's,
            unchanged, without a squeeze).
        """
        if self.squeeze_set is None:
            return run(None)
        plain = run(None)
        link = self.linkage
        t_own = link.decompose(self.own_wrenches(J, plain, self.carried_wrenches(state))).tensions
        F = link.squeeze_wrenches(self.squeeze_target - t_own)
        # Joint torques held over a control period while the arms move: J^T s at the
        # period's middle (J + J̇ h/2) keeps the mean tool wrench at s to first order.
        J_held = J if state is None or not self.squeeze_hold else [
            J[i] + 0.5 * self.squeeze_hold * state.task_jacobian_rate(i)
            for i in range(self.team.m)]
        S = self.squeeze_wrenches(J_held, plain, F)
        step = run([J_held[i].T @ S[i] for i in range(self.team.m)])
        # Over the hold: the torque changes through the same Jacobians.
        step.squeeze = t_own + self.realized_squeeze(J_held, step, plain)
        self._model_tensions = step.squeeze
        return step

    def realized_squeeze(self, J: Sequence[np.ndarray], step: Step, plain: Step) -> np.ndarray:
        """Tension the squeezed step's applied torques add to the plain step's.

        Arm i's torque change ``tau_i - tau_plain_i`` is a change of its wrench on
        the object of ``J_i^T``'s least-squares inverse applied to it (exact for
        a full-rank square J); the linkage's tensions of those wrench changes are
        what the squeeze adds, and equal ``target - t_own`` where nothing of it
        was clipped.

        Returns:
            Shape (n_members,) [N].
        """
        dF = np.stack([np.linalg.lstsq(J[i].T, a.tau - b.tau, rcond=None)[0]
                       for i, (a, b) in enumerate(zip(step.arms, plain.arms))])
        return self.linkage.decompose(dF).tensions


def least_z(eq_A: list[np.ndarray], eq_b: list[np.ndarray], in_A: list[np.ndarray],
            lo: list[np.ndarray], hi: list[np.ndarray], n: int, scale: float) -> np.ndarray:
    """``argmin |z|`` s.t. ``A_eq z = b_eq``, ``lo <= A_in z <= hi`` (PROX-QP, in units
    of ``scale``); zero if no z meets them all."""
    # z = scale z': the same constraints on z', right-hand sides divided by scale.
    A = np.vstack(eq_A) if eq_A else np.zeros((0, n))
    b = np.concatenate(eq_b) / scale if eq_b else np.zeros(0)
    C = np.vstack(in_A) if in_A else np.zeros((0, n))
    l = np.concatenate(lo) / scale if lo else np.zeros(0)  # noqa: E741
    u = np.concatenate(hi) / scale if hi else np.zeros(0)
    z = solve_squeeze_qp(np.eye(n), np.zeros(n), A, b, C, l, u)
    return np.zeros(n) if z is None else scale * z


def solve_squeeze_qp(H: np.ndarray, g: np.ndarray, A: np.ndarray, b: np.ndarray,  # noqa: E741
                     C: np.ndarray, l: np.ndarray, u: np.ndarray) -> np.ndarray | None:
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

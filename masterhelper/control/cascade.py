"""The master–helper torque cascade (Gao & Cheng 1991, Section 5): the reference.

For arms in cascade order 1..m, with feedback references ``a_i``
(:mod:`masterhelper.control.feedback`):

1. master: ``tau_hat_1 = rnea(arm 1 + payload, q_1, q̇_1, a_1)`` (Eq. 22);
2. clip at the limits, ``delta_i = tau_hat_i - clip(tau_hat_i)`` (Eqs. 24-25);
3. hand on: ``f_miss_i = J_i^-T delta_i`` at T_i, moved to the next tool,
   ``tau_tilde_i+1 = J_i+1^T (g_i+1 M g_i).act(f_miss_i)`` (Eqs. 26-28);
4. helper: ``tau_hat_i = rnea(arm i, q_i, q̇_i, a_i) + tau_tilde_i`` (Eq. 17),
   then 2-3 again; the last arm is unclipped (Eq. 29) unless it has limits,
   in which case what it cannot give is reported as unmet.

Clipping happens in the coordinates the arm's limits are stated in
(``Arm.limit_map``); deficits are mapped back to joint torques.

**A commanded squeeze** (``control.squeeze_N``, the member tensions of the
virtual linkage, :mod:`masterhelper.control.squeeze`) enters the cascade as
``J_i^T s_i`` added to every arm's ``tau_hat_i`` *before* its clip, ``s`` a
grasp-map null-space wrench, so it passes through the master's clip and the
hand-on like the rest of the command. A plain pass first gives the cascade's
own wrenches on the object (the master's: the payload it carries,
:func:`~masterhelper.control.squeeze.payload_wrench_at_tool`, less what its clip
hands on; a helper's: what it was handed, less what its own clip hands on) and
which limited coordinates clip; ``s`` has the member forces that replace the
plain pass's tensions by the set-point, and the internal moments (a small
PROX-QP) that make its torque zero on the clipped coordinates and keep every
other one within its limit. Each clip, each deficit and so each handed-on
wrench is then exactly that of the plain cascade, and the model's tensions are
the set-point even while the master is pinned at its limits. Where no internal
moments can do that (the squeeze itself needs more than some arm has), the pure
member forces are commanded: what the master's clip takes of them is handed on
as a wrench at the next tool (the resultant, hence the object's motion, is kept
and the tension gives way), and what the last arm's clip takes is unmet.
``Step.squeeze`` is the model's tension; the summary reports the plant's. The
squeeze's torques are held over the control period, so they use each tool
Jacobian predicted to the period's middle (:attr:`Allocator.squeeze_hold`).

This module is the plain, readable reference implementation; it is what
every faster variant is tested against.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import pinocchio as pin

from ..errors import InvalidValue
from ..model.team import Team
from .allocator import Allocator, Option, register_allocator
from .feedback import Feedback
from .projector import DeficitProjector
from .squeeze import payload_wrench_at_tool
from .state import ReferenceSample, TeamState
from .step import ArmStep, Step, condition_number, singular_condition

#: Condition number of a tool Jacobian's task rows above which the force chain
#: switches from the exact inverse to a damped one.
DEFAULT_MAX_CONDITION = 1e6

#: The cascade's two modes.
MODES = ("master-helper", "master-only")


def transmit(J: np.ndarray, deficit: np.ndarray, max_condition: float = DEFAULT_MAX_CONDITION):
    """Wrench at the tool that costs the arm the torques ``deficit``.

    Solves ``J^T f = deficit`` in the least-squares sense, damped when ``J`` is
    near singular so the result stays finite.

    Args:
        J: Task rows of the LOCAL tool Jacobian, shape (d, nv).
        deficit: Joint torques, shape (nv,) [N m].
        max_condition: Above this condition number of J, damp the inverse.

    Returns:
        ``(f, untransmitted, condition)``: wrench at the tool in its frame, shape (d,);
        the part of ``deficit`` that ``J^T f`` misses, shape (nv,); cond(J).
    """
    # J = U S V^T, so J^T f = V S U^T f; least squares: f = U S^+ V^T deficit.
    U, s, Vt = np.linalg.svd(J, full_matrices=False)
    cond = singular_condition(s)
    if s[0] == 0.0:  # a Jacobian of zeros passes nothing on
        return np.zeros(J.shape[0]), deficit.copy(), cond
    if cond > max_condition:
        # Damping keeps the wrench bounded; the lost part is reported, not hidden.
        lam2 = (s[0] / max_condition) ** 2
        gain = s / (s * s + lam2)
    else:
        gain = 1.0 / s
    f = U @ (gain * (Vt @ deficit))
    return f, deficit - J.T @ f, cond


def clip(arm, required: np.ndarray):
    """Clip joint torques at the arm's limits, in the limits' coordinates.

    Returns:
        ``(tau, deficit, saturated)``: applied joint torques (nv,), ``required - tau``
        (nv,), and which limited coordinates were clipped (nv,) bool.
    """
    if arm.torque_limit is None:
        return required.copy(), np.zeros_like(required), np.zeros(required.shape, bool)
    limited = arm.limit_map @ required
    clipped = np.minimum(np.maximum(limited, -arm.torque_limit), arm.torque_limit)
    saturated = clipped != limited
    # tau from the clipped values themselves, so round-off cannot push it past a limit.
    tau = arm.limit_map_inv @ clipped
    return tau, required - tau, saturated


def _outside(arm, required: np.ndarray) -> bool:
    return bool(np.any(np.abs(arm.limit_map @ required) > arm.torque_limit))


@register_allocator
class MasterHelperController(Allocator):
    """Computed-torque control of a team, torque shared by the master–helper cascade.

    Args:
        team: The team; ``team.arms[0]`` is the master.
        kp: Position gains [1/s^2], a number or one per arm.
        kd: Velocity gains [1/s], a number or one per arm.
        allocator: ``"master-helper"`` (the cascade) or ``"master-only"`` (helpers
            run only their zero-payload control; the master's deficit is dropped).
        max_condition: Condition number above which the force chain damps.
        feedback: The feedback law; PD on ``kp``, ``kd`` if None.
    """

    name = "master-helper"
    summary = "the paper's cascade: the master clips, helpers take what it could not give"
    OPTIONS = {
        "max_condition": Option(DEFAULT_MAX_CONDITION,
                                "tool-Jacobian condition number above which hand-on is damped"),
        "reference": Option(False, "use the plain reference implementation, never the "
                            "compiled one"),
    }

    def __init__(self, team: Team, kp: float | Sequence[float] = 100.0,
                 kd: float | Sequence[float] = 20.0, allocator: str | None = None,
                 max_condition: float = DEFAULT_MAX_CONDITION, *,
                 feedback: Feedback | None = None):
        super().__init__(team, kp, kd, feedback=feedback)
        mode = self.name if allocator is None else allocator
        if mode not in MODES:
            raise InvalidValue("allocator", mode, f"expected one of {MODES}")
        self.mode = mode
        self.max_condition = float(max_condition)
        self.master_model = team.augmented_model(0)
        self.master_data = self.master_model.createData()
        # g_{i+1} M g_i as dual action matrices, task rows: the force chain's links.
        self.chain = [team.reduce(team.tool_to_tool(i, i + 1).toDualActionMatrix())
                      for i in range(team.m - 1)]
        # Redundant limited arms that hand on: projected deficits instead of a clip.
        self.projectors = [
            DeficitProjector(a, team.dim)
            if (mode == "master-helper" and i < team.m - 1 and a.torque_limit is not None
                and a.nv > team.dim) else None
            for i, a in enumerate(team.arms)]

    @property
    def allocator(self) -> str:
        return self.mode

    def own_torque(self, i: int, state: TeamState, a_i: np.ndarray) -> np.ndarray:
        """Arm i's computed torque at ``a_i``: the master's with the payload (Eq. 22),
        a helper's alone (Eq. 17), shape (nv_i,) [N m]."""
        if i == 0:
            return pin.rnea(self.master_model, self.master_data, state.q[0], state.v[0],
                            a_i).copy()
        return self.team.arms[i].inverse_dynamics(state.q[i], state.v[i], a_i)

    def allocate(self, state: TeamState, ref: ReferenceSample) -> Step:
        accelerations = self.feedback.accelerations(state, ref)
        if self.squeeze_set is None:
            return self.cascade(state, accelerations)
        own = [self.own_torque(i, state, a) for i, a in enumerate(accelerations)]
        J = [state.task_jacobian(i) for i in range(self.team.m)]
        return self.apply_squeeze(
            J, lambda extra: self.cascade(state, accelerations, extra, own), state=state)

    def carried_wrenches(self, state: TeamState | None) -> np.ndarray:
        """The master's ``zero_payload`` torque carries the payload (Eq. 22): its
        wrench at the master's tool (from the rnea :meth:`own_torque` just ran),
        zero for the helpers; shape (m, dim)."""
        out = np.zeros((self.team.m, self.team.dim))
        out[0] = payload_wrench_at_tool(self.team, self.master_model, self.master_data)
        return out

    def cascade(self, state: TeamState, accelerations: Sequence[np.ndarray],
                extra: Sequence[np.ndarray] | None = None,
                own_torques: Sequence[np.ndarray] | None = None) -> Step:
        """The cascade at the feedback references ``accelerations`` (per arm, (nv_i,)).

        ``extra[i]`` (the squeeze's ``J_i^T s_i``, :meth:`Allocator.apply_squeeze`)
        is added to arm i's required torque before its clip, so it passes through
        the clip and the hand-on like the rest of the command: what the master
        cannot give of it is handed on as a wrench at the next tool (the object's
        motion is kept, the tension gives way), and so on down to the last arm,
        whose clip is unmet. ``own_torques`` are the arms' :meth:`own_torque`, if
        already computed.
        """
        team = self.team
        steps: list[ArmStep] = []
        unmet: list[np.ndarray] = []
        handed = None
        for i, arm in enumerate(team.arms):
            own = own_torques[i] if own_torques is not None else \
                self.own_torque(i, state, accelerations[i])
            J = state.task_jacobian(i)
            help_ = J.T @ handed if handed is not None else np.zeros(arm.nv)
            required = own + help_
            if extra is not None:
                required = required + extra[i]
            projected = None
            if self.projectors[i] is not None and _outside(arm, required):
                projected = self.projectors[i](J, required)
            if projected is not None:
                tau, deficit, saturated, f_miss = projected
                handed = self.chain[i] @ f_miss
                unmet.append(np.zeros(arm.nv))
                steps.append(ArmStep(tau=tau, required=required, zero_payload=own, help=help_,
                                     deficit=deficit, wrench_missing=f_miss, handed_on=handed,
                                     saturated=saturated, untransmitted=unmet[-1],
                                     condition=condition_number(J)))
                continue
            tau, deficit, saturated = clip(arm, required)
            if self.mode == "master-only" or i == team.m - 1:
                f_miss = np.zeros(team.dim)
                untransmitted = deficit
                cond = condition_number(J)
                handed = None
            else:
                f_miss, untransmitted, cond = transmit(J, deficit, self.max_condition)
                handed = self.chain[i] @ f_miss
            unmet.append(untransmitted)
            steps.append(ArmStep(tau=tau, required=required, zero_payload=own, help=help_,
                                 deficit=deficit, wrench_missing=f_miss,
                                 handed_on=handed if handed is not None else np.zeros(team.dim),
                                 saturated=saturated, untransmitted=untransmitted,
                                 condition=cond))
        return Step(steps, unmet)


@register_allocator
class MasterOnlyController(MasterHelperController):
    """The cascade without hand-on: the master clips and its deficit is dropped (unmet);
    helpers run only their zero-payload control. The paper's comparison case."""

    name = "master-only"
    summary = "the master alone carries the payload; what it cannot give is lost"

    def __init__(self, team: Team, kp: float | Sequence[float] = 100.0,
                 kd: float | Sequence[float] = 20.0, allocator: str | None = None,
                 max_condition: float = DEFAULT_MAX_CONDITION, *,
                 feedback: Feedback | None = None):
        super().__init__(team, kp, kd, allocator or self.name, max_condition,
                         feedback=feedback)

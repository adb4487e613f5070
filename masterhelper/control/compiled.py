"""The master–helper cascade in one compiled call per control step.

:class:`CompiledCascade` computes what
:class:`masterhelper.control.cascade.MasterHelperController` (the readable reference,
the specification) computes, to round-off, in one call into
``masterhelper._cascade``, a C++17 extension on Pinocchio's C++ library (the
``pin`` wheel's own libpinocchio; ``src/README.md`` maps each C++ function to the
Python function that specifies it). The team is taken once, one
``_cascade.ArmSpec`` per arm (:func:`arm_spec`: its ``pin.Model`` as built in
Python, the master's with the payload, its tool frame, gains, limits, limit
maps, whether its deficit is projected, and the force chain's link to the next
arm). Each step then runs, for every arm in cascade order: feedback
(``pin::difference`` for ``q ⊖ q_d``), rnea, the LOCAL tool Jacobian (from the
joint placements rnea has just computed, the arithmetic of
``computeFrameJacobian``), the clip in the limits' coordinates, or for a
redundant limited arm the deficit projection (a PROX-QP through proxsuite's C++
headers, polished on its active set as :func:`masterhelper.control.kkt.polish`
does), the hand-on (``transmit``), and with a commanded squeeze
(:meth:`Allocator.set_squeeze`) the squeeze's second pass (its internal moments
from the same small PROX-QP and polish as the reference's, the Jacobians
predicted over the hold with Pinocchio's Jacobian time variation), and writes
every output into preallocated flat arrays (:class:`FlatStep`).

Two entry points:

* :meth:`CompiledCascade.compute_flat` only fills :attr:`CompiledCascade.out`
  (the same arrays every call): no Python object per arm. The simulator runs it.
* :meth:`CompiledCascade.compute` (and ``allocate``) returns the reference's
  :class:`~masterhelper.control.step.Step` API: a :class:`CompiledStep` holding
  a copy of the flat outputs, whose per-arm :class:`ArmStep` objects are made on
  first access.

Steps routed to the reference (the kernel says why and stops; the reference
computes the step, which is copied into the flat arrays; ``FlatStep.compiled``
is then False and ``FlatStep.routed`` names the reason):

* ``"ill-conditioned"``: a saturated arm hands on through a Jacobian with
  cond > 1e4 (> 1e2 for a non-square one; or > ``max_condition``, where the
  reference damps). There the reference's wrench moves with its SVD's own
  round-off (about ``eps cond^2`` relative for a damped inverse, and arbitrarily
  at an exact singularity), so no other algorithm reproduces it to 1e-10.
* ``"projection"``: a redundant arm's projection QP whose polish is degenerate
  (more active rows than unknowns, or a numerically singular KKT system);
* ``"squeeze"``: the squeeze's QP whose polish fails its checks (the reference
  then keeps the solver's point, known only to its accuracy, 1e-9), or a
  realized tension through an ill-conditioned Jacobian.

Everything else (planar and spatial teams, absolute-angle limits, master-only,
redundant arms, projections, squeezes) runs compiled. The choice of this
variant over the reference is the factory's
(:func:`masterhelper.control.allocator.make_controller`, through
:func:`~masterhelper.control.allocator.register_compiled`).
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from ..errors import InvalidValue, ShapeError
from ..model.team import Team
from ..native import _cascade
from .allocator import register_compiled
from .cascade import DEFAULT_MAX_CONDITION, MasterHelperController
from .feedback import Feedback
from .flat import CompiledStep, FlatStep, flat_layout
from .squeeze import SQUEEZE_LIMIT_MARGIN, SQUEEZE_QP_ACCURACY
from .state import ReferenceSample, TeamState
from .step import Step

_DONE = _cascade.DONE
#: The dtype of a flat state array passed on as it is (compared by identity: the
#: cheap check of :meth:`CompiledCascade._flat`'s fast path).
_FLOAT64 = np.dtype(np.float64)
_ROUTED = {_cascade.PROJECTION: "projection", _cascade.ILL_CONDITIONED: "ill-conditioned",
           _cascade.SQUEEZE: "squeeze"}
def arm_spec(model, arm, kp: float, kd: float, chain: np.ndarray | None,
             projected: bool):
    """The kernel's description of one arm (``_cascade.ArmSpec``).

    Args:
        model: The arm's ``pin.Model`` in the cascade (the master's with the payload).
        arm: The :class:`~masterhelper.model.arm.Arm` (tool frame, limits, limit maps).
        kp, kd: Its gains [1/s^2], [1/s].
        chain: ``g_{i+1}Mg_i`` dual action, task rows (dim, dim); None for the last arm.
        projected: Whether its deficit is projected (a redundant limited arm that hands on).
    """
    spec = _cascade.ArmSpec()
    spec.model = model
    spec.tool_frame = int(arm.tool_frame_id)
    spec.kp, spec.kd = float(kp), float(kd)
    spec.limited = arm.torque_limit is not None
    spec.limit = (np.asarray(arm.torque_limit, float) if arm.torque_limit is not None
                  else np.full(arm.nv, np.inf))
    spec.limit_map = np.asarray(arm.limit_map, float)
    spec.limit_map_inv = np.asarray(arm.limit_map_inv, float)
    spec.projected = bool(projected)
    spec.chain = np.zeros((0, 0)) if chain is None else np.asarray(chain, float)
    return spec


class CompiledCascade(MasterHelperController):
    """Computed-torque control of a team, torque shared by the master–helper cascade,
    one compiled call per step. Same arguments and results as
    :class:`~masterhelper.control.cascade.MasterHelperController`, whose subclass it
    is: the reference validates the arguments and builds the chain, the master's
    model and the projectors, and computes the steps routed to it.

    Args:
        team: The team; ``team.arms[0]`` is the master.
        kp: Position gains [1/s^2], a number or one per arm.
        kd: Velocity gains [1/s], a number or one per arm.
        allocator: ``"master-helper"`` or ``"master-only"``.
        max_condition: Condition number above which the force chain damps.
        feedback: PD feedback (the kernel implements no other).

    Attributes:
        out: The :class:`FlatStep` that :meth:`compute_flat` fills.
        q_slices, v_slices: Arm i's part of the flat configuration and velocity.
    """

    def __init__(self, team: Team, kp: float | Sequence[float] = 100.0,
                 kd: float | Sequence[float] = 20.0, allocator: str | None = None,
                 max_condition: float = DEFAULT_MAX_CONDITION, *,
                 feedback: Feedback | None = None):
        super().__init__(team, kp, kd, allocator, max_condition, feedback=feedback)
        if type(self.feedback) is not Feedback:
            raise InvalidValue("feedback", self.feedback.name,
                               "the compiled cascade implements the PD feedback only")
        arms = team.arms
        models = [self.master_model] + [a.model for a in arms[1:]]
        for model, arm in zip(models, arms):
            if (not model.existFrame(arm.tool_frame)
                    or model.getFrameId(arm.tool_frame) != arm.tool_frame_id):
                raise InvalidValue(f"arm {arm.name!r}.tool_frame", arm.tool_frame,
                                   "tool frame id differs in the cascade's model")
        self.specs = [arm_spec(model, arm, self.kp[i], self.kd[i],
                               self.chain[i] if i + 1 < team.m else None,
                               self.projectors[i] is not None)
                      for i, (model, arm) in enumerate(zip(models, arms))]
        self._kernel = _cascade.Cascade(self.specs, np.ascontiguousarray(team.rows, np.int64),
                                        self.max_condition, self.mode == "master-only")
        self._floor = None
        self.nq, self.nv = self._kernel.nq, self._kernel.nv
        self.q_slices, self.v_slices = [], []
        q0 = v0 = 0
        for a in arms:
            self.q_slices.append(slice(q0, q0 + a.nq))
            self.v_slices.append(slice(v0, v0 + a.nv))
            q0, v0 = q0 + a.nq, v0 + a.nv
        self._bind(0)

    def _bind(self, n_members: int) -> None:
        """Allocate :attr:`out` (with ``n_members`` squeeze tensions) and bind it."""
        team = self.team
        self.layout = flat_layout(self.nv, team.m, team.dim, self._kernel.jacobian_size,
                                  n_members)
        self.out = FlatStep.zeros(self.nv, team.m, team.dim, self._kernel.jacobian_size,
                                  n_members)
        self._kernel.set_outputs(*self.out.arrays())

    # --------------------------------------------------------------- squeeze
    def set_squeeze(self, squeeze_N) -> None:
        """See :meth:`Allocator.set_squeeze`; the kernel computes the squeezed steps."""
        super().set_squeeze(squeeze_N)
        if self.squeeze_set is None:
            self._kernel.clear_squeeze()
            self.out.squeezed = False
            return
        link = self.linkage
        if self.out.squeeze.shape != (link.n_members,):
            self._bind(link.n_members)
        d, t = link.dim, link.n_members
        E = self.squeeze_free_directions
        unit = link.squeeze_wrenches(np.eye(t)).reshape(t, -1)
        master, j = self.team.arms[0], self.team.arms[0].tool_joint_id
        payload = (self.master_model.inertias[j].toDynamicParameters()
                   - master.model.inertias[j].toDynamicParameters())
        self._kernel.set_squeeze(
            np.ascontiguousarray(self.squeeze_target, float), np.ascontiguousarray(unit, float),
            np.ascontiguousarray(E.reshape(E.shape[0], -1), float),
            np.ascontiguousarray(link.matrix[d:d + t], float),
            np.ascontiguousarray(payload, float), SQUEEZE_LIMIT_MARGIN, SQUEEZE_QP_ACCURACY)
        self.out.squeezed = True

    def model_tensions(self) -> np.ndarray | None:
        """See :meth:`Squeezing.model_tensions`: the kernel's (or the routed step's)."""
        return self.out.squeeze if self.out.squeezed else None

    def retarget_squeeze(self, tensions: np.ndarray) -> None:
        """See :meth:`Squeezing.retarget_squeeze`; the kernel's target too."""
        super().retarget_squeeze(tensions)
        self._kernel.retarget(self.squeeze_target)

    # ----------------------------------------------------------------- steps
    def compute_flat(self, q: np.ndarray, v: np.ndarray, q_d: np.ndarray, v_d: np.ndarray,
                     a_d: np.ndarray, condition: bool = False) -> FlatStep:
        """One control step on flat arrays; fills and returns :attr:`out`.

        Args:
            q, q_d: All arms' configurations concatenated in cascade order, (nq,),
                float64, C-contiguous.
            v, v_d, a_d: All arms' joint velocities / accelerations, (nv,) [rad/s, rad/s^2].
            condition: Also compute every arm's ``cond(J)`` exactly (an eigenvalue
                decomposition per arm, about as much as the rest of the step). If
                False, ``out.condition`` is NaN except where a hand-on needed it;
                the hand-on itself is the same either way.

        Returns:
            :attr:`out`, overwritten by every call (copy what you keep).
        """
        status = self._kernel.step(q, v, q_d, v_d, a_d, condition, self.squeeze_hold)
        out = self.out
        if status == _DONE:
            if not out.compiled:
                out.compiled, out.routed = True, ""
            return out
        return self._from_reference(q, v, q_d, v_d, a_d, _ROUTED[status])

    def route(self, q: np.ndarray, v: np.ndarray, q_d: np.ndarray, v_d: np.ndarray,
              a_d: np.ndarray, status: int) -> FlatStep:
        """The step the kernel just declined with ``status`` (not DONE), computed by the
        reference into :attr:`out`, as :meth:`compute_flat` does (the whole-run loop,
        :mod:`masterhelper.sim.compiled_run`, calls it). Arguments as there."""
        return self._from_reference(q, v, q_d, v_d, a_d, _ROUTED[status])

    @property
    def kernel(self):
        """The ``_cascade.Cascade`` that :meth:`compute_flat` steps (bound to :attr:`out`)."""
        return self._kernel

    def compute(self, q: Sequence[np.ndarray] | np.ndarray, v, q_d, v_d, a_d) -> Step:
        """One control step; the reference's :class:`~masterhelper.control.step.Step`.

        Args:
            q, v: Per arm (cascade order), measured configuration (nq_i,) and
                joint velocity (nv_i,); or flat arrays as in :meth:`compute_flat`.
            q_d, v_d, a_d: Per arm (or flat), the reference.

        Returns:
            The applied torques and their diagnostics, as the reference computes
            them (a :class:`CompiledStep`).
        """
        nq, nv = self.nq, self.nv
        return self.step_from(self.compute_flat(self._flat(q, nq), self._flat(v, nv),
                                                self._flat(q_d, nq), self._flat(v_d, nv),
                                                self._flat(a_d, nv)))

    def allocate(self, state: TeamState, ref: ReferenceSample) -> Step:
        return self.compute(state.q, state.v, ref.q, ref.v, ref.a)

    def step_from(self, flat: FlatStep) -> CompiledStep:
        """A :class:`~masterhelper.control.step.Step` from flat outputs (copied)."""
        return CompiledStep(self.layout, self.v_slices, self.team.dim, flat.buffer.copy(),
                            flat.saturated.copy(), flat.squeezed)

    def floor(self, q: np.ndarray, v: np.ndarray, a: np.ndarray) -> float:
        """Benchmark floor: per arm one rnea and one ``computeFrameJacobian`` (LOCAL)
        in a C++ loop (``src/floor.cpp``), on flat arrays (as :meth:`compute_flat`).
        Returns a checksum."""
        if self._floor is None:
            self._floor = _cascade.Floor(self.specs)
        return self._floor(q, v, a)

    # -------------------------------------------------------------- internals
    @staticmethod
    def _flat(x, n: int) -> np.ndarray:
        if type(x) is np.ndarray and x.dtype is _FLOAT64 and x.shape == (n,) \
                and x.flags.c_contiguous:
            return x
        if isinstance(x, np.ndarray) and x.ndim == 1:
            arr = np.ascontiguousarray(x, float)
        else:
            arr = np.ascontiguousarray(np.concatenate([np.asarray(p, float).reshape(-1)
                                                       for p in x]))
        if arr.shape != (n,):
            raise ShapeError("state", (n,), arr.shape)
        return arr

    def _from_reference(self, q, v, q_d, v_d, a_d, reason: str) -> FlatStep:
        split_q = lambda x: [x[s] for s in self.q_slices]  # noqa: E731
        split_v = lambda x: [x[s] for s in self.v_slices]  # noqa: E731
        step = MasterHelperController.allocate(
            self, TeamState(self.team, split_q(q), split_v(v)),
            ReferenceSample(split_q(q_d), split_v(v_d), split_v(a_d)))
        out = self.out
        for i, (s, a) in enumerate(zip(self.v_slices, step.arms)):
            out.tau[s], out.required[s], out.zero_payload[s] = a.tau, a.required, a.zero_payload
            out.help[s], out.deficit[s], out.saturated[s] = a.help, a.deficit, a.saturated
            out.untransmitted[s] = step.unmet[i]
            out.wrench_missing[i], out.handed_on[i] = a.wrench_missing, a.handed_on
            out.condition[i] = a.condition
        if step.squeeze is not None:
            out.squeeze[:] = step.squeeze
        out.compiled, out.routed = False, reason
        return out


@register_compiled("master-helper", "master-only")
def compiled_cascade(name: str, team: Team, kp, kd, *, feedback: Feedback | None = None,
                     **options) -> CompiledCascade | None:
    """The compiled variant of the cascade allocator ``name``, or None where the
    kernel does not implement the request (a feedback other than PD: sliding)."""
    if feedback is not None and type(feedback) is not Feedback:
        return None
    return CompiledCascade(team, kp, kd, name, feedback=feedback, **options)


__all__ = ["CompiledCascade", "CompiledStep", "FlatStep", "arm_spec", "compiled_cascade"]

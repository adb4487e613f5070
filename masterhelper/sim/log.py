"""What a run records: one row per control step, preallocated and trimmed at the end."""

from __future__ import annotations

import weakref
from dataclasses import dataclass, field

import numpy as np

from ..control.step import Step
from ..errors import CoincidentGrasps, DegenerateLinkage
from ..model.linkage import VirtualLinkage
from ..model.team import Team


def load_share_norms(team: Team, wrenches: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Largest departure from equal load shares, force [N] and torque [N m], over
    the arms (:meth:`Team.internal_wrench`: each arm's wrench at O minus an equal
    share of the net; it counts unequal sharing, not squeezing).

    Args:
        wrenches: Shape (..., m, dim), e.g. a log's (N, m, dim).

    Returns:
        ``(force, torque)``, each of shape ``wrenches.shape[:-2]``.
    """
    internal = team.internal_wrench(wrenches)
    return (np.linalg.norm(internal[..., team.force_rows], axis=-1).max(axis=-1),
            np.linalg.norm(internal[..., team.torque_rows], axis=-1).max(axis=-1))


#: Each team's virtual linkage, made on first use: a team's grasps are fixed when it
#: is made (as its ``grasp_duals``), and every run's Recorder asks for it.
_LINKAGES: weakref.WeakKeyDictionary = weakref.WeakKeyDictionary()


def team_linkage(team: Team) -> VirtualLinkage | None:
    """The team's virtual linkage, or None for grasps that have none (three or
    more on one line, or two that coincide): such teams log no tensions."""
    if team not in _LINKAGES:
        try:
            _LINKAGES[team] = VirtualLinkage.of(team)
        except (DegenerateLinkage, CoincidentGrasps):
            _LINKAGES[team] = None
    return _LINKAGES[team]


@dataclass
class Log:
    """What a run recorded, one row per control step (N rows).

    Per-arm arrays are lists in cascade order. Torques are joint torques [N m]
    unless named ``*_limited`` (the coordinates the arm's limits use).
    ``force_imbalance`` / ``torque_imbalance`` are :func:`load_share_norms` per step.
    """

    t: np.ndarray
    q: list
    v: list
    q_d: list
    tau: list
    required: list
    zero_payload: list
    deficit: list
    tau_limited: list
    required_limited: list
    saturated: list
    position_error: np.ndarray
    orientation_error: np.ndarray
    residual_position: np.ndarray
    residual_orientation: np.ndarray
    wrenches: np.ndarray
    force_imbalance: np.ndarray
    torque_imbalance: np.ndarray
    unmet: np.ndarray
    object_poses: np.ndarray
    complete: bool = True
    stop_reason: str = ""
    #: Wall time spent in the controller's compute() over the run [s].
    controller_seconds: float = 0.0
    #: Per arm, the joint torques the plant reports it applied (its mean over the
    #: step; MuJoCo reads them back from its actuators), shape (N, nv_i) [N m].
    applied: list = field(default_factory=list)
    #: Virtual-linkage member tensions of ``wrenches``, (N, n_members) [N],
    #: positive pulling the grasps apart (:mod:`masterhelper.model.linkage`).
    tensions: np.ndarray | None = None
    #: Per step, the model's tension with the commanded squeeze (:attr:`Step.squeeze`,
    #: the controller's account; the plant's is ``tensions``), (N, n_members) [N];
    #: zeros without a squeeze.
    squeeze: np.ndarray | None = None
    #: Member names, e.g. ``"master-helper"``, in the columns' order.
    members: list = field(default_factory=list)
    #: ``{"steps", "routed", "routed_reasons"}``: control steps the compiled cascade
    #: (or the compiled qp's split) computed (0 for another allocator), how many of
    #: them its Python reference computed instead, and why (reason -> count); None
    #: for a log not from a run.
    compiled: dict | None = None
    #: Per arm, :attr:`ArmStep.handed_on`: the wrench arm i hands on, at the next
    #: arm's tool in T_i+1, task rows, shape (N, dim) [N; N m] (zeros for the last arm).
    handed_on: list = field(default_factory=list)
    #: The object's pose error ``log6(ref^-1 pose)`` (LOCAL, [linear; angular]) that
    #: ``position_error`` / ``orientation_error`` are the norms of, shape (N, 6) [m; rad].
    object_error: np.ndarray | None = None
    #: Sensor readings next to their truths (``sensor/<name>/reading``, ``/true``) and
    #: the object feedback's error and correction (``object_feedback/...``), by name,
    #: one row per step (:mod:`masterhelper.sim.sensors`); empty without them.
    sensors: dict = field(default_factory=dict)
    #: Per arm, the joint torques no arm supplied (:attr:`Step.unmet`), shape (N, nv_i)
    #: [N m] (joint coordinates); ``unmet`` is their norm per step.
    unmet_by_arm: list = field(default_factory=list)
    #: What the run's reference source logged, by name, one row per step
    #: (:meth:`~masterhelper.sim.reference_source.ReferenceSource.arrays`: online time
    #: scaling's ``time_scaling/s``, ``/ds``, ``/dds``); empty for a planned reference.
    timing: dict = field(default_factory=dict)


class Recorder:
    """Preallocated per-step arrays, all arms' joints side by side (cascade order);
    split per arm and trimmed when the run ends (:meth:`finish`).

    A step is recorded from flat arrays (:meth:`add_flat`, what the compiled
    cascade's :class:`~masterhelper.control.compiled.FlatStep` holds) or from a
    :class:`~masterhelper.control.step.Step` (:meth:`add`), with the same result.
    """

    def __init__(self, team: Team, N: int):
        self.team = team
        m = team.m
        nq = sum(a.nq for a in team.arms)
        nv = sum(a.nv for a in team.arms)
        self.q_slices, self.v_slices = [], []
        q0 = v0 = 0
        for a in team.arms:
            self.q_slices.append(slice(q0, q0 + a.nq))
            self.v_slices.append(slice(v0, v0 + a.nv))
            q0, v0 = q0 + a.nq, v0 + a.nv
        z = np.zeros
        self.t = z(N)
        self.q, self.q_d = z((N, nq)), z((N, nq))
        self.v, self.tau, self.applied = z((N, nv)), z((N, nv)), z((N, nv))
        self.required, self.zero_payload, self.deficit = z((N, nv)), z((N, nv)), z((N, nv))
        self.untransmitted = z((N, nv))
        self.saturated = z((N, nv), bool)
        self.handed_on = z((N, m, team.dim))
        self.err = z((N, 6))
        self.pos_err, self.rot_err = z(N), z(N)
        self.res_p, self.res_r = z(N), z(N)
        self.wrenches = z((N, m, team.dim))
        self.poses = z((N, 4, 4))
        self.linkage = team_linkage(team)
        n_members = self.linkage.n_members if self.linkage is not None else 0
        self.squeeze = z((N, n_members))
        self.filled = 0

    def add_flat(self, k: int, t: float, q: np.ndarray, v: np.ndarray, q_d: np.ndarray,
                 out, err: np.ndarray, res_p: float, res_r: float, wrenches: np.ndarray,
                 pose, applied: np.ndarray) -> None:
        """Row k from flat arrays: the measured ``q`` (nq,), ``v`` (nv,), the reference
        ``q_d`` (nq,), the controller's outputs ``out`` (``tau``, ``required``,
        ``zero_payload``, ``deficit``, ``saturated``, ``untransmitted`` (nv,), and
        ``squeeze`` (n_members,) if ``out.squeezed``), and the plant's ``applied``
        torques (nv,)."""
        self.t[k] = t
        self.q[k], self.v[k], self.q_d[k] = q, v, q_d
        self.tau[k], self.required[k] = out.tau, out.required
        self.zero_payload[k], self.deficit[k] = out.zero_payload, out.deficit
        self.untransmitted[k], self.saturated[k] = out.untransmitted, out.saturated
        self.handed_on[k] = out.handed_on
        self.applied[k] = applied
        if out.squeezed:
            self.squeeze[k] = out.squeeze
        self._add_common(k, err, res_p, res_r, wrenches, pose)

    def add(self, k, t, qs, vs, q_d, step: Step, err, res_p, res_r, wrenches, pose, applied):
        """Row k from per-arm lists and a :class:`~masterhelper.control.step.Step`."""
        self.t[k] = t
        cat = np.concatenate
        self.q[k], self.v[k], self.q_d[k] = cat(qs), cat(vs), cat(q_d)
        arms = step.arms
        self.tau[k] = cat([s.tau for s in arms])
        self.required[k] = cat([s.required for s in arms])
        self.zero_payload[k] = cat([s.zero_payload for s in arms])
        self.deficit[k] = cat([s.deficit for s in arms])
        self.saturated[k] = cat([s.saturated for s in arms])
        self.handed_on[k] = [s.handed_on for s in arms]
        self.untransmitted[k] = cat(step.unmet)
        self.applied[k] = cat(applied)
        if step.squeeze is not None:
            self.squeeze[k] = step.squeeze
        self._add_common(k, err, res_p, res_r, wrenches, pose)

    def _add_common(self, k, err, res_p, res_r, wrenches, pose) -> None:
        self.err[k] = err
        self.pos_err[k] = np.linalg.norm(err[:3])
        self.rot_err[k] = np.linalg.norm(err[3:])
        self.res_p[k], self.res_r[k] = res_p, res_r
        self.wrenches[k] = wrenches
        self.poses[k] = pose.homogeneous
        self.filled = k + 1

    def _per_arm(self, x: np.ndarray, slices, n: int) -> list[np.ndarray]:
        return [np.ascontiguousarray(x[:n, s]) for s in slices]

    def _unmet(self, n: int) -> np.ndarray:
        """:attr:`Step.unmet_norm` of every row: sqrt of the sum over arms of u_i . u_i."""
        total = np.zeros(n)
        for s in self.v_slices:
            u = self.untransmitted[:n, s]
            total += np.einsum("ij,ij->i", u, u)
        return np.sqrt(total)

    def finish(self, n: int, complete: bool, stop_reason: str) -> Log:
        # Load-share norms of every row at once (not per step in the control loop).
        fi, ti = load_share_norms(self.team, self.wrenches[:n])
        qs, vs = self.q_slices, self.v_slices
        tau, required = self._per_arm(self.tau, vs, n), self._per_arm(self.required, vs, n)
        arms = self.team.arms
        return Log(t=self.t[:n], q=self._per_arm(self.q, qs, n), v=self._per_arm(self.v, vs, n),
                   q_d=self._per_arm(self.q_d, qs, n), tau=tau,
                   applied=self._per_arm(self.applied, vs, n), required=required,
                   zero_payload=self._per_arm(self.zero_payload, vs, n),
                   deficit=self._per_arm(self.deficit, vs, n),
                   tau_limited=[x @ a.limit_map.T for a, x in zip(arms, tau)],
                   required_limited=[x @ a.limit_map.T for a, x in zip(arms, required)],
                   saturated=self._per_arm(self.saturated, vs, n),
                   position_error=self.pos_err[:n],
                   orientation_error=self.rot_err[:n], residual_position=self.res_p[:n],
                   residual_orientation=self.res_r[:n], wrenches=self.wrenches[:n],
                   force_imbalance=fi, torque_imbalance=ti,
                   unmet=self._unmet(n), object_poses=self.poses[:n], complete=complete,
                   stop_reason=stop_reason, tensions=self._tensions(n),
                   squeeze=self.squeeze[:n], members=self._members(),
                   handed_on=[np.ascontiguousarray(self.handed_on[:n, i])
                              for i in range(self.team.m)],
                   object_error=self.err[:n],
                   unmet_by_arm=self._per_arm(self.untransmitted, vs, n))

    def _tensions(self, n: int) -> np.ndarray:
        if self.linkage is None:
            return np.zeros((n, 0))
        return self.linkage.decompose(self.wrenches[:n]).tensions

    def _members(self) -> list[str]:
        if self.linkage is None:
            return []
        return self.linkage.member_labels([a.name for a in self.team.arms])

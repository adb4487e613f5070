"""What a run records: one row per control step, preallocated and trimmed at the end."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ..control.step import Step
from ..errors import CoincidentGrasps, DegenerateLinkage
from ..model.linkage import VirtualLinkage
from ..model.team import Team


def load_share_norms(team: Team, wrenches: np.ndarray) -> tuple[float, float]:
    """Largest departure from equal load shares, force [N] and torque [N m], over
    the arms (:meth:`Team.internal_wrench`: each arm's wrench at O minus an equal
    share of the net; it counts unequal sharing, not squeezing)."""
    internal = team.internal_wrench(wrenches)
    return (float(np.linalg.norm(internal[:, team.force_rows], axis=1).max()),
            float(np.linalg.norm(internal[:, team.torque_rows], axis=1).max()))


def team_linkage(team: Team) -> VirtualLinkage | None:
    """The team's virtual linkage, or None for grasps that have none (three or
    more on one line, or two that coincide): such teams log no tensions."""
    try:
        return VirtualLinkage.of(team)
    except (DegenerateLinkage, CoincidentGrasps):
        return None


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
    #: Per step, the tension the commanded squeeze realized (:attr:`Step.squeeze`),
    #: (N, n_members) [N]; zeros without a squeeze.
    squeeze: np.ndarray | None = None
    #: Member names, e.g. ``"master-helper"``, in the columns' order.
    members: list = field(default_factory=list)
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


class Recorder:
    """Preallocated per-step arrays; trimmed when the run ends."""

    def __init__(self, team: Team, N: int):
        self.team = team
        m = team.m
        nq = [a.nq for a in team.arms]
        nv = [a.nv for a in team.arms]
        z = np.zeros
        self.t = z(N)
        self.q = [z((N, n)) for n in nq]
        self.v = [z((N, n)) for n in nv]
        self.q_d = [z((N, n)) for n in nq]
        self.tau = [z((N, n)) for n in nv]
        self.applied = [z((N, n)) for n in nv]
        self.required = [z((N, n)) for n in nv]
        self.zero_payload = [z((N, n)) for n in nv]
        self.deficit = [z((N, n)) for n in nv]
        self.tau_limited = [z((N, n)) for n in nv]
        self.required_limited = [z((N, n)) for n in nv]
        self.saturated = [z((N, n), bool) for n in nv]
        self.handed_on = [z((N, team.dim)) for _ in nv]
        self.err = z((N, 6))
        self.pos_err, self.rot_err = z(N), z(N)
        self.res_p, self.res_r = z(N), z(N)
        self.wrenches = z((N, m, team.dim))
        self.fi, self.ti, self.unmet = z(N), z(N), z(N)
        self.unmet_arm = [z((N, n)) for n in nv]
        self.poses = z((N, 4, 4))
        self.linkage = team_linkage(team)
        n_members = self.linkage.n_members if self.linkage is not None else 0
        self.squeeze = z((N, n_members))
        self.filled = 0

    def add(self, k, t, qs, vs, q_d, step: Step, err, res_p, res_r, wrenches, fi, ti, pose,
            applied):
        self.t[k] = t
        for i, (arm, s) in enumerate(zip(self.team.arms, step.arms)):
            self.q[i][k], self.v[i][k], self.q_d[i][k] = qs[i], vs[i], q_d[i]
            self.tau[i][k], self.required[i][k] = s.tau, s.required
            self.applied[i][k] = applied[i]
            self.zero_payload[i][k], self.deficit[i][k] = s.zero_payload, s.deficit
            self.tau_limited[i][k] = arm.limit_map @ s.tau
            self.required_limited[i][k] = arm.limit_map @ s.required
            self.saturated[i][k] = s.saturated
            self.handed_on[i][k] = s.handed_on
        self.err[k] = err
        self.pos_err[k] = np.linalg.norm(err[:3])
        self.rot_err[k] = np.linalg.norm(err[3:])
        self.res_p[k], self.res_r[k] = res_p, res_r
        self.wrenches[k] = wrenches
        self.fi[k], self.ti[k] = fi, ti
        self.unmet[k] = step.unmet_norm
        for i, u in enumerate(step.unmet):
            self.unmet_arm[i][k] = u
        self.poses[k] = pose.homogeneous
        if step.squeeze is not None:
            self.squeeze[k] = step.squeeze
        self.filled = k + 1

    def finish(self, n: int, complete: bool, stop_reason: str) -> Log:
        cut = lambda xs: [x[:n] for x in xs]  # noqa: E731
        return Log(t=self.t[:n], q=cut(self.q), v=cut(self.v), q_d=cut(self.q_d),
                   tau=cut(self.tau), applied=cut(self.applied), required=cut(self.required),
                   zero_payload=cut(self.zero_payload), deficit=cut(self.deficit),
                   tau_limited=cut(self.tau_limited), required_limited=cut(self.required_limited),
                   saturated=cut(self.saturated), position_error=self.pos_err[:n],
                   orientation_error=self.rot_err[:n], residual_position=self.res_p[:n],
                   residual_orientation=self.res_r[:n], wrenches=self.wrenches[:n],
                   force_imbalance=self.fi[:n], torque_imbalance=self.ti[:n],
                   unmet=self.unmet[:n], object_poses=self.poses[:n], complete=complete,
                   stop_reason=stop_reason, tensions=self._tensions(n),
                   squeeze=self.squeeze[:n], members=self._members(),
                   handed_on=cut(self.handed_on), object_error=self.err[:n],
                   unmet_by_arm=cut(self.unmet_arm))

    def _tensions(self, n: int) -> np.ndarray:
        if self.linkage is None:
            return np.zeros((n, 0))
        return self.linkage.decompose(self.wrenches[:n]).tensions

    def _members(self) -> list[str]:
        if self.linkage is None:
            return []
        return self.linkage.member_labels([a.name for a in self.team.arms])

"""The summary's account of internal forces: virtual-linkage tensions, load
sharing, and the commanded squeeze.

``internal_wrench`` is the virtual linkage's (:mod:`masterhelper.model.linkage`):
how hard the arms pull the object apart (tension) or push it together
(compression) along each member joining two grasps, and the moments they apply
at the grasps. ``load_share`` is the metric the summary's ``internal_wrench``
held before (:meth:`Team.internal_wrench`: each arm's wrench at O minus an equal
share of the net), renamed for what it measures: unequal load sharing, not
squeezing. ``squeeze`` says how far the member tensions the object felt were
from the commanded squeeze (``control.squeeze_N``), from the plant's own wrenches
(or, where the truth is unknown, the wrist F/T readings), and which.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from ..model.linkage import VirtualLinkage
from ..model.team import Team
from ..sim.log import Log, team_linkage

#: The squeeze's deviation is counted from this long after the log's first step [s]
#: (the plant's answer to the first torques, before the squeeze is taken up).
SQUEEZE_SETTLE_S = 0.1

#: Where a log's ``wrenches`` come from, as the summary's ``squeeze.source`` says it.
WRENCH_SOURCES = {
    "plant": "the plant's own grasp wrenches (rigid chain: constraint forces; MuJoCo: weld "
             "forces)",
    "ft": "the wrist F/T readings (the plant's truth is unknown here)",
    "none": "nothing: no wrench was measured",
}


def internal_summary(team: Team, log: Log, squeeze_N: Sequence[float] | None = None,
                     source: str = "plant") -> dict:
    """The summary's ``internal_wrench``, ``load_share`` and ``squeeze`` entries.

    Args:
        team: The team that ran.
        log: Its log (``wrenches`` (N, m, dim), ``tensions`` their member tensions;
            ``squeeze`` the model's tension per step).
        squeeze_N: The commanded squeeze, one tension per member [N], or None.
        source: Where ``log.wrenches`` come from, a key of :data:`WRENCH_SOURCES`.

    Returns:
        ``{"internal_wrench": {"method": "virtual-linkage", "members",
        "max_tension_N", "max_compression_N" (positive), "max_internal_moment_Nm"
        (largest per-grasp moment's norm), and for 6-D teams of 4 or more grasps in
        one plane "max_normal_force_N"}, "load_share": {"max_force_imbalance_N",
        "max_torque_imbalance_Nm"}, "squeeze": {"set_N" (per member, or None),
        "max_deviation_N" (largest |tension - set| over members and the steps from
        :data:`SQUEEZE_SETTLE_S` on, of the tensions of ``log.wrenches``; 0 without a
        squeeze, None when nothing was measured), and with a squeeze "source",
        "measured_from", "after_s", "max_compression_N" / "max_tension_N" over those
        steps, and "model_max_deviation_N" (the controller's own account,
        :attr:`Step.squeeze`, which the plant need not show)}}``, maxima over the
        run. A team whose grasps have no
        linkage (three on one line) has ``"method": "none"`` and no maxima.
    """
    link = team_linkage(team)
    if link is None:
        internal = {"method": "none", "members": [],
                    "reason": "the grasps have no virtual linkage (three or more on one line)"}
    else:
        internal = internal_force_summary(link, log.wrenches)
        internal["members"] = link.member_labels([a.name for a in team.arms])
        internal = {"method": internal.pop("method"), "members": internal.pop("members"),
                    **internal}
    share = {"max_force_imbalance_N": _max(log.force_imbalance),
             "max_torque_imbalance_Nm": _max(log.torque_imbalance)}
    squeeze = {"set_N": None, "max_deviation_N": 0.0}
    if squeeze_N is not None:
        squeeze = squeeze_summary(log, np.asarray(squeeze_N, dtype=float), source)
    return {"internal_wrench": internal, "load_share": share, "squeeze": squeeze}


def squeeze_summary(log: Log, set_N: np.ndarray, source: str = "plant") -> dict:
    """The summary's ``squeeze`` entry for a commanded squeeze (:func:`internal_summary`)."""
    if source not in WRENCH_SOURCES:
        raise ValueError(f"source: expected one of {tuple(WRENCH_SOURCES)}, got {source!r}")
    t = log.tensions if log.tensions is not None else np.zeros((0, set_N.size))
    late = log.t >= (log.t[0] if len(log.t) else 0.0) + SQUEEZE_SETTLE_S - 1e-12
    felt = t[late] if len(t) == len(log.t) else np.zeros((0, set_N.size))
    model = log.squeeze[late] if log.squeeze is not None and len(log.squeeze) == len(log.t) \
        else np.zeros((0, set_N.size))
    measured = source != "none" and felt.size > 0
    return {"set_N": [float(x) for x in set_N], "source": source,
            "measured_from": WRENCH_SOURCES[source], "after_s": SQUEEZE_SETTLE_S,
            "max_deviation_N": float(np.abs(felt - set_N).max()) if measured else None,
            "max_compression_N": float(max(0.0, -felt.min())) if measured else None,
            "max_tension_N": float(max(0.0, felt.max())) if measured else None,
            "model_max_deviation_N": float(np.abs(model - set_N).max()) if model.size else None}


def _max(x: np.ndarray) -> float:
    return float(np.max(x)) if len(x) else 0.0


def internal_force_summary(linkage: VirtualLinkage, wrenches: np.ndarray) -> dict:
    """The extremes a summary reports, over members (or grasps) and time.

    Args:
        linkage: The team's linkage.
        wrenches: Arm wrenches over time, shape (N, m, dim) (a log's ``wrenches``).

    Returns:
        ``{"method": "virtual-linkage", "max_tension_N", "max_compression_N"
        (as a positive number), "max_internal_moment_Nm" (largest per-grasp
        moment vector's norm)}``, plus ``"max_normal_force_N"`` for coplanar
        6-D teams. Zero where the team has no members.
    """
    lf = linkage.decompose(wrenches)
    t = lf.tensions
    moments = np.linalg.norm(linkage.grasp_moments(lf.moments), axis=-1)
    out = {"method": "virtual-linkage",
           "max_tension_N": float(max(0.0, t.max())) if t.size else 0.0,
           "max_compression_N": float(max(0.0, -t.min())) if t.size else 0.0,
           "max_internal_moment_Nm": float(moments.max()) if moments.size else 0.0}
    if linkage.n_normal:
        out["max_normal_force_N"] = float(np.abs(lf.normal).max()) if lf.normal.size else 0.0
    return out

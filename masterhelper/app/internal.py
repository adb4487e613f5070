"""The summary's account of internal forces: virtual-linkage tensions, load
sharing, and the commanded squeeze.

``internal_wrench`` is the virtual linkage's (:mod:`masterhelper.model.linkage`):
how hard the arms pull the object apart (tension) or push it together
(compression) along each member joining two grasps, and the moments they apply
at the grasps. ``load_share`` is the metric the summary's ``internal_wrench``
held before (:meth:`Team.internal_wrench`: each arm's wrench at O minus an equal
share of the net), renamed for what it measures: unequal load sharing, not
squeezing. ``squeeze`` says how far the commanded squeeze (``control.squeeze_N``)
was realized.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from ..model.linkage import VirtualLinkage
from ..model.team import Team
from ..sim.log import Log, team_linkage


def internal_summary(team: Team, log: Log, squeeze_N: Sequence[float] | None = None) -> dict:
    """The summary's ``internal_wrench``, ``load_share`` and ``squeeze`` entries.

    Args:
        team: The team that ran.
        log: Its log (``wrenches`` (N, m, dim); ``squeeze`` per step).
        squeeze_N: The commanded squeeze, one tension per member [N], or None.

    Returns:
        ``{"internal_wrench": {"method": "virtual-linkage", "members",
        "max_tension_N", "max_compression_N" (positive), "max_internal_moment_Nm"
        (largest per-grasp moment's norm), and for 6-D teams of 4 or more grasps in
        one plane "max_normal_force_N"}, "load_share": {"max_force_imbalance_N",
        "max_torque_imbalance_Nm"}, "squeeze": {"set_N" (per member, or None),
        "max_deviation_N" (largest |realized - set| over members and steps; 0
        without a squeeze)}}``, maxima over the run. A team whose grasps have no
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
        set_ = np.asarray(squeeze_N, dtype=float)
        realized = log.squeeze if log.squeeze is not None else np.zeros((0, set_.size))
        squeeze = {"set_N": [float(x) for x in set_],
                   "max_deviation_N": float(np.abs(realized - set_).max())
                   if realized.size else 0.0}
    return {"internal_wrench": internal, "load_share": share, "squeeze": squeeze}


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

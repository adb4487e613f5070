"""Whether a run was followed: the verdict ``summary.json`` states, and its reasons.

``complete`` says the simulation reached its end; ``followed`` says the team
did what was asked along the way. A run is *not followed* when any of:

- torque was unmet beyond ``tracking.unmet_tolerance_Nm`` (per joint, in the
  limits' coordinates; the default 1e-6 N m is ``capacity``'s criterion, so a
  scenario within its capacity runs followed);
- the object's position error exceeded ``tracking.tolerance_m``;
- a joint of the plant crossed its velocity or position limit;
- the run stopped before the motion's end (a limit with
  ``limits.on_violation = "stop"``, divergence, an interruption).

Each reason is one line naming when, which arm and which joint.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

from ..model.limits import LimitCrossing, joint_limits_summary, motion_limits
from ..model.team import Team
from ..sim.log import Log


@dataclass
class Verdict:
    """A run's verdict.

    Attributes:
        followed: Whether the run did what the scenario asked.
        reasons: Why not, one line each (empty when followed).
    """

    followed: bool
    reasons: list[str] = field(default_factory=list)

    def line(self) -> str:
        """The verdict in one line, for the console."""
        if self.followed:
            return "verdict: followed"
        more = f" (+{len(self.reasons) - 2} more in summary.json)" if len(self.reasons) > 2 else ""
        return "verdict: NOT FOLLOWED: " + "; ".join(self.reasons[:2]) + more


def plant_limits(team: Team, log: Log) -> tuple[list[dict], list[LimitCrossing]]:
    """Per arm, the plant's motion against its limits, and every crossing.

    Returns:
        ``(per_arm, crossings)``: per arm (cascade order) ``{"max_velocity_ratio",
        "min_position_margin_rad", "velocity_limit", "position_limit"}`` (see
        :func:`masterhelper.model.limits.motion_limits`), and the crossings.
    """
    per_arm, crossings = [], []
    for i, arm in enumerate(team.arms):
        margins, crossed = motion_limits(arm, log.t, log.q[i], log.v[i])
        per_arm.append({**margins, **joint_limits_summary(arm.joint_names, arm.velocity_limit,
                                                          arm.position_limit)})
        crossings += crossed
    return per_arm, crossings


def worst_unmet(team: Team, log: Log) -> tuple[float, float, str, str, float] | None:
    """The largest unmet joint torque of a run (limit coordinates).

    Returns:
        ``(amount [N m], t [s], arm, joint, first_t)`` (``first_t``: the first
        instant with any unmet torque above 1e-12 N m), or None if nothing was logged.
    """
    best = None
    first = np.inf
    for i, arm in enumerate(team.arms):
        if i >= len(log.unmet_by_arm) or not len(log.unmet_by_arm[i]):
            continue
        unmet = np.abs(log.unmet_by_arm[i] @ arm.limit_map.T)
        k, j = np.unravel_index(int(np.argmax(unmet)), unmet.shape)
        rows = np.nonzero((unmet > 1e-12).any(axis=1))[0]
        if rows.size:
            first = min(first, float(log.t[rows[0]]))
        if best is None or unmet[k, j] > best[0]:
            best = (float(unmet[k, j]), float(log.t[k]), arm.name, arm.joint_names[j])
    if best is None:
        return None
    return (*best, first if np.isfinite(first) else best[1])


def judge(team: Team, log: Log, *, tolerance_m: float, unmet_tolerance_Nm: float,
          crossings: Sequence[LimitCrossing] = (), stop_reason: str = "") -> Verdict:
    """The verdict of a run.

    Args:
        team: The team that ran (the controller's model: names and limits).
        log: Its log.
        tolerance_m: ``tracking.tolerance_m`` [m].
        unmet_tolerance_Nm: ``tracking.unmet_tolerance_Nm`` [N m].
        crossings: The plant's limit crossings (:func:`plant_limits`).
        stop_reason: Why the run stopped early ("" if it completed).
    """
    reasons = []
    if stop_reason:
        reasons.append(f"the run stopped before the motion's end: {stop_reason}")
    unmet = worst_unmet(team, log)
    if unmet is not None and unmet[0] > unmet_tolerance_Nm:
        amount, t, arm, joint, first = unmet
        reasons.append(f"torque unmet: {amount:.4g} N m at t = {t:.4g} s (arm {arm!r}, joint "
                       f"{joint}; unmet from t = {first:.4g} s), beyond "
                       f"tracking.unmet_tolerance_Nm = {unmet_tolerance_Nm:g}")
    if len(log.position_error):
        k = int(np.argmax(log.position_error))
        err = float(log.position_error[k])
        if err > tolerance_m:
            over = np.nonzero(log.position_error > tolerance_m)[0]
            reasons.append(f"object error {1e3 * err:.4g} mm at t = {float(log.t[k]):.4g} s "
                           f"(beyond tracking.tolerance_m = {1e3 * tolerance_m:g} mm from t = "
                           f"{float(log.t[over[0]]):.4g} s)")
    seen = {r for r in reasons}
    for c in crossings:
        text = f"limit crossed: {c.describe()}"
        if text not in seen:
            reasons.append(text)
            seen.add(text)
    return Verdict(not reasons, reasons)


def add_verdict(summary: dict, team: Team, log: Log, *, tolerance_m: float,
                unmet_tolerance_Nm: float, on_violation: str = "report",
                reference_crossings: Sequence[LimitCrossing] = (),
                stop_crossing: LimitCrossing | None = None) -> Verdict:
    """Add the limits and the verdict to a run's summary (in place).

    Adds ``followed`` and ``followed_reasons`` after ``complete``, per arm
    ``max_velocity_ratio``, ``min_position_margin_rad``, ``velocity_limit`` and
    ``position_limit`` (the plant's motion against them), and ``limits``:
    ``{"on_violation", "reference": [crossings of the planned reference],
    "plant": [crossings of the plant's motion], "stopped_by": crossing or None}``,
    each crossing as :meth:`LimitCrossing.as_json`.

    Args:
        summary: :func:`masterhelper.app.outputs.summarize`'s dict.
        team, log: The run's team and log.
        tolerance_m, unmet_tolerance_Nm: The scenario's ``tracking`` keys.
        on_violation: ``limits.on_violation``.
        reference_crossings: The planned reference's crossings (stated, not judged:
            the verdict is about the plant).
        stop_crossing: The crossing that stopped the run (``on_violation = "stop"``).
    """
    per_arm, crossings = plant_limits(team, log)
    if stop_crossing is not None:  # the state that stopped the run is not a log row
        entry = per_arm[[a.name for a in team.arms].index(stop_crossing.arm)]
        c = stop_crossing
        if c.kind == "velocity":
            entry["max_velocity_ratio"] = max(entry["max_velocity_ratio"] or 0.0,
                                              abs(c.value) / c.limit)
        else:
            beyond = -abs(c.value - c.limit)
            entry["min_position_margin_rad"] = min(entry["min_position_margin_rad"] or 0.0,
                                                   beyond)
    if stop_crossing is not None and all(
            (c.arm, c.joint, c.kind) != (stop_crossing.arm, stop_crossing.joint,
                                         stop_crossing.kind) for c in crossings):
        crossings.append(stop_crossing)
    for entry, extra in zip(summary["arms"], per_arm):
        entry.update(extra)
    verdict = judge(team, log, tolerance_m=tolerance_m, unmet_tolerance_Nm=unmet_tolerance_Nm,
                    crossings=crossings, stop_reason=summary.get("stop_reason", ""))
    summary["limits"] = {
        "on_violation": on_violation,
        "reference": [c.as_json() for c in reference_crossings],
        "plant": [c.as_json() for c in crossings],
        "stopped_by": None if stop_crossing is None else stop_crossing.as_json(),
    }
    summary["tracking"]["tolerance_m"] = float(tolerance_m)
    summary["unmet_deficit"]["tolerance_Nm"] = float(unmet_tolerance_Nm)
    ordered = {}
    for key, value in summary.items():
        ordered[key] = value
        if key == "complete":
            ordered["followed"] = verdict.followed
            ordered["followed_reasons"] = list(verdict.reasons)
    summary.clear()
    summary.update(ordered)
    return verdict


def capacity_verdict(mass_kg: float, max_payload_kg: float | None, limiting: str,
                     crossings: Sequence[LimitCrossing] = ()) -> Verdict:
    """Whether a run at the scenario's mass would be followed, as ``capacity`` predicts
    it on the planned reference: the mass within the allocator's capacity (nothing
    unmet, no torque over a limit) and the reference within every joint limit.

    Args:
        mass_kg: The scenario's payload mass [kg].
        max_payload_kg: The allocator's capacity [kg]; None when unbounded.
        limiting: What limits it ("t = .. s, arm, joint"), for the reason.
        crossings: The planned reference's joint limit crossings.
    """
    reasons = []
    if max_payload_kg is not None and mass_kg > max_payload_kg:
        where = f" ({limiting})" if limiting else ""
        reasons.append(f"payload {mass_kg:.4g} kg above the capacity {max_payload_kg:.4g} kg"
                       f"{where}: torque would be unmet")
    reasons += [f"the planned reference crosses a limit: {c.describe()}" for c in crossings]
    return Verdict(not reasons, reasons)

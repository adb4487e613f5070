"""Online time scaling for a scenario's run: its reference source, its summary, its figure.

``control.time_scaling = "online"`` (:mod:`masterhelper.control.time_scaling`):
:func:`scaled_reference_for` plans the path once at unit speed on a grid
(:func:`masterhelper.motion.path_table.plan_path`), wraps the allocator's
feasibility along it (:class:`masterhelper.app.path_feasibility.PathFeasibility`,
the scenario's mass, torque limits shrunk by the scaler's margin) and gives the
simulator a :class:`~masterhelper.sim.scaled_reference.ScaledReference`.
:func:`time_scaling_summary` is the summary's ``time_scaling`` entry and
:func:`time_scaling_figure` the run's ``time_scaling.png``.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pinocchio as pin

from ..control.time_scaling import OnlineScaler
from ..figures import column, finish_time_axis, heading, note, png_bytes, titled
from ..model.team import Team
from ..motion.path_table import plan_path
from ..motion.timing import Timing
from ..sim.log import Log
from ..sim.scaled_reference import ScaledReference
from .path_feasibility import PathFeasibility
from .scenario import Scenario

#: Points of the path table's grid in s (the braking curve's grid too).
GRID = 101
#: The speed ratio is taken where the nominal ṡ is at least this fraction of its peak
#: (at the ends of a rest-to-rest move both speeds vanish) ...
RATIO_FLOOR = 0.1
#: ... and before the last stretch of the path, this long in s, the braking into the end
#: (a timing that ends at full speed, as a linear one does, brakes in no time).
RATIO_TAIL = 0.01


def scaled_reference_for(scenario: Scenario, allocator: str | None = None) -> ScaledReference:
    """The time-scaled reference source of a run of ``allocator`` (the scenario's if None).

    Raises:
        IKError: the path leaves an arm's reach (as planning the nominal reference would).
    """
    allocator = allocator or scenario.allocator
    params = scenario.time_scaling
    grid = np.linspace(0.0, 1.0, GRID)
    table = plan_path(scenario.team, scenario.trajectory, grid)
    feasibility = PathFeasibility(planning_scenario(scenario, params.margin), allocator, table)
    scaler = OnlineScaler(feasibility, scenario.trajectory.timing, grid, params,
                          scenario.control_dt, exact=feasibility.affine_allocator)
    return ScaledReference(table, scenario.trajectory, scaler, scenario.control_dt,
                           scenario.duration, params.delay_cap(scenario.trajectory.duration),
                           models=[a.model for a in scenario.team.arms])


def planning_scenario(scenario: Scenario, margin: float) -> Scenario:
    """The scenario with every torque limit scaled by ``1 - margin``: what the scaler
    judges the path states on. The allocator itself then clips and hands on at the
    scaled limits (a master-helper master saturates below its true limit), so the
    run's allocator, at the full limits, keeps ``margin`` of each for its feedback.
    (:class:`PathFeasibility`'s own ``margin`` scales only the check, which a
    saturating master would always fail.)"""
    arms = [a.with_torque_limit_scale(1.0 - margin) for a in scenario.team.arms]
    team = Team(arms, scenario.team.payload, scenario.team.grasps)
    return dataclasses.replace(scenario, team=team)


def nominal_errors(scenario: Scenario, log: Log) -> dict:
    """The object's error against the original timing (the pose at the end of each
    step against the nominal trajectory's at that time): max position [m] and
    orientation [rad]."""
    dt = scenario.control_dt
    pos = rot = 0.0
    for t, pose in zip(log.t, log.object_poses):
        want = scenario.trajectory.sample(float(t) + dt)[0]
        err = pin.log6(want.actInv(pin.SE3(pose[:3, :3], pose[:3, 3]))).vector
        pos = max(pos, float(np.linalg.norm(err[:3])))
        rot = max(rot, float(np.linalg.norm(err[3:])))
    return {"max_position_error_m": pos, "max_orientation_error_rad": rot}


def time_scaling_summary(scenario: Scenario, source: ScaledReference, log: Log) -> dict:
    """The summary's ``time_scaling``.

    Keys: ``mode`` and its settings; ``arrived`` and ``arrival_s`` (when s came to rest
    at 1, None if not); ``delay_s`` (arrival, or the run's end if it did not arrive,
    minus the nominal duration; None when stopped); ``min_speed_ratio`` (least
    ṡ / ṡ_n at the same s, where ṡ_n >= :data:`RATIO_FLOOR` of its peak and before
    the last :data:`RATIO_TAIL` of the path; 0 when stopped); ``final_s``;
    ``stopped`` with ``stop_s`` (where the motion rests), ``hold_limit_s`` (the first
    s found not holdable), ``stop_t_s``, ``stop_arm``, ``stop_joint``, ``stop_kind``,
    ``stop_amount_Nm`` and ``stop_reason`` (who cannot hold beyond; None when the
    whole path is holdable); ``path_error_m`` (the tracking error against the
    time-scaled reference: ``tracking``'s) and ``nominal_timing_error``
    (:func:`nominal_errors`).
    """
    sc = source.scaler
    n = len(log.t)
    s, ds = source.s[:n + 1], source.ds[:n + 1]
    nominal_T = scenario.trajectory.duration
    arrived = sc.stopped_at is not None and not sc.short
    end = sc.stopped_at if arrived else n * scenario.control_dt
    peak = float(np.max(sc.nominal_ds))
    ds_n = np.interp(s, sc.nominal_s, sc.nominal_ds)
    moving = (ds_n >= RATIO_FLOOR * peak) & (s < sc.s_end - RATIO_TAIL)
    ratio = float(np.min(ds[moving] / ds_n[moving])) if moving.any() else None
    st = sc.static
    if sc.short:
        ratio = 0.0  # it stopped where the nominal timing goes on
    return {
        **scenario.time_scaling.as_dict(),
        "arrived": bool(arrived),
        "arrival_s": float(sc.stopped_at) if arrived else None,
        "delay_s": None if sc.short else float(end - nominal_T),
        "min_speed_ratio": ratio,
        "final_s": float(s[-1]) if len(s) else 0.0,
        "stopped": sc.short,
        "stop_s": float(sc.s_end) if sc.short else None,
        "hold_limit_s": None if st is None else st.s_fail,
        "stop_t_s": None if not sc.short or sc.stopped_at is None else float(sc.stopped_at),
        "stop_arm": None if st is None else st.arm,
        "stop_joint": None if st is None else st.joint,
        "stop_kind": None if st is None else st.kind,
        "stop_amount_Nm": None if st is None else st.amount,
        "stop_reason": sc.why_short() or None,
        "path_error_m": float(np.max(log.position_error)) if n else 0.0,
        "nominal_timing_error": nominal_errors(scenario, log),
    }


def time_scaling_figure(timing: Timing, log: Log, stop: str = "", s_end: float = 1.0,
                        title: str = "") -> bytes:
    """``time_scaling.png``: s(t), ṡ(t) and s̈(t) of the run (its log's
    ``time_scaling/*`` arrays) against the nominal timing's, and, for a motion that
    stops short (``stop``: why), its stop point ``s_end``."""
    n = len(log.t)
    t = log.t
    nominal = np.array([timing.at(float(x)) for x in t]).reshape(n, 3)
    fig, axes = column(3)
    series = ((log.timing["time_scaling/s"], 0, "s [1]"),
              (log.timing["time_scaling/ds"], 1, "ṡ [1/s]"),
              (log.timing["time_scaling/dds"], 2, "s̈ [1/s²]"))
    for ax, (x, j, label) in zip(axes, series):
        ax.plot(t, nominal[:, j], color="0.4", lw=1.2, ls="--", label="nominal timing")
        ax.plot(t, x[:n], color="C0", lw=1.8, label="time-scaled")
        ax.set_ylabel(label)
    heading(axes[0], titled(title, "path parameter: time-scaled against nominal"))
    if stop:
        axes[0].axhline(s_end, color="C3", lw=0.9, ls=":", label="stop point")
        note(axes[0], stop)
    axes[0].legend(loc="lower right", fontsize=8)
    finish_time_axis(axes, t)
    return png_bytes(fig)

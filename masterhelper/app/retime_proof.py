"""The proof of a retimed trajectory: plan it at the control rate, as ``run`` does,
and evaluate the allocator at every control instant as ``capacity`` does (torques
within limits, nothing unmet), with every joint velocity checked."""

from __future__ import annotations

import math

import numpy as np

from ..errors import InfeasibleAllocation
from ..model.limits import motion_limits
from ..motion.planning import plan
from ..motion.trajectories import Trajectory
from .capacity_eval import Evaluator, Violation
from .scenario import Scenario


def instants(duration: float, dt: float) -> np.ndarray:
    """Control instants ``0, dt, ...`` up to and including ``duration`` [s]."""
    n = int(math.floor(duration / dt + 1e-9))
    t = np.arange(n + 1) * dt
    return t if abs(t[-1] - duration) <= 1e-12 else np.append(t, duration)


def failures(scenario: Scenario, allocator: str, trajectory: Trajectory, *, mass: float,
             order=None, margin: float = 0.0, first: bool = False
             ) -> list[tuple[float, Violation]]:
    """Every failing control instant of ``trajectory`` (planned at the scenario's control
    rate) for the allocator at ``mass``: torque (as ``capacity``, the allocator and
    the check with the torque limits scaled by ``1 - margin``) and joint velocity
    (``|v| > (1 - margin) vlim``). Returns ``(t, Violation)`` pairs in time order; a
    velocity failure has ``kind`` "velocity" and ``amount`` the speed [rad/s]. With
    ``first``, the torque check stops at its first failing instant (the velocity
    check, vectorised, is always whole)."""
    times = instants(trajectory.duration, scenario.control_dt)
    ref = plan(scenario.team, trajectory, times)
    ev = Evaluator(scenario, ref, allocator, order, derate=margin)
    ctrl = ev.controller(mass)
    out = []
    for k in range(len(times)):
        try:
            bad = ev.violation(ev.step(ctrl, k), k)
        except InfeasibleAllocation as exc:
            bad = Violation(k, float(times[k]), None, None, "infeasible", float(exc.deficit))
        if bad is not None:
            out.append((float(times[k]), bad))
            if first:
                break
    for i, arm in enumerate(scenario.team.arms):
        if arm.velocity_limit is None:
            continue
        ratio = np.abs(ref.v[i]) / ((1.0 - margin) * arm.velocity_limit)
        for k in np.nonzero(ratio.max(axis=1) > 1.0)[0]:
            j = int(np.argmax(ratio[k]))
            out.append((float(times[k]), Violation(int(k), float(times[k]), arm.name,
                                                   arm.joint_names[j], "velocity",
                                                   float(abs(ref.v[i][k, j])))))
    return sorted(out, key=lambda p: p[0])


def position_crossings(scenario: Scenario, trajectory: Trajectory) -> list:
    """The planned reference's position limit crossings (the path's, whatever its timing)."""
    times = instants(trajectory.duration, scenario.control_dt)
    ref = plan(scenario.team, trajectory, times)
    out = []
    for i, arm in enumerate(scenario.team.arms):
        out += [c for c in motion_limits(arm, times, ref.q[i], ref.v[i])[1]
                if c.kind == "position"]
    return out



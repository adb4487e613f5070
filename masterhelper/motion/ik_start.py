"""Choosing where inverse kinematics starts when an arm has no ``ik_seed``.

The neutral posture is tried first on the first tool target: if IK converges
from it, that is the start (what the planner always did, so arms that need no
seed keep their motion). Otherwise the middle of the joint ranges and a few
postures drawn (seeded) within them are tried, and of those that converge the
planner keeps the one farthest from a singularity (largest smallest singular
value of the task Jacobian), then farthest from the joint limits. The choice is
reported (:class:`StartChoice`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pinocchio as pin

from ..errors import IKError
from ..model.arm import Arm
from .ik import ik_failure, solve_ik

#: Drawn starts tried besides the neutral posture and the middle of the ranges.
DRAWN_STARTS = 6


@dataclass
class StartChoice:
    """The posture IK started from.

    Attributes:
        q: The solution at the first target, shape (nq,) (the reference's first sample).
        start: The start it converged from, shape (nq,).
        label: Which start ("neutral", "mid-range", "drawn 3").
        tried: Starts tried.
        converged: Starts that converged.
        sigma_min: Smallest singular value of the task Jacobian at ``q``.
    """

    q: np.ndarray
    start: np.ndarray
    label: str
    tried: int
    converged: int
    sigma_min: float

    def describe(self, arm: str) -> str:
        """One line: which posture was chosen and why."""
        q = ", ".join(f"{x:.3f}" for x in self.q)
        why = ("it converged" if self.tried == 1 else
               f"farthest from a singularity of the {self.converged} that converged, "
               f"sigma_min {self.sigma_min:.3g}")
        return (f"arm {arm!r} has no ik_seed: IK from {self.tried} start(s); chose the "
                f"{self.label} start ({why}): q = [{q}] rad (set ik_seed to fix it)")


def _starts(arm: Arm) -> list[tuple[str, np.ndarray]]:
    model = arm.model
    lower = np.array(model.lowerPositionLimit, dtype=float)
    upper = np.array(model.upperPositionLimit, dtype=float)
    bounded = (lower < upper) & (np.abs(lower) < 1e6) & (np.abs(upper) < 1e6)
    neutral = pin.neutral(model)
    out = [("neutral", neutral)]
    if bounded.any() and model.nq == model.nv:
        mid = np.where(bounded, 0.5 * (lower + upper), neutral)
        out.append(("mid-range", mid))
        rng = np.random.default_rng(0)
        lo, hi = np.where(bounded, lower, -np.pi), np.where(bounded, upper, np.pi)
        for k in range(DRAWN_STARTS):
            out.append((f"drawn {k + 1}", rng.uniform(lo, hi)))
    return out


def choose_start(arm: Arm, target: pin.SE3, time: float = 0.0) -> StartChoice:
    """IK on ``target`` from several starts; the best converged solution.

    Raises:
        IKError: no start converged (its message names the cause, as
            :func:`masterhelper.motion.ik.ik_failure`).
    """
    model = arm.model
    lower = np.array(model.lowerPositionLimit, dtype=float)
    upper = np.array(model.upperPositionLimit, dtype=float)
    found = []
    starts = _starts(arm)
    first: IKError | None = None
    for k, (label, q0) in enumerate(starts):
        try:
            q = solve_ik(arm, target, q0, posture=q0, time=time)
        except IKError as exc:
            first = first or exc
            continue
        if k == 0:  # the neutral posture converged: the planner's start as always
            sigma = float(np.linalg.svd(arm.tool_jacobian(q)[arm.task_rows],
                                        compute_uv=False)[-1])
            return StartChoice(q, q0, label, 1, 1, sigma)
        sigma = float(np.linalg.svd(arm.tool_jacobian(q)[arm.task_rows], compute_uv=False)[-1])
        margin = np.minimum(q - lower, upper - q)
        margin = float(np.min(margin[np.isfinite(margin) & (np.abs(margin) < 1e6)], initial=1e6))
        found.append((round(sigma, 6), margin, label, q0, q))
    if not found:
        raise ik_failure(arm, target, first.q_end, time,
                         f"any of {len(starts)} starts (neutral, mid-range, drawn)")
    sigma, _, label, q0, q = max(found, key=lambda f: (f[0], f[1]))
    return StartChoice(q, q0, label, len(starts), len(found), sigma)

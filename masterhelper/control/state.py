"""One control step's inputs: the team's measured state with its kinematics, and the reference.

:class:`TeamState` computes each arm's kinematics once per step, on first
use, and every allocator reads them from there: the LOCAL tool Jacobian
(``pin.computeFrameJacobian``, one pass) for every arm, and one velocity pass
(``pin.forwardKinematics(q, v, 0)``) for the tool placement and drift ``J̇ q̇``
together, only for the arms an allocator asks them of (the baselines' master).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import pinocchio as pin

from ..model.team import Team
from .step import condition_number


@dataclass
class ReferenceSample:
    """Each arm's reference at one instant, per arm in cascade order.

    Attributes:
        q: Desired configurations, shape (nq_i,) each.
        v: Desired joint velocities, shape (nv_i,) each [rad/s or m/s].
        a: Desired joint accelerations, shape (nv_i,) each [rad/s^2 or m/s^2].
    """

    q: Sequence[np.ndarray]
    v: Sequence[np.ndarray]
    a: Sequence[np.ndarray]

    @classmethod
    def of(cls, ref, k: int) -> ReferenceSample:
        """Sample k of a planned :class:`~masterhelper.motion.Reference`."""
        m = len(ref.q)
        return cls([ref.q[i][k] for i in range(m)], [ref.v[i][k] for i in range(m)],
                   [ref.a[i][k] for i in range(m)])


class TeamState:
    """The arms' measured state at one control step, and their kinematics, computed once.

    Args:
        team: The team (arms in cascade order).
        q: Per arm, configuration, shape (nq_i,).
        v: Per arm, joint velocity, shape (nv_i,).
    """

    def __init__(self, team: Team, q: Sequence[np.ndarray], v: Sequence[np.ndarray]):
        self.team = team
        self.q, self.v = q, v
        m = team.m
        self._placement: list[pin.SE3 | None] = [None] * m
        self._jacobian: list[np.ndarray | None] = [None] * m
        self._drift: list[np.ndarray | None] = [None] * m
        self._condition: list[float | None] = [None] * m

    def _velocity_pass(self, i: int) -> None:
        arm = self.team.arms[i]
        model, data, frame = arm.model, arm.data, arm.tool_frame_id
        pin.forwardKinematics(model, data, self.q[i], self.v[i], np.zeros(arm.nv))
        self._placement[i] = pin.SE3(pin.updateFramePlacement(model, data, frame))
        self._drift[i] = pin.getFrameAcceleration(model, data, frame, pin.LOCAL).vector.copy()

    def tool_placement(self, i: int) -> pin.SE3:
        """World placement of arm i's tool frame."""
        if self._placement[i] is None:
            self._velocity_pass(i)
        return self._placement[i]

    def tool_jacobian(self, i: int) -> np.ndarray:
        """Arm i's tool Jacobian in the tool frame (LOCAL), ``[linear; angular]``, (6, nv_i)."""
        if self._jacobian[i] is None:
            arm = self.team.arms[i]
            self._jacobian[i] = pin.computeFrameJacobian(arm.model, arm.data, self.q[i],
                                                         arm.tool_frame_id, pin.LOCAL)
        return self._jacobian[i]

    def task_jacobian_rate(self, i: int) -> np.ndarray:
        """Time derivative of :meth:`task_jacobian` at the measured velocity, (dim, nv_i)."""
        arm = self.team.arms[i]
        pin.computeJointJacobiansTimeVariation(arm.model, arm.data, self.q[i], self.v[i])
        dJ = pin.getFrameJacobianTimeVariation(arm.model, arm.data, arm.tool_frame_id, pin.LOCAL)
        return dJ[self.team.rows]

    def task_jacobian(self, i: int) -> np.ndarray:
        """The task rows of :meth:`tool_jacobian`, shape (dim, nv_i)."""
        return self.tool_jacobian(i)[self.team.rows]

    def task_condition(self, i: int) -> float:
        """:func:`~masterhelper.control.step.condition_number` of :meth:`task_jacobian`."""
        if self._condition[i] is None:
            self._condition[i] = condition_number(self.task_jacobian(i))
        return self._condition[i]

    def tool_drift(self, i: int) -> np.ndarray:
        """Arm i's tool acceleration at zero joint acceleration, ``J̇ q̇``, LOCAL, shape (6,)."""
        if self._drift[i] is None:
            self._velocity_pass(i)
        return self._drift[i]

"""The plant interface: the simulated world a controller acts on.

A plant holds its own state and team (which may differ from the model the
controller is given). The :class:`~masterhelper.sim.simulator.Simulator`
reads it with :meth:`Plant.measure`, holds the controller's torques over a
control period with :meth:`Plant.advance`, and logs what that returns.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from dataclasses import dataclass

import numpy as np
import pinocchio as pin

from ..errors import MasterHelperError
from ..model.team import Team


@dataclass
class Advance:
    """What a plant reports for one control period.

    Attributes:
        applied: Per arm (cascade order), joint torques the plant applied over the
            period (its mean, as the engine reports it), shape (nv_i,) [N m].
        wrenches: Mean wrench each arm applied on the object over the period, at
            its tool, in T_i, task rows, shape (m, dim) [N; N m].
        residual_position: Largest tool–grasp gap at the end of the period [m].
        residual_orientation: Largest tool–grasp orientation gap at its end [rad].
    """

    applied: list[np.ndarray]
    wrenches: np.ndarray
    residual_position: float
    residual_orientation: float


@dataclass(frozen=True)
class JointFriction:
    """Joint friction a plant adds and no controller models: viscous plus a smooth
    Coulomb term, ``tau_f = -b v - c tanh(v / v_s)`` on every arm joint.

    Attributes:
        viscous: b [N m s/rad], >= 0.
        coulomb: c [N m], >= 0.
        velocity_scale: v_s [rad/s], > 0: below it the Coulomb term is linear
            (a smooth stand-in for the sign function).
    """

    viscous: float = 0.0
    coulomb: float = 0.0
    velocity_scale: float = 0.01

    @property
    def active(self) -> bool:
        """Whether it applies any torque at all."""
        return self.viscous > 0 or self.coulomb > 0

    def torque(self, v: np.ndarray) -> np.ndarray:
        """Friction torques at joint velocities ``v`` [rad/s], same shape [N m]."""
        return -self.viscous * v - self.coulomb * np.tanh(v / self.velocity_scale)


class Plant(ABC):
    """A simulated team and object.

    Attributes:
        team: The team the plant simulates (its payload and links may differ from
            the controller's model).
    """

    team: Team

    @abstractmethod
    def reset(self, q: list[np.ndarray], v: list[np.ndarray], object_pose: pin.SE3,
              object_twist: np.ndarray) -> None:
        """Set the state.

        Args:
            q: Per arm (cascade order), configuration, shape (nq_i,).
            v: Per arm, joint velocity, shape (nv_i,).
            object_pose: World placement of the object frame O.
            object_twist: Object twist in O (LOCAL), ``[v; w]``, shape (6,).
        """

    @abstractmethod
    def measure(self) -> tuple[list[np.ndarray], list[np.ndarray]]:
        """Per arm, copies of the configuration (nq_i,) and joint velocity (nv_i,)."""

    @abstractmethod
    def advance(self, torques: list[np.ndarray], duration: float, dt: float) -> Advance:
        """Hold the joint torques (zero-order hold) for ``duration`` [s] in steps ``dt`` [s].

        Args:
            torques: Per arm, joint torques, shape (nv_i,) [N m].
            duration: Control period [s], a whole multiple of ``dt``.
            dt: Integration step [s].
        """

    @abstractmethod
    def object_pose(self) -> pin.SE3:
        """World placement of the object frame O now."""

    def tool_wrenches(self) -> np.ndarray:
        """What a wrist force/torque sensor at each tool reads now: the wrench arm i
        applies on the object, at its tool in T_i (LOCAL), task rows, at the current
        state under the torques last applied (zero before the first
        :meth:`advance`), shape (m, dim) [N; N m]. The same convention as
        :attr:`Advance.wrenches`, but at an instant instead of a period's mean.

        Raises:
            MasterHelperError: the engine cannot tell (the default).
        """
        raise MasterHelperError(f"the plant {type(self).__name__} gives no tool wrenches: "
                                "it cannot carry a wrist force/torque sensor")

    @property
    def gives_tool_wrenches(self) -> bool:
        """Whether :meth:`tool_wrenches` is implemented."""
        return type(self).tool_wrenches is not Plant.tool_wrenches

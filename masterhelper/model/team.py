"""A team: m arms, one payload and one grasp per arm.

The team owns the transition chains of Gao & Cheng (1991):

* velocity chain (Eq. 12): the object twist in O gives each tool's twist,
  ``nu_T_i = (g_iMo).act(nu_O)``;
* force chain (Eq. 4): a wrench at tool i (in T_i) is ``(oMg_i).act(f_i)`` at
  the object, and ``(g_jMg_i).act(f_i)`` at tool j;
* grasp map ``G = [oMg_1* ... oMg_m*]`` (dual action matrices), net object
  wrench ``= G [f_1; ...; f_m]``;
* the augmented master model: an arm with the payload rigidly appended at its
  tool, whose ``rnea`` is the paper's ``M̄ a + N̄`` (Eq. 22).

Planar teams use the in-plane rows (vx, vy, wz) of every spatial quantity.
Arms are held in cascade order: ``team.arms[0]`` is the master.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import pinocchio as pin

from ..errors import InvalidValue, MasterHelperError, ShapeError
from .arm import Arm
from .payload import Payload

ORTHONORMAL_TOL = 1e-9


def check_placement(field: str, placement) -> pin.SE3:
    """A placement as pin.SE3, from an SE3 or a (4, 4) homogeneous matrix.

    Raises:
        InvalidValue: the rotation is not orthonormal or is a reflection, or a
            value is not finite.
    """
    if isinstance(placement, pin.SE3):
        H = placement.homogeneous
    else:
        H = np.asarray(placement, dtype=float)
        if H.shape != (4, 4):
            raise ShapeError(field, (4, 4), H.shape)
    if not np.all(np.isfinite(H)):
        raise InvalidValue(field, H.tolist(), "values must be finite")
    R = H[:3, :3]
    err = np.abs(R.T @ R - np.eye(3)).max()
    if err > ORTHONORMAL_TOL:
        raise InvalidValue(field, np.round(R, 6).tolist(),
                           f"rotation is not orthonormal (|R^T R - I| = {err:.2g})")
    if np.linalg.det(R) < 0:
        raise InvalidValue(field, np.round(R, 6).tolist(),
                           "rotation is a reflection (det -1), not a rotation")
    return pin.SE3(R.copy(), H[:3, 3].copy())


class Team:
    """Arms, payload and grasps, in cascade order (master first).

    Args:
        arms: The arms, each with a unique name.
        payload: The carried object.
        grasps: Per arm, the tool frame's placement in the object frame
            (``oMg_i``, tool rigidly coincident with its grasp frame).
        order: Arm names, master first; the order of ``arms`` if None.
    """

    def __init__(self, arms: Sequence[Arm], payload: Payload,
                 grasps: Sequence[pin.SE3 | np.ndarray], order: Sequence[str] | None = None):
        if len(arms) == 0:
            raise InvalidValue("team.arms", [], "a team needs at least one arm")
        if len(grasps) != len(arms):
            raise ShapeError("team.grasps", (len(arms),), (len(grasps),))
        names = [a.name for a in arms]
        dup = sorted({n for n in names if names.count(n) > 1})
        if dup:
            raise InvalidValue("team.arms.name", dup[0], "arm names must be unique")
        checked = [check_placement(f"arm {a.name!r}.grasp", g) for a, g in zip(arms, grasps)]
        if order is None:
            order = names
        order = list(order)
        if sorted(order) != sorted(names):
            raise InvalidValue("team.order", order, f"must name each arm once: {names}")
        index = {n: i for i, n in enumerate(names)}
        self.arms: list[Arm] = [arms[index[n]] for n in order]
        #: Per arm (cascade order), the tool's placement in the object frame, oMg_i.
        self.grasps: list[pin.SE3] = [checked[index[n]] for n in order]
        self.payload = payload

        planar = {a.planar for a in self.arms}
        if len(planar) != 1:
            raise InvalidValue("team.planar", sorted(planar), "all arms must be planar or none")
        self.planar = planar.pop()
        gravity = [np.asarray(a.model.gravity.linear) for a in self.arms]
        if any(np.abs(g - gravity[0]).max() > 1e-12 for g in gravity):
            raise InvalidValue("team.gravity", [g.tolist() for g in gravity],
                               "all arms must share the world's gravity")
        #: Gravity in the world [m/s^2], shape (3,).
        self.gravity = gravity[0].copy()
        if self.planar:
            for a, g in zip(self.arms, self.grasps):
                if abs(g.rotation[2, 2] - 1.0) > ORTHONORMAL_TOL:
                    raise InvalidValue(f"arm {a.name!r}.grasp", g.rotation.tolist(),
                                       "a planar grasp may only rotate about z")
        self.rows = self.arms[0].task_rows
        #: Task-space dimension: 3 (planar) or 6.
        self.dim = len(self.rows)
        #: Which task rows are forces and which torques (indices into ``rows``).
        self.force_rows = np.array([0, 1]) if self.planar else np.arange(3)
        self.torque_rows = np.array([2]) if self.planar else np.arange(3, 6)
        #: Per arm, ``oMg_i*`` (the dual action matrix of its grasp), task rows,
        #: shape (m, dim, dim): the grasp map's blocks, fixed with the grasps.
        self.grasp_duals = np.stack([self.reduce(g.toDualActionMatrix()) for g in self.grasps])

    @property
    def m(self) -> int:
        """Number of arms."""
        return len(self.arms)

    def arm(self, name: str) -> Arm:
        """The arm with this name."""
        for a in self.arms:
            if a.name == name:
                return a
        raise MasterHelperError(f"no arm named {name!r} in the team; arms: "
                                f"{[a.name for a in self.arms]}")

    # ------------------------------------------------------------- chains
    def reduce(self, matrix: np.ndarray) -> np.ndarray:
        """The task rows and columns of a (6, 6) spatial matrix: (dim, dim)."""
        return matrix[np.ix_(self.rows, self.rows)]

    def grasp_map(self) -> np.ndarray:
        """Grasp map ``G = [oMg_1* ... oMg_m*]``, shape (dim, dim m).

        ``G @ concatenate(f_i)``, each ``f_i`` a wrench at tool i in T_i, is the
        net wrench on the object in O.
        """
        return np.hstack(list(self.grasp_duals))

    def tool_twists(self, twist_in_object: np.ndarray) -> list[np.ndarray]:
        """Velocity chain: each tool's twist in its own frame, shape (6,) each.

        Args:
            twist_in_object: Object twist in O, ``[v; w]``, shape (6,) [m/s; rad/s].
        """
        nu = pin.Motion(np.asarray(twist_in_object, dtype=float))
        return [g.actInv(nu).vector for g in self.grasps]

    def tool_to_tool(self, src: int, dst: int) -> pin.SE3:
        """Placement of tool ``src`` in tool ``dst``: ``g_dst M g_src``."""
        return self.grasps[dst].actInv(self.grasps[src])

    def move_wrench(self, wrench_at_src: np.ndarray, src: int, dst: int) -> np.ndarray:
        """Force chain: a wrench at tool ``src`` (in T_src) moved through the
        object to tool ``dst`` (in T_dst), shape (6,) [N; N m]."""
        return self.tool_to_tool(src, dst).act(pin.Force(np.asarray(wrench_at_src, float))).vector

    def internal_wrench(self, wrenches: np.ndarray) -> np.ndarray:
        """The squeezing part of the arms' wrenches on the object.

        Each arm's wrench is moved to O (``w_i = oMg_i* f_i``) and compared with an
        equal share of the net wrench, ``w_i - (1/m) sum_j w_j``. This is the
        null-space part ``(I - G^# G) F`` of the grasp map for the non-squeezing
        generalized inverse ``G^# = [(1/m) oMg_i*^-1]`` of Erhart & Hirche
        (IEEE T-RO 31(5), 2015), which, unlike the Moore–Penrose inverse, does
        not mix force and torque units.

        Args:
            wrenches: Each arm's wrench on the object at its tool, in T_i, task
                rows, shape (..., m, dim) [N; N m] (leading axes: e.g. time).

        Returns:
            The internal part of each arm's wrench, in O, shape (..., m, dim).
        """
        wrenches = np.asarray(wrenches)
        # One matrix product per arm over all leading axes (an einsum or a stacked
        # matmul of 6 x 6 blocks costs several times more on a whole log).
        in_object = np.stack([wrenches[..., i, :] @ dual.T
                              for i, dual in enumerate(self.grasp_duals)], axis=-2)
        return in_object - in_object.mean(axis=-2, keepdims=True)

    # --------------------------------------------------- augmented model
    def augmented_model(self, index: int = 0) -> pin.Model:
        """Arm ``index`` with the payload's inertia rigidly appended at its tool.

        Its ``rnea`` is the torque the arm needs to carry the payload alone
        (payload gravity included), the paper's ``M̄_1 a + N̄_1`` (Eq. 22).
        """
        arm = self.arms[index]
        model = arm.model.copy()
        joint = arm.tool_joint_id
        joint_M_tool = arm.model.frames[arm.tool_frame_id].placement
        joint_M_object = joint_M_tool * self.grasps[index].inverse()
        model.inertias[joint] = model.inertias[joint] + joint_M_object.act(self.payload.inertia)
        model.addFrame(pin.Frame("payload", joint, arm.tool_frame_id, joint_M_object,
                                 pin.FrameType.OP_FRAME))
        return model

    def describe(self) -> str:
        """A few lines a person can read: arms, roles, limits, payload."""
        lines = [f"team of {self.m} arm(s){' (planar)' if self.planar else ''}, "
                 f"payload {self.payload.mass:g} kg {self.payload.shape['type']}"]
        for i, (a, g) in enumerate(zip(self.arms, self.grasps)):
            role = "master" if i == 0 else "helper"
            lim = "unlimited" if a.torque_limit is None else \
                "[" + ", ".join(f"{x:g}" for x in a.torque_limit) + f"] N m ({a.limit_coordinates})"
            lines.append(f"  {i + 1}. {a.name:<10} {role:<6} {a.source} nv={a.nv} "
                         f"tool={a.tool_frame}"
                         f" grasp at {np.round(g.translation, 4).tolist()} m, limits {lim}")
        return "\n".join(lines)

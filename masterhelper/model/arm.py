"""One robot arm: a URDF (or an example-robot-data name) loaded into Pinocchio.

The arm's base placement is baked into its model, so the model's universe
frame *is* the world frame: every placement an :class:`Arm` returns is in the
world, and its gravity is the world's gravity.
"""

from __future__ import annotations

import contextlib
import copy
import functools
import io
import os
import sys
import tempfile
from collections.abc import Sequence
from pathlib import Path

import numpy as np
import pinocchio as pin

from ..errors import (
    FrameNotFound,
    InvalidValue,
    JointCountError,
    RobotNotFound,
    ShapeError,
    URDFError,
)
from .limits import check_position_limit, check_velocity_limit

#: Rows of a spatial vector ``[linear; angular]`` that a planar arm (x-y plane,
#: rotation about z) uses: vx, vy, wz.
PLANAR_ROWS = np.array([0, 1, 5])
SPATIAL_ROWS = np.arange(6)

LIMIT_COORDINATES = ("joint", "absolute")


def robot_data_names() -> list[str]:
    """Names that :meth:`Arm.from_robot_data` accepts."""
    import example_robot_data

    return sorted(example_robot_data.ROBOTS)


class Arm:
    """A serial arm with a tool frame, a base placement and torque limits.

    Args:
        model: Pinocchio model of the arm, base at its universe frame.
        name: Name of the arm in the team (unique there).
        tool_frame: Frame of the model that grasps the payload.
        base_placement: Placement of the model's universe frame in the world;
            identity if None. Baked into ``self.model``.
        torque_limit: Per-joint limits ``|tau_j| <= limit_j`` [N m], shape (nv,),
            ``inf`` for an unlimited joint; ``"urdf"`` takes the model's effort
            limits (zeros there mean unlimited); None means unlimited.
        limit_coordinates: ``"joint"`` (limits on joint torques) or
            ``"absolute"`` (planar serial arms only: limits on the generalized
            forces of absolute link angles, as in Gao & Cheng 1991).
        planar: The arm moves in the world x-y plane; task rows are vx, vy, wz.
        gravity: Gravity acceleration in the world [m/s^2], shape (3,).
        visual_model: Optional visual geometry for replay.
        source: Where the arm came from (a path or a robot name), for messages.
        ik_seed: Joint configuration to start inverse kinematics from, shape (nq,)
            (after locking); the model's neutral configuration if None.
        locked_joints: Joints to lock (e.g. a gripper's fingers), by name, or a
            mapping name -> value [rad or m]; locked at 0 (or the given value).
        velocity_limit: Per-joint ``|v_j| <= limit_j`` [rad/s or m/s], shape (nv,),
            ``inf`` for an unlimited joint; ``"urdf"`` (the model's velocity limits,
            zeros there mean unlimited), ``"none"`` or None: unlimited.
        position_limit: Per joint ``[lower, upper]`` [rad or m], or one number x
            for ``|q_j| <= x``; ``"urdf"`` (the model's), ``"none"`` or None.
    """

    def __init__(
        self,
        model: pin.Model,
        *,
        name: str,
        tool_frame: str,
        base_placement: pin.SE3 | None = None,
        torque_limit: Sequence[float] | np.ndarray | str | None = "urdf",
        limit_coordinates: str = "joint",
        planar: bool = False,
        gravity: Sequence[float] = (0.0, 0.0, -9.81),
        visual_model: pin.GeometryModel | None = None,
        source: str = "",
        ik_seed: Sequence[float] | np.ndarray | None = None,
        locked_joints: Sequence[str] | dict[str, float] = (),
        velocity_limit: Sequence[float] | np.ndarray | str | None = "urdf",
        position_limit: Sequence | np.ndarray | str | None = "urdf",
    ):
        self.name = name
        self.source = source
        self.model = model.copy()
        self.visual_model = visual_model.copy() if visual_model is not None else None
        #: Joints of the source model locked out of ``self.model``, name -> value
        #: [rad or m] (empty if none); another engine built from the same URDF
        #: must fix them at these values too.
        self.locked_joints: dict[str, float] = {}
        if locked_joints:
            self._lock(locked_joints)
        if base_placement is None:
            base_placement = pin.SE3.Identity()
        self.base_placement = pin.SE3(base_placement)
        self._bake_base(self.base_placement)
        self.model.gravity = pin.Motion(_vector(f"arm {name!r}.gravity", gravity, 3), np.zeros(3))
        self.data = self.model.createData()

        if not self.model.existFrame(tool_frame):
            names = [f.name for f in self.model.frames]
            raise FrameNotFound(tool_frame, names, arm=name, ends=self.chain_end_frames())
        self.tool_frame = tool_frame
        self.tool_frame_id = self.model.getFrameId(tool_frame)
        self.tool_joint_id = self.model.frames[self.tool_frame_id].parentJoint

        self.planar = bool(planar)
        self.task_rows = PLANAR_ROWS if self.planar else SPATIAL_ROWS
        self.nq, self.nv = self.model.nq, self.model.nv

        #: Names of the velocity coordinates (one per nv), e.g. ``panda_joint4``.
        self.joint_names = _coordinate_names(self.model, "nvs")
        self.torque_limit = self._check_limit(torque_limit)
        #: ``|v_j| <= velocity_limit[j]`` [rad/s or m/s], shape (nv,) (inf: unlimited),
        #: or None without any velocity limit.
        self.velocity_limit = check_velocity_limit(
            f"arm {name!r}.velocity_limit", velocity_limit, self.model, self.joint_hint("nvs"))
        #: ``(lower, upper)`` per configuration coordinate, shape (nq,) each [rad or m]
        #: (+-inf: unlimited), or None without any position limit.
        self.position_limit = check_position_limit(
            f"arm {name!r}.position_limit", position_limit, self.model, self.joint_hint("nvs"))
        self.limit_coordinates = limit_coordinates
        self.limit_map = self._limit_map(limit_coordinates)
        # tau_joint = limit_map_inv @ tau_limited: maps a deficit back to joints.
        self.limit_map_inv = np.linalg.inv(self.limit_map)

        #: Whether ``ik_seed`` was given (else the planner tries several starts).
        self.ik_seed_given = ik_seed is not None
        if ik_seed is None:
            self.ik_seed = pin.neutral(self.model)
        else:
            arr = np.asarray(ik_seed, dtype=float).reshape(-1)
            if arr.size != self.nq:
                raise JointCountError(f"arm {name!r}.ik_seed", self.joint_hint("nqs"), arr.size)
            self.ik_seed = _vector(f"arm {name!r}.ik_seed", arr, self.nq)

    # ---------------------------------------------------------------- names
    def joint_hint(self, per: str = "nvs") -> tuple[list[str], list[str]]:
        """``(names, locked)``: the joint name of each coordinate (``per`` = "nvs" for
        velocities/torques, "nqs" for configurations) and the locked joints' names."""
        return _coordinate_names(self.model, per), list(self.locked_joints)

    def chain_end_frames(self) -> list[str]:
        """Frames at the ends of the arm's chain (bodies and operational frames on
        joints with no child joint, not hanging from a locked joint), deepest first:
        a Panda's ``panda_hand_tcp, panda_hand, panda_link8, panda_link7``."""
        model = self.model
        has_child = {model.parents[j] for j in range(1, model.njoints)}
        leaves = {j for j in range(1, model.njoints) if j not in has_child}
        locked = set(self.locked_joints)
        found = []
        for fid, frame in enumerate(model.frames):
            if frame.parentJoint not in leaves or frame.type not in (pin.FrameType.BODY,
                                                                      pin.FrameType.OP_FRAME):
                continue
            depth, cur, seen, under_locked = 0, fid, set(), False
            while cur not in seen and cur != 0:
                seen.add(cur)
                under_locked |= model.frames[cur].name in locked
                cur = model.frames[cur].parentFrame
                depth += 1
            if not under_locked:
                found.append((-depth, fid, frame.name))
        return [name for _, _, name in sorted(found)]

    # ------------------------------------------------------------------ loaders
    @classmethod
    def from_urdf(cls, path: str | os.PathLike, *, tool_frame: str, name: str | None = None,
                  package_dirs: Sequence[str] = (), with_visuals: bool = True,
                  **kwargs) -> Arm:
        """Load an arm from a URDF file.

        Args:
            path: The URDF file.
            tool_frame: Frame that grasps the payload.
            name: Arm name; the file's stem if None.
            package_dirs: Folders to resolve ``package://`` mesh paths against;
                the URDF's own folder and its parents are always searched.
            with_visuals: Also load the visual geometry (for replay).
            **kwargs: Passed on to :class:`Arm`.
        """
        path = Path(path)
        if not path.is_file():
            raise RobotNotFound(str(path), "URDF file not found")
        try:
            with _quiet() as chatter:
                model = pin.buildModelFromUrdf(str(path))
        except (RuntimeError, ValueError) as exc:
            reason = _first_line(exc)
            if chatter:  # urdfdom says what is wrong on stderr, not in the exception
                said = " ".join(chatter[0].removeprefix("Error:").split())
                reason += f"; the parser says: {said[:160]}"
            raise URDFError(str(path), reason) from None
        if model.nv == 0:
            raise URDFError(str(path), "the model has no moving joint")
        visual = None
        if with_visuals:
            dirs = [str(p) for p in package_dirs] + [str(p) for p in path.resolve().parents][:4]
            try:
                with _quiet():
                    visual = pin.buildGeomFromUrdf(model, str(path), pin.GeometryType.VISUAL,
                                                  package_dirs=dirs)
            except (RuntimeError, ValueError):
                visual = None  # meshes missing: dynamics still load; replay draws no arm body
        return cls(model, name=name or path.stem, tool_frame=tool_frame, visual_model=visual,
                   source=str(path), **kwargs)

    @classmethod
    def from_robot_data(cls, robot: str, *, tool_frame: str, name: str | None = None,
                        with_visuals: bool = True, **kwargs) -> Arm:
        """Load an arm shipped by example-robot-data, e.g. ``"ur5"`` or ``"panda"``.

        Args:
            robot: example-robot-data name.
            tool_frame: Frame that grasps the payload (``"tool0"`` on the UR5).
            name: Arm name; ``robot`` if None.
            with_visuals: Also load the visual geometry (for replay).
            **kwargs: Passed on to :class:`Arm`.
        """
        names = robot_data_names()
        if robot not in names:
            raise RobotNotFound(robot, "not an example-robot-data robot", names)
        model, visual = _robot_data(robot)  # Arm copies both: the cache stays pristine
        return cls(model, name=name or robot, tool_frame=tool_frame,
                   visual_model=visual if with_visuals else None,
                   source=robot, **kwargs)

    @classmethod
    def load(cls, robot: str | os.PathLike, **kwargs) -> Arm:
        """Load from a URDF path (anything ending in ``.urdf`` or an existing file)
        or else an example-robot-data name."""
        text = str(robot)
        if text.endswith(".urdf") or os.sep in text or Path(text).is_file():
            return cls.from_urdf(text, **kwargs)
        return cls.from_robot_data(text, **kwargs)

    # -------------------------------------------------------------- dynamics
    def mass_matrix(self, q: np.ndarray) -> np.ndarray:
        """Joint-space inertia M(q), shape (nv, nv) [kg m^2 or kg]."""
        return pin.crba(self.model, self.data, q).copy()

    def nonlinear_effects(self, q: np.ndarray, v: np.ndarray) -> np.ndarray:
        """N(q, v): Coriolis, centrifugal and gravity torques, shape (nv,) [N m]."""
        return pin.nonLinearEffects(self.model, self.data, q, v).copy()

    def inverse_dynamics(self, q: np.ndarray, v: np.ndarray, a: np.ndarray) -> np.ndarray:
        """Joint torques ``M a + N`` for the arm alone (no payload), shape (nv,) [N m]."""
        return pin.rnea(self.model, self.data, q, v, a).copy()

    def tool_placement(self, q: np.ndarray) -> pin.SE3:
        """Placement of the tool frame in the world."""
        pin.framesForwardKinematics(self.model, self.data, q)
        return pin.SE3(self.data.oMf[self.tool_frame_id])

    def tool_jacobian(self, q: np.ndarray) -> np.ndarray:
        """Tool Jacobian in the tool frame (LOCAL), ``[linear; angular]``, shape (6, nv)."""
        return pin.computeFrameJacobian(self.model, self.data, q, self.tool_frame_id,
                                        pin.LOCAL).copy()

    def tool_drift(self, q: np.ndarray, v: np.ndarray) -> np.ndarray:
        """Tool spatial acceleration at zero joint acceleration, ``J̇ v``.

        Returns:
            LOCAL spatial acceleration of the tool frame, ``[linear; angular]``,
            shape (6,) [m/s^2; rad/s^2].
        """
        pin.forwardKinematics(self.model, self.data, q, v, np.zeros(self.nv))
        return pin.getFrameAcceleration(self.model, self.data, self.tool_frame_id,
                                        pin.LOCAL).vector.copy()

    def tool_twist(self, q: np.ndarray, v: np.ndarray) -> np.ndarray:
        """Tool twist in the tool frame (LOCAL), shape (6,) [m/s; rad/s]."""
        pin.forwardKinematics(self.model, self.data, q, v)
        velocity = pin.getFrameVelocity(self.model, self.data, self.tool_frame_id, pin.LOCAL)
        return velocity.vector.copy()

    def with_link_mass_scale(self, scale: float) -> Arm:
        """A copy whose every link's mass and rotational inertia are ``scale`` times
        this arm's (same kinematics, limits and names): a plant's true arm."""
        other = copy.copy(self)
        other.model = self.model.copy()
        for j in range(1, other.model.njoints):
            Y = other.model.inertias[j]
            other.model.inertias[j] = pin.Inertia(scale * Y.mass, Y.lever, scale * Y.inertia)
        other.data = other.model.createData()
        return other

    def with_torque_limit_scale(self, scale: float) -> Arm:
        """A copy whose torque limits are ``scale`` times this arm's (same model, data
        and everything else; an arm without limits stays without): e.g. the limits an
        allocator plans with when part of them is kept free for feedback."""
        other = copy.copy(self)
        if self.torque_limit is not None:
            other.torque_limit = float(scale) * np.asarray(self.torque_limit, dtype=float)
        return other

    # ---------------------------------------------------------------- limits
    def limited_torque(self, tau: np.ndarray) -> np.ndarray:
        """Joint torques in the coordinates the limits are stated in, shape (nv,)."""
        return self.limit_map @ tau

    def limit_violation(self, tau: np.ndarray) -> float:
        """How far ``tau`` (joint torques) lies outside the limits [N m]; 0 inside."""
        if self.torque_limit is None:
            return 0.0
        return float(max(0.0, np.max(np.abs(self.limited_torque(tau)) - self.torque_limit)))

    # -------------------------------------------------------------- internals
    def _bake_base(self, base: pin.SE3) -> None:
        """Make the model's universe the world: left-multiply everything on joint 0."""
        model = self.model
        for j in range(1, model.njoints):
            if model.parents[j] == 0:
                model.jointPlacements[j] = base * model.jointPlacements[j]
        for frame in model.frames:
            if frame.parentJoint == 0 and frame.name != "universe":
                frame.placement = base * frame.placement
        if self.visual_model is not None:
            for geom in self.visual_model.geometryObjects:
                if geom.parentJoint == 0:
                    geom.placement = base * geom.placement

    def _lock(self, locked) -> None:
        """Replace the model by one with ``locked`` joints fixed (pin.buildReducedModel)."""
        values = dict(locked) if isinstance(locked, dict) else {n: 0.0 for n in locked}
        names = list(self.model.names)[1:]
        q_ref = pin.neutral(self.model)
        ids = []
        for joint, value in values.items():
            if not self.model.existJointName(joint):
                raise InvalidValue(f"arm {self.name!r}.locked_joints", joint,
                                   f"no such joint{_hint(joint, names)}")
            jid = self.model.getJointId(joint)
            if self.model.joints[jid].nq != 1:
                raise InvalidValue(f"arm {self.name!r}.locked_joints", joint,
                                   "only one-degree-of-freedom joints can be locked")
            q_ref[self.model.joints[jid].idx_q] = float(value)
            ids.append(jid)
        self.locked_joints = {joint: float(value) for joint, value in values.items()}
        if self.visual_model is not None:
            self.model, self.visual_model = pin.buildReducedModel(self.model, self.visual_model,
                                                                  ids, q_ref)
        else:
            self.model = pin.buildReducedModel(self.model, ids, q_ref)

    def _check_limit(self, limit) -> np.ndarray | None:
        field = f"arm {self.name!r}.torque_limit"
        if limit is None or (isinstance(limit, str) and limit == "none"):
            return None
        if isinstance(limit, str):
            if limit != "urdf":
                raise InvalidValue(field, limit, "expected a list of numbers, 'urdf' or 'none'")
            effort = np.array(self.model.effortLimit, dtype=float)
            if effort.size != self.model.nv or not np.any((effort > 0) & np.isfinite(effort)):
                return None
            return np.where(effort > 0, effort, np.inf)
        arr = np.asarray(limit, dtype=float).reshape(-1)
        if arr.size != self.model.nv:
            raise JointCountError(field, self.joint_hint("nvs"), arr.size)
        if np.any(np.isnan(arr)):
            raise InvalidValue(field, arr.tolist(), "NaN limit; use inf for an unlimited joint")
        if np.any(arr <= 0):
            raise InvalidValue(field, arr.tolist(), "limits must be > 0 (inf for unlimited)")
        return arr

    def _limit_map(self, coordinates: str) -> np.ndarray:
        field = f"arm {self.name!r}.limit_coordinates"
        n = self.model.nv
        if coordinates == "joint":
            return np.eye(n)
        if coordinates != "absolute":
            raise InvalidValue(field, coordinates, f"expected one of {LIMIT_COORDINATES}")
        # Absolute link angles q_abs = T q_rel (T lower-triangular ones) exist only
        # for a planar serial chain of revolute z joints.
        model = self.model
        serial = all(model.parents[j] == j - 1 for j in range(1, model.njoints))
        revolute_z = all(
            model.joints[j].shortname() in ("JointModelRZ", "JointModelRevoluteUnboundedZ")
            for j in range(1, model.njoints))
        if not (self.planar and serial and revolute_z and model.nq == n):
            raise InvalidValue(field, coordinates,
                               "'absolute' needs a planar serial arm of revolute z joints")
        T = np.tril(np.ones((n, n)))
        # tau_rel = T^T tau_abs, so tau_abs = T^-T tau_rel.
        return np.linalg.inv(T).T


@functools.lru_cache(maxsize=8)
def _robot_data(robot: str) -> tuple[pin.Model, pin.GeometryModel]:
    """example-robot-data's model and visual model of ``robot``, loaded once per process
    (a load parses the URDF and its meshes: ~2 s for a Panda)."""
    import example_robot_data

    with _quiet():
        wrapper = example_robot_data.load(robot)
    return wrapper.model, wrapper.visual_model


def prefixed(model: pin.Model, prefix: str) -> pin.Model:
    """A copy of ``model`` whose joint and frame names start with ``prefix``
    (``pin.appendModel`` needs unique names)."""
    out = model.copy()
    for j in range(1, out.njoints):
        out.names[j] = prefix + out.names[j]
    for f in out.frames:
        if f.name != "universe":
            f.name = prefix + f.name
    return out


def _coordinate_names(model: pin.Model, per: str) -> list[str]:
    """The joint name of each coordinate: ``per`` = "nvs" (velocity) or "nqs" (configuration)."""
    counts = getattr(model, per)
    names = []
    for jid in range(1, model.njoints):
        names += [model.names[jid]] * counts[jid]
    return names


def _vector(field: str, value, size: int) -> np.ndarray:
    arr = np.asarray(value, dtype=float).reshape(-1)
    if arr.size != size:
        raise ShapeError(field, (size,), (arr.size,))
    if not np.all(np.isfinite(arr)):
        raise InvalidValue(field, arr.tolist(), "values must be finite")
    return arr


def _hint(name: str, available: Sequence[str]) -> str:
    from ..errors import close_matches

    matches = close_matches(name, available)
    return f"; did you mean {matches[0]!r}?" if matches else ""


def _first_line(exc: BaseException) -> str:
    text = str(exc).strip().splitlines()
    return text[0] if text else type(exc).__name__


@contextlib.contextmanager
def _quiet():
    """Silence loaders that print: Python's stdout (example-robot-data) and file
    descriptor 2 (urdfdom, in C++).

    Yields a list holding, after the block, the non-empty lines printed on fd 2;
    on success they are passed on to stderr (they are warnings then).
    """
    lines: list[str] = []
    sys.stderr.flush()
    try:
        saved = os.dup(2)
    except OSError:  # no stderr to capture
        with contextlib.redirect_stdout(io.StringIO()):
            yield lines
        return
    failed = False
    try:
        with tempfile.TemporaryFile() as tmp, contextlib.redirect_stdout(io.StringIO()):
            os.dup2(tmp.fileno(), 2)
            try:
                yield lines
            except BaseException:
                failed = True
                raise
            finally:
                os.dup2(saved, 2)
                tmp.seek(0)
                text = tmp.read().decode("utf-8", "replace")
                lines += [ln.strip() for ln in text.splitlines() if ln.strip()]
    finally:
        os.close(saved)
        if lines and not failed:
            sys.stderr.write("".join(line + "\n" for line in lines))

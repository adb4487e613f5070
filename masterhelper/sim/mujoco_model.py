"""The MuJoCo model of a team (what :class:`~masterhelper.sim.mujoco_plant.MujocoPlant`
simulates), built from the team itself, not written per robot:

* each arm is compiled from its own URDF by MuJoCo's URDF importer (``MjSpec``),
  with visual and collision elements stripped (dynamics only) and
  ``fusestatic="false"`` so massless tool links stay bodies; it is attached under
  a frame at ``arm.base_placement`` with its names prefixed ``<arm>/``;
* the joints the :class:`~masterhelper.arm.Arm` locked (``arm.locked_joints``)
  are removed and their values baked into the child bodies' placements; mimic
  equalities the importer creates are removed (Pinocchio ignores mimic tags);
* every joint loses what the importer adds beyond Pinocchio's model: position
  limits, the effort limit turned into ``actuatorfrcrange``, damping,
  frictionloss and armature — the controller clips, not the engine; friction,
  when asked for, is applied by :class:`MujocoPlant` as joint torques so that
  both plants can share one friction model;
* one motor per joint (gear 1, no control or force range);
* the payload is a body with the payload's mass, centre of mass (the body
  origin, O) and rotational inertia: a free joint, or for planar teams two
  slides (world x, y) and a hinge (world z), mirroring the Pinocchio closed
  chain's planar joint, in the plane of the tools;
* one site-to-site ``weld`` per grasp (tool site on the arm's tool frame, grasp
  site at ``team.grasps[i]`` on the payload), with the given ``solref`` and
  ``solimp`` or MuJoCo's own defaults;
* contacts are disabled unless ``contacts=True`` (then primitive collision
  shapes of the URDFs and the payload's shape collide; meshes never load).
"""

from __future__ import annotations

import contextlib
import functools
import io
import math
import xml.etree.ElementTree as ET
from collections.abc import Sequence
from pathlib import Path

import numpy as np
import pinocchio as pin

from ..errors import InvalidValue, MissingDependency, ShapeError, URDFError
from ..model.arm import Arm
from ..model.team import Team

#: Integrator names accepted (MuJoCo's own spelling in MJCF).
INTEGRATORS = ("Euler", "RK4", "implicit", "implicitfast")
#: MuJoCo's defaults for equality constraints (used when solref/solimp are None).
MUJOCO_DEFAULT_SOLREF = (0.02, 1.0)
MUJOCO_DEFAULT_SOLIMP = (0.9, 0.95, 0.001, 0.5, 2.0)
OBJECT_BODY = "object"
TOOL_SITE = "tool_site"


def require_mujoco():
    """The ``mujoco`` module (imported on first use: a scenario on another engine does
    not load it), or a :class:`MissingDependency` saying how to install it."""
    try:
        import mujoco
    except ImportError:  # pragma: no cover - exercised only without mujoco
        raise MissingDependency("mujoco", "the MuJoCo plant") from None
    return mujoco


# --------------------------------------------------------------- validation
def check_solref(solref) -> tuple[float, float] | None:
    if solref is None:
        return None
    try:
        arr = np.asarray(solref, dtype=float).reshape(-1)
    except (TypeError, ValueError):
        raise InvalidValue("plant.mujoco.solref", solref, "expected 2 numbers") from None
    if arr.size != 2:
        raise ShapeError("plant.mujoco.solref", (2,), (arr.size,))
    if not np.all(np.isfinite(arr)) or not (np.all(arr > 0) or np.all(arr < 0)):
        raise InvalidValue("plant.mujoco.solref", arr.tolist(),
                           "expected [timeconst > 0 s, dampratio > 0] or "
                           "[-stiffness, -damping] (both < 0)")
    return float(arr[0]), float(arr[1])


def check_solimp(solimp) -> tuple[float, ...] | None:
    if solimp is None:
        return None
    try:
        arr = np.asarray(solimp, dtype=float).reshape(-1)
    except (TypeError, ValueError):
        raise InvalidValue("plant.mujoco.solimp", solimp, "expected 3 or 5 numbers") from None
    if arr.size not in (3, 5):
        raise ShapeError("plant.mujoco.solimp", "(3,) or (5,)", (arr.size,))
    if arr.size == 3:
        arr = np.concatenate([arr, MUJOCO_DEFAULT_SOLIMP[3:]])
    dmin, dmax, width, mid, power = arr
    ok = (np.all(np.isfinite(arr)) and 0 < dmin < 1 and 0 < dmax < 1 and width > 0
          and 0 < mid < 1 and power >= 1)
    if not ok:
        raise InvalidValue("plant.mujoco.solimp", arr.tolist(),
                           "expected [dmin, dmax in (0, 1), width > 0 m, midpoint in (0, 1), "
                           "power >= 1]")
    return tuple(float(x) for x in arr)


def check_integrator(integrator: str) -> str:
    if integrator not in INTEGRATORS:
        raise InvalidValue("plant.mujoco.integrator", integrator, f"expected one of {INTEGRATORS}")
    return integrator


def check_positive(field: str, value, *, allow_zero: bool = False) -> float:
    try:
        x = float(value)
    except (TypeError, ValueError):
        raise InvalidValue(field, value, "expected a number") from None
    if not math.isfinite(x) or x < 0 or (x == 0 and not allow_zero):
        raise InvalidValue(field, value, "expected a finite number >= 0" if allow_zero
                           else "expected a finite number > 0")
    return x


# ------------------------------------------------------------------ URDFs
@functools.cache
def _robot_data_urdf(name: str) -> str:
    import example_robot_data

    with contextlib.redirect_stdout(io.StringIO()):
        _robot, _q0, urdf_path, _srdf = example_robot_data.load_full(name)
    return str(urdf_path)


def urdf_path(arm: Arm) -> Path:
    """The URDF an arm was loaded from: ``arm.source`` if it is a file, else the
    example-robot-data robot of that name."""
    source = Path(arm.source)
    if arm.source and source.is_file():
        return source
    if not arm.source:
        raise InvalidValue(f"arm {arm.name!r}.source", arm.source,
                           "the MuJoCo plant needs the arm's URDF path or robot name")
    return Path(_robot_data_urdf(arm.source))


def _dynamics_urdf(path: Path) -> str:
    """The URDF's text without visual/collision meshes, with MuJoCo's compiler
    told to keep static bodies (tool frames) apart."""
    try:
        root = ET.parse(path).getroot()
    except ET.ParseError as exc:
        raise URDFError(str(path), f"not valid XML: {exc}") from None
    for link in root.iter("link"):
        for tag in ("visual", "collision"):
            for element in link.findall(tag):
                link.remove(element)
    for element in root.findall("mujoco"):
        root.remove(element)
    extra = ET.SubElement(root, "mujoco")
    ET.SubElement(extra, "compiler", fusestatic="false", discardvisual="true")
    return ET.tostring(root, encoding="unicode")


def _primitive_collisions(path: Path) -> dict[str, list[ET.Element]]:
    """Per link, the URDF's collision elements with primitive shapes (no meshes)."""
    root = ET.parse(path).getroot()
    out: dict[str, list[ET.Element]] = {}
    for link in root.iter("link"):
        for col in link.findall("collision"):
            geometry = col.find("geometry")
            if geometry is not None and geometry.find("mesh") is None:
                out.setdefault(link.get("name"), []).append(col)
    return out


def _se3(pos, quat_wxyz) -> pin.SE3:
    w, x, y, z = (float(c) for c in quat_wxyz)
    return pin.SE3(pin.Quaternion(w, x, y, z).normalized().matrix(), np.asarray(pos, float))


def _pos_quat(M: pin.SE3) -> tuple[list[float], list[float]]:
    q = pin.Quaternion(M.rotation)
    return M.translation.tolist(), [q.w, q.x, q.y, q.z]


# ----------------------------------------------------------------- model
def _arm_spec(arm: Arm, link_mass_scale: float, contacts: bool):
    """One arm's MjSpec from its URDF, cleaned to Pinocchio's model of it."""
    mj = require_mujoco()
    path = urdf_path(arm)
    try:
        spec = mj.MjSpec.from_string(_dynamics_urdf(path))
    except ValueError as exc:
        raise URDFError(str(path), f"MuJoCo cannot import it: {exc}") from None
    locked = dict(arm.locked_joints)
    for joint in list(spec.joints):
        if joint.name not in locked:
            continue
        body = joint.parent
        value = locked[joint.name]
        axis = np.asarray(joint.axis, float) / np.linalg.norm(joint.axis)
        if joint.type == mj.mjtJoint.mjJNT_HINGE:
            R = pin.AngleAxis(value, axis).matrix()
            p = np.asarray(joint.pos, float)
            local = pin.SE3(R, p - R @ p)
        elif joint.type == mj.mjtJoint.mjJNT_SLIDE:
            local = pin.SE3(np.eye(3), axis * value)
        else:
            raise InvalidValue(f"arm {arm.name!r}.locked_joints", joint.name,
                               "only hinge and slide joints can be locked")
        body.pos, body.quat = _pos_quat(_se3(body.pos, body.quat) * local)
        spec.delete(joint)
    for eq in list(spec.equalities):  # mimic joints: Pinocchio's model ignores them
        if eq.type == mj.mjtEq.mjEQ_JOINT:
            spec.delete(eq)
    off = mj.mjtLimited.mjLIMITED_FALSE
    for joint in spec.joints:
        joint.limited = off
        joint.actfrclimited = off
        joint.actfrcrange = [0.0, 0.0]
        joint.damping = np.zeros_like(np.asarray(joint.damping, float))
        joint.frictionloss = 0.0
        joint.armature = 0.0
        joint.stiffness = np.zeros_like(np.asarray(joint.stiffness, float))
    if link_mass_scale != 1.0:
        for body in spec.bodies:
            if body.name != "world" and body.mass > 0:
                body.mass = body.mass * link_mass_scale
                body.inertia = np.asarray(body.inertia, float) * link_mass_scale
                full = np.asarray(body.fullinertia, float)
                if np.all(np.isfinite(full)):
                    body.fullinertia = full * link_mass_scale
    if contacts:
        _add_primitive_geoms(spec, path)

    names = [arm.model.names[j] for j in range(1, arm.model.njoints)]
    have = [j.name for j in spec.joints]
    if sorted(names) != sorted(have):
        raise InvalidValue(f"arm {arm.name!r}.source", str(path),
                           f"MuJoCo's joints {have} differ from Pinocchio's {names}")
    for j in range(1, arm.model.njoints):
        jm = arm.model.joints[j]
        if jm.nq != 1 or jm.nv != 1:
            raise InvalidValue(f"arm {arm.name!r}.source", arm.model.names[j],
                               f"joint type {jm.shortname()} is not supported by the MuJoCo "
                               "plant (one-degree-of-freedom revolute or prismatic only)")

    tool = spec.body(arm.tool_frame)
    if tool is not None:
        tool.add_site(name=TOOL_SITE, pos=[0.0, 0.0, 0.0])
    else:  # a frame that is not a link: its placement on its parent joint's body
        frame = arm.model.frames[arm.tool_frame_id]
        joint = spec.joint(arm.model.names[frame.parentJoint])
        pos, quat = _pos_quat(frame.placement)
        joint.parent.add_site(name=TOOL_SITE, pos=pos, quat=quat)
    return spec


def _add_primitive_geoms(spec, path: Path) -> None:
    mj = require_mujoco()
    for link, elements in _primitive_collisions(path).items():
        body = spec.body(link)
        if body is None:
            continue
        for col in elements:
            origin = col.find("origin")
            xyz = [float(x) for x in (origin.get("xyz", "0 0 0") if origin is not None
                                      else "0 0 0").split()]
            rpy = [float(x) for x in (origin.get("rpy", "0 0 0") if origin is not None
                                      else "0 0 0").split()]
            pos, quat = _pos_quat(pin.SE3(pin.rpy.rpyToMatrix(*rpy), np.array(xyz)))
            shape = col.find("geometry")[0]
            geom = body.add_geom(pos=pos, quat=quat, mass=0.0)
            if shape.tag == "box":
                geom.type = mj.mjtGeom.mjGEOM_BOX
                geom.size = [0.5 * float(s) for s in shape.get("size").split()]
            elif shape.tag == "cylinder":
                geom.type = mj.mjtGeom.mjGEOM_CYLINDER
                geom.size = [float(shape.get("radius")), 0.5 * float(shape.get("length")), 0]
            elif shape.tag == "sphere":
                geom.type = mj.mjtGeom.mjGEOM_SPHERE
                geom.size = [float(shape.get("radius")), 0, 0]
            else:
                spec.delete(geom)


def _object_height(team: Team) -> float:
    """Height of O's plane for a planar team: the tools' plane minus the grasps' offset."""
    arm = team.arms[0]
    return float(arm.tool_placement(arm.ik_seed).translation[2] - team.grasps[0].translation[2])


def team_spec(team: Team, *, dt: float, solref, solimp, integrator: str,
               link_mass_scale: float, contacts: bool):
    mj = require_mujoco()
    spec = mj.MjSpec()
    spec.modelname = "masterhelper_team"
    spec.compiler.degree = False
    spec.compiler.fusestatic = False
    spec.compiler.autolimits = True
    spec.option.timestep = dt
    spec.option.gravity = np.asarray(team.gravity, float)
    spec.option.integrator = {
        "Euler": mj.mjtIntegrator.mjINT_EULER, "RK4": mj.mjtIntegrator.mjINT_RK4,
        "implicit": mj.mjtIntegrator.mjINT_IMPLICIT,
        "implicitfast": mj.mjtIntegrator.mjINT_IMPLICITFAST}[integrator]
    spec.option.jacobian = mj.mjtJacobian.mjJAC_DENSE
    if not contacts:
        spec.option.disableflags = spec.option.disableflags | mj.mjtDisableBit.mjDSBL_CONTACT

    for arm in team.arms:
        child = _arm_spec(arm, link_mass_scale, contacts)
        pos, quat = _pos_quat(arm.base_placement)
        frame = spec.worldbody.add_frame(pos=pos, quat=quat)
        spec.attach(child, prefix=f"{arm.name}/", frame=frame)

    payload = team.payload
    I = payload.rotational_inertia
    height = _object_height(team) if team.planar else 0.0
    body = spec.worldbody.add_body(name=OBJECT_BODY, pos=[0.0, 0.0, height])
    body.explicitinertial = True
    body.mass = payload.mass
    body.ipos = [0.0, 0.0, 0.0]
    body.fullinertia = [I[0, 0], I[1, 1], I[2, 2], I[0, 1], I[0, 2], I[1, 2]]
    if team.planar:
        body.add_joint(name="object/x", type=mj.mjtJoint.mjJNT_SLIDE, axis=[1, 0, 0])
        body.add_joint(name="object/y", type=mj.mjtJoint.mjJNT_SLIDE, axis=[0, 1, 0])
        body.add_joint(name="object/theta", type=mj.mjtJoint.mjJNT_HINGE, axis=[0, 0, 1])
    else:
        body.add_freejoint(name="object/free")
    shape = payload.shape
    geom = body.add_geom(name="object/shape", mass=0.0, rgba=[0.85, 0.6, 0.2, 0.8])
    if shape["type"] == "box":
        geom.type, geom.size = mj.mjtGeom.mjGEOM_BOX, [0.5 * s for s in shape["size"]]
    elif shape["type"] == "cylinder":
        geom.type = mj.mjtGeom.mjGEOM_CYLINDER
        geom.size = [shape["radius"], 0.5 * shape["length"], 0.0]
    else:
        geom.type, geom.size = mj.mjtGeom.mjGEOM_SPHERE, [shape["radius"], 0.0, 0.0]
    if not contacts:
        geom.contype, geom.conaffinity = 0, 0

    for arm, grasp in zip(team.arms, team.grasps):
        pos, quat = _pos_quat(grasp)
        body.add_site(name=f"object/grasp_{arm.name}", pos=pos, quat=quat)
        eq = spec.add_equality(name=f"grasp_{arm.name}", type=mj.mjtEq.mjEQ_WELD,
                               objtype=mj.mjtObj.mjOBJ_SITE, name1=f"{arm.name}/{TOOL_SITE}",
                               name2=f"object/grasp_{arm.name}")
        if solref is not None:
            eq.solref = list(solref)
        if solimp is not None:
            eq.solimp = list(solimp)
        # Wrist force/torque at the tool site (what sim/sensors_ft.py reads): the
        # interaction between the tool site's body and its parent, in the site frame.
        for kind, suffix in ((mj.mjtSensor.mjSENS_FORCE, "force"),
                             (mj.mjtSensor.mjSENS_TORQUE, "torque")):
            spec.add_sensor(name=f"{arm.name}/ft_{suffix}", type=kind,
                            objtype=mj.mjtObj.mjOBJ_SITE, objname=f"{arm.name}/{TOOL_SITE}")
        for j in range(1, arm.model.njoints):
            name = f"{arm.name}/{arm.model.names[j]}"
            act = spec.add_actuator(name=name, target=name, trntype=mj.mjtTrn.mjTRN_JOINT)
            act.set_to_motor()
            act.ctrllimited = mj.mjtLimited.mjLIMITED_FALSE
            act.forcelimited = mj.mjtLimited.mjLIMITED_FALSE
    return spec


def build_mjcf(team: Team, *, dt: float = 1e-4, solref: Sequence[float] | None = None,
               solimp: Sequence[float] | None = None, integrator: str = "implicitfast",
               link_mass_scale: float = 1.0, contacts: bool = False) -> str:
    """The MJCF of the team's MuJoCo model (what :class:`MujocoPlant` simulates).

    Args: as :class:`MujocoPlant`.

    Returns:
        MJCF text that ``mujoco.MjModel.from_xml_string`` compiles (no meshes needed).
    """
    spec = team_spec(team, dt=check_positive("simulation.dt", dt),
                      solref=check_solref(solref), solimp=check_solimp(solimp),
                      integrator=check_integrator(integrator),
                      link_mass_scale=check_positive("plant.link_mass_scale", link_mass_scale),
                      contacts=bool(contacts))
    spec.compile()
    return spec.to_xml()

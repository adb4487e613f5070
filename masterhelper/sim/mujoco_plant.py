"""MuJoCo as a second plant: the team simulated by an engine this project did not write.

The model is built from the team itself, not written per robot:

* each arm is compiled from its own URDF by MuJoCo's URDF importer (``MjSpec``),
  with visual and collision elements stripped (dynamics only) and
  ``fusestatic="false"`` so massless tool links stay bodies; it is attached under
  a frame at ``arm.base_placement`` with its names prefixed ``<arm>/``;
* the joints the :class:`~masterhelper.model.arm.Arm` locked (``arm.locked_joints``)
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

Wrenches on the object are read from the welds' constraint forces: weld i's
rows of ``efc_J^T efc_force`` on the payload's joints are the generalized force
arm i applies to the object, turned into a wrench in O by virtual work through
O's Jacobian (``blockdiag(R^T, I)`` for MuJoCo's free and planar joints,
checked against ``mj_jacBody`` when the plant is built), averaged over the
sub-steps and moved to the tool frame with the grasp's dual action matrix.

Length: about 650 lines, over the house's 400: building the MuJoCo model from
the team (URDF import, locks, welds, payload) and reading it back (state,
wrenches, gaps) share one set of index maps; split, each half needs the other's.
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

from ..errors import InvalidValue, MasterHelperError, MissingDependency, ShapeError, URDFError
from ..model.arm import Arm
from ..model.team import Team
from .plant import Advance, Plant

try:
    import mujoco
except ImportError:  # pragma: no cover - exercised only without mujoco
    mujoco = None

#: Integrator names accepted (MuJoCo's own spelling in MJCF).
INTEGRATORS = ("Euler", "RK4", "implicit", "implicitfast")
#: MuJoCo's defaults for equality constraints (used when solref/solimp are None).
MUJOCO_DEFAULT_SOLREF = (0.02, 1.0)
MUJOCO_DEFAULT_SOLIMP = (0.9, 0.95, 0.001, 0.5, 2.0)
OBJECT_BODY = "object"
TOOL_SITE = "tool_site"


def require_mujoco():
    """The ``mujoco`` module, or a :class:`MissingDependency` saying how to install it."""
    if mujoco is None:
        raise MissingDependency("mujoco", "the MuJoCo plant")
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


def _check_positive(field: str, value, *, allow_zero: bool = False) -> float:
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


def _team_spec(team: Team, *, dt: float, solref, solimp, integrator: str,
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
    spec = _team_spec(team, dt=_check_positive("simulation.dt", dt),
                      solref=check_solref(solref), solimp=check_solimp(solimp),
                      integrator=check_integrator(integrator),
                      link_mass_scale=_check_positive("plant.link_mass_scale", link_mass_scale),
                      contacts=bool(contacts))
    spec.compile()
    return spec.to_xml()


# ----------------------------------------------------------------- plant
class MujocoPlant(Plant):
    """The team simulated by MuJoCo, with compliant (soft) weld grasps.

    Args:
        team: The team to simulate (its payload may differ from the controller's).
        dt: MuJoCo timestep [s]; a control period of ``duration`` takes
            ``round(duration / dt)`` steps.
        solref: Welds' ``solref`` (``[timeconst s, dampratio]``); MuJoCo's default
            (0.02, 1) if None.
        solimp: Welds' ``solimp`` (3 or 5 numbers); MuJoCo's default
            (0.9, 0.95, 0.001, 0.5, 2) if None. MuJoCo clamps d to 0.9999.
        integrator: ``"Euler"``, ``"RK4"``, ``"implicit"`` or ``"implicitfast"``.
        link_mass_scale: Factor on every arm link's mass and rotational inertia.
        friction_viscous: Viscous joint friction b [N m s/rad], every arm joint.
        friction_coulomb: Coulomb joint friction c [N m], every arm joint.
        coulomb_velocity: Smoothing velocity v_s of the Coulomb term [rad/s]:
            the friction torque is ``-b v - c tanh(v / v_s)``, applied through
            ``qfrc_applied`` (not MuJoCo's frictionloss).
        contacts: Let the team's bodies collide (primitive URDF collision shapes
            and the payload's shape; mesh shapes are never loaded).

    Attributes:
        model: The compiled ``mujoco.MjModel``.
        data: Its ``mujoco.MjData``.
        mjcf: The model as MJCF (keep it as ``plant.xml``); MuJoCo writes numbers
            to 6 significant digits, so it reloads to the same model to ~1e-6.
        qpos_index: Per arm, ``data.qpos`` indices of its Pinocchio q, shape (nq_i,).
        dof_index: Per arm, ``data.qvel`` indices of its Pinocchio v, shape (nv_i,).
        tool_sites: Per arm, the id of its tool site.
        grasp_sites: Per arm, the id of its grasp site on the object.
        welds: Per arm, the id of its weld equality.
        object_body: Id of the object's body (its frame is O).
        object_dofs: ``data.qvel`` indices of the object's joints, shape (6,) (free
            joint) or (3,) (planar: slide x, slide y, hinge z).
    """

    def __init__(self, team: Team, *, dt: float, solref: Sequence[float] | None = None,
                 solimp: Sequence[float] | None = None, integrator: str = "implicitfast",
                 link_mass_scale: float = 1.0, friction_viscous: float = 0.0,
                 friction_coulomb: float = 0.0, coulomb_velocity: float = 0.01,
                 contacts: bool = False):
        mj = require_mujoco()
        self.team = team
        self.dt = _check_positive("simulation.dt", dt)
        self.solref = check_solref(solref)
        self.solimp = check_solimp(solimp)
        self.integrator = check_integrator(integrator)
        self.link_mass_scale = _check_positive("plant.link_mass_scale", link_mass_scale)
        self.friction_viscous = _check_positive("plant.friction_viscous", friction_viscous,
                                                allow_zero=True)
        self.friction_coulomb = _check_positive("plant.friction_coulomb", friction_coulomb,
                                                allow_zero=True)
        self.coulomb_velocity = _check_positive("plant.coulomb_velocity", coulomb_velocity)
        self.contacts = bool(contacts)
        spec = _team_spec(team, dt=self.dt, solref=self.solref, solimp=self.solimp,
                          integrator=self.integrator, link_mass_scale=self.link_mass_scale,
                          contacts=self.contacts)
        # The model compiled from the spec keeps every digit; MuJoCo's MJCF writer
        # rounds numbers to 6 significant digits, so a model reloaded from
        # ``self.mjcf`` (plant.xml) agrees with this one to ~1e-6 relative only.
        self.model = spec.compile()
        self.mjcf = spec.to_xml()
        self.data = mj.MjData(self.model)
        m = self.model

        def jid(name):
            return mj.mj_name2id(m, mj.mjtObj.mjOBJ_JOINT, name)

        self.qpos_index, self.dof_index, self.actuators = [], [], []
        for arm in team.arms:
            names = [f"{arm.name}/{arm.model.names[j]}" for j in range(1, arm.model.njoints)]
            self.qpos_index.append(np.array([m.jnt_qposadr[jid(n)] for n in names]))
            self.dof_index.append(np.array([m.jnt_dofadr[jid(n)] for n in names]))
            self.actuators.append(np.array(
                [mj.mj_name2id(m, mj.mjtObj.mjOBJ_ACTUATOR, n) for n in names]))
        self._arm_dofs = np.concatenate(self.dof_index)
        self._ctrl_index = np.concatenate(self.actuators)
        self.tool_sites = [mj.mj_name2id(m, mj.mjtObj.mjOBJ_SITE, f"{a.name}/{TOOL_SITE}")
                           for a in team.arms]
        self.grasp_sites = [mj.mj_name2id(m, mj.mjtObj.mjOBJ_SITE, f"object/grasp_{a.name}")
                            for a in team.arms]
        self.welds = [mj.mj_name2id(m, mj.mjtObj.mjOBJ_EQUALITY, f"grasp_{a.name}")
                      for a in team.arms]
        self.object_body = mj.mj_name2id(m, mj.mjtObj.mjOBJ_BODY, OBJECT_BODY)
        first = m.body_jntadr[self.object_body]
        self._object_qpos = int(m.jnt_qposadr[first])
        self.object_dofs = np.arange(m.body_dofadr[self.object_body],
                                      m.body_dofadr[self.object_body] + m.body_dofnum[
                                          self.object_body])
        self._plane_origin = np.array(m.body_pos[self.object_body], float)
        # f_Ti = (g_iMo)* w_O: each grasp's inverse dual action, task rows.
        self._to_tool = np.stack([team.reduce(g.inverse().toDualActionMatrix())
                                  for g in team.grasps])
        self._jacp = np.zeros((3, m.nv))
        self._jacr = np.zeros((3, m.nv))
        self._equality = int(mj.mjtConstraint.mjCNSTR_EQUALITY)
        self._weld_rows = np.repeat(np.asarray(self.welds), 6)
        if not np.array_equal(self.welds, np.arange(team.m)):
            raise MasterHelperError(f"unexpected weld ids {self.welds}")
        self.reset([a.ik_seed for a in team.arms], [np.zeros(a.nv) for a in team.arms],
                   pin.SE3(pin.rpy.rpyToMatrix(0.0, 0.0, 0.3) if team.planar
                           else pin.rpy.rpyToMatrix(0.1, -0.2, 0.3), np.zeros(3)),
                   np.zeros(6))
        self._check_object_jacobian()

    # ------------------------------------------------------------ settings
    def settings(self) -> dict:
        """The engine settings in force, for a run's summary."""
        return {"engine": "mujoco", "mujoco_version": mujoco.__version__,
                "dt": self.dt, "integrator": self.integrator,
                "solref": list(self.solref or MUJOCO_DEFAULT_SOLREF),
                "solimp": list(self.solimp or MUJOCO_DEFAULT_SOLIMP),
                "solref_default": self.solref is None, "solimp_default": self.solimp is None,
                "link_mass_scale": self.link_mass_scale,
                "friction_viscous": self.friction_viscous,
                "friction_coulomb": self.friction_coulomb,
                "coulomb_velocity": self.coulomb_velocity, "contacts": self.contacts}

    # --------------------------------------------------------------- state
    def reset(self, q: list[np.ndarray], v: list[np.ndarray], object_pose: pin.SE3,
              object_twist: np.ndarray) -> None:
        """Set the state (see :meth:`Plant.reset`); MuJoCo's warm start is cleared."""
        mj, m, d = mujoco, self.model, self.data
        team = self.team
        if len(q) != team.m or len(v) != team.m:
            raise ShapeError("plant.reset.q", (team.m,), (len(q), len(v)))
        mj.mj_resetData(m, d)
        for i, arm in enumerate(team.arms):
            d.qpos[self.qpos_index[i]] = _vec(f"arm {arm.name!r}.q", q[i], arm.nq)
            d.qvel[self.dof_index[i]] = _vec(f"arm {arm.name!r}.v", v[i], arm.nv)
        twist = _vec("object_twist", object_twist, 6)
        R, p = object_pose.rotation, object_pose.translation
        a, dofs = self._object_qpos, self.object_dofs
        if team.planar:
            d.qpos[a:a + 3] = [p[0] - self._plane_origin[0], p[1] - self._plane_origin[1],
                               math.atan2(R[1, 0], R[0, 0])]
            d.qvel[dofs] = [*(R @ twist[:3])[:2], twist[5]]
        else:
            quat = pin.Quaternion(R).normalized()
            d.qpos[a:a + 7] = [*p, quat.w, quat.x, quat.y, quat.z]
            # free joint: linear velocity of the origin in the world, angular in the body
            d.qvel[dofs] = [*(R @ twist[:3]), *twist[3:]]
        mj.mj_forward(m, d)

    def measure(self) -> tuple[list[np.ndarray], list[np.ndarray]]:
        """Each arm's ``(q, v)``: MuJoCo's hinge/slide qpos and qvel are Pinocchio's
        revolute/prismatic q and v (same zero, same axis)."""
        d = self.data
        return ([d.qpos[ix].copy() for ix in self.qpos_index],
                [d.qvel[ix].copy() for ix in self.dof_index])

    def object_pose(self) -> pin.SE3:
        """World placement of O (the object body's frame, its centre of mass)."""
        d = self.data
        mujoco.mj_kinematics(self.model, d)
        return pin.SE3(d.xmat[self.object_body].reshape(3, 3).copy(),
                       d.xpos[self.object_body].copy())

    # ------------------------------------------------------------ stepping
    def advance(self, torques: list[np.ndarray], duration: float,
                dt: float | None = None) -> Advance:
        """Hold ``torques`` for ``duration`` s (see :meth:`Plant.advance`); ``dt``, if
        given, becomes MuJoCo's timestep."""
        mj, m, d, team = mujoco, self.model, self.data, self.team
        if dt is not None and dt != self.dt:
            self.dt = m.opt.timestep = float(dt)
        steps = duration / self.dt
        n = int(round(steps))
        if n < 1 or abs(steps - n) > 1e-6 * max(1.0, steps):
            raise InvalidValue("plant.advance.duration", duration,
                               f"must be a whole multiple of the MuJoCo timestep {self.dt} s")
        if len(torques) != team.m:
            raise ShapeError("plant.advance.torques", (team.m,), (len(torques),))
        ctrl = np.concatenate([_vec(f"arm {a.name!r}.torque", t, a.nv)
                               for a, t in zip(team.arms, torques)])
        d.ctrl[self._ctrl_index] = ctrl
        friction = self.friction_viscous > 0 or self.friction_coulomb > 0
        applied = np.zeros(m.nu)
        wrenches = np.zeros((team.m, team.dim))
        for _ in range(n):
            if friction:
                w = d.qvel[self._arm_dofs]
                d.qfrc_applied[self._arm_dofs] = (
                    -self.friction_viscous * w
                    - self.friction_coulomb * np.tanh(w / self.coulomb_velocity))
            mj.mj_step(m, d)
            applied += d.actuator_force
            wrenches += self._object_wrenches()
        self._check_efc_layout()
        mj.mj_kinematics(m, d)
        pos, rot = self.residuals()
        applied /= n
        # f_Ti = (g_iMo)* w_O, linear, so applied once to the period's mean.
        at_tools = np.einsum("mij,mj->mi", self._to_tool, wrenches / n)
        return Advance(applied=[applied[ix].copy() for ix in self.actuators],
                       wrenches=at_tools, residual_position=pos, residual_orientation=rot)

    def _object_jacobian(self) -> np.ndarray:
        """O's LOCAL Jacobian w.r.t. the object's joints, task rows, from
        ``mj_jacBody``: shape (dim, ndof). Virtual work: ``Q = J_O^T w_O``."""
        mj, m, d = mujoco, self.model, self.data
        mj.mj_jacBody(m, d, self._jacp, self._jacr, self.object_body)
        R = d.xmat[self.object_body].reshape(3, 3)
        dofs = self.object_dofs
        return np.vstack([R.T @ self._jacp[:, dofs], R.T @ self._jacr[:, dofs]])[self.team.rows]

    def _check_object_jacobian(self) -> None:
        """The fast path of :meth:`_object_wrenches` relies on MuJoCo's joint
        conventions (free joint: linear velocity in the world, angular in the body;
        planar: world slides, z hinge), i.e. ``J_O = blockdiag(R^T, I)``: check them
        against ``mj_jacBody`` once."""
        J_O = self._object_jacobian()
        R = self.data.xmat[self.object_body].reshape(3, 3)
        k = 2 if self.team.planar else 3
        expected = np.eye(self.team.dim)
        expected[:k, :k] = R.T[:k, :k]
        if np.abs(J_O - expected).max() > 1e-12:
            raise MasterHelperError("MuJoCo's object joint Jacobian is not [R^T 0; 0 I]; "
                                    "this mujoco version's joint conventions are unsupported")

    def _object_wrenches(self) -> np.ndarray:
        """Each arm's wrench on the object in O, task rows, from the constraint
        forces of the last forward pass, shape (m, dim) [N; N m].

        Weld i's rows of ``efc_J^T efc_force`` on the object's joints are the
        generalized force Q_i arm i applies to the object; ``w_O = J_O^-T Q_i`` with
        ``J_O = blockdiag(R^T, I)`` (checked against ``mj_jacBody`` at
        construction), so ``w_O = [R^T f; tau]``.
        """
        m, d, team = self.model, self.data, self.team
        rows = self._weld_rows.size
        # Equality rows come first, by equality id, 6 rows per weld (checked per period).
        Jw = d.efc_J[:rows * m.nv].reshape(team.m, 6, m.nv)[:, :, self.object_dofs]
        Q = (Jw * d.efc_force[:rows].reshape(team.m, 6, 1)).sum(axis=1)
        R = d.xmat[self.object_body].reshape(3, 3)
        k = 2 if team.planar else 3
        Q[:, :k] = Q[:, :k] @ R[:k, :k]  # rows of R^T f
        return Q

    def _check_efc_layout(self) -> None:
        d, rows = self.data, self._weld_rows.size
        if d.nefc < rows or not (np.array_equal(d.efc_id[:rows], self._weld_rows)
                                 and np.all(d.efc_type[:rows] == self._equality)):
            raise MasterHelperError("MuJoCo's constraint rows do not start with the welds "
                                    f"(efc_id {d.efc_id[:rows].tolist()}); cannot read "
                                    "the grasp wrenches")

    def residuals(self) -> tuple[float, float]:
        """Largest weld gap at the current kinematics: ``log6`` of the grasp site in
        the tool site, linear part [m] and angular part [rad] (as the Pinocchio
        chain's constraint residuals)."""
        d = self.data
        pos = rot = 0.0
        for tool, grasp in zip(self.tool_sites, self.grasp_sites):
            tool_M = pin.SE3(d.site_xmat[tool].reshape(3, 3).copy(), d.site_xpos[tool].copy())
            grasp_M = pin.SE3(d.site_xmat[grasp].reshape(3, 3).copy(),
                              d.site_xpos[grasp].copy())
            err = pin.log6(tool_M.actInv(grasp_M)).vector
            pos = max(pos, float(np.linalg.norm(err[:3])))
            rot = max(rot, float(np.linalg.norm(err[3:])))
        return pos, rot


def _vec(field: str, value, size: int) -> np.ndarray:
    arr = np.asarray(value, dtype=float).reshape(-1)
    if arr.size != size:
        raise ShapeError(field, (size,), (arr.size,))
    return arr

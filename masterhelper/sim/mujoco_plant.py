"""MuJoCo as a second plant: the team simulated by an engine this project did not write.

The model is built from the team by :mod:`masterhelper.sim.mujoco_model` (URDF
import, locks, welds, payload); this module simulates it and reads it back, and
registers the engine ``plant.engine = "mujoco"`` with its ``[plant.mujoco]`` keys.

Wrenches on the object are read from the welds' constraint forces: weld i's
rows of ``efc_J^T efc_force`` on the payload's joints are the generalized force
arm i applies to the object, turned into a wrench in O by virtual work through
O's Jacobian (``blockdiag(R^T, I)`` for MuJoCo's free and planar joints,
checked against ``mj_jacBody`` when the plant is built), averaged over the
sub-steps and moved to the tool frame with the grasp's dual action matrix.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
import pinocchio as pin

from ..errors import InvalidValue, MasterHelperError, ShapeError
from ..keys import Key
from ..model.team import Team
from .mujoco_model import (
    INTEGRATORS,
    MUJOCO_DEFAULT_SOLIMP,
    MUJOCO_DEFAULT_SOLREF,
    OBJECT_BODY,
    TOOL_SITE,
    build_mjcf,
    check_integrator,
    check_positive,
    check_solimp,
    check_solref,
    require_mujoco,
    team_spec,
)
from .plant import Advance, Plant
from .plants import PlantEngine, PlantParams, register_plant, true_team

__all__ = ["INTEGRATORS", "MujocoEngine", "MujocoPlant", "build_mjcf"]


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
        mj = self._mj = require_mujoco()
        self.team = team
        self.dt = check_positive("simulation.dt", dt)
        self.solref = check_solref(solref)
        self.solimp = check_solimp(solimp)
        self.integrator = check_integrator(integrator)
        self.link_mass_scale = check_positive("plant.link_mass_scale", link_mass_scale)
        self.friction_viscous = check_positive("plant.friction_viscous", friction_viscous,
                                                allow_zero=True)
        self.friction_coulomb = check_positive("plant.friction_coulomb", friction_coulomb,
                                                allow_zero=True)
        self.coulomb_velocity = check_positive("plant.coulomb_velocity", coulomb_velocity)
        self.contacts = bool(contacts)
        spec = team_spec(team, dt=self.dt, solref=self.solref, solimp=self.solimp,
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
        # sensordata rows of each tool's [force; torque] (mujoco_model adds the sensors)
        adr = []
        for a in team.arms:
            ids = [mj.mj_name2id(m, mj.mjtObj.mjOBJ_SENSOR, f"{a.name}/ft_{k}")
                   for k in ("force", "torque")]
            adr.append(np.concatenate([m.sensor_adr[i] + np.arange(3) for i in ids]))
        self._ft_index = np.stack(adr)
        #: Whether each tool site's body carries no mass (its F/T reading is the weld's).
        self.massless_tools = [float(m.body_subtreemass[m.site_bodyid[s]]) == 0.0
                               for s in self.tool_sites]

    # ------------------------------------------------------------ settings
    def settings(self) -> dict:
        """The engine settings in force, for a run's summary."""
        return {"engine": "mujoco", "mujoco_version": self._mj.__version__,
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
        mj, m, d = self._mj, self.model, self.data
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
        self._mj.mj_kinematics(self.model, d)
        return pin.SE3(d.xmat[self.object_body].reshape(3, 3).copy(),
                       d.xpos[self.object_body].copy())

    # ------------------------------------------------------------ stepping
    def advance(self, torques: list[np.ndarray], duration: float,
                dt: float | None = None) -> Advance:
        """Hold ``torques`` for ``duration`` s (see :meth:`Plant.advance`); ``dt``, if
        given, becomes MuJoCo's timestep."""
        mj, m, d, team = self._mj, self.model, self.data, self.team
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

    def tool_wrenches(self) -> np.ndarray:
        """See :meth:`Plant.tool_wrenches`: MuJoCo's own ``force`` and ``torque``
        sensors at each tool site (``data.sensordata`` after an ``mj_forward`` at the
        current state, the last torques still in ``data.ctrl``). The tool sites sit on
        massless tool bodies, so the reading is the weld's wrench on the object."""
        self._mj.mj_forward(self.model, self.data)
        return self.data.sensordata[self._ft_index][:, self.team.rows].copy()

    def _object_jacobian(self) -> np.ndarray:
        """O's LOCAL Jacobian w.r.t. the object's joints, task rows, from
        ``mj_jacBody``: shape (dim, ndof). Virtual work: ``Q = J_O^T w_O``."""
        mj, m, d = self._mj, self.model, self.data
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


# ---------------------------------------------------------------- engine
@register_plant
class MujocoEngine(PlantEngine):
    """``plant.engine = "mujoco"``: :class:`MujocoPlant`, set up by ``[plant.mujoco]``."""

    name = "mujoco"
    summary = "MuJoCo, welded grasps; see [plant.mujoco]"
    compliant = True
    KEYS = {
        "solref": Key("floats", None, "the welds' solref [timeconst s, dampratio] (MuJoCo's "
                      "default (0.02, 1) if absent)"),
        "solimp": Key("floats", None, "the welds' solimp [d0, d_width, width(, midpoint, "
                      "power)] (MuJoCo's default if absent)"),
        "integrator": Key("str", "implicitfast", "\"Euler\", \"RK4\", \"implicit\" or "
                          "\"implicitfast\"; the timestep is simulation.dt"),
        "contacts": Key("bool", False, "let the team's bodies and the payload collide"),
    }

    @classmethod
    def check(cls, given: dict) -> dict:
        require_mujoco()
        for key, check in (("solref", check_solref), ("solimp", check_solimp),
                           ("integrator", check_integrator)):
            if key in given:
                check(given[key])
        return {**given, "integrator": given.get("integrator", cls.KEYS["integrator"].default)}

    @classmethod
    def build(cls, team: Team, params: PlantParams, *, sim_dt: float,
              baumgarte: tuple[float, float]) -> MujocoPlant:
        f = params.friction
        # MuJoCo compiles the arms from their URDFs: the link scale is applied there.
        plant_team = true_team(team, PlantParams(**{**params.__dict__, "link_mass_scale": 1.0}))
        return MujocoPlant(plant_team, dt=sim_dt, link_mass_scale=params.link_mass_scale,
                           friction_viscous=f.viscous, friction_coulomb=f.coulomb,
                           coulomb_velocity=f.velocity_scale, **params.options)

    @classmethod
    def report(cls, plant: MujocoPlant) -> dict:
        return {"mujoco": plant.settings()}

    @classmethod
    def files(cls, plant: MujocoPlant) -> dict[str, bytes]:
        return {"plant.xml": plant.mjcf.encode()}  # the model, for MuJoCo's own viewer

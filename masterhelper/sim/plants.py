"""The simulated world where it differs from the controller's model, and the plant registry.

A scenario's ``[plant]`` table is read into :class:`PlantParams`. The plant
simulates :func:`true_team` (the nominal team with its payload and links
perturbed), while the controller keeps the nominal one; the sensor
(:class:`~masterhelper.sim.sensor.Sensor`) adds noise and delay to what the
controller reads. Plants are registered by engine name (:data:`PLANTS`); the
defaults give exactly the nominal closed chain.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import asdict, dataclass, field

import numpy as np

from ..model.payload import Payload
from ..model.team import Team
from .closed_chain import ClosedChain
from .integrators import DEFAULT_INTEGRATOR
from .plant import JointFriction, Plant
from .sensor import Sensor


@dataclass(frozen=True)
class PlantParams:
    """Every ``[plant]`` key, as run. Defaults are the controller's own model.

    Attributes:
        engine: Registered plant engine (:data:`PLANTS`).
        payload_mass_scale: True payload mass / model mass (the rotational
            inertia scales with it), > 0.
        payload_com_offset: True centre of mass minus the model's, in O [m], (3,).
        payload_inertia_scale: Extra factor on the true rotational inertia, > 0.
        link_mass_scale: Every arm link's mass and inertia, true / model, > 0.
        friction_viscous: b [N m s/rad] on every joint, >= 0.
        friction_coulomb: c [N m] on every joint, >= 0 (smooth: tanh).
        friction_velocity: The Coulomb term's velocity scale [rad/s], > 0.
        noise_q: Position measurement noise, standard deviation [rad], >= 0.
        noise_v: Velocity measurement noise, standard deviation [rad/s], >= 0.
        delay_steps: Control periods between measurement and torque, >= 0.
        seed: Seed of the measurement noise.
        mujoco: The ``[plant.mujoco]`` settings (engine "mujoco" only).
    """

    engine: str = "pinocchio"
    payload_mass_scale: float = 1.0
    payload_com_offset: tuple[float, float, float] = (0.0, 0.0, 0.0)
    payload_inertia_scale: float = 1.0
    link_mass_scale: float = 1.0
    friction_viscous: float = 0.0
    friction_coulomb: float = 0.0
    friction_velocity: float = 0.01
    noise_q: float = 0.0
    noise_v: float = 0.0
    delay_steps: int = 0
    seed: int = 0
    mujoco: dict = field(default_factory=dict)

    @property
    def friction(self) -> JointFriction:
        return JointFriction(self.friction_viscous, self.friction_coulomb,
                             self.friction_velocity)

    def as_dict(self) -> dict:
        """Every parameter, for summary.json."""
        out = asdict(self)
        out["payload_com_offset"] = [float(x) for x in self.payload_com_offset]
        if self.engine != "mujoco":
            out.pop("mujoco")
        return out


def true_team(team: Team, params: PlantParams) -> Team:
    """The team the plant simulates: the nominal one, or a copy with its payload and
    links perturbed as ``params`` say (same arms' kinematics, grasps and order)."""
    payload = team.payload
    perturbed_payload = (params.payload_mass_scale != 1.0 or params.payload_inertia_scale != 1.0
                         or any(x != 0.0 for x in params.payload_com_offset))
    if not perturbed_payload and params.link_mass_scale == 1.0:
        return team
    if perturbed_payload:
        scale = params.payload_mass_scale
        payload = Payload(scale * payload.mass,
                          scale * params.payload_inertia_scale * payload.rotational_inertia,
                          payload.shape, payload.name,
                          com=payload.com + np.asarray(params.payload_com_offset, dtype=float))
    arms = team.arms if params.link_mass_scale == 1.0 else [
        a.with_link_mass_scale(params.link_mass_scale) for a in team.arms]
    return Team(arms, payload, team.grasps)


def _pinocchio(team: Team, params: PlantParams, *, sim_dt: float, baumgarte,
               integrator: str = DEFAULT_INTEGRATOR, rk_steps: int = 1) -> Plant:
    return ClosedChain(true_team(team, params), baumgarte=baumgarte, friction=params.friction,
                       integrator=integrator, steps=rk_steps)


def _mujoco(team: Team, params: PlantParams, *, sim_dt: float, baumgarte, **_chain) -> Plant:
    from .mujoco_plant import MujocoPlant

    f = params.friction
    # MuJoCo compiles the arms from their URDFs: the link scale is applied there.
    plant_team = true_team(team, PlantParams(**{**asdict(params), "link_mass_scale": 1.0}))
    return MujocoPlant(plant_team, dt=sim_dt, link_mass_scale=params.link_mass_scale,
                       friction_viscous=f.viscous, friction_coulomb=f.coulomb,
                       coulomb_velocity=f.velocity_scale, **params.mujoco)


#: Plant engines by ``plant.engine`` name: ``build(team, params, sim_dt=, baumgarte=,
#: integrator=, rk_steps=)`` (the last two: the closed chain's ``simulation.integrator``).
PLANTS: dict[str, Callable[..., Plant]] = {"pinocchio": _pinocchio, "mujoco": _mujoco}


def make_plant(team: Team, params: PlantParams, *, sim_dt: float,
               baumgarte: tuple[float, float], integrator: str = DEFAULT_INTEGRATOR,
               rk_steps: int = 1) -> Plant:
    """The plant ``params.engine`` simulating the nominal ``team`` perturbed by ``params``."""
    return PLANTS[params.engine](team, params, sim_dt=sim_dt, baumgarte=baumgarte,
                                 integrator=integrator, rk_steps=rk_steps)


def make_sensor(team: Team, params: PlantParams) -> Sensor:
    """What the controller reads of the plant's state."""
    return Sensor(team, params.noise_q, params.noise_v, params.delay_steps, params.seed)

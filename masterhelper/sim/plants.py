"""The simulated world where it differs from the controller's model, and the plant registry.

A scenario's ``[plant]`` table is read into :class:`PlantParams`. The plant
simulates :func:`true_team` (the nominal team with its payload and links
perturbed), while the controller keeps the nominal one; the sensor
(:class:`~masterhelper.sim.sensor.Sensor`) adds noise and delay to what the
controller reads. Plant engines are registered by name (:func:`register_plant`,
:data:`PLANTS`); each declares its own ``[plant.<name>]`` keys. The defaults
give exactly the nominal closed chain (engine ``"pinocchio"``,
:mod:`masterhelper.sim.rigid_plant`).
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from dataclasses import asdict, dataclass, field
from typing import ClassVar

import numpy as np

from ..keys import Key
from ..model.payload import Payload
from ..model.team import Team
from ..registry import Registry
from .plant import JointFriction, Plant
from .sensor import Sensor

#: ``plant.engine`` when a scenario names none: the rigid closed chain.
DEFAULT_ENGINE = "pinocchio"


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
        options: The engine's own settings (its ``[plant.<engine>]`` table, checked
            by :meth:`PlantEngine.check`).
    """

    engine: str = DEFAULT_ENGINE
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
    options: dict = field(default_factory=dict)

    @property
    def friction(self) -> JointFriction:
        return JointFriction(self.friction_viscous, self.friction_coulomb,
                             self.friction_velocity)

    def as_dict(self) -> dict:
        """Every parameter but the engine's own settings, for summary.json (the engine
        reports those, :meth:`PlantEngine.report`)."""
        out = asdict(self)
        out["payload_com_offset"] = [float(x) for x in self.payload_com_offset]
        out.pop("options")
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


class PlantEngine(ABC):
    """One ``plant.engine``: its keys, how it builds the plant, what it reports.

    Subclasses registered with :func:`register_plant` set ``name``, ``summary``
    and ``KEYS`` (the engine's own ``[plant.<name>]`` table; empty: none), and
    implement :meth:`build`; :meth:`check` validates the table's values,
    :meth:`report` and :meth:`files` add to a run's summary and outputs.
    """

    #: ``plant.engine`` value.
    name: ClassVar[str] = ""
    #: One line for the README.
    summary: ClassVar[str] = ""
    #: Keys of its ``[plant.<name>]`` table.
    KEYS: ClassVar[dict[str, Key]] = {}
    #: Whether its grasps give under load (soft welds): a run with object feedback
    #: settles on the hold first (:mod:`masterhelper.sim.settle`, ``"auto"``).
    compliant: ClassVar[bool] = False

    @classmethod
    def check(cls, given: dict) -> dict:
        """The engine's settings from the ``[plant.<name>]`` keys given (types checked).

        Raises:
            InvalidValue: a bad value, its ``field`` the full key
                (``plant.<name>.<key>``).
            MissingDependency: the engine's library is not installed.
        """
        return dict(given)

    @classmethod
    @abstractmethod
    def build(cls, team: Team, params: PlantParams, *, sim_dt: float,
              baumgarte: tuple[float, float]) -> Plant:
        """The plant simulating the nominal ``team`` perturbed by ``params``.

        Args:
            team: The nominal team.
            params: Every ``[plant]`` value; ``params.options`` is :meth:`check`'s result.
            sim_dt: Simulation step [s].
            baumgarte: Constraint stabilisation gains [Kp 1/s^2, Kd 1/s].
        """

    @classmethod
    def report(cls, plant: Plant) -> dict:
        """Entries the engine adds to the summary's ``plant`` table (none by default)."""
        return {}

    @classmethod
    def files(cls, plant: Plant) -> dict[str, bytes]:
        """Files the engine adds to a run's outputs, by name (none by default)."""
        return {}


#: Plant engines by ``plant.engine`` name, in registration order.
PLANTS: Registry[PlantEngine] = Registry("plant engine", "plant.engine")


def register_plant(cls: type[PlantEngine]) -> type[PlantEngine]:
    """Class decorator: make ``cls`` available as ``plant.engine = cls.name``.

    Raises:
        DuplicateName: another engine holds the name.
    """
    return PLANTS.register(cls)


def plant_engine(name: str) -> type[PlantEngine]:
    """The engine registered as ``name``.

    Raises:
        InvalidValue: no such engine (field ``plant.engine``, with close matches).
    """
    return PLANTS.lookup(name)


def make_plant(team: Team, params: PlantParams, *, sim_dt: float,
               baumgarte: tuple[float, float]) -> Plant:
    """The plant ``params.engine`` simulating the nominal ``team`` perturbed by ``params``."""
    return plant_engine(params.engine).build(team, params, sim_dt=sim_dt, baumgarte=baumgarte)


def make_sensor(team: Team, params: PlantParams) -> Sensor:
    """What the controller reads of the plant's state."""
    return Sensor(team, params.noise_q, params.noise_v, params.delay_steps, params.seed)

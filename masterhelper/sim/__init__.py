"""Simulation: plants, the control loop and its log.

Importing this package registers the built-in plant engines, in this order:
pinocchio (:mod:`.rigid_plant`), mujoco (:mod:`.mujoco_plant`; MuJoCo itself is
imported when a plant is built).
"""

# isort: off
from . import rigid_plant  # noqa: F401  (registers "pinocchio", the default, first)
from . import mujoco_plant  # noqa: F401
from . import sensor_models  # noqa: F401  (registers object_pose, wrist_ft)
# isort: on
from .closed_chain import DEFAULT_SIM_DT, ClosedChain, baumgarte_for
from .log import Log
from .plant import Advance, Plant
from .plants import PLANTS, PlantEngine, PlantParams, register_plant
from .sensors import SENSORS, SensorModel, register_sensor
from .simulator import Simulator

__all__ = ["DEFAULT_SIM_DT", "PLANTS", "SENSORS", "Advance", "ClosedChain", "Log", "Plant",
           "PlantEngine", "PlantParams", "SensorModel", "Simulator", "baumgarte_for",
           "register_plant", "register_sensor"]

"""A scenario's parts: its reference, controller, plant and simulator, each built as
the scenario says (re-exported by :mod:`masterhelper.app.runner`)."""

from __future__ import annotations

import numpy as np

from ..control.allocator import Allocator
from ..control.object_feedback import ObjectPoseFeedback
from ..control.robust import DEFAULT_VARIANT, RobustVariant, robust_variant
from ..control.squeeze_feedback import SqueezeFeedback
from ..motion.planning import Reference, plan
from ..sim.closed_chain import ClosedChain
from ..sim.plant import Plant
from ..sim.plants import make_plant, make_sensor
from ..sim.sensors import SensorSuite, make_sensors
from ..sim.simulator import Simulator
from .scenario import Scenario


def variant_for(scenario: Scenario, allocator: str) -> type[RobustVariant]:
    """The robust variant a run of ``allocator`` uses: the scenario's where it applies
    (:meth:`RobustVariant.applies_to`), else the plain allocator (:data:`DEFAULT_VARIANT`)."""
    cls = robust_variant(scenario.robust)
    return cls if cls.applies_to(allocator) else robust_variant(DEFAULT_VARIANT)


def robust_for(scenario: Scenario, allocator: str) -> str:
    """The name of :func:`variant_for`."""
    return variant_for(scenario, allocator).name


def controller_for(scenario: Scenario, allocator: str | None = None) -> Allocator:
    """The scenario's controller (or another allocator on the same team), with the
    scenario's options for that allocator and its robust variant (``control.robust``)."""
    name = allocator or scenario.allocator
    cls = variant_for(scenario, name)
    settings = scenario.robust_options if cls.name == scenario.robust else {}
    return cls.build(scenario.team, name, scenario.kp, scenario.kd,
                     control_dt=scenario.control_dt, squeeze_N=scenario.squeeze_N,
                     options=scenario.allocator_options(name), settings=settings)


def chain_for(scenario: Scenario) -> ClosedChain:
    """The closed chain of the scenario's nominal team (the controller's model)."""
    return ClosedChain(scenario.team, baumgarte=scenario.baumgarte)


def plant_for(scenario: Scenario) -> Plant:
    """The scenario's plant: its engine, simulating the team as ``[plant]`` says."""
    return make_plant(scenario.team, scenario.plant, sim_dt=scenario.sim_dt,
                      baumgarte=scenario.baumgarte)


def sensors_for(scenario: Scenario) -> SensorSuite | None:
    """The scenario's ``[sensors]`` (None if it has none), seeded by ``plant.seed``
    unless a sensor sets its own."""
    return make_sensors(scenario.team, scenario.sensors, scenario.control_dt,
                        scenario.plant.seed)


def object_feedback_for(scenario: Scenario) -> ObjectPoseFeedback | None:
    """The scenario's object-level feedback (None when ``control.object_feedback``
    is ``"none"``)."""
    params = scenario.object_feedback
    if not params.active:
        return None
    return ObjectPoseFeedback(scenario.team, params, scenario.control_dt)


def squeeze_feedback_for(scenario: Scenario, controller: Allocator) -> SqueezeFeedback | None:
    """The scenario's squeeze feedback on ``controller`` (None when
    ``control.squeeze_feedback`` is false)."""
    if not scenario.squeeze_feedback.active:
        return None
    return SqueezeFeedback(scenario.team, scenario.squeeze_feedback, scenario.control_dt,
                           scenario.squeeze_N, controller)


def simulator_for(scenario: Scenario, allocator: str | None = None) -> Simulator:
    """The scenario's plant driven by its controller (or ``allocator``), at the
    scenario's rates, the controller reading through the scenario's sensors and
    corrected by its object and squeeze feedback."""
    controller = controller_for(scenario, allocator)
    return Simulator(plant_for(scenario), controller,
                     scenario.control_dt, scenario.sim_dt, max_residual=scenario.max_residual,
                     sensor=make_sensor(scenario.team, scenario.plant),
                     sensors=sensors_for(scenario), object_feedback=object_feedback_for(scenario),
                     squeeze_feedback=squeeze_feedback_for(scenario, controller))


def reference_for(scenario: Scenario, times: np.ndarray | None = None) -> Reference:
    """The scenario's joint references at the control instants (or ``times``)."""
    if times is None:
        times = scenario.sample_times()
    return plan(scenario.team, scenario.trajectory, times)

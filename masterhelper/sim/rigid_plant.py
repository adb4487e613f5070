"""The plant engine ``"pinocchio"``: the rigid closed chain (:class:`ClosedChain`), the
default, simulating the team the controller models (perturbed as ``[plant]`` says)."""

from __future__ import annotations

from ..model.team import Team
from .closed_chain import ClosedChain
from .plant import Plant
from .plants import PlantEngine, PlantParams, register_plant, true_team


@register_plant
class RigidChain(PlantEngine):
    """The closed chain on Pinocchio's constrained dynamics (``pin.constraintDynamics``)."""

    name = "pinocchio"
    summary = "the rigid closed chain on Pinocchio's constrained dynamics"

    @classmethod
    def build(cls, team: Team, params: PlantParams, *, sim_dt: float,
              baumgarte: tuple[float, float]) -> Plant:
        return ClosedChain(true_team(team, params), baumgarte=baumgarte,
                           friction=params.friction)

"""The plant engine ``"pinocchio"``: the rigid closed chain (:class:`ClosedChain`), the
default, simulating the team the controller models (perturbed as ``[plant]`` says)."""

from __future__ import annotations

from ..errors import InvalidValue
from ..keys import Key
from ..model.team import Team
from .closed_chain import ClosedChain
from .integrators import DEFAULT_INTEGRATOR, INTEGRATORS
from .plant import Plant
from .plants import PlantEngine, PlantParams, register_plant, true_team


@register_plant
class RigidChain(PlantEngine):
    """The closed chain on Pinocchio's constrained dynamics (``pin.constraintDynamics``)."""

    name = "pinocchio"
    summary = "the rigid closed chain on Pinocchio's constrained dynamics; see [plant.pinocchio]"
    KEYS = {
        "integrator": Key("str", DEFAULT_INTEGRATOR, "; ".join((
            ", ".join(f'"{n}"' for n in INTEGRATORS),
            "\"rk2\" to \"rk4\": explicit Runge-Kutta of that order, rk_steps steps per "
            "control period, projected onto the loop closures after each",
            "\"euler\": semi-implicit Euler with simulation.baumgarte at simulation.dt"))),
        "rk_steps": Key("int", 1, "Runge-Kutta steps per control period", positive=True),
    }

    @classmethod
    def check(cls, given: dict) -> dict:
        out = {key: given.get(key, spec.default) for key, spec in cls.KEYS.items()}
        if out["integrator"] not in INTEGRATORS:
            raise InvalidValue("plant.pinocchio.integrator", out["integrator"],
                               f"expected one of {', '.join(INTEGRATORS)}")
        return out

    @classmethod
    def build(cls, team: Team, params: PlantParams, *, sim_dt: float,
              baumgarte: tuple[float, float]) -> Plant:
        options = cls.check(params.options)
        return ClosedChain(true_team(team, params), baumgarte=baumgarte,
                           friction=params.friction, integrator=options["integrator"],
                           steps=options["rk_steps"])

    @classmethod
    def report(cls, plant: ClosedChain) -> dict:
        return {"pinocchio": {"integrator": plant.integrator,
                              "rk_steps": plant.steps if plant.tableau is not None else None}}

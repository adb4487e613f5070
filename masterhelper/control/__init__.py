"""Control: feedback, the allocator interface and registry, the cascade and its baselines.

Importing this package registers the built-in allocators, in this order:
master-helper, master-only (:mod:`.cascade`), pseudo-inverse, erhart-hirche
(:mod:`.baselines`), qp (:mod:`.qp`); and the compiled variants of the first two
(:mod:`.compiled`) and of qp (:mod:`.qp_compiled`), which ``make_controller``
returns for them.
"""

from .allocator import (
    REGISTRY,
    Allocator,
    Option,
    allocator_class,
    allocator_names,
    make_controller,
    register_allocator,
)
from .baselines import BaselineController, ErhartHircheController, PseudoInverseController
from .cascade import MasterHelperController, MasterOnlyController, clip, transmit
from .compiled import CompiledCascade
from .feedback import Feedback
from .qp import QPController
from .qp_compiled import CompiledQP
from .state import ReferenceSample, TeamState
from .step import ArmStep, Step

__all__ = [
    "REGISTRY", "Allocator", "ArmStep", "BaselineController",
    "CompiledCascade", "CompiledQP", "ErhartHircheController",
    "Feedback", "MasterHelperController", "MasterOnlyController", "Option",
    "PseudoInverseController", "QPController", "ReferenceSample", "Step", "TeamState",
    "allocator_class", "allocator_names", "clip", "make_controller", "register_allocator",
    "transmit",
]

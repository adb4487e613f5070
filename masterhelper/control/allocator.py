"""The allocator interface and its registry.

An allocator turns one control step's team state and reference into every
arm's joint torques (and the diagnostics the log keeps). Each is a class
derived from :class:`Allocator`, registered by name with
:func:`register_allocator`; the scenario schema, the CLI's ``--allocator``
help, ``compare``, ``capacity`` and the benchmark all read the registry, so a
new allocator is one module with one decorated class::

    from masterhelper.control import Allocator, Option, register_allocator

    @register_allocator
    class Greedy(Allocator):
        name = "greedy"
        summary = "each arm alone, clipped"
        OPTIONS = {"scale": Option(1.0, "extra factor on the payload torque")}

        def allocate(self, state, ref):
            ...  # return a Step

A commanded squeeze (``control.squeeze_N``, :meth:`Allocator.set_squeeze`) is
part of the interface, not of each allocator (:mod:`masterhelper.control.squeeze`,
a base of :class:`Allocator`): the set-point replaces the tension of every
allocator's own split, and :meth:`Allocator.apply_squeeze` runs around each
allocator family's step once (the baselines' split-and-clip, the cascade's
clip-and-hand-on).
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import ClassVar

import numpy as np

from ..errors import InvalidValue, close_matches
from ..keys import Key
from ..model.team import Team
from ..registry import Registry
from .feedback import Feedback
from .squeeze import Squeezing
from .state import ReferenceSample, TeamState
from .step import Step


@dataclass(frozen=True)
class Option:
    """One allocator option: its default and meaning (the constructor validates it).

    The README's ``[control.options.<allocator>]`` tables are generated from these.
    """

    default: object
    doc: str

    def as_key(self) -> Key:
        """The option as a documented scenario key (its value is the constructor's to check)."""
        return Key("any", self.default, self.doc)


class Allocator(Squeezing, ABC):
    """Load sharing for a team: torques for every arm from one step's state and reference.

    Args:
        team: The team; ``team.arms[0]`` is the master.
        kp: Position gains [1/s^2], a number or one per arm.
        kd: Velocity gains [1/s], a number or one per arm.
        feedback: The feedback law (PD on ``kp``, ``kd`` if None); robust variants
            pass theirs.
        **options: The allocator's options, names from :attr:`OPTIONS`.
    """

    #: Registry name (``control.allocator`` in a scenario).
    name: ClassVar[str] = ""
    #: One line for ``--help`` and the README.
    summary: ClassVar[str] = ""
    #: Options the constructor accepts besides team, gains and feedback.
    OPTIONS: ClassVar[dict[str, Option]] = {}

    def __init__(self, team: Team, kp: float | Sequence[float] = 100.0,
                 kd: float | Sequence[float] = 20.0, *, feedback: Feedback | None = None):
        self.team = team
        self.feedback = feedback if feedback is not None else Feedback(team, kp, kd)
        self.kp, self.kd = self.feedback.kp, self.feedback.kd
        self.init_squeeze()

    @classmethod
    def create(cls, team: Team, kp=100.0, kd=20.0, *, feedback: Feedback | None = None,
               **options) -> Allocator:
        """This class's allocator for the team: ``cls(...)``. The option ``reference``,
        where a class declares it, is the factory's (:func:`make_controller`: this
        class, never its compiled variant); it is checked and taken out here."""
        pop_reference(options)
        return cls(team, kp, kd, feedback=feedback, **options)

    @property
    def allocator(self) -> str:
        """The registry name (kept for callers of the first version)."""
        return self.name

    def feedback_acceleration(self, i: int, q, v, q_d, v_d, a_d) -> np.ndarray:
        """Arm i's feedback reference acceleration, shape (nv_i,)."""
        return self.feedback.acceleration(i, q, v, q_d, v_d, a_d)

    def reset(self) -> None:
        """Forget what earlier steps left behind (a solver's warm start), so the next
        step is computed as the first one is. Allocators without memory do nothing."""
        return None

    @abstractmethod
    def allocate(self, state: TeamState, ref: ReferenceSample) -> Step:
        """One control step.

        Args:
            state: The measured state (and its kinematics, computed once).
            ref: Each arm's reference at this instant.

        Returns:
            The applied torques and their diagnostics.

        Raises:
            InfeasibleAllocation: the allocator found no split within the limits
                (those that report it rather than clip).
        """

    def compute(self, q: Sequence[np.ndarray], v: Sequence[np.ndarray],
                q_d: Sequence[np.ndarray], v_d: Sequence[np.ndarray],
                a_d: Sequence[np.ndarray]) -> Step:
        """:meth:`allocate` from per-arm lists (cascade order): measured ``q`` (nq_i,),
        ``v`` (nv_i,) and the reference ``q_d``, ``v_d``, ``a_d``."""
        return self.allocate(TeamState(self.team, q, v), ReferenceSample(q_d, v_d, a_d))


#: Registered allocator classes by name, in registration order.
REGISTRY: Registry[Allocator] = Registry("allocator", "control.allocator")


def register_allocator(cls: type[Allocator]) -> type[Allocator]:
    """Class decorator: make ``cls`` available under ``cls.name`` everywhere.

    Raises:
        DuplicateName: another allocator holds the name.
    """
    return REGISTRY.register(cls)


def allocator_names() -> tuple[str, ...]:
    """Every registered allocator's name."""
    return REGISTRY.names()


def allocator_class(name: str) -> type[Allocator]:
    """The class registered as ``name``.

    Raises:
        InvalidValue: no such allocator (with the closest names).
    """
    return REGISTRY.lookup(name, "allocator")


def check_options(name: str, options: dict) -> None:
    """Fail on an option the allocator does not take (values are its constructor's job).

    Raises:
        InvalidValue: unknown option, naming the close matches.
    """
    allowed = tuple(allocator_class(name).OPTIONS)
    for key in options:
        if key not in allowed:
            hint = close_matches(key, allowed)
            sug = f"did you mean {hint[0]!r}?" if hint else f"expected one of {allowed}"
            raise InvalidValue(f"allocator {name!r} option", key,
                               f"unknown option; {sug}" if allowed else
                               "this allocator takes no options")


def pop_reference(options: dict) -> bool:
    """The factory's ``reference`` option taken out of ``options`` (False if absent).

    Raises:
        InvalidValue: it is not a bool.
    """
    reference = options.pop("reference", False)
    if not isinstance(reference, bool):
        raise InvalidValue("reference", reference, "expected true or false")
    return reference


#: Compiled variants by allocator name: ``factory(name, team, kp, kd, feedback=...,
#: **options)`` returning the variant, or None where it does not implement the
#: request (:func:`register_compiled`).
COMPILED: dict[str, Callable[..., Allocator | None]] = {}


def register_compiled(*names: str):
    """Decorator: ``factory`` builds the compiled variant of the allocators ``names``,
    equal to each one's reference to 1e-10, which :func:`make_controller` returns
    unless asked for the reference (option ``reference = true``)."""
    def register(factory: Callable[..., Allocator | None]):
        for name in names:
            allocator_class(name)  # a registered allocator
            if name in COMPILED:
                raise InvalidValue("compiled variant", name, "already registered")
            COMPILED[name] = factory
        return factory

    return register


def make_controller(team: Team, allocator: str = "master-helper",
                    kp: float | Sequence[float] = 100.0, kd: float | Sequence[float] = 20.0,
                    *, feedback: Feedback | None = None, squeeze_N=None,
                    squeeze_hold: float = 0.0,
                    **options) -> Allocator:
    """The registered allocator ``allocator`` for the team: its compiled variant
    (:func:`register_compiled`) where there is one that implements the request,
    else the allocator's own class.

    Args:
        team: The team.
        allocator: A registered name (:func:`allocator_names`).
        kp: Position gains [1/s^2], a number or one per arm.
        kd: Velocity gains [1/s], a number or one per arm.
        feedback: The feedback law; PD on ``kp``, ``kd`` if None.
        squeeze_N: The commanded squeeze (:meth:`Allocator.set_squeeze`), or None.
        squeeze_hold: How long its torques are held [s] (the control period), see
            :attr:`Allocator.squeeze_hold`.
        **options: The allocator's options (its :attr:`Allocator.OPTIONS`);
            ``reference = True`` (where the allocator declares it) asks for its own
            class, never the compiled variant.

    Raises:
        InvalidValue: unknown allocator or option, or a bad option value or squeeze.
    """
    cls = allocator_class(allocator)
    check_options(allocator, options)
    reference = pop_reference(options)
    ctrl = None
    if not reference and allocator in COMPILED:
        ctrl = COMPILED[allocator](allocator, team, kp, kd, feedback=feedback, **options)
    if ctrl is None:
        ctrl = cls.create(team, kp, kd, feedback=feedback, **options)
    if squeeze_N is not None:
        ctrl.set_squeeze(squeeze_N)
        ctrl.squeeze_hold = float(squeeze_hold)
    return ctrl


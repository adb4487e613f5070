"""Errors raised by masterhelper.

Every error is a :class:`MasterHelperError`; its message is one line that names
the offending field and value, so the CLI can print it as is and exit 2.
The named subclasses keep the offending values as attributes.
"""

from __future__ import annotations

import difflib
from collections.abc import Iterable, Sequence


class MasterHelperError(Exception):
    """Base class of every error masterhelper raises on purpose."""


def close_matches(name: str, available: Iterable[str], n: int = 3) -> list[str]:
    """Names in ``available`` that look like ``name`` (best first)."""
    return difflib.get_close_matches(name, list(available), n=n, cutoff=0.5)


def _suggest(name: str, available: Sequence[str]) -> str:
    matches = close_matches(name, available)
    if matches:
        return "; did you mean " + " or ".join(repr(m) for m in matches) + "?"
    shown = ", ".join(repr(a) for a in list(available)[:8])
    more = ", ..." if len(available) > 8 else ""
    return f"; available: {shown}{more}" if available else ""


class FrameNotFound(MasterHelperError):
    """A frame name that the arm's model does not have."""

    def __init__(self, name: str, available: Sequence[str], arm: str = ""):
        self.name, self.available, self.arm = name, list(available), arm
        where = f" in arm {arm!r}" if arm else ""
        super().__init__(f"frame {name!r} not found{where}{_suggest(name, self.available)}")


class RobotNotFound(MasterHelperError):
    """A URDF path that does not exist or an unknown example-robot-data name."""

    def __init__(self, source: str, reason: str, available: Sequence[str] = ()):
        self.source, self.reason, self.available = source, reason, list(available)
        super().__init__(f"robot {source!r}: {reason}{_suggest(source, self.available)}")


class URDFError(MasterHelperError):
    """A URDF file that exists but cannot be parsed into a model."""

    def __init__(self, path: str, reason: str):
        self.path, self.reason = path, reason
        super().__init__(f"URDF {path!r}: {reason}")


class InvalidValue(MasterHelperError, ValueError):
    """A numeric input that is out of range or ill-formed.

    Attributes:
        field: Dotted name of the field, e.g. ``"arm 'left'.torque_limit"``.
        value: The offending value.
        reason: What is wrong and what would be right.
    """

    def __init__(self, field: str, value: object, reason: str):
        self.field, self.value, self.reason = field, value, reason
        super().__init__(f"{field} = {_short(value)}: {reason}")


class ShapeError(InvalidValue):
    """An array of the wrong shape or length."""

    def __init__(self, field: str, expected: object, actual: object):
        self.expected, self.actual = expected, actual
        super().__init__(field, actual, f"expected shape {expected}, got {actual}")


class DegenerateLinkage(InvalidValue):
    """Grasps whose placement admits no virtual linkage (collinear, nearly coplanar).

    Attributes:
        field, value, reason: As :class:`InvalidValue`; ``field`` is ``"team.grasps"``.
    """


class CoincidentGrasps(DegenerateLinkage):
    """Two grasp points that coincide: the member joining them has no length.

    Attributes:
        i, j: The two grasps (cascade order, 0-based).
        distance: Their distance [m].
    """

    def __init__(self, i: int, j: int, distance: float):
        self.i, self.j, self.distance = i, j, distance
        super().__init__("team.grasps", [i, j],
                         f"grasps {i} and {j} are {distance:.3g} m apart; a virtual-linkage "
                         "member needs two distinct grasp points (move one grasp)")


class ScenarioError(MasterHelperError):
    """A scenario file that is malformed or holds a bad value.

    Attributes:
        path: The scenario file.
        key: Dotted key in the file (``arms[1].tool_frame``), or "" for the file itself.
        reason: What is wrong, naming the bad value.
    """

    def __init__(self, path: str, key: str, reason: str):
        self.path, self.key, self.reason = str(path), key, reason
        where = f" [{key}]" if key else ""
        super().__init__(f"{self.path}{where}: {reason}")


class IKError(MasterHelperError):
    """Inverse kinematics failed: the path leaves the workspace or jumps branch."""

    def __init__(self, arm: str, time: float, residual: float, reason: str = ""):
        self.arm, self.time, self.residual = arm, time, residual
        reason = reason or (f"residual {residual:.3g} after the iteration cap; "
                            "the trajectory leaves the arm's workspace")
        super().__init__(f"IK failed for arm {arm!r} at t = {time:.4g} s: {reason}")


class InfeasibleAllocation(MasterHelperError):
    """The team's torque limits cannot supply the wrench the motion needs."""

    def __init__(self, allocator: str, deficit: float, reason: str = ""):
        self.allocator, self.deficit = allocator, deficit
        extra = f": {reason}" if reason else ""
        super().__init__(
            f"allocator {allocator!r} infeasible, torque deficit {deficit:.4g} N m{extra}"
        )


def _short(value: object) -> str:
    text = repr(value)
    return text if len(text) <= 80 else text[:77] + "..."


class MissingDependency(MasterHelperError, ImportError):
    """An optional engine or library that is not installed.

    Attributes:
        package: The pip package to install.
        purpose: What needs it.
    """

    def __init__(self, package: str, purpose: str):
        self.package, self.purpose = package, purpose
        super().__init__(f"{purpose} needs the {package!r} package: pip install {package}")


class DuplicateName(MasterHelperError):
    """A second registration under a name a registry already holds.

    Attributes:
        registry: What the registry holds, e.g. ``"allocator"``.
        name: The name registered twice.
        existing: The class registered first (kept).
    """

    def __init__(self, registry: str, name: str, existing: object):
        self.registry, self.name, self.existing = registry, name, existing
        where = getattr(existing, "__module__", "?") + "." + getattr(existing, "__qualname__", "?")
        super().__init__(f"{registry} {name!r} is already registered (by {where}); "
                         "choose another name")

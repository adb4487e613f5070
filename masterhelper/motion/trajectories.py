"""Object trajectories: the desired motion of the object frame O in the world.

A trajectory gives, at time t, the world placement of O, its twist and its
spatial acceleration, both in O (LOCAL), ``[linear; angular]``.

A trajectory is also a path and a timing (:mod:`masterhelper.motion.timing`):
``path(s)`` gives the placement at the path parameter s ∈ [0, 1] and its first
two derivatives in s, ``timing.at(t)`` gives ``(s, ṡ, s̈)``, and the sample at t
is their composition (twist ``= d1 ṡ``, acceleration ``= d2 ṡ² + d1 s̈``). A
retimed motion keeps ``path`` and replaces ``timing``. The bundled types all
have both; a type that only defines :meth:`Trajectory.sample` cannot be retimed.

Trajectory types are registered by name (:func:`register_trajectory`); each
declares its own ``[trajectory]`` keys (:meth:`Trajectory.schema`: ``type``,
``duration`` and its ``KEYS``), which the scenario loader checks a table
against (a key of another type is an unknown key) and the README documents.
A new type is one class with ``type_name``, ``KEYS`` and ``from_spec`` plus the
decorator.
"""

from __future__ import annotations

import copy
import math
from abc import ABC
from collections.abc import Sequence
from dataclasses import dataclass
from typing import ClassVar

import numpy as np
import pinocchio as pin

from ..errors import InvalidValue
from ..keys import Key
from ..native import _cascade
from ..registry import Registry
from .timing import LinearTiming, MinimumJerkTiming, SineTiming, Timing

#: Trajectory classes by their scenario ``trajectory.type``.
TRAJECTORIES: Registry[Trajectory] = Registry("trajectory type", "trajectory.type", "type_name")


def register_trajectory(cls: type[Trajectory]) -> type[Trajectory]:
    """Class decorator: make ``cls`` available as ``trajectory.type = cls.type_name``.

    Raises:
        DuplicateName: another type holds the name.
    """
    return TRAJECTORIES.register(cls)


@dataclass
class PathSamples:
    """A trajectory sampled at many times, as arrays (:meth:`Trajectory.sample_many`).

    Attributes:
        rotations: World rotation of O at each sample, shape (N, 3, 3).
        translations: World position of O, shape (N, 3) [m].
        twists: Twist of O, shape (N, 6), in O (LOCAL), ``[linear; angular]`` [m/s, rad/s].
        accelerations: Spatial acceleration of O, shape (N, 6), in O [m/s^2, rad/s^2].
    """

    rotations: np.ndarray
    translations: np.ndarray
    twists: np.ndarray
    accelerations: np.ndarray

    def pose(self, k: int) -> pin.SE3:
        """World placement of O at sample k."""
        return pin.SE3(self.rotations[k], self.translations[k])

    def poses(self) -> list[pin.SE3]:
        """Every sample's world placement of O, a list of N new pin.SE3."""
        return _cascade.se3_list(self.rotations, self.translations)


class Trajectory(ABC):
    """Desired motion of the object frame O in the world.

    Subclasses registered with :func:`register_trajectory` declare their
    scenario keys in ``KEYS`` and build themselves from the validated values in
    :meth:`from_spec`. They define :meth:`path` and set :attr:`timing`, and
    :meth:`sample` composes the two (a subclass may override it with a closed
    form that agrees); or, giving no path, they define :meth:`sample` alone.
    """

    #: The scenario's ``trajectory.type`` of this class.
    type_name: ClassVar[str] = ""
    #: One line for the README.
    summary: ClassVar[str] = ""
    #: Scenario keys of this type besides ``type``, ``duration`` and ``timing``.
    KEYS: ClassVar[dict[str, Key]] = {}
    #: The ``trajectory.timing`` values of this type: "auto" (its own timing over
    #: ``duration``) and "fastest" (``run`` and ``check`` retime the path first).
    TIMINGS: ClassVar[tuple[str, ...]] = ("auto", "fastest")

    @classmethod
    def schema(cls) -> dict[str, Key]:
        """Every key of a ``[trajectory]`` table of this type."""
        names = " or ".join(f'"{n}"' for n in TRAJECTORIES)
        return {"type": Key("str", None, names, required=True),
                "duration": Key("float", None, "length of the motion [s]", required=True,
                                positive=True),
                "timing": Key("str", "auto", "\"auto\" (the type's own timing over duration) "
                              "or \"fastest\" (`run` and `check` first retime the path: the "
                              "fastest timing the team keeps with the run's allocator, as "
                              "`masterhelper retime` computes it)"),
                **cls.KEYS}

    @classmethod
    def from_spec(cls, spec: dict, duration: float) -> Trajectory:
        """Build from the validated ``[trajectory]`` table (keys of :meth:`schema`)."""
        raise NotImplementedError

    #: Duration of the motion [s]; the trajectory holds its end pose afterwards.
    duration: float
    #: The path parameter as a function of time (``timing.duration == duration``).
    timing: Timing

    def path(self, s: float) -> tuple[pin.SE3, np.ndarray, np.ndarray]:
        """Placement at the path parameter s and its derivatives in s.

        Args:
            s: Path parameter, in [0, 1] (clamped).

        Returns:
            ``(world_M_object, d1, d2)``: a pin.SE3, the body twist per unit s
            ``d1`` (O frame, LOCAL, ``[linear; angular]``, shape (6,) [m; rad]) and
            its derivative in s ``d2`` (shape (6,)), so that a timing s(t) gives
            twist ``d1 ṡ`` and acceleration ``d2 ṡ² + d1 s̈``.

        Raises:
            NotImplementedError: the type defines no path (only :meth:`sample`).
        """
        raise NotImplementedError(f"trajectory type {self.type_name!r} defines no path(s)")

    def sample(self, t: float) -> tuple[pin.SE3, np.ndarray, np.ndarray]:
        """Pose, twist and acceleration at time t: :meth:`path` composed with :attr:`timing`.

        Returns:
            ``(world_M_object, twist, acceleration)``: a pin.SE3, and two arrays of
            shape (6,) in O (LOCAL), ``[linear; angular]`` [m/s, rad/s; m/s^2, rad/s^2].
        """
        s, ds, dds = self.timing.at(t)
        pose, d1, d2 = self.path(s)
        return pose, d1 * ds, d2 * (ds * ds) + d1 * dds

    def sample_many(self, times: np.ndarray) -> PathSamples:
        """:meth:`sample` at every time, as arrays (the planner's input).

        This one calls :meth:`sample` per time; a subclass may override it with
        batched arithmetic that agrees to round-off.

        Args:
            times: Shape (N,) [s].
        """
        times = np.asarray(times, dtype=float).reshape(-1)
        n = len(times)
        rotations, translations = np.empty((n, 3, 3)), np.empty((n, 3))
        twists, accelerations = np.empty((n, 6)), np.empty((n, 6))
        for k, t in enumerate(times):
            pose, twists[k], accelerations[k] = self.sample(float(t))
            rotations[k], translations[k] = pose.rotation, pose.translation
        return PathSamples(rotations, translations, twists, accelerations)

    def retimed(self, timing: Timing) -> Trajectory:
        """The same path with another timing: a shallow copy whose ``timing`` is
        ``timing`` and ``duration`` its duration (the path and what it reads are
        shared, so ``path(s)`` is unchanged and ``sample`` composes it with
        ``timing``)."""
        out = copy.copy(self)
        out.timing = timing
        out.duration = float(timing.duration)
        return out

    def native_timing(self) -> bool:
        """Whether :attr:`timing` is the one the type built (so a closed-form
        :meth:`sample` of the subclass applies), not one given by :meth:`retimed`."""
        return self.timing is getattr(self, "_built_timing", None)


@register_trajectory
class Sinusoid(Trajectory):
    """Translation ``p(t) = c + A sin(omega (t - t0))`` at a fixed orientation.

    The paper's motion (Gao & Cheng 1991, Section 6) is ``A = (0.5, 0.5, 0)`` m,
    ``omega = pi/2`` rad/s, ``t0 = 1`` s over t in [0, 2] s.

    As a path: where sin is monotone over the motion (the phase crosses no
    turning point inside it, as in the paper's), the path is the straight
    segment ``c + A (sin phi0 + s (sin phi1 - sin phi0))``, whose tangent never
    vanishes (a retiming needs that: the phase parameter's ``d1 ∝ cos`` is zero
    where the paper's motion starts and ends), with the timing
    :class:`~masterhelper.motion.timing.SineTiming`; otherwise the path
    parameter is the phase, ``s = t / duration`` (:class:`LinearTiming`). Either
    way ``sample(t)`` is the closed form above.

    Args:
        center: Placement of O at ``sin = 0`` (its rotation is kept throughout).
        amplitude: A, shape (3,) [m], in world axes.
        omega: Angular frequency [rad/s].
        t0: Time of the zero crossing [s].
        duration: Length of the motion [s].
    """

    type_name = "sinusoid"
    summary = "translation c + A sin(omega (t - t0)) at a fixed orientation"
    KEYS = {
        "center": Key("placement", None, "placement at the zero crossing", required=True),
        "amplitude": Key("vec3", None, "amplitude A in world axes [m]", required=True),
        "omega": Key("float", None, "angular frequency [rad/s]", required=True),
        "t0": Key("float", 0.0, "time of the zero crossing [s]"),
    }

    @classmethod
    def from_spec(cls, spec: dict, duration: float) -> Sinusoid:
        return cls(spec["center"], spec["amplitude"], spec["omega"], spec["t0"], duration)

    def __init__(self, center: pin.SE3, amplitude: Sequence[float], omega: float,
                 t0: float, duration: float):
        self.center = pin.SE3(center)
        self.amplitude = np.asarray(amplitude, dtype=float).reshape(3)
        self.omega, self.t0, self.duration = float(omega), float(t0), float(duration)
        if not self.duration > 0:
            raise InvalidValue("trajectory.duration", duration, "duration must be > 0 s")
        #: The file's duration, which the path's geometry is defined over.
        self.span = self.duration
        phases = sorted((-self.omega * self.t0, self.omega * (self.duration - self.t0)))
        #: Whether the path is the straight segment (sin monotone over the motion).
        self.straight = self.omega != 0 and _monotone_sine(*phases)
        if self.straight:
            self.timing = self._built_timing = SineTiming(self.duration, self.omega, self.t0)
            self.sin0, self.sin_span = self.timing.sin0, self.timing.span
        else:
            self.timing = self._built_timing = LinearTiming(self.duration)

    def path(self, s: float):
        """The straight segment (``straight``) or the phase ``omega (s span - t0)``
        (see the class and :meth:`Trajectory.path`)."""
        s = min(max(s, 0.0), 1.0)
        R = self.center.rotation
        if self.straight:
            p = self.center.translation + self.amplitude * (self.sin0 + s * self.sin_span)
            d1 = np.concatenate([R.T @ (self.amplitude * self.sin_span), np.zeros(3)])
            return pin.SE3(R, p), d1, np.zeros(6)
        T = self.span
        phase = self.omega * (s * T - self.t0)
        p = self.center.translation + self.amplitude * math.sin(phase)
        d1 = np.concatenate([R.T @ (self.amplitude * self.omega * T * math.cos(phase)),
                             np.zeros(3)])
        d2 = np.concatenate([R.T @ (-self.amplitude * (self.omega * T) ** 2 * math.sin(phase)),
                             np.zeros(3)])
        return pin.SE3(R, p), d1, d2

    def sample(self, t: float):
        if not self.native_timing():
            return super().sample(t)
        # Its own closed form (the composition of path and timing up to round-off).
        s = min(max(t, 0.0), self.duration)
        phase = self.omega * (s - self.t0)
        R = self.center.rotation
        p = self.center.translation + self.amplitude * math.sin(phase)
        moving = 0.0 <= t <= self.duration
        dp = self.amplitude * self.omega * math.cos(phase) * moving
        ddp = -self.amplitude * self.omega**2 * math.sin(phase) * moving
        twist = np.concatenate([R.T @ dp, np.zeros(3)])
        acc = np.concatenate([R.T @ ddp, np.zeros(3)])
        return pin.SE3(R, p), twist, acc

    def sample_many(self, times: np.ndarray) -> PathSamples:
        """:meth:`sample`'s closed form at every time, batched (:meth:`Trajectory.sample_many`)."""
        if not self.native_timing():
            return super().sample_many(times)
        t = np.asarray(times, dtype=float).reshape(-1)
        n = len(t)
        phase = self.omega * (np.clip(t, 0.0, self.duration) - self.t0)
        sin, cos = np.sin(phase), np.cos(phase)
        R = self.center.rotation
        moving = ((0.0 <= t) & (t <= self.duration))[:, None]
        dp = self.amplitude * self.omega * cos[:, None] * moving
        ddp = -self.amplitude * self.omega**2 * sin[:, None] * moving
        zeros = np.zeros((n, 3))
        return PathSamples(np.broadcast_to(R, (n, 3, 3)).copy(),
                           self.center.translation + self.amplitude * sin[:, None],
                           np.hstack([dp @ R, zeros]), np.hstack([ddp @ R, zeros]))


@register_trajectory
class MinimumJerk(Trajectory):
    """Minimum-jerk move in SE(3) along the geodesic ``start · exp(s(t) xi)``.

    ``s = 10 tau^3 - 15 tau^4 + 6 tau^5`` with ``tau = t / duration`` and
    ``xi = log6(start^-1 goal)``; the twist in O is ``s' xi`` and its
    acceleration ``s'' xi`` (xi is constant in O).

    Args:
        start: Placement of O at t = 0.
        goal: Placement of O at t = duration.
        duration: Length of the move [s], > 0.
    """

    type_name = "min-jerk"
    summary = "minimum-jerk move in SE(3) along the geodesic from start to goal"
    KEYS = {
        "start": Key("placement", None, "placement at t = 0", required=True),
        "goal": Key("placement", None, "placement at t = duration", required=True),
    }

    @classmethod
    def from_spec(cls, spec: dict, duration: float) -> MinimumJerk:
        return cls(spec["start"], spec["goal"], duration)

    def __init__(self, start: pin.SE3, goal: pin.SE3, duration: float):
        self.start, self.goal = pin.SE3(start), pin.SE3(goal)
        self.duration = float(duration)
        if not self.duration > 0:
            raise InvalidValue("trajectory.duration", duration, "duration must be > 0 s")
        self.xi = pin.log6(self.start.actInv(self.goal)).vector
        self.timing = self._built_timing = MinimumJerkTiming(self.duration)

    def path(self, s: float):
        """The geodesic ``start · exp6(s xi)``; d1 = xi, d2 = 0 (see :meth:`Trajectory.path`)."""
        s = min(max(s, 0.0), 1.0)
        return self.start * pin.exp6(pin.Motion(s * self.xi)), self.xi.copy(), np.zeros(6)

    def sample(self, t: float):
        if not self.native_timing():
            return super().sample(t)
        # Its own closed form (the composition of path and timing up to round-off).
        T = self.duration
        tau = min(max(t / T, 0.0), 1.0)
        s = tau**3 * (10 - 15 * tau + 6 * tau**2)
        moving = 0.0 <= t <= T
        ds = 30 * tau**2 * (1 - tau) ** 2 / T * moving
        dds = 60 * tau * (1 - tau) * (1 - 2 * tau) / T**2 * moving
        pose = self.start * pin.exp6(pin.Motion(s * self.xi))
        return pose, ds * self.xi, dds * self.xi

    def sample_many(self, times: np.ndarray) -> PathSamples:
        """:meth:`sample`'s closed form at every time, batched: the timing in numpy,
        the geodesic's placements by Pinocchio's exp6 in one compiled call
        (``_cascade.geodesic_poses``); see :meth:`Trajectory.sample_many`."""
        if not self.native_timing():
            return super().sample_many(times)
        t = np.asarray(times, dtype=float).reshape(-1)
        n, T = len(t), self.duration
        tau = np.clip(t / T, 0.0, 1.0)
        s = tau**3 * (10 - 15 * tau + 6 * tau**2)
        moving = (0.0 <= t) & (t <= T)
        ds = 30 * tau**2 * (1 - tau) ** 2 / T * moving
        dds = 60 * tau * (1 - tau) * (1 - 2 * tau) / T**2 * moving
        rotations, translations = np.empty((n, 3, 3)), np.empty((n, 3))
        _cascade.geodesic_poses(np.ascontiguousarray(self.start.homogeneous),
                                np.ascontiguousarray(self.xi, dtype=float),
                                np.ascontiguousarray(s), rotations, translations)
        return PathSamples(rotations, translations, ds[:, None] * self.xi,
                           dds[:, None] * self.xi)


def _monotone_sine(lo: float, hi: float) -> bool:
    """Whether no turning point of sin, ``(k + 1/2) pi``, lies strictly inside (lo, hi)."""
    eps = 1e-9 * max(1.0, abs(lo), abs(hi))
    k = math.ceil((lo + eps) / math.pi - 0.5)  # first turning point above lo
    return (k + 0.5) * math.pi >= hi - eps

"""Timings: the path parameter s ∈ [0, 1] as a function of time.

A trajectory is a path (a placement for each s, :meth:`Trajectory.path`) and a
timing ``s(t)`` (:class:`Timing`). Retiming a motion is replacing its timing
and keeping its path. Every timing here starts and ends at ``s = 0`` and
``s = 1`` and holds them outside ``[0, duration]`` (``ṡ = s̈ = 0`` there).
"""

from __future__ import annotations

from abc import ABC, abstractmethod

from ..errors import InvalidValue


class Timing(ABC):
    """The path parameter as a function of time, ``s(t)`` with ``s(0) = 0``, ``s(T) = 1``.

    Args:
        duration: T, the length of the motion [s], > 0.
    """

    #: Name of the timing, as a scenario's ``trajectory.timing`` spells it.
    name: str = ""

    def __init__(self, duration: float):
        self.duration = float(duration)
        if not self.duration > 0:
            raise InvalidValue("trajectory.duration", duration, "duration must be > 0 s")

    @abstractmethod
    def at(self, t: float) -> tuple[float, float, float]:
        """``(s, ṡ, s̈)`` at time t [1, 1/s, 1/s^2]; s clamped to [0, 1] outside [0, T]."""


class LinearTiming(Timing):
    """``s = t / T``: the path is traversed at a constant rate."""

    name = "linear"

    def at(self, t: float) -> tuple[float, float, float]:
        T = self.duration
        moving = 0.0 <= t <= T
        return min(max(t / T, 0.0), 1.0), (1.0 / T) * moving, 0.0


class MinimumJerkTiming(Timing):
    """``s = 10 tau^3 - 15 tau^4 + 6 tau^5``, ``tau = t / T``: at rest at both ends,
    with zero acceleration there (the minimum-jerk law of a rest-to-rest move)."""

    name = "min-jerk"

    def at(self, t: float) -> tuple[float, float, float]:
        T = self.duration
        tau = min(max(t / T, 0.0), 1.0)
        moving = 0.0 <= t <= T
        s = tau**3 * (10 - 15 * tau + 6 * tau**2)
        ds = 30 * tau**2 * (1 - tau) ** 2 / T * moving
        dds = 60 * tau * (1 - tau) * (1 - 2 * tau) / T**2 * moving
        return s, ds, dds

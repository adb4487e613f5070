"""Timings: the path parameter s ∈ [0, 1] as a function of time.

A trajectory is a path (a placement for each s, :meth:`Trajectory.path`) and a
timing ``s(t)`` (:class:`Timing`). Retiming a motion is replacing its timing
and keeping its path. Every timing here starts and ends at ``s = 0`` and
``s = 1`` and holds them outside ``[0, duration]`` (``ṡ = s̈ = 0`` there).
"""

from __future__ import annotations

import math
from abc import ABC, abstractmethod

import numpy as np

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


class SineTiming(Timing):
    """``s = (sin(omega (t - t0)) - sin phi0) / (sin phi1 - sin phi0)``, ``phi = omega (t - t0)``
    from ``phi0`` at t = 0 to ``phi1`` at t = T: the sinusoid's law along a straight
    segment parameterized by its length (:class:`~masterhelper.motion.trajectories.Sinusoid`
    where sin is monotone over the motion).

    Args:
        duration: T [s], > 0.
        omega: Angular frequency [rad/s].
        t0: Time of the zero crossing [s].
    """

    name = "sine"

    def __init__(self, duration: float, omega: float, t0: float):
        super().__init__(duration)
        self.omega, self.t0 = float(omega), float(t0)
        self.sin0 = math.sin(-self.omega * self.t0)
        self.span = math.sin(self.omega * (self.duration - self.t0)) - self.sin0
        if self.span == 0:
            raise InvalidValue("trajectory.omega", omega, "the sinusoid does not move")

    def at(self, t: float) -> tuple[float, float, float]:
        T = self.duration
        moving = 0.0 <= t <= T
        phase = self.omega * (min(max(t, 0.0), T) - self.t0)
        s = (math.sin(phase) - self.sin0) / self.span
        ds = self.omega * math.cos(phase) / self.span * moving
        dds = -self.omega**2 * math.sin(phase) / self.span * moving
        return min(max(s, 0.0), 1.0), ds, dds


class TabulatedTiming(Timing):
    """A timing given by its path speed on a grid: ``ṡ(s_i) = sd_i``, constant s̈
    between grid points (``ṡ²`` linear in s there), as TOPP-RA's profiles are
    (and toppra's ``ParametrizeConstAccel``).

    Args:
        ss: Grid of s, shape (N,), increasing from 0 to 1.
        sd: Path speed at each grid point [1/s], shape (N,), >= 0, and > 0 on one
            side of every interval.

    Attributes:
        ts: Time at each grid point [s], shape (N,) (``ts[-1]`` is the duration).
        us: s̈ on each interval [1/s²], shape (N - 1,).
    """

    name = "tabulated"

    def __init__(self, ss, sd):
        self.ss = np.asarray(ss, dtype=float).reshape(-1)
        self.sd = np.asarray(sd, dtype=float).reshape(-1)
        if (self.ss.shape != self.sd.shape or self.ss.size < 2 or self.ss[0] != 0.0
                or self.ss[-1] != 1.0 or not np.all(np.diff(self.ss) > 0)):
            raise InvalidValue("tabulated timing", f"{self.ss.size} grid points",
                               "an increasing grid from 0 to 1 with one speed per point")
        if not np.all(np.isfinite(self.sd)) or np.any(self.sd < 0) \
                or np.any(self.sd[1:] + self.sd[:-1] <= 0):
            raise InvalidValue("tabulated timing", "speeds",
                               "finite, >= 0, and not zero at both ends of an interval")
        ds = np.diff(self.ss)
        self.us = (self.sd[1:] ** 2 - self.sd[:-1] ** 2) / (2 * ds)
        self.ts = np.concatenate([[0.0], np.cumsum(2 * ds / (self.sd[1:] + self.sd[:-1]))])
        super().__init__(float(self.ts[-1]))

    def at(self, t: float) -> tuple[float, float, float]:
        if t < 0.0:
            return 0.0, 0.0, 0.0
        if t > self.duration:
            return 1.0, 0.0, 0.0
        # A time within round-off of a grid time is that grid time: s̈ is the next
        # interval's there (a timing on the control grid switches at the instants).
        eps = 1e-9 * max(1.0, self.duration)
        i = int(min(max(np.searchsorted(self.ts, t + eps, side="right") - 1, 0),
                    len(self.us) - 1))
        dt = t - self.ts[i]
        u = float(self.us[i])
        sd = float(self.sd[i]) + u * dt
        s = float(self.ss[i]) + float(self.sd[i]) * dt + 0.5 * u * dt * dt
        return min(max(s, 0.0), 1.0), max(sd, 0.0), u


def on_control_grid(timing: Timing, dt: float) -> TabulatedTiming:
    """``timing`` resampled so that s̈ changes only at the control instants ``k dt``.

    A controller holds each torque for one period (zero-order hold); a reference
    whose s̈ jumps inside a period (a TOPP-RA profile's switches) is followed with
    a velocity error of ``Δq̈ · (time left in the period)`` that feedback then has
    to remove. This timing has the speed of ``timing`` slowed uniformly to a whole
    number N of periods (``T' = ceil(T / dt) dt``, by less than ``dt / T``), taken
    at the N + 1 instants, and constant s̈ between them (ṡ linear in t, s by the
    trapezoid rule), renormalised to end at s = 1 (a factor ``1 + O(dt²)``).

    Args:
        timing: Any timing, duration T.
        dt: The control period [s], > 0.

    Returns:
        A :class:`TabulatedTiming` with ``ts = k dt``, k = 0..N.
    """
    T = timing.duration
    n = max(1, int(math.ceil(T / dt - 1e-9)))
    ratio = T / (n * dt)
    sd = np.array([timing.at(k * dt * ratio)[1] * ratio for k in range(n + 1)])
    sd[0], sd[-1] = timing.at(0.0)[1] * ratio, timing.at(T)[1] * ratio
    ss = np.concatenate([[0.0], np.cumsum(0.5 * dt * (sd[1:] + sd[:-1]))])
    end = float(ss[-1])
    ss, sd = ss / end, sd / end
    ss[-1] = 1.0
    keep = np.concatenate([[True], np.diff(ss) > 0])  # a period at rest adds no grid point
    return TabulatedTiming(ss[keep], sd[keep])

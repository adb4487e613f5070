"""A reference decided during the run: the path at the time-scaled ``(s, ṡ, s̈)``.

:class:`ScaledReference` is the :class:`~masterhelper.sim.reference_source.ReferenceSource`
of online time scaling (:mod:`masterhelper.control.time_scaling`): at each control
step it asks the scaler for s̈, gives the simulator the path table's sample at
``(s, ṡ, s̈)`` and advances ``(s, ṡ)``. It ends the run once the path parameter is at
rest at its stop point and the nominal duration is over (or when the run has gone
on past the nominal end as long as the scaler allows, or after the first step
when not even the start can be held).
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
import pinocchio as pin

from ..control.state import ReferenceSample
from ..control.time_scaling import OnlineScaler
from ..motion.path_table import PathTable
from ..motion.trajectories import Trajectory
from .reference_source import ReferenceSource


class ScaledReference(ReferenceSource):
    """The path at the scaler's ``(s, ṡ, s̈)``, step by step.

    Args:
        table: The unit-speed plan of the path (:class:`PathTable`: ``sample(s, u, x)`` gives
            per arm ``q(s)``, ``q'(s) sqrt(x)``, ``q'(s) u + q''(s) x``).
        trajectory: The object's trajectory (its :meth:`~Trajectory.path` gives the
            object's reference placement and twist).
        scaler: The s̈ law (:class:`~masterhelper.control.time_scaling.OnlineScaler`).
        control_dt: Control period [s].
        duration: The nominal run's simulated time [s] (``simulation.duration``): the run
            lasts at least this long.
        max_delay_s: How much longer it may last to arrive [s].
        models: The arms' models (:meth:`PathTable.at`: needed where ``nq != nv``).
    """

    def __init__(self, table: PathTable, trajectory: Trajectory, scaler: OnlineScaler,
                 control_dt: float, duration: float, max_delay_s: float,
                 models: Sequence[pin.Model] | None = None):
        self.table, self.trajectory, self.scaler = table, trajectory, scaler
        self.models = models
        self.dt = float(control_dt)
        self.duration = float(duration)
        self.steps = int(math.floor((duration + max_delay_s) / self.dt + 1e-9))
        self.max_delay_s = float(max_delay_s)
        self.begin()

    def begin(self) -> None:
        self.scaler.reset()
        n = self.steps + 1
        self.s, self.ds, self.dds = np.zeros(n), np.zeros(n), np.zeros(n)
        self.decided = -1  # the last step whose s̈ is chosen
        self._sample: tuple[int, ReferenceSample] | None = None
        self.stop_reason = ""

    def time(self, k: int) -> float:
        return k * self.dt

    def _decide(self, k: int) -> None:
        """Choose s̈ of every step up to k (in order), advancing ``(s, ṡ)``."""
        sc = self.scaler
        while self.decided < k:
            j = self.decided + 1
            t = self.time(j)
            self.s[j], self.ds[j] = sc.s, sc.ds
            u = sc.choose(t)
            self.dds[j] = u
            sc.advance(u, t)
            self.s[j + 1], self.ds[j + 1] = sc.s, sc.ds
            self.decided = j

    def sample(self, k: int) -> ReferenceSample:
        if self._sample is not None and self._sample[0] == k:
            return self._sample[1]
        self._decide(k)
        q, v, a = self.table.sample(float(self.s[k]), float(self.dds[k]),
                                    float(self.ds[k]) ** 2, self.models)
        out = ReferenceSample(list(q), list(v), list(a))
        self._sample = (k, out)
        return out

    def object_pose(self, k: int) -> pin.SE3:
        if k > self.decided + 1:
            self._decide(k - 1)
        return self.trajectory.path(float(self.s[k]))[0]

    def object_twist(self, k: int) -> np.ndarray:
        if k > self.decided + 1:
            self._decide(k - 1)
        return self.trajectory.path(float(self.s[k]))[1] * float(self.ds[k])

    def done(self, k: int) -> bool:
        sc = self.scaler
        t_next = self.time(k + 1)
        if sc.static is not None and sc.static.at_start:
            self.stop_reason = (f"time scaling ended the run after its first step: "
                                f"{sc.static.describe()}")
            return True
        if sc.stopped_at is not None and t_next >= self.duration - 1e-12:
            if sc.short:
                self.stop_reason = (f"time scaling stopped the motion at s = {sc.s_end:.4g} "
                                    f"(t = {sc.stopped_at:.4g} s) and held it: "
                                    f"{sc.why_short()}")
            return True
        if k + 1 >= self.steps:
            self.stop_reason = (f"time scaling: not at the path's end (s = {sc.s:.4g}) "
                                f"{self.max_delay_s:g} s after the nominal end "
                                "(control.time_scaling.max_delay_s)")
            return True
        return False

    def arrays(self, n: int) -> dict[str, np.ndarray]:
        return {"time_scaling/s": self.s[:n].copy(), "time_scaling/ds": self.ds[:n].copy(),
                "time_scaling/dds": self.dds[:n].copy()}

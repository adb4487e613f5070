"""Where the control loop takes each step's reference from: a :class:`ReferenceSource`.

The simulator (:class:`~masterhelper.sim.simulator.Simulator`) asks its source,
step by step, for the reference sample it controls to (each arm's ``q_d``,
``q̇_d``, ``q̈_d``) and for the object's reference placement it measures the error
against. The default source is :class:`ArraySource`, a
:class:`~masterhelper.motion.planning.Reference` planned before the run (today's
arrays, read as they are). A source that decides its samples during the run
(online time scaling, :mod:`masterhelper.control.time_scaling`) subclasses
:class:`ReferenceSource` and may end the run itself (:meth:`ReferenceSource.done`).
"""

from __future__ import annotations

from abc import ABC, abstractmethod

import numpy as np
import pinocchio as pin

from ..control.state import ReferenceSample
from ..motion.planning import Reference


class ReferenceSource(ABC):
    """Each control step's reference, asked for in order of the steps.

    Step k runs from :meth:`time` (k) to ``time(k) + control_dt``; its sample is
    :meth:`sample` (k) and the object's reference at its end is
    :meth:`object_pose` (k + 1). The simulator asks for ``sample(k)`` before
    ``object_pose(k + 1)``, and for step k before step k + 1.

    Attributes:
        steps: The most control steps the run takes (rows the log preallocates).
        stop_reason: Why the source ended the run before its motion's end ("" if it
            did not; read after :meth:`done` returned True).
    """

    steps: int = 0
    stop_reason: str = ""

    def begin(self) -> None:
        """Called once before step 0 (a source with state starts it here)."""
        self.stop_reason = ""

    @abstractmethod
    def time(self, k: int) -> float:
        """Time of step k [s]."""

    @abstractmethod
    def sample(self, k: int) -> ReferenceSample:
        """Step k's reference, per arm in cascade order."""

    def flat(self, k: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Step k's ``(q_d, v_d, a_d)``, all arms side by side, shapes (nq,), (nv,), (nv,)."""
        s = self.sample(k)
        return np.concatenate(s.q), np.concatenate(s.v), np.concatenate(s.a)

    @abstractmethod
    def object_pose(self, k: int) -> pin.SE3:
        """World placement of the object's reference at sample k (k <= steps)."""

    @abstractmethod
    def object_twist(self, k: int) -> np.ndarray:
        """The object's reference twist at sample k, in O (LOCAL), shape (6,)."""

    def done(self, k: int) -> bool:
        """True when the run ends after step k (before :attr:`steps`); default never."""
        return False

    def arrays(self, n: int) -> dict[str, np.ndarray]:
        """What the source logs, one row per step, for the first n steps, by name."""
        return {}


class ArraySource(ReferenceSource):
    """A reference planned before the run, read sample by sample (N samples: N - 1 steps).

    Args:
        ref: The planned reference (:func:`masterhelper.motion.planning.plan`).
    """

    def __init__(self, ref: Reference):
        self.ref = ref
        self.steps = len(ref.times) - 1
        m = len(ref.q)
        self._flat = tuple(np.ascontiguousarray(np.concatenate([x[i] for i in range(m)], axis=1))
                           for x in (ref.q, ref.v, ref.a))

    def time(self, k: int) -> float:
        return float(self.ref.times[k])

    def sample(self, k: int) -> ReferenceSample:
        return ReferenceSample.of(self.ref, k)

    def flat(self, k: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        Q, V, A = self._flat
        return Q[k], V[k], A[k]

    def object_pose(self, k: int) -> pin.SE3:
        return self.ref.object_poses[k]

    def object_twist(self, k: int) -> np.ndarray:
        return self.ref.object_twists[k]

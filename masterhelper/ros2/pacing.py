"""A real-time loop's clock: absolute deadlines at a fixed period, and what the loop
measured of itself (period, jitter, deadline misses, compute time, state age).

The loop serves its messages (a ROS executor's ``spin_once``) until each
deadline ``t0 + k dt`` on ``time.perf_counter``. Waking after a later deadline has passed
skips to the current one and counts the skipped periods as deadline misses, so
the step index follows wall time, as the plant on the other side does. Nothing
here imports rclpy.
"""

from __future__ import annotations

import gc
import math
import os
import time
from collections.abc import Callable

import numpy as np

from ..errors import MasterHelperError


def set_realtime(priority: int) -> None:
    """Prepare this process for its loop: move every object made so far out of the
    garbage collector's sight (``gc.freeze``: a full collection then walks only what
    the loop makes, not the models and the reference, and takes microseconds
    rather than milliseconds), and with ``priority`` (1-99) run its threads, and
    those it starts later (the middleware's), under ``SCHED_FIFO``, as
    ros2_control's controller manager runs its loop; 0 leaves the scheduling
    alone. Call it before rclpy starts.

    Raises:
        MasterHelperError: the system does not allow it (no CAP_SYS_NICE, no such policy).
    """
    gc.collect()
    gc.freeze()
    if priority <= 0:
        return
    if not 1 <= priority <= 99:
        raise MasterHelperError(f"--rt-priority = {priority}: expected 1 to 99 (0: off)")
    try:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(priority))
    except (AttributeError, OSError) as exc:
        why = getattr(exc, "strerror", None) or str(exc)
        raise MasterHelperError(f"--rt-priority = {priority}: SCHED_FIFO not allowed "
                                f"({why}); run as root, or with CAP_SYS_NICE, or without "
                                "the option") from None


class Pacer:
    """Deadlines ``t0 + k dt`` on ``time.perf_counter``.

    Args:
        period: The period dt [s], > 0.
        pump: Called as ``pump(timeout)`` [s] while waiting (a ROS executor's
            ``spin_once``); it may return early. None: ``time.sleep``.
        drain: After an overrun (a deadline already past, no wait), call
            ``pump(0)`` this many times, so messages that came meanwhile are served.
    """

    def __init__(self, period: float, pump: Callable[[float], None] | None = None,
                 drain: int = 0):
        self.period = float(period)
        self.pump = pump or time.sleep
        self.drain = int(drain)
        self.t0 = time.perf_counter()
        self.k = 0

    def restart(self) -> None:
        """Step 0 is now."""
        self.t0 = time.perf_counter()
        self.k = 0

    def wait_next(self) -> int:
        """Serve messages until the next deadline; return the step index reached.

        Returns:
            The index k of the deadline just passed: the previous one plus one,
            or more after an overrun (the skipped ones are deadline misses).
        """
        deadline = self.t0 + (self.k + 1) * self.period
        waited = False
        while True:
            left = deadline - time.perf_counter()
            if left <= 0:
                break
            self.pump(left)
            waited = True
        if not waited:
            for _ in range(self.drain):
                self.pump(0.0)
        now = time.perf_counter()
        self.k = max(self.k + 1, int(math.floor((now - self.t0) / self.period)))
        return self.k


class LoopStats:
    """Per-step measurements of a real-time loop, and their summary.

    Args:
        period: The nominal period [s].
    """

    def __init__(self, period: float):
        self.period = float(period)
        self.wake: list[float] = []
        self.compute: list[float] = []
        self.age: list[float] = []
        self.misses = 0

    def add(self, wake: float, compute: float, age: float = math.nan,
            skipped: int = 0) -> None:
        """One step: its wake time [s, perf_counter], compute time [s], the age of
        the state it used [s] (NaN if none) and how many deadlines it skipped.

        A step whose compute ends after its period is over is a deadline miss,
        and so is every skipped deadline."""
        self.wake.append(wake)
        self.compute.append(compute)
        self.age.append(age)
        self.misses += int(skipped) + int(compute > self.period)

    def summary(self) -> dict:
        """``steps``, ``period_s`` (p50, p99, max of the time between wakes),
        ``jitter_s`` (standard deviation of that period), ``deadline_misses``,
        ``compute_s`` (p50, p99, max) and ``state_age_s`` (p50, p99, max: how old
        the newest state was when used, from its header stamp)."""
        periods = np.diff(self.wake) if len(self.wake) > 1 else np.zeros(0)
        return {"steps": len(self.wake), "nominal_period_s": self.period,
                "period_s": _stats(periods),
                "jitter_s": float(np.std(periods)) if len(periods) else 0.0,
                "deadline_misses": int(self.misses),
                "compute_s": _stats(np.asarray(self.compute)),
                "state_age_s": _stats(np.asarray(self.age))}

    def last_period(self) -> float:
        """The latest period [s] (the nominal one before two steps)."""
        return self.wake[-1] - self.wake[-2] if len(self.wake) > 1 else self.period


def _stats(x: np.ndarray) -> dict:
    x = x[np.isfinite(x)] if len(x) else x
    if not len(x):
        return {"p50": None, "p99": None, "max": None}
    return {"p50": float(np.percentile(x, 50)), "p99": float(np.percentile(x, 99)),
            "max": float(np.max(x))}

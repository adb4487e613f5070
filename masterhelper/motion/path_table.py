"""The team's joint path as a function of the path parameter s, tabulated on a grid.

A trajectory is a path and a timing (:mod:`masterhelper.motion.timing`). For a
non-redundant arm the joint reference is a path too: ``q(s)``, and for any
timing ``q̇ = q'(s) ṡ`` and ``q̈ = q'(s) s̈ + q''(s) ṡ²``. :func:`plan_path`
plans the trajectory with its timing replaced by ``LinearTiming(1.0)``
(``s = t``, ``ṡ = 1``, ``s̈ = 0``) on a grid of s, so the planned reference's
``q``, ``v``, ``a`` *are* ``q(s)``, ``q'(s)``, ``q''(s)``
(:func:`~masterhelper.motion.planning.plan` reads only ``trajectory.sample``,
never its duration). :class:`PathTable` interpolates them between grid points
and composes them with ``(u, x) = (s̈, ṡ²)``, the variables of a time-optimal
path parameterization (TOPP-RA, Pham & Pham 2018).

A redundant arm (more joints than task rows) also moves in its null space, at a
posture gain in 1/s (see :func:`~masterhelper.motion.planning.plan`): that part
of its motion depends on the timing, so its ``q(s)`` here is the one planned at
``ṡ = 1``; a retimed motion must be planned again on its own timing to be exact.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import pinocchio as pin

from ..errors import InvalidValue
from ..model.team import Team
from .planning import Reference, plan
from .timing import LinearTiming
from .trajectories import Trajectory


def unit_timing(trajectory: Trajectory) -> Trajectory:
    """The trajectory's path with the timing ``s = t`` (``LinearTiming(1.0)``).

    A shallow copy: the path (and everything it reads) is shared, only
    ``timing`` and ``duration`` change, so its ``sample(t)`` is ``path(t)``
    composed with ``ṡ = 1``, ``s̈ = 0``.
    """
    return trajectory.retimed(LinearTiming(1.0))


def plan_path(team: Team, trajectory: Trajectory, ss: Sequence[float]) -> PathTable:
    """The team's joint path on the grid ``ss``.

    Args:
        team: The team (arms in the order of the returned reference).
        trajectory: The object's motion; only its path is used.
        ss: Grid of the path parameter, shape (N,), increasing, within [0, 1].

    Returns:
        The :class:`PathTable`; its reference's ``times`` are ``ss``.

    Raises:
        InvalidValue: ``ss`` not increasing or outside [0, 1].
        IKError: the path leaves an arm's reach (as :func:`plan`).
    """
    grid = np.asarray(ss, dtype=float).reshape(-1)
    if grid.size < 2 or not np.all(np.diff(grid) > 0) or grid[0] < 0 or grid[-1] > 1:
        raise InvalidValue("path grid", f"{grid.size} points in [{grid.min(initial=0):g}, "
                           f"{grid.max(initial=0):g}]",
                           "two or more increasing values within [0, 1]")
    return PathTable(grid, plan(team, unit_timing(trajectory), grid))


def _hermite(h: float, tau: float, y0, y1, d0, d1):
    """Cubic Hermite on one interval of length h at ``tau`` ∈ [0, 1]: value and derivative."""
    t2, t3 = tau * tau, tau * tau * tau
    h00, h10, h01, h11 = 2 * t3 - 3 * t2 + 1, t3 - 2 * t2 + tau, -2 * t3 + 3 * t2, t3 - t2
    g00, g10, g01, g11 = 6 * t2 - 6 * tau, 3 * t2 - 4 * tau + 1, -6 * t2 + 6 * tau, 3 * t2 - 2 * tau
    value = h00 * y0 + h10 * h * d0 + h01 * y1 + h11 * h * d1
    slope = (g00 * y0 + g10 * h * d0 + g01 * y1 + g11 * h * d1) / h
    return value, slope


@dataclass
class PathTable:
    """The team's joint path ``q(s)``, ``q'(s)``, ``q''(s)`` on a grid of s.

    Attributes:
        ss: The grid, shape (N,), increasing, within [0, 1].
        reference: The reference planned at ``s = t`` on ``ss``: per arm (team
            order) ``q`` (N, nq_i) = q(s), ``v`` (N, nv_i) = q'(s) [rad per unit s],
            ``a`` (N, nv_i) = q''(s); and the object's path (``object_twists`` =
            d1, ``object_accelerations`` = d2, in O, ``[linear; angular]``).
    """

    ss: np.ndarray
    reference: Reference

    def __post_init__(self):
        self.ss = np.asarray(self.ss, dtype=float)
        self._models = None

    @property
    def m(self) -> int:
        """Number of arms."""
        return len(self.reference.q)

    def interval(self, s: float) -> tuple[int, float]:
        """``(k, tau)``: s lies in ``[ss[k], ss[k+1]]`` at fraction tau (s clamped)."""
        ss = self.ss
        s = min(max(float(s), ss[0]), ss[-1])
        k = int(min(max(np.searchsorted(ss, s, side="right") - 1, 0), len(ss) - 2))
        return k, (s - ss[k]) / (ss[k + 1] - ss[k])

    def at(self, s: float, models: Sequence[pin.Model] | None = None
           ) -> tuple[list[np.ndarray], list[np.ndarray], list[np.ndarray]]:
        """Per arm, ``(q(s), q'(s), q''(s))`` by interpolation on the grid.

        ``q`` is the cubic Hermite of the grid's q with slopes q'; ``q'`` the cubic
        Hermite of q' with slopes q'', and ``q''`` that interpolant's derivative.
        All three are exact at grid points. An arm whose configuration is not a
        vector space (``nq != nv``) is interpolated in its tangent space
        (``pin.difference`` / ``pin.integrate``; pass the arms' ``models``).

        Args:
            s: Path parameter, clamped to the grid.
            models: Per arm, its pin.Model; needed only where ``nq != nv``.

        Returns:
            Three lists (one entry per arm, team order): shapes (nq_i,), (nv_i,),
            (nv_i,) [rad; rad per unit s; rad per unit s²].
        """
        k, tau = self.interval(s)
        h = float(self.ss[k + 1] - self.ss[k])
        ref = self.reference
        qs, dqs, ddqs = [], [], []
        for i in range(self.m):
            Q, V, A = ref.q[i], ref.v[i], ref.a[i]
            if Q.shape[1] == V.shape[1]:
                q, _ = _hermite(h, tau, Q[k], Q[k + 1], V[k], V[k + 1])
            else:
                if models is None:
                    raise InvalidValue("PathTable.at models", None,
                                       f"arm {i} has nq != nv; pass the arms' models")
                delta = pin.difference(models[i], Q[k], Q[k + 1])
                d, _ = _hermite(h, tau, np.zeros_like(delta), delta, V[k], V[k + 1])
                q = pin.integrate(models[i], Q[k], d)
            dq, ddq = _hermite(h, tau, V[k], V[k + 1], A[k], A[k + 1])
            qs.append(np.asarray(q, dtype=float))
            dqs.append(dq)
            ddqs.append(ddq)
        return qs, dqs, ddqs

    def sample(self, s: float, u: float, x: float,
               models: Sequence[pin.Model] | None = None
               ) -> tuple[list[np.ndarray], list[np.ndarray], list[np.ndarray]]:
        """The joint reference at path state ``(s, ṡ, s̈)`` with ``u = s̈``, ``x = ṡ²``.

        Args:
            s: Path parameter.
            u: Path acceleration s̈ [1/s²].
            x: Squared path speed ṡ² [1/s²], >= 0 (negative values count as 0).
            models: As :meth:`at`.

        Returns:
            Per arm ``q(s)``, ``q'(s) sqrt(x)``, ``q'(s) u + q''(s) x``: shapes
            (nq_i,), (nv_i,), (nv_i,) [rad, rad/s, rad/s²].
        """
        q, dq, ddq = self.at(s, models)
        x = max(float(x), 0.0)
        rate = float(np.sqrt(x))
        return q, [d * rate for d in dq], [d * float(u) + dd * x for d, dd in zip(dq, ddq)]

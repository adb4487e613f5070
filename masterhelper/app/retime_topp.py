"""toppra's TOPP-RA on a :class:`~masterhelper.motion.path_table.PathTable` with one
allocator's per-grid-point polygons (:mod:`.retime_stage`), through toppra's public
classes: a geometric path (``AbstractGeometricPath``), a ``LinearConstraint``
subclass in its interpolation discretization, the ``TOPPRA`` algorithm (seidel
LPs, backward controllable sets and greedy forward pass) and the
``ParametrizeConstAccel`` parametrizer.
"""

from __future__ import annotations

import math

import numpy as np
import toppra
from scipy.optimize import linprog
from toppra.constraint import DiscretizationType, LinearConstraint, canlinear_colloc_to_interpolate
from toppra.interpolator import AbstractGeometricPath

from ..motion.path_table import PathTable
from .retime_stage import Stage


class TablePath(AbstractGeometricPath):
    """A :class:`PathTable` as a toppra geometric path: the arms' joints stacked
    (team order), ``path(s, order)`` = q, q', q'' (order 0 only where nq = nv)."""

    def __init__(self, table: PathTable):
        self.table = table
        self._dof = sum(v.shape[1] for v in table.reference.v)

    def __call__(self, path_positions, order: int = 0):
        ss = np.atleast_1d(np.asarray(path_positions, dtype=float))
        out = np.array([np.concatenate(self.table.at(float(s))[order]) for s in ss])
        return out[0] if np.ndim(path_positions) == 0 else out

    @property
    def dof(self) -> int:
        return self._dof

    @property
    def path_interval(self):
        return np.array([self.table.ss[0], self.table.ss[-1]])


class StagePolygons(LinearConstraint):
    """Per grid point i, ``F_i [u, x] <= g_i`` and ``0 <= x <= xmax_i``, as a toppra
    linear constraint (``v = [u, x]``: a = (1, 0), b = (0, 1), c = 0), in its
    interpolation discretization.

    Args:
        stages: One :class:`Stage` per grid point (each with a polygon).
        shrink: Per grid point, the polygon and x bound scaled by ``1 - shrink``.
        xmax: Per grid point, the velocity bound on x [1/s²].
    """

    def __init__(self, stages: list[Stage], shrink: np.ndarray, xmax: np.ndarray):
        super().__init__()
        k = max(len(st.g) for st in stages)
        n = len(stages)
        self.F = np.zeros((n, k, 2))
        self.g = np.ones((n, k))
        for i, st in enumerate(stages):
            self.F[i, :len(st.g)] = st.F
            self.g[i, :len(st.g)] = st.g * (1.0 - shrink[i])
        self.xmax = np.asarray(xmax, dtype=float) * (1.0 - np.asarray(shrink))
        self.ss = np.array([st.s for st in stages])
        self.dof = 2
        self.set_discretization_type(DiscretizationType.Interpolation)

    def compute_constraint_params(self, path, gridpoints):
        if len(gridpoints) != len(self.ss) or not np.allclose(gridpoints, self.ss):
            raise ValueError("StagePolygons is defined on its own grid only")
        n = len(self.ss)
        a = np.tile([1.0, 0.0], (n, 1))
        b = np.tile([0.0, 1.0], (n, 1))
        c = np.zeros((n, 2))
        xbound = np.column_stack([np.zeros(n), self.xmax])
        # It passes its 6th and 7th arguments through, returned as (ubound, xbound).
        return canlinear_colloc_to_interpolate(a, b, c, self.F, self.g, None, xbound,
                                               np.asarray(gridpoints, dtype=float))


def topp(table: PathTable, constraints: list) -> tuple[np.ndarray | None, float | None]:
    """toppra's TOPPRA on the table's grid, rest to rest: ``(sd on the grid, duration)``
    (ParametrizeConstAccel's), or (None, None) if it finds no profile."""
    instance = toppra.algorithm.TOPPRA(constraints, TablePath(table), gridpoints=table.ss,
                                       solver_wrapper="seidel",
                                       parametrizer="ParametrizeConstAccel")
    out = instance.compute_trajectory(0.0, 0.0)
    if out is None:
        return None, None
    sd = np.maximum(np.asarray(instance.problem_data.sd_vec, dtype=float), 0.0)
    return sd, float(out.duration)




def limit_curve(constraint: StagePolygons) -> np.ndarray:
    """Per grid point, the square root of the largest x its polygon and bound allow
    (the largest ṡ any s̈ allows there) [1/s]."""
    out = np.zeros(len(constraint.ss))
    for i in range(len(out)):
        res = linprog([0.0, -1.0], A_ub=constraint.F[i], b_ub=constraint.g[i],
                      bounds=[(None, None), (0.0, constraint.xmax[i])], method="highs")
        out[i] = math.sqrt(max(float(res.x[1]), 0.0)) if res.status == 0 else 0.0
    return out

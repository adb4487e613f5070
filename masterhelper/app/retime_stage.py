"""One allocator's feasible path states at one s, as a polygon ``F [u, x] <= g``.

TOPP-RA (Pham & Pham 2018) takes, at each grid point, a polygon in
``(u, x) = (s̈, ṡ²)``. How it is obtained depends on the allocator
(:class:`~masterhelper.app.path_feasibility.PathFeasibility` decides
feasibility the way ``capacity`` does):

- **Affine allocators** (pseudo-inverse, erhart-hirche, master-only): every
  limited joint's torque before clipping is affine in (u, x) and the feasible
  set is exactly ``|c0 + cu u + cx x| <= limit`` row by row: the polygon is
  **exact** (:meth:`PathFeasibility.affine`).
- **The QP** (``qp``): feasible when some split ``F`` of the object wrench
  meets ``G F = w_O(u, x)`` with every arm's ``L (tau0_i(u, x) + J_i^T f_i)``
  within its limit: a polyhedron in (u, x, F) whose projection onto (u, x) is
  convex. Its support points in :data:`DIRECTIONS` directions are found by LPs
  (scipy's HiGHS) with the shares F as slack variables; their convex hull is
  an **inner** polygon (feasible: the set is convex), exact at the support
  points. ``w_O`` and ``tau0`` are affine in (u, x) and read off the baseline
  part every grasp-map allocator shares (three evaluations).
- **Other allocators** (the master-helper cascade): the feasible set is
  piecewise linear and possibly not convex. Its boundary is found by
  bisection of :meth:`PathFeasibility.check` along :data:`DIRECTIONS` rays
  from the static state (0, 0) in the half plane x >= 0; the polygon is the
  convex hull of (0, 0) and those boundary points: **inner where the set is
  convex**, not guaranteed otherwise (``retime`` proves its result on the
  planned reference and tightens where it fails).

Every polygon holds the static state (0, 0) (``g >= 0``); a stage where even
that fails is beyond the team's static capacity (:class:`Stage` ``static``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.optimize import linprog
from scipy.spatial import ConvexHull, QhullError

from ..control.state import TeamState
from .capacity_eval import Violation
from .path_feasibility import PathFeasibility

#: Support directions (QP LPs) or rays (bisection) per stage, over the half plane x >= 0
#: (plus the two ends along x = 0).
DIRECTIONS = 8
#: Bisection steps along each ray: the boundary to 2**-RAY_BISECT of its bracket.
RAY_BISECT = 14
#: Box on (u, x) [1/s²] every polygon is clipped to (a 10 ms motion of the whole path
#: needs |u|, x of about 1e4).
U_BOX = 1e5
X_BOX = 1e5


@dataclass
class Stage:
    """The feasible (u, x) at one grid point.

    Attributes:
        s: The path parameter.
        F, g: ``F @ [u, x] <= g``, shapes (k, 2), (k,); None where ``static`` fails.
        x_velocity: The joint velocity limits' bound on x [1/s²] (inf: none).
        static: None, or the Violation of the static state (0, 0) there.
    """

    s: float
    F: np.ndarray | None
    g: np.ndarray | None
    x_velocity: float
    static: Violation | None = None


def stage(pf: PathFeasibility, s: float, method: str,
          base: PathFeasibility | None = None) -> Stage:
    """The :class:`Stage` at s by ``method`` ("affine", "lp" or "rays"; see the module);
    "lp" reads the object wrench and zero-payload torques from ``base``, the
    pseudo-inverse on the same table (:func:`lp_base`)."""
    xv = pf.x_velocity(s)
    bad = pf.check(s, 0.0, 0.0)
    if bad is not None:
        return Stage(float(s), None, None, xv, bad)
    if method == "affine":
        F, g = pf.affine(s).polygon()
    elif method == "lp":
        F, g = _hull(_lp_support(pf, base, s))
    else:
        F, g = _hull(_ray_boundary(pf, s, xv))
    box_F = np.array([[1.0, 0.0], [-1.0, 0.0], [0.0, 1.0], [0.0, -1.0]])
    box_g = np.array([U_BOX, U_BOX, X_BOX, 0.0])
    return Stage(float(s), np.vstack([F, box_F]), np.concatenate([g, box_g]), xv)


def lp_base(pf: PathFeasibility) -> PathFeasibility:
    """The pseudo-inverse on ``pf``'s table, mass and order: the QP LPs' ``w_O`` and ``tau0``."""
    ev = pf.evaluator
    return PathFeasibility(pf.scenario, "pseudo-inverse", pf.table, mass=pf.mass,
                           order=ev.order, margin=pf.margin)


def method_for(pf: PathFeasibility) -> str:
    """How :func:`stage` bounds this allocator: "affine", "lp" (the QP) or "rays"."""
    if pf.affine_allocator:
        return "affine"
    if pf.evaluator.allocator == "qp" and pf.scenario.squeeze_N is None:
        return "lp"
    return "rays"


# ------------------------------------------------------------- the QP's LPs
def _affine_parts(pf: PathFeasibility, base: PathFeasibility, s: float):
    """``w_O`` and each arm's ``tau0`` at (0,0), (1,0), (0,1), read from the
    pseudo-inverse's steps (``base``: the part every grasp-map allocator shares,
    the QP's included), and the arms' task Jacobians and the grasp map at s."""
    w, t0 = [], []
    for u, x in ((0.0, 0.0), (1.0, 0.0), (0.0, 1.0)):
        step = base.evaluator.step_at(base.ctrl, *base.state(s, u, x))
        t0.append([st.zero_payload for st in step.arms])
        w.append(np.array(base.ctrl.last_object_wrench, dtype=float))
    q, v, _ = pf.state(s, 0.0, 0.0)
    state = TeamState(pf.ctrl.team, q, v)
    J = [state.task_jacobian(i) for i in range(pf.ctrl.team.m)]
    return w, t0, J, np.asarray(pf.ctrl.G, dtype=float)


def _lp_support(pf: PathFeasibility, base: PathFeasibility, s: float) -> np.ndarray:
    """Support points of the QP's feasible (u, x) at s, shape (k, 2)."""
    w, t0, J, G = _affine_parts(pf, base, s)
    arms = pf.evaluator.arms
    m, dim = len(arms), G.shape[0]
    n = 2 + m * dim
    A_eq = np.zeros((dim, n))
    A_eq[:, 2:] = G
    A_eq[:, 0] = -(w[1] - w[0])
    A_eq[:, 1] = -(w[2] - w[0])
    b_eq = w[0]
    rows, rhs = [], []
    for i, arm in enumerate(arms):
        if arm.torque_limit is None:
            continue
        L, lim = arm.limit_map, np.asarray(arm.torque_limit, dtype=float)
        base, du, dx = L @ t0[0][i], L @ (t0[1][i] - t0[0][i]), L @ (t0[2][i] - t0[0][i])
        block = np.zeros((arm.nv, n))
        block[:, 0], block[:, 1] = du, dx
        block[:, 2 + i * dim: 2 + (i + 1) * dim] = L @ J[i].T
        finite = np.isfinite(lim)
        rows += [block[finite], -block[finite]]
        rhs += [(lim - base)[finite], (lim + base)[finite]]
    A_ub = np.vstack(rows) if rows else None
    b_ub = np.concatenate(rhs) if rhs else None
    bounds = [(-U_BOX, U_BOX), (0.0, X_BOX)] + [(None, None)] * (m * dim)
    # Scale the directions by the set's extent along u and x.
    extent = []
    for c in ([0, 1], [1, 0]):
        res = linprog(-np.r_[c, np.zeros(n - 2)], A_ub=A_ub, b_ub=b_ub, A_eq=A_eq,
                      b_eq=b_eq, bounds=bounds, method="highs")
        extent.append(abs(float(res.x[0 if c[0] else 1])) if res.status == 0 else 0.0)
    xs, us = max(extent[0], 1e-9), max(extent[1], 1e-9)
    points = []
    for th in np.linspace(0.0, math.pi, DIRECTIONS + 1):  # x >= 0: the upper half plane
        c = np.zeros(n)
        c[0], c[1] = -math.cos(th) / us, -math.sin(th) / xs
        res = linprog(c, A_ub=A_ub, b_ub=b_ub, A_eq=A_eq, b_eq=b_eq, bounds=bounds,
                      method="highs")
        if res.status == 0:
            points.append(res.x[:2])
    at_rest = [(-U_BOX, U_BOX), (0.0, 0.0)] + bounds[2:]  # the extremes along x = 0
    for sign in (1.0, -1.0):
        res = linprog(np.r_[-sign, 0.0, np.zeros(n - 2)], A_ub=A_ub, b_ub=b_ub, A_eq=A_eq,
                      b_eq=b_eq, bounds=at_rest, method="highs")
        if res.status == 0:
            points.append(res.x[:2])
    return np.array(points + [[0.0, 0.0]])


# ------------------------------------------------------------- rays
def _ray_boundary(pf: PathFeasibility, s: float, x_velocity: float) -> np.ndarray:
    """Boundary points along rays from (0, 0) into x >= 0, shape (k, 2)."""
    def reach(du: float, dx: float) -> float:
        """The largest r with (r du, r dx) feasible, by doubling then bisection."""
        good, bad = 0.0, 1.0
        while pf.check(s, bad * du, bad * dx) is None:
            good, bad = bad, 2.0 * bad
            if bad * max(abs(du) / U_BOX, abs(dx) / X_BOX) > 1.0:
                return good
        for _ in range(RAY_BISECT):
            mid = 0.5 * (good + bad)
            if pf.check(s, mid * du, mid * dx) is None:
                good = mid
            else:
                bad = mid
        return good

    u_hi, u_lo = reach(1.0, 0.0), reach(-1.0, 0.0)
    x_top = reach(0.0, 1.0)
    us = max(u_hi, u_lo, 1e-9)
    xs = max(x_top, 1e-9)
    points = [[0.0, 0.0], [u_hi, 0.0], [-u_lo, 0.0], [0.0, x_top]]
    for th in np.linspace(0.0, math.pi, DIRECTIONS + 1)[1:-1]:
        du, dx = us * math.cos(th), xs * math.sin(th)
        r = reach(du, dx)
        points.append([r * du, r * dx])
    return np.array(points)


def _hull(points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``(F, g)`` of the convex hull of points (k, 2) that include (0, 0); a degenerate
    hull (a segment or the point) gives the segment's box."""
    pts = np.unique(np.round(points, 12), axis=0)
    try:
        hull = ConvexHull(pts)
    except (QhullError, ValueError):
        lo, hi = pts.min(axis=0), pts.max(axis=0)
        return (np.array([[1.0, 0.0], [-1.0, 0.0], [0.0, 1.0], [0.0, -1.0]]),
                np.array([hi[0], -lo[0], hi[1], -lo[1]]))
    F, g = hull.equations[:, :2], -hull.equations[:, 2]
    return F, np.maximum(g, 0.0)  # (0, 0) is in it: round-off only

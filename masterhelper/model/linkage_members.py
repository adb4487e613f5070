"""The virtual linkage's members and internal moments, chosen from the grasp points.

Plain functions on the grasp points (shape (m, k): k = 2 for planar teams, 3
for 6-D ones, in the object frame O [m]); :class:`~masterhelper.model.linkage.
VirtualLinkage` assembles its invertible map from them.

Members and moments, by team
----------------------------
6-D teams (6 rows per grasp, ``6 m`` unknowns = ``6 + members + moments``):

* m = 1: the resultant only.
* m = 2: one member and 5 internal moments. Forces at two points cannot make a
  moment about the line joining them, so the resultant's moment about that
  line must come from the grasps' moments; it is shared equally and is not
  internal. Internal are the two grasps' moments across the member (2 each,
  along ``u``, ``v`` of the member frame) and the twist about it,
  ``(n_1 - n_0) . e / 2`` with 0-based grasp indices and ``e`` the unit vector
  from grasp 0 to grasp 1 (positive: grasp 1 turns positively about ``e``,
  grasp 0 negatively). The member frame has ``e`` as its x axis
  and is ``pin.Quaternion.FromTwoVectors(x, e)``.
* m = 3: the triangle, 3 tensions, 9 internal moments (3 per grasp).
* m >= 4, grasps not all in one plane: 3m - 6 members (a statically
  determinate truss), 3m internal moments. Members are chosen
  deterministically: the **base triangle** is the triple of grasps with the
  largest area (first such in index order); then the other grasps are added in
  index order, and each new grasp is joined to the grasps already placed,
  nearest first (ties by index), keeping a member only if it makes the truss
  stiffer (its force pattern is independent of those kept, relative tolerance
  :data:`RIGIDITY_TOL`). This is a Henneberg-type construction: generically each
  new grasp gets the 3 members to its nearest placed neighbours.
* m >= 4, grasps all in one plane (a ring of arms around a disc): no set of
  members can carry forces normal to the plane, so the truss has 2m - 3
  in-plane members (same rule) and the remaining m - 3 internal forces are
  **normal forces** [N]: for each grasp k not in the base triangle (a, b, c),
  a force along the plane's normal at k balanced by forces at a, b, c in
  proportion to k's barycentric coordinates in that triangle.

Planar teams (rows (fx, fy, tz)): m = 1 the resultant only; m >= 2 have 2m - 3
in-plane members (same rule) and m internal moments (tz at each grasp).
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass, field

import numpy as np
import pinocchio as pin

from ..errors import CoincidentGrasps, DegenerateLinkage

#: Grasp points closer than this [m] coincide.
LENGTH_TOL = 1e-6

#: Relative spread (singular value over the largest) below which grasp points
#: count as collinear or coplanar.
SPREAD_TOL = 1e-9

#: Relative residual below which a member's force pattern counts as dependent
#: on the members already kept.
RIGIDITY_TOL = 1e-6


@dataclass(frozen=True)
class NodeOrder:
    """The order grasps join the truss in, and what choosing it found.

    Attributes:
        order: Grasp indices, the base triangle first (all of them for m = 2).
        base: The base triangle's grasp indices; empty for m = 2.
        coplanar: A 6-D team with m >= 4 grasps in one plane.
        normal_axis: That plane's unit normal in O, shape (3,); zeros otherwise.
    """

    order: list[int]
    base: tuple[int, ...] = ()
    coplanar: bool = False
    normal_axis: np.ndarray = field(default_factory=lambda: np.zeros(3))


def check_distinct(points: np.ndarray) -> None:
    """Raise :class:`CoincidentGrasps` for two grasp points closer than :data:`LENGTH_TOL`."""
    for i, j in itertools.combinations(range(len(points)), 2):
        dist = float(np.linalg.norm(points[j] - points[i]))
        if dist < LENGTH_TOL:
            raise CoincidentGrasps(i, j, dist)


def spread(points: np.ndarray) -> np.ndarray:
    """Singular values of the centred grasp points, relative to the largest."""
    s = np.linalg.svd(points - points.mean(axis=0), compute_uv=False)
    return s / s[0]


def node_order(points: np.ndarray, planar: bool) -> NodeOrder:
    """Base triangle (largest area, first in index order) first, then the rest.

    Raises:
        DegenerateLinkage: three or more grasps on one line.
    """
    m = len(points)
    if m == 2:
        return NodeOrder([0, 1])
    rel = spread(points)
    if rel[1] <= SPREAD_TOL:
        raise DegenerateLinkage("team.grasps", np.round(points, 6).tolist(),
                                f"the {m} grasps lie on one line; a virtual linkage needs "
                                "3 or more grasps off a common line (or only 2 grasps)")
    best, area = None, -1.0
    for tri in itertools.combinations(range(m), 3):
        a, b, c = (np.append(points[t], 0.0) if planar else points[t] for t in tri)
        s = 0.5 * float(np.linalg.norm(np.cross(b - a, c - a)))
        if s > area * (1 + 1e-12):
            best, area = tri, s
    coplanar, normal_axis = False, np.zeros(3)
    if not planar and m >= 4 and rel[2] <= SPREAD_TOL:
        coplanar = True
        a, b, c = (points[t] for t in best)
        nrm = np.cross(b - a, c - a)
        normal_axis = nrm / np.linalg.norm(nrm)
    order = list(best) + [i for i in range(m) if i not in best]
    return NodeOrder(order, best, coplanar, normal_axis)


def member_count(m: int, planar: bool, coplanar: bool) -> int:
    """How many members the truss of m grasps has."""
    if m == 2:
        return 1
    if planar or coplanar:
        return 2 * m - 3
    return 3 * m - 6


def member_pattern(points: np.ndarray, i: int, j: int) -> np.ndarray:
    """Unit-tension forces of member (i, j): -e at i, +e at j, e from i to j;
    stacked per grasp in O's axes, shape (k m,)."""
    m, k = points.shape
    e = points[j] - points[i]
    e = e / np.linalg.norm(e)
    p = np.zeros(k * m)
    p[i * k:(i + 1) * k] = -e
    p[j * k:(j + 1) * k] = e
    return p


def choose_members(points: np.ndarray, order: list[int], target: int) -> list[tuple[int, int]]:
    """The members (i, j), i < j, sorted: each new grasp joined to those placed,
    nearest first, keeping a member only if it stiffens the truss.

    Raises:
        DegenerateLinkage: fewer than ``target`` independent members.
    """
    kept: list[tuple[int, int]] = []
    basis: list[np.ndarray] = []
    for pos in range(1, len(order)):
        node = order[pos]
        placed = sorted(order[:pos],
                        key=lambda j: (float(np.linalg.norm(points[j] - points[node])), j))
        for other in placed:
            p = member_pattern(points, other, node)
            r = p.copy()
            for q in basis:  # modified Gram-Schmidt
                r -= (q @ r) * q
            norm = float(np.linalg.norm(r))
            if norm > RIGIDITY_TOL * float(np.linalg.norm(p)):
                basis.append(r / norm)
                kept.append((min(other, node), max(other, node)))
    if len(kept) != target:
        raise DegenerateLinkage(
            "team.grasps", np.round(points, 6).tolist(),
            f"only {len(kept)} of {target} independent members: the grasps are nearly "
            "coplanar (or collinear); move a grasp off their common plane or into it")
    return sorted(kept)


def normal_modes(points: np.ndarray, nodes: NodeOrder) -> np.ndarray:
    """Coplanar 6-D teams: per grasp outside the base triangle, a normal force
    balanced at the triangle's grasps by its barycentric coordinates, shape (3 m, m - 3)."""
    m = len(points)
    a, b, c = nodes.base
    n = nodes.normal_axis
    A = np.vstack([points[[a, b, c]].T, np.ones(3)])  # (4, 3)
    modes = []
    for k in range(m):
        if k in nodes.base:
            continue
        lam = np.linalg.lstsq(A, np.append(points[k], 1.0), rcond=None)[0]
        mode = np.zeros(3 * m)
        mode[3 * k:3 * k + 3] = n
        for w, node in zip(lam, (a, b, c)):
            mode[3 * node:3 * node + 3] -= w * n
        modes.append(mode)
    return np.column_stack(modes)


def moment_rows(points: np.ndarray, torque_rows: np.ndarray, planar: bool, dim: int
                ) -> tuple[np.ndarray, list[str], np.ndarray]:
    """Rows of the linkage map picking the internal moments from (grasp point, O
    axes) wrenches, their labels, and the member frame (m = 2, 6-D; else identity)."""
    m = len(points)
    if planar or m >= 3:
        rows = np.zeros((len(torque_rows) * m, dim * m))
        labels = []
        axes = ["z"] if planar else ["x", "y", "z"]
        for i in range(m):
            for a, col in enumerate(torque_rows):
                rows[i * len(torque_rows) + a, i * dim + col] = 1.0
                labels.append(f"grasp {i} moment {axes[a]} (O axes)")
        return rows, labels, np.eye(3)
    # m = 2, 6-D: moments across the member at each grasp, and the twist.
    e = points[1] - points[0]
    e = e / np.linalg.norm(e)
    R = pin.Quaternion.FromTwoVectors(np.array([1.0, 0.0, 0.0]), e).matrix()
    u, v = R[:, 1], R[:, 2]
    rows = np.zeros((5, 12))
    rows[0, 3:6], rows[1, 3:6] = u, v
    rows[2, 9:12], rows[3, 9:12] = u, v
    rows[4, 3:6], rows[4, 9:12] = -0.5 * e, 0.5 * e
    labels = ["grasp 0 moment across member (u)", "grasp 0 moment across member (v)",
              "grasp 1 moment across member (u)", "grasp 1 moment across member (v)",
              "twist about member (grasp 1 minus grasp 0, halved)"]
    return rows, labels, R

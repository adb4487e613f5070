"""The virtual linkage: the arms' wrenches as resultant, member tensions and moments.

Williams & Khatib ("The virtual linkage: a model for internal forces in
multi-grasp manipulation", ICRA 1993) model the grasped object as a linkage of
massless members joining the grasp points, with a joint at every grasp that
carries a moment. The arms' stacked wrenches ``F`` (shape (m, dim), arm i's
wrench on the object at its tool, in T_i) then map one-to-one onto

* the **resultant**: the net wrench on the object at O, in O, ``G F``;
* one **tension** per member (i, j) [N]: the force pulling grasps i and j
  apart along the line joining them (negative: pushing them together,
  compression);
* the **internal moments** [N m]: the moments the arms apply at their grasp
  points, about the grasp point, in O's axes.

What counts as internal, and why
--------------------------------
The resultant is what moves the object and the internal part is everything
in the null space of the grasp map ``G``; the null space is fixed by the grasp
geometry, but *how a given F is split* into "resultant part" plus "internal
part" is a choice, and the choice is what decides whether a number means
squeezing. This module makes the following choice, in two rules. It follows
the virtual linkage's model (members with tensions, moments at the grasps);
the text of Williams & Khatib's paper was not found by the search, so the
construction below (member choice, the m = 2 and coplanar cases, rule 1) is
derived here, not transcribed from it:

1. **The resultant is carried by forces at the grasps, and by the smallest
   ones that can** (least squares over the grasp forces, whose entries all are
   newtons, so no force is traded against a moment and the split does not
   depend on the length unit or on the frame). Moments at the grasps carry
   the resultant only where forces cannot: for two grasps, the moment about
   the line joining them, shared equally.
2. **Whatever else the arms apply is internal**: forces that cancel (the
   member tensions), and the moments at the grasps (the joints' moments).

Consequences a reader should know:

* Two arms each carrying half the weight side by side (equal forces) have
  zero tension: load sharing is not squeezing.
* Equal and opposite forces along the line joining two grasps are exactly
  that member's tension, and nothing else.
* The Erhart–Hirche split with equal shares (every arm's wrench moved to O is
  ``w_O / m``, so every arm's line of action passes through O) has **zero
  tensions** but, when the grasps are away from O, **nonzero internal
  moments**: to put its force's line of action through O, arm i adds
  ``-(p_i x f)/m``-type moments at its grasp, equal and opposite between
  grasps on either side of O. For a bar held at both ends these bend the bar;
  the virtual linkage reports them as internal moments, not as squeezing.
* :meth:`masterhelper.model.team.Team.internal_wrench` (each arm's wrench at O minus
  an equal share) is the null-space part of the Erhart–Hirche inverse: it
  counts unequal load shares as internal. This module does not; it answers
  "how hard do the arms pull apart or push together along each member".

Literature read for this choice (with the ``search`` tool; only what was
found is stated). The abstract of P. Donner, S. Endo and M. Buss,
"Physically plausible wrench decomposition for multieffector object
manipulation" (IEEE T-RO 34(6), 2018) says the literature lacked a
*physically plausible* decomposition into manipulation and internal parts;
they pose it as a convex optimization that minimizes the Euclidean norms of
the manipulation forces and torques, constrain the internal and manipulation
wrenches by the applied wrench for physical plausibility, and study three-digit
grasps and a two-agent beam. An optimization with such constraints is not a
linear map of the wrenches; this decomposition stays linear and invertible,
which a commanded squeeze needs, and shares their "smallest manipulation forces"
idea only in rule 1 (least-squares grasp forces). For S. Erhart and
S. Hirche, "Internal force analysis and load distribution for cooperative
multi-robot manipulation" (IEEE T-RO 31(5), 2015), the search found only the
title page; their non-squeezing load distribution is the one implemented in
:class:`masterhelper.control.baselines.ErhartHircheController` and described there.
Their analysis is not restated here beyond that class's docstring. A 2026
preprint (J. Flight and C. Gosselin, arXiv:2603.11431) also surfaced; its
abstract says it identifies shortcomings in current load-distribution
approaches; it was not read further.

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

Grasps that coincide raise :class:`CoincidentGrasps`; three or more grasps on
one line (forces along the line cannot be told apart from shear across it)
raise :class:`DegenerateLinkage`.

All spatial algebra is Pinocchio's: wrenches move with ``SE3`` dual action
matrices (``toDualActionMatrix``); the grasp points' geometry (member
directions, areas) is plain vector arithmetic.

Length: about 610 lines, over the house's 400: the member choice, the
moment bases for m = 1, 2 and more, planar and coplanar teams, and the squeeze
are one invertible map, and split they would each need the others' bases.
"""

from __future__ import annotations

import itertools
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import pinocchio as pin

from ..errors import CoincidentGrasps, DegenerateLinkage, InvalidValue, ShapeError
from .team import check_placement

#: Grasp points closer than this [m] coincide.
LENGTH_TOL = 1e-6

#: Relative spread (singular value over the largest) below which grasp points
#: count as collinear or coplanar.
SPREAD_TOL = 1e-9

#: Relative residual below which a member's force pattern counts as dependent
#: on the members already kept.
RIGIDITY_TOL = 1e-6

#: Task rows (indices into a 6-D spatial vector) of planar and 6-D teams.
PLANAR_ROWS = np.array([0, 1, 5])
SPATIAL_ROWS = np.arange(6)


@dataclass(frozen=True)
class LinkageForces:
    """Arm wrenches in virtual-linkage coordinates (leading axes: e.g. time).

    Attributes:
        resultant: Net wrench on the object at O, in O, task rows,
            ``[force; torque]``, shape (..., dim) [N; N m].
        tensions: One per member (:attr:`VirtualLinkage.members`), positive
            pulling the grasps apart, shape (..., n_members) [N].
        moments: Internal moments, shape (..., n_moments) [N m]; their order is
            :attr:`VirtualLinkage.moment_labels`, and
            :meth:`VirtualLinkage.grasp_moments` gives them per grasp.
        normal: Internal forces normal to the grasps' plane, for 6-D teams
            with m >= 4 grasps in one plane, else empty; shape (..., n_normal) [N].
    """

    resultant: np.ndarray
    tensions: np.ndarray
    moments: np.ndarray
    normal: np.ndarray

    def vector(self) -> np.ndarray:
        """All coordinates, concatenated: shape (..., dim m)."""
        return np.concatenate([self.resultant, self.tensions, self.moments, self.normal],
                              axis=-1)


class VirtualLinkage:
    """The invertible map between arm wrenches and [resultant; tensions; moments].

    Args:
        grasps: Per arm (cascade order), the tool's placement in the object
            frame O (``oMg_i``), as pin.SE3 or (4, 4) homogeneous matrices.
        planar: True for planar teams (rows (fx, fy, tz)); grasps then only
            rotate about z.

    Raises:
        CoincidentGrasps: two grasp points closer than :data:`LENGTH_TOL`.
        DegenerateLinkage: three or more grasps on one line, or grasps so
            nearly coplanar that no well-conditioned member set exists.
        InvalidValue: a grasp that is not a rigid placement.
    """

    def __init__(self, grasps: Sequence[pin.SE3 | np.ndarray], planar: bool):
        self.grasps = [check_placement(f"team.grasps[{i}]", g) for i, g in enumerate(grasps)]
        if not self.grasps:
            raise InvalidValue("team.grasps", [], "a virtual linkage needs at least one grasp")
        self.planar = bool(planar)
        self.rows = PLANAR_ROWS if self.planar else SPATIAL_ROWS
        #: Task-space dimension per grasp: 3 (planar) or 6.
        self.dim = len(self.rows)
        m, d = self.m, self.dim
        self._k = 2 if self.planar else 3  # force (and geometry) components per grasp
        force_rows = np.arange(self._k)
        torque_rows = np.arange(self._k, d)

        # Per grasp: T_i -> (grasp point, O axes), and (grasp point, O axes) -> O.
        to_point = [self._reduce(pin.SE3(g.rotation, np.zeros(3)).toDualActionMatrix())
                    for g in self.grasps]
        to_object = [self._reduce(pin.SE3(np.eye(3), g.translation).toDualActionMatrix())
                     for g in self.grasps]
        X = _block_diag(to_point)
        # Back from (grasp point, O axes) to T_i, for the squeeze.
        X_inv = _block_diag([self._reduce(pin.SE3(g.rotation, np.zeros(3)).inverse()
                                          .toDualActionMatrix()) for g in self.grasps])
        G_point = np.hstack(to_object)
        #: Grasp map ``G``, shape (dim, dim m): ``G @ F.ravel()`` is the resultant.
        self.grasp_map = G_point @ X

        points = np.array([g.translation[:self._k] for g in self.grasps])
        self._points = points
        self._check_distinct(points)
        self.coplanar = False
        self._normal_axis = np.zeros(3)
        self._base: tuple[int, ...] = ()
        self._member_frame = np.eye(3)
        if m == 1:
            members: list[tuple[int, int]] = []
            normal_modes = np.zeros((self._k * m, 0))
            moment_rows = np.zeros((0, d * m))
            labels: list[str] = []
        else:
            order = self._node_order(points)
            target = self._member_count(points)
            members = self._choose_members(points, order, target)
            normal_modes = self._normal_modes(points) if self.coplanar else \
                np.zeros((self._k * m, 0))
            moment_rows, labels = self._moment_rows(points, torque_rows)

        #: Members (i, j), i < j, 0-based grasp indices (cascade order), in the
        #: order of :attr:`LinkageForces.tensions`.
        self.members: list[tuple[int, int]] = members
        #: What each internal moment is, in the order of :attr:`LinkageForces.moments`.
        self.moment_labels: list[str] = labels
        P = np.column_stack([self._pattern(points, i, j) for i, j in members]) if members \
            else np.zeros((self._k * m, 0))
        B = np.hstack([P, normal_modes])
        # Coordinates of the cancelling forces in the member (and normal) basis,
        # along the forces that carry the resultant: B^+ (B's columns span the
        # null space of the forces' map to O; its complement, the row space, is
        # exactly where rule 1's least-squares forces live).
        if B.shape[1]:
            T_force = np.linalg.solve(B.T @ B, B.T)
        else:
            T_force = np.zeros((0, self._k * m))
        T = np.zeros((T_force.shape[0], d * m))
        F_cols = np.concatenate([i * d + force_rows for i in range(m)])
        T[:, F_cols] = T_force

        D_point = np.vstack([G_point, T, moment_rows])
        if D_point.shape != (d * m, d * m):  # a counting error, not a user error
            raise RuntimeError(f"virtual linkage is {D_point.shape}, expected square {d * m}")
        D = D_point @ X
        #: Condition number of :attr:`matrix` (units mixed: a diagnostic only).
        self.condition = float(np.linalg.cond(D))
        if not np.isfinite(self.condition) or self.condition > 1e12:
            raise DegenerateLinkage("team.grasps", np.round(points, 6).tolist(),
                                    f"the virtual linkage is singular (condition "
                                    f"{self.condition:.3g}); spread the grasps out")
        self._D = D
        self._C = np.linalg.inv(D)
        # Squeeze: member force patterns in (grasp point, O axes), moved to T_i.
        P_full = np.zeros((d * m, len(members)))
        P_full[F_cols] = P
        self._S = X_inv @ P_full
        self.n_members = len(members)
        self.n_moments = moment_rows.shape[0]
        self.n_normal = normal_modes.shape[1]

    @classmethod
    def of(cls, team) -> VirtualLinkage:
        """The virtual linkage of a :class:`masterhelper.model.team.Team`'s grasps."""
        return cls(team.grasps, team.planar)

    @property
    def m(self) -> int:
        """Number of grasps."""
        return len(self.grasps)

    @property
    def matrix(self) -> np.ndarray:
        """``D``, shape (dim m, dim m): ``D @ F.ravel()`` is
        ``[resultant; tensions; moments; normal]`` (:meth:`LinkageForces.vector`)."""
        return self._D.copy()

    @property
    def inverse(self) -> np.ndarray:
        """``D^-1``, shape (dim m, dim m): linkage coordinates to ``F.ravel()``."""
        return self._C.copy()

    # ------------------------------------------------------------ the map
    def decompose(self, wrenches: np.ndarray) -> LinkageForces:
        """Resultant, member tensions and internal moments of the arms' wrenches.

        Args:
            wrenches: Each arm's wrench on the object at its tool, in T_i, task
                rows, shape (..., m, dim) [N; N m] (e.g. a run log's ``wrenches``,
                (N, m, dim)).

        Returns:
            The linkage coordinates, with the same leading axes.
        """
        F = np.asarray(wrenches, dtype=float)
        if F.ndim < 2 or F.shape[-2:] != (self.m, self.dim):
            raise ShapeError("wrenches", ("...", self.m, self.dim), F.shape)
        x = F.reshape(*F.shape[:-2], self.m * self.dim) @ self._D.T
        return self._split(x)

    def compose(self, resultant: np.ndarray, tensions: np.ndarray, moments: np.ndarray,
                normal: np.ndarray | None = None) -> np.ndarray:
        """The arm wrenches with these linkage coordinates (inverse of :meth:`decompose`).

        Args:
            resultant: Net wrench at O, in O, shape (..., dim) [N; N m].
            tensions: Per member, shape (..., n_members) [N].
            moments: Internal moments, shape (..., n_moments) [N m].
            normal: Normal internal forces, shape (..., n_normal) [N]; zero if None.

        Returns:
            Each arm's wrench on the object at its tool, in T_i, shape (..., m, dim).
        """
        parts = {"resultant": (resultant, self.dim), "tensions": (tensions, self.n_members),
                 "moments": (moments, self.n_moments)}
        arrays = []
        for name, (value, n) in parts.items():
            a = np.asarray(value, dtype=float)
            if a.ndim == 0 or a.shape[-1] != n:
                raise ShapeError(name, ("...", n), a.shape)
            arrays.append(a)
        if normal is None:
            normal = np.zeros(arrays[0].shape[:-1] + (self.n_normal,))
        normal = np.asarray(normal, dtype=float)
        if normal.ndim == 0 or normal.shape[-1] != self.n_normal:
            raise ShapeError("normal", ("...", self.n_normal), normal.shape)
        arrays.append(normal)
        lead = np.broadcast_shapes(*(a.shape[:-1] for a in arrays))
        x = np.concatenate([np.broadcast_to(a, lead + a.shape[-1:]) for a in arrays], axis=-1)
        return (x @ self._C.T).reshape(*lead, self.m, self.dim)

    def grasp_moments(self, moments: np.ndarray) -> np.ndarray:
        """Internal moments per grasp, as vectors about the grasp point in O's axes.

        For m = 2 (6-D) grasp 1's vector is its moment across the member minus
        half the twist about it, grasp 2's plus half (the twist's sign as in
        the module docstring); otherwise the internal moments are already per grasp.

        Args:
            moments: :attr:`LinkageForces.moments`, shape (..., n_moments) [N m].

        Returns:
            Shape (..., m, 3) for 6-D teams, (..., m, 1) (tz) for planar ones [N m].
        """
        n = np.asarray(moments, dtype=float)
        nt = self.dim - self._k
        lead = n.shape[:-1]
        if self.m == 1:
            return np.zeros(lead + (1, nt))
        if self.planar or self.m >= 3:
            return n.reshape(*lead, self.m, nt)
        R = self._member_frame
        u, v, e = R[:, 1], R[:, 2], R[:, 0]
        a1, b1, a2, b2, tw = (n[..., k, None] for k in range(5))
        first = a1 * u + b1 * v - tw * e
        second = a2 * u + b2 * v + tw * e
        return np.stack([first, second], axis=-2)

    def _split(self, x: np.ndarray) -> LinkageForces:
        d, t, n = self.dim, self.n_members, self.n_moments
        return LinkageForces(resultant=x[..., :d], tensions=x[..., d:d + t],
                             moments=x[..., d + t:d + t + n], normal=x[..., d + t + n:])

    # ------------------------------------------------------------ squeeze
    def squeeze_wrenches(self, tensions: np.ndarray) -> np.ndarray:
        """Wrenches that squeeze (or stretch) the object without moving it.

        Pure forces along the members, equal and opposite at each member's
        ends: they lie in the grasp map's null space (``G F = 0``), have exactly
        these tensions and zero internal moments (and zero normal forces).

        Args:
            tensions: Per member, shape (..., n_members) [N]; negative squeezes.

        Returns:
            Each arm's wrench on the object at its tool, in T_i, task rows,
            shape (..., m, dim) [N; N m].
        """
        t = np.asarray(tensions, dtype=float)
        if t.ndim == 0 or t.shape[-1] != self.n_members:
            raise ShapeError("tensions", ("...", self.n_members), t.shape)
        return (t @ self._S.T).reshape(*t.shape[:-1], self.m, self.dim)

    def squeeze(self, squeeze_N) -> np.ndarray:
        """:meth:`squeeze_wrenches` of a validated set-point (``control.squeeze_N``).

        Args:
            squeeze_N: One tension for every member, or one per member
                (:attr:`members` order) [N]; negative squeezes.

        Returns:
            Shape (m, dim), as :meth:`squeeze_wrenches`.

        Raises:
            InvalidValue: wrong count, not a number, or not finite (field
                ``control.squeeze_N``).
        """
        return self.squeeze_wrenches(check_squeeze(squeeze_N, self.n_members))

    def member_labels(self, names: Sequence[str]) -> list[str]:
        """Human names of the members, e.g. ``"master-helper"``, from arm names."""
        return [f"{names[i]}-{names[j]}" for i, j in self.members]

    # ------------------------------------------------------------ building
    def _reduce(self, matrix: np.ndarray) -> np.ndarray:
        return matrix[np.ix_(self.rows, self.rows)]

    def _check_distinct(self, points: np.ndarray) -> None:
        for i, j in itertools.combinations(range(self.m), 2):
            dist = float(np.linalg.norm(points[j] - points[i]))
            if dist < LENGTH_TOL:
                raise CoincidentGrasps(i, j, dist)

    def _spread(self, points: np.ndarray) -> np.ndarray:
        """Singular values of the centred grasp points, relative to the largest."""
        s = np.linalg.svd(points - points.mean(axis=0), compute_uv=False)
        return s / s[0]

    def _node_order(self, points: np.ndarray) -> list[int]:
        """Base triangle (largest area, first in index order) first, then the rest."""
        m = self.m
        if m == 2:
            return [0, 1]
        spread = self._spread(points)
        if spread[1] <= SPREAD_TOL:
            raise DegenerateLinkage("team.grasps", np.round(points, 6).tolist(),
                                    f"the {m} grasps lie on one line; a virtual linkage needs "
                                    "3 or more grasps off a common line (or only 2 grasps)")
        best, area = None, -1.0
        for tri in itertools.combinations(range(m), 3):
            a, b, c = (np.append(points[t], 0.0) if self.planar else points[t] for t in tri)
            s = 0.5 * float(np.linalg.norm(np.cross(b - a, c - a)))
            if s > area * (1 + 1e-12):
                best, area = tri, s
        self._base = best
        if not self.planar and m >= 4 and spread[2] <= SPREAD_TOL:
            self.coplanar = True
            a, b, c = (points[t] for t in best)
            nrm = np.cross(b - a, c - a)
            self._normal_axis = nrm / np.linalg.norm(nrm)
        return list(best) + [i for i in range(m) if i not in best]

    def _member_count(self, points: np.ndarray) -> int:
        m = self.m
        if m == 2:
            return 1
        if self.planar or self.coplanar:
            return 2 * m - 3
        return 3 * m - 6

    def _pattern(self, points: np.ndarray, i: int, j: int) -> np.ndarray:
        """Unit-tension forces of member (i, j): -e at i, +e at j, e from i to j;
        stacked per grasp in O's axes, shape (k m,)."""
        k = self._k
        e = points[j] - points[i]
        e = e / np.linalg.norm(e)
        p = np.zeros(k * self.m)
        p[i * k:(i + 1) * k] = -e
        p[j * k:(j + 1) * k] = e
        return p

    def _choose_members(self, points: np.ndarray, order: list[int], target: int):
        kept: list[tuple[int, int]] = []
        basis: list[np.ndarray] = []
        for pos in range(1, len(order)):
            node = order[pos]
            placed = sorted(order[:pos],
                            key=lambda j: (float(np.linalg.norm(points[j] - points[node])), j))
            for other in placed:
                p = self._pattern(points, other, node)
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

    def _normal_modes(self, points: np.ndarray) -> np.ndarray:
        """Coplanar 6-D teams: per grasp outside the base triangle, a normal force
        balanced at the triangle's grasps by its barycentric coordinates."""
        a, b, c = self._base
        n = self._normal_axis
        A = np.vstack([points[[a, b, c]].T, np.ones(3)])  # (4, 3)
        modes = []
        for k in range(self.m):
            if k in self._base:
                continue
            lam = np.linalg.lstsq(A, np.append(points[k], 1.0), rcond=None)[0]
            mode = np.zeros(3 * self.m)
            mode[3 * k:3 * k + 3] = n
            for w, node in zip(lam, (a, b, c)):
                mode[3 * node:3 * node + 3] -= w * n
            modes.append(mode)
        return np.column_stack(modes)

    def _moment_rows(self, points: np.ndarray, torque_rows: np.ndarray):
        """Rows of D picking the internal moments from (grasp point, O axes) wrenches."""
        m, d = self.m, self.dim
        if self.planar or m >= 3:
            rows = np.zeros((len(torque_rows) * m, d * m))
            labels = []
            axes = ["z"] if self.planar else ["x", "y", "z"]
            for i in range(m):
                for a, col in enumerate(torque_rows):
                    rows[i * len(torque_rows) + a, i * d + col] = 1.0
                    labels.append(f"grasp {i} moment {axes[a]} (O axes)")
            return rows, labels
        # m = 2, 6-D: moments across the member at each grasp, and the twist.
        e = points[1] - points[0]
        e = e / np.linalg.norm(e)
        R = pin.Quaternion.FromTwoVectors(np.array([1.0, 0.0, 0.0]), e).matrix()
        self._member_frame = R
        u, v = R[:, 1], R[:, 2]
        rows = np.zeros((5, 12))
        rows[0, 3:6], rows[1, 3:6] = u, v
        rows[2, 9:12], rows[3, 9:12] = u, v
        rows[4, 3:6], rows[4, 9:12] = -0.5 * e, 0.5 * e
        labels = ["grasp 0 moment across member (u)", "grasp 0 moment across member (v)",
                  "grasp 1 moment across member (u)", "grasp 1 moment across member (v)",
                  "twist about member (grasp 1 minus grasp 0, halved)"]
        return rows, labels


def check_squeeze(squeeze_N, n_members: int, field: str = "control.squeeze_N") -> np.ndarray:
    """A squeeze set-point as one tension per member, shape (n_members,) [N].

    Args:
        squeeze_N: One number for every member, or a sequence of one per member.
        n_members: The linkage's member count.
        field: The field named in errors.

    Raises:
        InvalidValue: not numbers, a wrong count (the message names the values
            and the member count), a non-finite value, or a nonzero squeeze for a
            team without members.
    """
    if isinstance(squeeze_N, (bool, np.bool_)) or isinstance(squeeze_N, str):
        raise InvalidValue(field, squeeze_N, "expected a number [N] or one per member")
    try:
        arr = np.asarray(squeeze_N, dtype=float)
    except (TypeError, ValueError):
        raise InvalidValue(field, squeeze_N,
                           "expected a number [N] or one per member") from None
    if arr.ndim == 0:
        if not np.isfinite(arr):
            raise InvalidValue(field, float(arr), "tensions must be finite numbers [N]")
        if n_members == 0 and arr != 0:
            raise InvalidValue(field, float(arr),
                               "a single grasp has no member to squeeze; use 0 or leave it unset")
        arr = np.full(n_members, float(arr))
    if arr.shape != (n_members,):
        raise InvalidValue(field, arr.tolist(),
                           f"expected shape ({n_members},): one tension [N] for every member "
                           f"or one per member ({n_members}), got shape {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise InvalidValue(field, arr.tolist(), "tensions must be finite numbers [N]")
    return arr


def internal_force_summary(linkage: VirtualLinkage, wrenches: np.ndarray) -> dict:
    """The extremes a summary reports, over members (or grasps) and time.

    Args:
        linkage: The team's linkage.
        wrenches: Arm wrenches over time, shape (N, m, dim) (a log's ``wrenches``).

    Returns:
        ``{"method": "virtual-linkage", "max_tension_N", "max_compression_N"
        (as a positive number), "max_internal_moment_Nm" (largest per-grasp
        moment vector's norm)}``, plus ``"max_normal_force_N"`` for coplanar
        6-D teams. Zero where the team has no members.
    """
    lf = linkage.decompose(wrenches)
    t = lf.tensions
    moments = np.linalg.norm(linkage.grasp_moments(lf.moments), axis=-1)
    out = {"method": "virtual-linkage",
           "max_tension_N": float(max(0.0, t.max())) if t.size else 0.0,
           "max_compression_N": float(max(0.0, -t.min())) if t.size else 0.0,
           "max_internal_moment_Nm": float(moments.max()) if moments.size else 0.0}
    if linkage.n_normal:
        out["max_normal_force_N"] = float(np.abs(lf.normal).max()) if lf.normal.size else 0.0
    return out


def _block_diag(blocks: Sequence[np.ndarray]) -> np.ndarray:
    n = sum(b.shape[0] for b in blocks)
    out = np.zeros((n, n))
    k = 0
    for b in blocks:
        s = b.shape[0]
        out[k:k + s, k:k + s] = b
        k += s
    return out

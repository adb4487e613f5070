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
* :meth:`masterhelper.team.Team.internal_wrench` (each arm's wrench at O minus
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
:class:`masterhelper.allocation.ErhartHircheController` and described there.
Their analysis is not restated here beyond that class's docstring. A 2026
preprint (J. Flight and C. Gosselin, arXiv:2603.11431) also surfaced; its
abstract says it identifies shortcomings in current load-distribution
approaches; it was not read further.

How the members and moments are chosen for each team size, planar and
coplanar teams included: :mod:`masterhelper.model.linkage_members`.

Grasps that coincide raise :class:`CoincidentGrasps`; three or more grasps on
one line (forces along the line cannot be told apart from shear across it)
raise :class:`DegenerateLinkage`.

All spatial algebra is Pinocchio's: wrenches move with ``SE3`` dual action
matrices (``toDualActionMatrix``); the grasp points' geometry (member
directions, areas) is plain vector arithmetic.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import pinocchio as pin

from ..errors import DegenerateLinkage, InvalidValue, ShapeError
from .linkage_members import (
    LENGTH_TOL,
    RIGIDITY_TOL,
    SPREAD_TOL,
    check_distinct,
    choose_members,
    member_count,
    member_pattern,
    moment_rows,
    node_order,
    normal_modes,
)
from .team import check_placement

__all__ = ["LENGTH_TOL", "PLANAR_ROWS", "RIGIDITY_TOL", "SPATIAL_ROWS", "SPREAD_TOL",
           "LinkageForces", "VirtualLinkage", "check_squeeze"]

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
        to_point = [_reduce(self.rows, pin.SE3(g.rotation, np.zeros(3)).toDualActionMatrix())
                    for g in self.grasps]
        to_object = [_reduce(self.rows, pin.SE3(np.eye(3), g.translation).toDualActionMatrix())
                     for g in self.grasps]
        X = _block_diag(to_point)
        # Back from (grasp point, O axes) to T_i, for the squeeze.
        X_inv = _block_diag([_reduce(self.rows, pin.SE3(g.rotation, np.zeros(3)).inverse()
                                          .toDualActionMatrix()) for g in self.grasps])
        G_point = np.hstack(to_object)
        #: Grasp map ``G``, shape (dim, dim m): ``G @ F.ravel()`` is the resultant.
        self.grasp_map = G_point @ X

        points = np.array([g.translation[:self._k] for g in self.grasps])
        self._points = points
        check_distinct(points)
        self.coplanar = False
        self._member_frame = np.eye(3)
        if m == 1:
            members: list[tuple[int, int]] = []
            normals = np.zeros((self._k * m, 0))
            moments = np.zeros((0, d * m))
            labels: list[str] = []
        else:
            nodes = node_order(points, self.planar)
            self.coplanar = nodes.coplanar
            members = choose_members(points, nodes.order,
                                     member_count(m, self.planar, self.coplanar))
            normals = normal_modes(points, nodes) if self.coplanar else \
                np.zeros((self._k * m, 0))
            moments, labels, self._member_frame = moment_rows(points, torque_rows,
                                                              self.planar, d)

        #: Members (i, j), i < j, 0-based grasp indices (cascade order), in the
        #: order of :attr:`LinkageForces.tensions`.
        self.members: list[tuple[int, int]] = members
        #: What each internal moment is, in the order of :attr:`LinkageForces.moments`.
        self.moment_labels: list[str] = labels
        P = np.column_stack([member_pattern(points, i, j) for i, j in members]) if members \
            else np.zeros((self._k * m, 0))
        B = np.hstack([P, normals])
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

        D_point = np.vstack([G_point, T, moments])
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
        self.n_moments = moments.shape[0]
        self.n_normal = normals.shape[1]

    @classmethod
    def of(cls, team) -> VirtualLinkage:
        """The virtual linkage of a :class:`masterhelper.team.Team`'s grasps."""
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


def _reduce(rows: np.ndarray, matrix: np.ndarray) -> np.ndarray:
    """The task rows and columns of a 6x6 action matrix."""
    return matrix[np.ix_(rows, rows)]


def _block_diag(blocks: Sequence[np.ndarray]) -> np.ndarray:
    n = sum(b.shape[0] for b in blocks)
    out = np.zeros((n, n))
    k = 0
    for b in blocks:
        s = b.shape[0]
        out[k:k + s, k:k + s] = b
        k += s
    return out

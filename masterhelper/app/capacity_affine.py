"""A clip-and-split allocator's torques as affine functions of the payload mass: which
instants a mass surely carries, without making the step (:class:`AffineTorques`).

For an allocator whose ``mass_linear`` holds
(:attr:`~masterhelper.control.baselines.BaselineController.mass_linear`: the
pseudo-inverse and Erhart–Hirche splits, no squeeze, plain feedback), arm i's
torque before its clip at instant k is ``tau0_i + J_i^T f_i`` with ``tau0_i``
independent of the mass and ``f_i`` proportional to it (the payload's inertia is
scaled with its mass, so ``w_O`` is proportional to it too). In the limits'
coordinates, at mass ``m``,

    x(m) = L tau0_i + (m / m_ref) L J_i^T f_i(m_ref),

and the step's unmet torque is ``max(|x| - limit, 0)`` row by row (the clip).
A step at ``(k, m)`` is *surely carried* when every row's predicted unmet torque
is below ``UNMET_TOL`` by more than a guard (:data:`GUARD` times the row's
magnitude ``|L| (|tau0| + (m / m_ref) |J|^T |f|)``, plus :data:`GUARD` N m),
which is far above the round-off between this prediction and the step itself;
the step itself is then carried too, so the evaluator need not make it. Every
other step is made, so every reported failure is the step's own.

The clipped torques never exceed a limit by more than the round-off of ``L L^-1``;
:func:`usable` says whether that stays below ``LIMIT_TOL`` for every arm (it is
exact for joint-coordinate limits, ``L = I``).
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

#: Relative guard between a predicted unmet torque and the tolerance (see module doc).
GUARD = 1e-9
#: Bound on the relative round-off of ``L (L^-1 x)`` (a few hundred ulps).
ROUNDOFF = 1e-13


def usable(arms: Sequence, limit_tol: float) -> bool:
    """Whether ``L (L^-1 clip(x))`` stays within ``limit_tol`` of each limit for every
    arm (torque limit, limit map and its inverse), so a clipped step is never over."""
    for arm in arms:
        if arm.torque_limit is None:
            continue
        L = np.asarray(arm.limit_map)
        if np.array_equal(L, np.eye(L.shape[0])):
            continue
        lim = np.asarray(arm.torque_limit, dtype=float)
        top = float(lim[np.isfinite(lim)].max(initial=0.0))
        gain = np.abs(L).sum(axis=1).max() * np.abs(arm.limit_map_inv).sum(axis=1).max()
        if top * gain * ROUNDOFF >= limit_tol:
            return False
    return True


class AffineTorques:
    """Per instant, every limited arm's pre-clip torque in its limits' coordinates as
    ``a + m b`` (module doc), filled instant by instant from one reference mass.

    Args:
        arms: The team's arms, cascade order (torque limits and limit maps).
        n: Number of instants.
        mass_ref: The mass [kg] the terms passed to :meth:`fill` were computed at.
        unmet_tol: Unmet torque [N m] above which a step is not carried.
    """

    def __init__(self, arms: Sequence, n: int, mass_ref: float, unmet_tol: float):
        self.mass_ref = float(mass_ref)
        self.unmet_tol = float(unmet_tol)
        #: Per arm with torque limits: (arm index, L, |L|, limits).
        self.limited = [(i, np.asarray(a.limit_map), np.abs(a.limit_map),
                         np.asarray(a.torque_limit, dtype=float))
                        for i, a in enumerate(arms) if a.torque_limit is not None]
        self.filled = np.zeros(n, bool)
        # a, b and their magnitudes per limited arm, shape (n, nv_i).
        self.a = [np.zeros((n, L.shape[0])) for _, L, _, _ in self.limited]
        self.b = [np.zeros_like(x) for x in self.a]
        self.a_mag = [np.zeros_like(x) for x in self.a]
        self.b_mag = [np.zeros_like(x) for x in self.a]

    def missing(self, instants: np.ndarray) -> np.ndarray:
        """The instants among ``instants`` not filled yet (unique, ascending)."""
        idx = np.unique(instants)
        return idx[~self.filled[idx]]

    def fill(self, k: int, tau0: Sequence[np.ndarray], J: Sequence[np.ndarray],
             F: np.ndarray) -> None:
        """Instant k's terms at :attr:`mass_ref`.

        Args:
            k: Instant index.
            tau0: Per arm, zero-payload torque, shape (nv_i,) [N m].
            J: Per arm, task rows of the LOCAL tool Jacobian, shape (dim, nv_i).
            F: Each arm's wrench on the object at its tool, in T_i, shape (m, dim).
        """
        for t, (i, L, L_abs, _) in enumerate(self.limited):
            self.a[t][k] = L @ tau0[i]
            self.b[t][k] = (L @ (J[i].T @ F[i])) / self.mass_ref
            self.a_mag[t][k] = L_abs @ np.abs(tau0[i])
            self.b_mag[t][k] = (L_abs @ (np.abs(J[i]).T @ np.abs(F[i]))) / self.mass_ref
        self.filled[k] = True

    def carried(self, mass: float, instants: np.ndarray) -> np.ndarray:
        """Which of ``instants`` (filled) are surely carried at ``mass``, shape (len,) bool."""
        sure = np.ones(len(instants), bool)
        for t, (_, _, _, lim) in enumerate(self.limited):
            x = self.a[t][instants] + mass * self.b[t][instants]
            guard = GUARD * (1.0 + self.a_mag[t][instants] + mass * self.b_mag[t][instants])
            sure &= np.all(np.abs(x) - lim < self.unmet_tol - guard, axis=1)
        return sure

    def margins(self, mass: float, instants: np.ndarray, m: int) -> np.ndarray:
        """Each arm's torque margin ``min_j (limit_j - |clip(x)_j|) / limit_j`` at
        ``mass`` on ``instants`` (filled), shape (m, len) (NaN: an arm without limits)."""
        out = np.full((m, len(instants)), np.nan)
        for t, (i, _, _, lim) in enumerate(self.limited):
            x = self.a[t][instants] + mass * self.b[t][instants]
            clipped = np.minimum(np.maximum(x, -lim), lim)
            out[i] = np.min((lim - np.abs(clipped)) / lim, axis=1)
        return out

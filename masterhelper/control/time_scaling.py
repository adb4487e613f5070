r"""Online time scaling: the path parameter slows down where the team cannot keep up.

``control.time_scaling = "online"`` (or a ``[control.time_scaling]`` table with
``mode = "online"`` and the options of
:data:`~masterhelper.control.time_scaling_params.KEYS`). The object's path is kept;
its timing is decided during the run, one control step at a time, in the
spirit of Dahl & Nielsen, "Torque-limited path following by on-line trajectory
time scaling" (IEEE Trans. Robotics and Automation 6(5), 1990): the path
parameter s is a state ``(s, ṡ)`` whose acceleration ``u = s̈`` the scaler picks
at every control step, and the reference the allocator sees is the path at
``(s, ṡ, s̈)`` (each arm's ``q(s)``, ``q'(s) ṡ``, ``q'(s) s̈ + q''(s) ṡ²``).

At each step, with ``x = ṡ²``:

1. **Track the nominal timing.** The scenario's timing gives ``s_n(t)``, ``ṡ_n``,
   ``s̈_n``; the wanted acceleration is ``u* = s̈_n + k_p (s_n - s) + k_d (ṡ_n - ṡ)``
   (a PD on the path parameter's error: a run that fell behind catches up as
   far as the team allows). Past the nominal end, ``t >= T``, the wanted s̈ is
   the largest the limits allow: the scaler rides the braking curve into the
   end, a finite finish instead of the PD's exponential approach.
2. **Clamp to what the team can give** at ``(s, x)`` on the reference state:
   ``u ∈ [u_lo, u_hi]``, the interval the allocator carries there with torque
   limits shrunk by ``margin`` (room for the joint feedback terms): from
   :meth:`Feasibility.u_range` where it is exact (the affine allocators), else
   the end of the carried interval the last step's s̈ lies in, found with
   :meth:`Feasibility.check` from there (:meth:`OnlineScaler._carried`: a few
   evaluations a step instead of u_range's scan).
3. **Keep ṡ² under the limit curve** ``X(s) = min(x_vel(s), B(s))``: ``x_vel``
   the largest ṡ² the joint velocity limits allow (:meth:`Feasibility.x_velocity`),
   ``B`` the braking curve, the largest ṡ² from which the team can still brake
   with ``u >= u_lo`` to rest at the stop point. ``B`` is integrated backwards
   once, before the run, on the path table's grid (the upper bound of TOPP-RA's
   controllable sets): ``B_i`` is the largest ``x <= x_vel(s_i)`` with
   ``x + 2 Δ_i u <= B_{i+1}`` for a u carried both at ``(s_i, x)`` and at
   ``(s_{i+1}, B_{i+1})``, found by bisection. The cap is
   ``u <= (sqrt(X(s + ṡ dt)) - ṡ) / dt``; where it and ``u_lo`` disagree, ``u_lo``
   (the torques) wins.
4. **Integrate** ``(s, ṡ)`` exactly over the control period with ``u`` held, never
   backwards (ṡ >= 0) and never past the stop point.

**Beyond statics.** Before the run the scaler looks ahead along the path: the
first s at which even holding still (``s̈ = ṡ = 0``) is beyond the team
(:meth:`Feasibility.check`), refined by bisection between grid points, ends the
path for the scaler. The stop point is the last s found holdable there (or
the first grid point before it where the braking curve closes), the braking
curve is integrated back from rest at it, and the run brakes to a
stop at that pose and holds it; :class:`StaticLimit` names the arm and the
joint that cannot hold beyond it. Where not even the start can be held, there
is nothing to brake to: the run ends after its first control step. No
acceleration the reference asks for is then beyond the team (within the
braking curve's grid), so no torque demand grows without bound.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Protocol

import numpy as np

from ..motion.timing import Timing
from .time_scaling_params import TimeScalingParams

#: Bisection steps for the braking curve's ṡ² at a grid point, and for the static limit's s.
BISECTIONS = 24
#: Within this of the stop point [1] and slower than REST_DS [1/s], the path parameter
#: is at rest there (the PD's approach to it is otherwise only asymptotic).
REST_S, REST_DS = 1e-6, 1e-4
#: A braking curve below this ṡ² [1/s^2] at a grid point is closed there.
X_REST = 1e-8
#: Points of the deceleration ladder a braking step must find carried (:meth:`_can_brake`).
LADDER = 4
#: Relative resolution of the braking curve's ṡ² [1].
X_TOL = 1e-4
#: First step of the bracket searched for the end of the carried s̈ interval [1/s^2] ...
U_STEP = 0.5
#: ... doubling up to this [1/s^2] ...
U_STEP_MAX = 4.0
#: ... and the resolution its bisection stops at [1/s^2] (at most U_BISECT steps).
U_TOL = 0.01
U_BISECT = 16


class Feasibility(Protocol):
    """What the scaler asks of the team along its path, on the reference state
    (:class:`masterhelper.app.path_feasibility.PathFeasibility` is one)."""

    def check(self, s: float, u: float, x: float):
        """None if the team carries the path at ``(s, s̈ = u, ṡ² = x)``, else why not
        (an object with ``arm``, ``joint``, ``kind`` and ``amount``)."""

    def u_range(self, s: float, x: float, lo: float, hi: float) -> tuple[float, float] | None:
        """The interval of s̈ in ``[lo, hi]`` carried at ``(s, ṡ² = x)`` [1/s^2], or None."""

    def x_velocity(self, s: float) -> float:
        """The largest ṡ² the joint velocity limits allow at s [1/s^2]."""


@dataclass(frozen=True)
class StaticLimit:
    """Where holding still on the path is beyond the team.

    Attributes:
        s_stop: The last path parameter found holdable before it (the stop point).
        s_fail: The first path parameter found not holdable.
        arm, joint: Who cannot hold it (None: the allocation is infeasible there).
        kind: The failure ("unmet", "over limit", "infeasible").
        amount: Its size there [N m].
        at_start: Not even the start can be held (there is no stop point to brake to).
    """

    s_stop: float
    s_fail: float
    arm: str | None
    joint: str | None
    kind: str
    amount: float
    at_start: bool = False

    def describe(self) -> str:
        who = (f"arm {self.arm!r} joint {self.joint}" if self.arm is not None
               else "the allocation")
        where = "at the start" if self.at_start else f"from s = {self.s_fail:.4g}"
        return (f"holding still on the path is beyond the team {where} ({who}: {self.kind} "
                f"{self.amount:.3g} N m)")


class OnlineScaler:
    """The path parameter's state ``(s, ṡ)`` and the s̈ law of the module docstring.

    Args:
        feasibility: The team along its path (:class:`Feasibility`), margin included.
        timing: The scenario's nominal timing ``s_n(t)``.
        grid: The path table's grid of s, increasing from 0 to 1, shape (G,).
        params: The settings (:class:`TimeScalingParams`).
        control_dt: Control period [s].
        exact: :meth:`Feasibility.u_range` is exact and cheap (the affine allocators):
            clamp s̈ with it; else walk :meth:`Feasibility.check` (:meth:`_carried`).

    Attributes:
        static: Where holding still fails (None if the whole path is holdable).
        s_end: The stop point: 1, or :attr:`StaticLimit.s_stop`, or the first grid point
            before it where the braking curve closes (nothing carried brakes into the
            stretch beyond).
        brake: The braking curve B on :attr:`grid` up to ``s_end``, shape (G,) [1/s^2]
            (0 beyond ``s_end``).
        x_vel: The velocity limits' ṡ² bound on the grid, shape (G,) [1/s^2].
        u_bound: The s̈ range ``[-u_bound, u_bound]`` searched [1/s^2].
    """

    def __init__(self, feasibility: Feasibility, timing: Timing, grid: np.ndarray,
                 params: TimeScalingParams, control_dt: float, exact: bool = False):
        self.feasibility, self.timing, self.params = feasibility, timing, params
        self.exact = bool(exact)
        self.grid = np.asarray(grid, dtype=float).reshape(-1)
        self.dt = float(control_dt)
        T = timing.duration
        ts = np.linspace(0.0, T, 401)
        nominal = np.array([timing.at(float(t)) for t in ts])
        #: The nominal timing's s and ṡ on a fine grid (ṡ_n as a function of s).
        self.nominal_s, self.nominal_ds = nominal[:, 0], nominal[:, 1]
        peak_ds = float(np.max(np.abs(nominal[:, 1])))
        peak_dds = float(np.max(np.abs(nominal[:, 2])))
        self.u_bound = 2.0 * (peak_dds + params.kp + params.kd * peak_ds) + 1.0
        self.x_cap = (8.0 * peak_ds) ** 2 + 1.0
        keep = (1.0 - params.margin) ** 2  # the margin of the velocity limits too
        self.x_vel = np.array([min(keep * float(feasibility.x_velocity(float(s))), self.x_cap)
                               for s in self.grid])
        self.static = self._static_limit()
        self.s_end = 1.0 if self.static is None else self.static.s_stop
        self.brake = self._braking_curve()
        # Where the curve closes before the stop point (the team cannot brake into the
        # last stretch), the motion rests at the first grid point it closes at.
        closed = np.nonzero((self.brake <= X_REST) & (self.grid < self.s_end))[0]
        if len(closed):
            self.s_end = float(self.grid[closed[0]])
            self.brake[closed[0]:] = 0.0
        self.reset()

    # --------------------------------------------------------------- setup
    def _holds(self, s: float):
        return self.feasibility.check(float(s), 0.0, 0.0)

    def _static_limit(self) -> StaticLimit | None:
        """The first grid point where holding still fails, refined by bisection."""
        prev = None
        for s in self.grid:
            bad = self._holds(s)
            if bad is None:
                prev = float(s)
                continue
            if prev is None:  # not even the start can be held
                return StaticLimit(0.0, 0.0, bad.arm, bad.joint, bad.kind, float(bad.amount),
                                   at_start=True)
            lo, hi, why = prev, float(s), bad
            for _ in range(BISECTIONS):
                if hi - lo < 1e-6:
                    break
                mid = 0.5 * (lo + hi)
                found = self._holds(mid)
                if found is None:
                    lo = mid
                else:
                    hi, why = mid, found
            return StaticLimit(lo, hi, why.arm, why.joint, why.kind, float(why.amount))
        return None

    def _ok(self, s: float, u: float, x: float) -> bool:
        return self.feasibility.check(float(s), float(u), float(x)) is None

    def _can_brake(self, s: float, x: float, delta: float, target: float) -> bool:
        """Whether some carried s̈ at ``(s, x)`` gets ṡ² down to ``target`` within ``delta``
        of s: ``x + 2 delta u <= target`` for a carried u, i.e. the carried interval
        reaches below ``u* = (target - x) / (2 delta)``. With u* >= 0: u* or u = 0
        (holding the speed) is carried. With u* < 0: u* and the points
        ``u* (1 - j / LADDER)`` between it and 0 are carried (the cascade's carried
        set need not be an interval: an island of strong deceleration apart from
        the interval the motion is in does not count as reachable)."""
        u_star = (target - x) / (2.0 * delta)
        if u_star < -self.u_bound:
            return False
        if u_star >= 0.0:
            return self._ok(s, u_star, x) or self._ok(s, 0.0, x)
        # Carried at both ends of the step (where the team can brake less, nearer a
        # static limit, the end decides), and on the ladder to 0 at its start.
        return (self._ok(s + delta, u_star, target)
                and all(self._ok(s, u_star * (1.0 - j / LADDER), x) for j in range(LADDER)))

    def _braking_curve(self) -> np.ndarray:
        """B on the grid: rest at ``s_end``, integrated backwards (module docstring, 3)."""
        G = len(self.grid)
        B = np.zeros(G)
        inside = np.nonzero(self.grid < self.s_end - 1e-12)[0]
        nxt_s, nxt_B = self.s_end, 0.0
        for i in inside[::-1]:
            s = float(self.grid[i])
            delta = nxt_s - s
            hi = float(self.x_vel[i])
            if self._can_brake(s, hi, delta, nxt_B):
                B[i] = hi
            elif self._can_brake(s, 0.0, delta, nxt_B):
                lo = 0.0
                for _ in range(BISECTIONS):
                    mid = 0.5 * (lo + hi)
                    if self._can_brake(s, mid, delta, nxt_B):
                        lo = mid
                    else:
                        hi = mid
                    if hi - lo <= X_TOL * max(hi, 1e-9):
                        break
                B[i] = lo
            nxt_s, nxt_B = s, float(B[i])
        return B

    @property
    def short(self) -> bool:
        """The motion stops before the path's end (:attr:`s_end` < 1)."""
        return self.s_end < 1.0

    def why_short(self) -> str:
        """Why the motion stops at :attr:`s_end` ("" if it does not)."""
        if self.static is not None:
            return self.static.describe()
        if self.short:
            return (f"nothing the team carries brakes into the path beyond s = "
                    f"{self.s_end:.4g} (the braking curve closes there)")
        return ""

    # --------------------------------------------------------------- the law
    def reset(self) -> None:
        """Back to s = 0, at the nominal timing's starting speed (0 for a rest-to-rest
        timing) or the limit curve's, whichever is lower."""
        start = max(float(self.timing.at(0.0)[1]), 0.0)
        self.s, self.ds = 0.0, min(start, math.sqrt(self.limit_curve(0.0)))
        self.last_u, self.side = 0.0, 0.0
        self.stopped_at: float | None = None

    def limit_curve(self, s: float) -> float:
        """``X(s) = min(x_vel(s), B(s))`` (linear between grid points) [1/s^2]; 0 from
        the stop point on."""
        if s >= self.s_end:
            return 0.0
        grid = self.grid
        X = np.minimum(self.x_vel, self.brake)
        # The curve reaches 0 at s_end (which may fall between grid points).
        j = int(np.searchsorted(grid, s, side="right"))
        if j >= len(grid) or grid[j] >= self.s_end:
            s0, x0 = float(grid[j - 1]), float(X[j - 1])
            w = (s - s0) / max(self.s_end - s0, 1e-15)
            return max(x0 * (1.0 - w), 0.0)
        s0, s1 = float(grid[j - 1]), float(grid[j])
        w = (s - s0) / (s1 - s0)
        return float(X[j - 1] * (1.0 - w) + X[j] * w)

    def nominal_speed(self, s: float) -> float:
        """The nominal timing's ṡ at path parameter s (on its way there) [1/s]."""
        return float(np.interp(s, self.nominal_s, self.nominal_ds))

    def choose(self, t: float) -> float:
        """s̈ at time t [s] from the current ``(s, ṡ)`` (module docstring, 1-3)."""
        if self.stopped_at is not None:
            return 0.0
        s, ds = self.s, self.ds
        if t < self.timing.duration:
            sn, dsn, ddsn = self.timing.at(t)
            want = ddsn + self.params.kp * (sn - s) + self.params.kd * (dsn - ds)
        else:  # late: as fast as the limits allow; the braking curve brings it to rest
            want = self.u_bound
        cap = (math.sqrt(self.limit_curve(s + ds * self.dt)) - ds) / self.dt
        u = self._carried(s, ds * ds, min(want, cap))
        return float(max(u, -ds / self.dt))

    def _carried(self, s: float, x: float, u: float) -> float:
        """The carried s̈ at ``(s, x)`` nearest to u within the carried interval the motion
        is in. With ``exact`` that interval is :meth:`Feasibility.u_range`'s. Otherwise
        (the cascade's carried set need not be an interval) it is walked from an
        anchor, the last step's s̈ or a point just inside it (the interval moves little
        between steps), towards u in steps doubling from :data:`U_STEP` up to
        :data:`U_STEP_MAX`, the first uncarried step bisected to :data:`U_TOL`: an
        island of carried s̈ farther than that from the interval is not jumped to."""
        u = min(max(u, -self.u_bound), self.u_bound)
        if self.exact:
            got = self.feasibility.u_range(s, x, -self.u_bound, self.u_bound)
            if got is None:  # outside what the team carries here: brake
                return min(u, 0.0)
            return min(max(u, got[0]), got[1])
        if abs(u - self.last_u) <= U_STEP and self._ok(s, u, x):
            self.last_u = u
            return u
        good = self._anchor(s, x)
        if good is None:
            return min(u, 0.0)
        bad, step = None, U_STEP
        while good != u:
            probe = u if abs(u - good) <= step else good + math.copysign(step, u - good)
            if not self._ok(s, probe, x):
                bad = probe
                break
            good, step = probe, min(2.0 * step, U_STEP_MAX)
        for _ in range(U_BISECT):
            if bad is None or abs(bad - good) <= U_TOL:
                break
            mid = 0.5 * (good + bad)
            if self._ok(s, mid, x):
                good = mid
            else:
                bad = mid
        self.side = 0.0 if bad is None else math.copysign(1.0, bad - good)
        self.last_u = good
        return good

    def _anchor(self, s: float, x: float) -> float | None:
        """A carried s̈ at ``(s, x)`` in the interval of the last step's: that s̈, or one
        a little inside from the end it was clamped at, or (failing those) the middle of
        :meth:`Feasibility.u_range`; None if nothing is carried."""
        for back in (0.0, U_STEP, 4.0 * U_STEP):
            cand = self.last_u - self.side * back
            if (back == 0.0 or self.side != 0.0) and self._ok(s, cand, x):
                return cand
        got = self.feasibility.u_range(s, x, -self.u_bound, self.u_bound)
        if got is None:
            return None
        mid = min(max(self.last_u, got[0]), got[1])
        return mid if self._ok(s, mid, x) else 0.5 * (got[0] + got[1])

    def advance(self, u: float, t: float) -> None:
        """Hold s̈ = u over one control period from ``(s, ṡ)`` at time t [s]."""
        if self.stopped_at is not None:
            return
        dt, s, ds = self.dt, self.s, self.ds
        ds_next = ds + u * dt
        if ds_next < 0.0:  # at rest within the period: never backwards
            s_next = s - ds * ds / (2.0 * u) if u < 0 else s
            ds_next = 0.0
        else:
            s_next = s + ds * dt + 0.5 * u * dt * dt
        if s_next >= self.s_end or (self.s_end - s_next < REST_S and ds_next < REST_DS):
            s_next, ds_next = self.s_end, 0.0  # at the stop point (or close enough: at rest)
        self.s, self.ds = float(s_next), float(ds_next)
        if self.ds == 0.0 and self.s >= self.s_end - 1e-9:
            self.stopped_at = t + dt

"""How fast can the team carry it: the fastest timing of the scenario's path, per allocator.

``masterhelper retime SCENARIO`` times the scenario's path (its placements
``path(s)``, its timing ignored) as fast as the team can follow it with one
allocator: on the planned reference every arm within its torque limits,
nothing unmet, every joint within its velocity limit. The method:

1. **The path** in s on a grid (:func:`~masterhelper.motion.path_table.plan_path`).
2. **Per grid point, a polygon** of feasible ``(u, x) = (s̈, ṡ²)``
   (:mod:`.retime_stage`): exact for the affine allocators, an inner polygon
   by LPs for the QP, by ray bisection for the cascade; with the joint
   velocity limits as a bound on x.
3. **TOPP-RA** (toppra's ``TOPPRA`` with its seidel LPs, its backward
   controllable-set and forward greedy passes, and ``ParametrizeConstAccel``):
   the polygons enter as a toppra ``LinearConstraint`` subclass in its
   interpolation discretization (each stage's u and x also satisfy the next
   grid point's polygon). The profile is ``ṡ`` on the grid with constant s̈
   between points (:class:`~masterhelper.motion.timing.TabulatedTiming`).
4. **The proof.** The retimed trajectory is planned at the control rate (what
   ``run`` plans: a redundant arm's null-space motion depends on the timing)
   and the allocator is evaluated on every instant as ``capacity`` does, at
   the scenario's mass, with every joint velocity checked. Where an instant
   fails, the polygons (and velocity bound) of the two grid points around it
   (and, in round r, those within r :data:`TIGHTEN_WIDTH` in s) are shrunk toward the static
   state and TOPP-RA is run again, up to
   :data:`MAX_ROUNDS` rounds. Only a profile with no failing instant is returned
   as proven.

**Exact and conservative.** Every returned timing is *feasible* at every
control instant (proven, step 4) with the limits scaled by ``1 - margin``
(:data:`DEFAULT_MARGIN`, room for the closed loop's tracking error). It is
time-optimal for the polygons on the grid: exactly so for the affine
allocators, conservative for the QP (the inner polygon) and the cascade (inner
where its set is convex); the grid (:data:`DEFAULT_GRID` points) and the
shrinking of step 4 cost a little more. ``limiting`` names what stops it going
faster: the first instant that fails when the profile is sped up uniformly by
:data:`TIGHT_FACTOR`.
"""

from __future__ import annotations

import dataclasses
import time
from dataclasses import dataclass, field

import numpy as np

from ..errors import MasterHelperError
from ..motion.path_table import PathTable, plan_path
from ..motion.planning import plan
from ..motion.timing import TabulatedTiming, on_control_grid
from ..motion.trajectories import Trajectory
from .capacity_eval import Evaluator, Violation
from .path_feasibility import PathFeasibility
from .retime_proof import failures, instants
from .retime_stage import lp_base, method_for, stage
from .retime_topp import StagePolygons, limit_curve, topp
from .scenario import Scenario

#: Grid points along s.
DEFAULT_GRID = 101
#: Torque and velocity limits are honoured scaled by ``1 - margin``.
DEFAULT_MARGIN = 0.01
#: Below this, a lowered margin (:func:`margins_to_try`) goes to 0.
MIN_FALLBACK_MARGIN = 0.002
#: Rounds of "prove, shrink where it fails, TOPP-RA again".
MAX_ROUNDS = 25
#: First shrink of a failing grid point's polygon (doubled each time it fails again).
FIRST_SHRINK = 1e-2
#: In round r a failing instant at s tightens every grid point within r times this
#: distance in s, besides its interval's two (where the cascade's set is not convex
#: the failures spread along the path, and a tightening that widens converges in
#: fewer rounds).
TIGHTEN_WIDTH = 0.004
#: ``limiting`` is what fails first with the profile this much faster uniformly.
TIGHT_FACTOR = 1.03


class RetimeError(MasterHelperError):
    """A path retime cannot time (its tangent vanishes, or TOPP-RA finds no profile)."""


@dataclass(frozen=True)
class Limiting:
    """What keeps a timing from going faster.

    Attributes:
        arm, joint: Where (None for an infeasible QP).
        s: Path parameter; t: the time at that s on the fastest timing [s].
        kind: "torque" (a torque over its limit or unmet) or "velocity".
        detail: The failure's own kind ("unmet", "over limit", "infeasible", "velocity").
    """

    arm: str | None
    joint: str | None
    s: float
    t: float
    kind: str
    detail: str

    def as_json(self) -> dict:
        return {"arm": self.arm, "joint": self.joint, "s": self.s, "t": self.t,
                "kind": self.kind, "detail": self.detail}

    def describe(self) -> str:
        where = f"{self.arm}, {self.joint}" if self.arm else "no split"
        return f"{where} ({self.kind}) at s = {self.s:.3f}"


@dataclass
class Retime:
    """One allocator's fastest timing of the path.

    Attributes:
        allocator: Its name.
        duration_s: The fastest duration [s], or None (``static`` or not found).
        ss: The grid, shape (N,).
        sd: The profile ``ṡ(s)`` on it [1/s], shape (N,) (None without one).
        limit_sd: The limit curve: the largest ṡ any s̈ allows at each grid point
            (torques and velocity limits, after the proof's shrinking) [1/s].
        limiting: What fails first TIGHT_FACTOR faster (None: nothing did).
        static: Where even holding the load still fails: the Violation (``s`` set).
        proven: No control instant of the timing fails.
        rounds: TOPP-RA runs made.
        method: How the polygons were made ("affine", "lp", "rays").
        margin: The limits' margin used.
        wall_time_s: Time taken [s].
    """

    allocator: str
    duration_s: float | None
    ss: np.ndarray
    sd: np.ndarray | None
    limit_sd: np.ndarray
    limiting: Limiting | None = None
    static: Violation | None = None
    proven: bool = False
    rounds: int = 0
    method: str = ""
    margin: float = DEFAULT_MARGIN
    wall_time_s: float = 0.0
    toppra_duration_s: float | None = None
    control_dt: float = 1e-3
    notes: list[str] = field(default_factory=list)

    @property
    def profile(self) -> TabulatedTiming | None:
        """TOPP-RA's profile as a timing: ṡ on the grid, constant s̈ between grid points
        (None without a profile)."""
        return None if self.sd is None else TabulatedTiming(self.ss, self.sd)

    @property
    def timing(self) -> TabulatedTiming | None:
        """The fastest timing: :attr:`profile` on the control grid (s̈ constant over each
        control period, :func:`~masterhelper.motion.timing.on_control_grid`), the one
        proven and run (None without a profile)."""
        return None if self.sd is None else on_control_grid(self.profile, self.control_dt)

    def trajectory(self, trajectory: Trajectory) -> Trajectory:
        """``trajectory``'s path on the fastest timing."""
        if self.sd is None:
            raise RetimeError(self.failure())
        return trajectory.retimed(self.timing)

    def as_json(self, profile: bool = True) -> dict:
        """The result for ``retime.json`` (``profile``: with s, ṡ(s) and the limit curve)
        or, without, for a run's summary."""
        out = {"allocator": self.allocator, "duration_s": self.duration_s,
               "proven": self.proven,
               "limiting": None if self.limiting is None else self.limiting.as_json(),
               "beyond_static_capacity": None if self.static is None else {
                   "arm": self.static.arm, "joint": self.static.joint, "s": self.static.s,
                   "kind": self.static.kind, "amount": self.static.amount},
               "failure": self.failure() or None, "method": self.method,
               "margin": self.margin, "grid_points": int(len(self.ss)),
               "rounds": self.rounds, "wall_time_s": self.wall_time_s}
        if profile:
            out["s"] = [float(x) for x in self.ss]
            out["sd"] = None if self.sd is None else [float(x) for x in self.sd]
            out["limit_sd"] = [float(x) for x in self.limit_sd]
        return out

    def failure(self) -> str:
        """One line saying why there is no timing ("" if there is one)."""
        if self.static is not None:
            v = self.static
            where = f"{v.arm}, {v.joint}" if v.arm else "no split of the load"
            derated = (f" with the torque limits derated by {100 * self.margin:g} % "
                       "(--margin)" if self.margin else "")
            return (f"{self.allocator}: the load is beyond the team's static capacity{derated} "
                    f"at s = {v.s:.3f} ({where}: {v.kind} {v.amount:.3g} N m even at rest)")
        if self.sd is None:
            return f"{self.allocator}: no timing found ({'; '.join(self.notes)})"
        if not self.proven:
            return f"{self.allocator}: no timing proven in {self.rounds} rounds"
        return ""


# ------------------------------------------------------------- retime
def retime(scenario: Scenario, allocator: str, *, grid: int = DEFAULT_GRID,
           margin: float = DEFAULT_MARGIN, mass: float | None = None, order=None,
           table: PathTable | None = None) -> Retime:
    """The allocator's fastest timing of the scenario's path (see the module).

    Args:
        scenario: The scenario (team, path, control rate, payload).
        allocator: A registered allocator name.
        grid: Grid points along s (``table``'s if given).
        margin: Torque and velocity limits are honoured scaled by ``1 - margin``.
        mass: Payload mass [kg]; the scenario's if None.
        order: Cascade order; the scenario's if None.
        table: The path table to reuse (:func:`plan_path`).

    Raises:
        RetimeError: the path's tangent vanishes at a grid point (no timing can move it).
    """
    start = time.perf_counter()
    mass = float(scenario.team.payload.mass if mass is None else mass)
    if table is None:
        table = plan_path(scenario.team, scenario.trajectory, np.linspace(0.0, 1.0, grid))
    ss = table.ss
    asked = margin
    for margin in margins_to_try(asked):
        pf = PathFeasibility(scenario, allocator, table, mass=mass, order=order, margin=margin)
        method = method_for(pf)
        base = lp_base(pf) if method == "lp" else None
        stages = [stage(pf, s, method, base) for s in ss]
        blocked = [st for st in stages if st.static is not None]
        if not blocked:
            break
    out = Retime(allocator, None, ss, None, np.zeros(len(ss)), method=method, margin=margin,
                 control_dt=scenario.control_dt)
    if blocked:  # even at margin 0: the load is beyond the team at rest
        out.static = blocked[0].static
        out.wall_time_s = time.perf_counter() - start
        return out
    if margin != asked:
        out.notes.append(f"margin lowered from {100 * asked:g} % to {100 * margin:g} %: the "
                         f"team holds the load at rest with less spare than {100 * asked:g} %")
    _check_tangent(table)
    xmax = np.minimum([st.x_velocity * (1.0 - margin) ** 2 for st in stages], 1e10)
    shrink = np.zeros(len(ss))
    for out.rounds in range(1, MAX_ROUNDS + 1):
        constraint = StagePolygons(stages, shrink, xmax)
        sd, duration = topp(table, [constraint])
        if sd is None or np.any((sd[1:] <= 0) & (sd[:-1] <= 0)):
            out.notes.append(f"TOPP-RA found no profile that moves in round {out.rounds}")
            break
        out.sd, out.toppra_duration_s = sd, duration
        traj = out.trajectory(scenario.trajectory)
        out.duration_s = traj.duration
        bad = failures(scenario, allocator, traj, mass=mass, order=order, margin=margin)
        if not bad:
            out.proven = True
            break
        tighten = set()
        width = TIGHTEN_WIDTH * out.rounds  # wider each round
        for t, _ in bad:  # the grid points of s's interval and those within ``width``
            s_bad = traj.timing.at(t)[0]
            k, _tau = table.interval(s_bad)
            near = np.flatnonzero(np.abs(ss - s_bad) <= width)
            tighten.update((k, k + 1, *near.tolist()))
        for i in tighten:  # once per round, however many instants failed around it
            shrink[i] = min(0.5, max(FIRST_SHRINK, 2.0 * shrink[i]))
    if out.sd is not None:
        out.limit_sd = limit_curve(constraint)  # the last round's polygons
    if out.proven:
        out.limiting = _limiting(scenario, allocator, out, mass, order, margin)
    out.wall_time_s = time.perf_counter() - start
    return out


def margins_to_try(margin: float) -> list[float]:
    """The margins :func:`retime` tries in turn: ``margin``, then halved down to
    :data:`MIN_FALLBACK_MARGIN` and 0, for a team whose spare at rest is below
    ``margin`` (it is still timed, closer to its limits, and the result says so)."""
    out = [float(margin)]
    while out[-1] > MIN_FALLBACK_MARGIN:
        out.append(out[-1] / 2)
    return out + ([0.0] if out[-1] > 0 else [])


def _check_tangent(table: PathTable) -> None:
    """Refuse a path whose joint tangent q'(s) vanishes at an interior grid point."""
    dq = np.hstack(table.reference.v)
    norms = np.linalg.norm(dq, axis=1)
    scale = float(norms.max()) if len(norms) else 0.0
    if scale == 0.0:
        raise RetimeError("the path does not move the arms (q'(s) = 0 everywhere)")


def faster(result: Retime, trajectory: Trajectory, factor: float) -> Trajectory:
    """``trajectory``'s path on the result's timing sped up uniformly by ``factor``
    (``s(factor t)``)."""
    timing = result.timing
    return trajectory.retimed(TabulatedTiming(timing.ss, factor * timing.sd))


def _limiting(scenario: Scenario, allocator: str, result: Retime, mass: float, order,
              margin: float) -> Limiting | None:
    fast = faster(result, scenario.trajectory, TIGHT_FACTOR)
    bad = failures(scenario, allocator, fast, mass=mass, order=order, margin=margin,
                   first=True)
    if not bad:
        return None
    t, v = bad[0]
    s = fast.timing.at(t)[0]
    # The time of that s on the fastest timing itself.
    own_timing = result.timing
    t_own = float(np.interp(s, own_timing.ss, own_timing.ts))
    arm, joint = v.arm, v.joint
    if arm is None:  # an infeasible QP: the limit closest there on the fastest timing
        own = scenario.trajectory.retimed(result.timing)
        times = instants(own.duration, scenario.control_dt)
        ev = Evaluator(scenario, plan(scenario.team, own, times), allocator, order,
                       derate=margin)
        arm, joint = ev.tightest(mass, int(np.argmin(np.abs(times - t_own))))
    kind = "velocity" if v.kind == "velocity" else "torque"
    return Limiting(arm, joint, float(s), t_own, kind, v.kind)


def fastest_scenario(scenario: Scenario, allocator: str | None = None, *,
                     grid: int = DEFAULT_GRID, margin: float = DEFAULT_MARGIN
                     ) -> tuple[Scenario, Retime]:
    """``trajectory.timing = "fastest"``: the scenario on the allocator's fastest timing
    of its path (its ``duration`` follows, unless ``simulation.duration`` is set).

    Raises:
        RetimeError: no proven timing (the load beyond the team's static capacity, in
            one line naming the arm, joint and s).
    """
    allocator = allocator or scenario.allocator
    result = retime(scenario, allocator, grid=grid, margin=margin)
    if not result.proven:
        raise RetimeError(f"trajectory.timing = \"fastest\": {result.failure()}")
    trajectory = result.trajectory(scenario.trajectory)
    duration = scenario.duration if scenario.duration_given else trajectory.duration
    return dataclasses.replace(scenario, trajectory=trajectory, duration=duration), result


def retime_note(result: Retime, scenario: Scenario) -> str:
    """One line saying what ``trajectory.timing = "fastest"`` chose."""
    lim = "" if result.limiting is None else f"; limiting: {result.limiting.describe()}"
    lim += "".join(f"; {note}" for note in result.notes)
    return (f"trajectory.timing = \"fastest\": {result.allocator}'s fastest timing of the "
            f"path, {result.duration_s:.4g} s (proven at {1 / scenario.control_dt:g} Hz){lim}")

"""Waypoint paths: the object through a list of placements, C² in position and rotation.

``trajectory.type = "waypoints"``: a list of placements ``{ xyz, rpy }`` with
optional times ``t``. The path is a function of s ∈ [0, 1]:

- **Knots.** With times, waypoint i sits at ``s_i = t_i / T``; without, at its
  cumulative chord length (translation plus :data:`ROTATION_LENGTH` times the
  rotation angle between neighbours), normalised to [0, 1].
- **Position.** A cubic spline in R³ through the knots (C²).
- **Rotation.** A *cumulative rotation-vector spline*: with ``R_0`` the first
  waypoint's rotation, ``r_i = log3(R_0^T R_i)``, a cubic spline ``r(s)``
  through the ``r_i`` and ``R(s) = R_0 exp3(r(s))``. ``exp3`` is analytic, so
  the rotation is C² too (a spline in the tangent space of each previous knot
  is only C¹ at the knots unless a nonlinear system is solved), and it passes
  through every waypoint exactly. It asks the whole path to stay within π of
  ``R_0`` (where ``log3`` is one-to-one); a path that turns further is refused
  (split it into two scenarios). The body rate per unit s is ``w = Jexp3(r) r'``
  and its derivative ``Jexp3(r) r'' + (d/ds Jexp3(r)) r'``, the last factor a
  central difference of Pinocchio's Jexp3 along r' (step :data:`JEXP3_STEP`):
  it agrees with the closed form ``Jexp3(r) (r'' - Hlog3(R_rel, w) w)`` to about
  1e-11 where that is accurate (beyond 0.1 rad); Hlog3 is NaN at the identity,
  where every such path starts, and loses digits near it.
- **Ends.** With times the spline is clamped (``dp/ds = dr/ds = 0`` at both
  ends) and the timing is linear (``s = t / T``), so the object passes waypoint
  i at ``t_i`` and starts and ends at rest. Without times the spline is natural
  (zero second derivative at the ends: a geometric path whose end tangents are
  not zero, which a time-optimal retiming needs) and the timing is the
  minimum-jerk law over ``trajectory.duration`` (rest to rest).
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
import pinocchio as pin

from ..errors import InvalidValue
from ..keys import Key
from .timing import LinearTiming, MinimumJerkTiming
from .trajectories import Trajectory, register_trajectory

#: Length [m] one radian of rotation counts for in the chord-length knots.
ROTATION_LENGTH = 0.1
#: ``trajectory.timing`` values of a waypoint path ("auto": "times" if times are given;
#: "fastest": retimed by ``run``, the path as with "auto").
TIMINGS = ("auto", "min-jerk", "times", "fastest")
#: Step of the central difference of Jexp3 along r' [rad] (relative to |r'| when above 1).
JEXP3_STEP = 1e-5
#: Largest rotation from the first waypoint [rad] the rotation spline may reach.
MAX_ROTATION = math.pi - 1e-3
FIELD = "trajectory.waypoints"


class CubicSpline:
    """A cubic spline through ``(x_i, y_i)``, C², vector valued.

    Args:
        x: Knots, shape (n + 1,), increasing.
        y: Values, shape (n + 1, d).
        ends: ``"natural"`` (zero second derivative at both ends) or
            ``"clamped"`` (zero first derivative at both ends).
    """

    def __init__(self, x: np.ndarray, y: np.ndarray, ends: str = "natural"):
        self.x = np.asarray(x, dtype=float)
        self.y = np.asarray(y, dtype=float)
        n = len(self.x) - 1
        h = np.diff(self.x)
        A = np.zeros((n + 1, n + 1))
        b = np.zeros_like(self.y)
        for i in range(1, n):  # continuity of the first derivative at inner knots
            A[i, i - 1], A[i, i], A[i, i + 1] = h[i - 1], 2 * (h[i - 1] + h[i]), h[i]
            b[i] = 6 * ((self.y[i + 1] - self.y[i]) / h[i] - (self.y[i] - self.y[i - 1]) / h[i - 1])
        if ends == "natural":
            A[0, 0] = A[n, n] = 1.0
        else:  # clamped: y'(x_0) = y'(x_n) = 0
            A[0, 0], A[0, 1] = 2 * h[0], h[0]
            b[0] = 6 * (self.y[1] - self.y[0]) / h[0]
            A[n, n - 1], A[n, n] = h[n - 1], 2 * h[n - 1]
            b[n] = -6 * (self.y[n] - self.y[n - 1]) / h[n - 1]
        #: Second derivatives at the knots, shape (n + 1, d).
        self.M = np.linalg.solve(A, b)

    def __call__(self, s: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Value, first and second derivative at s (clamped to the knots' range)."""
        x, y, M = self.x, self.y, self.M
        s = min(max(s, x[0]), x[-1])
        i = int(min(max(np.searchsorted(x, s, side="right") - 1, 0), len(x) - 2))
        h = x[i + 1] - x[i]
        a, b = (x[i + 1] - s) / h, (s - x[i]) / h
        value = a * y[i] + b * y[i + 1] + ((a**3 - a) * M[i] + (b**3 - b) * M[i + 1]) * h * h / 6
        d1 = (y[i + 1] - y[i]) / h + ((1 - 3 * a * a) * M[i] + (3 * b * b - 1) * M[i + 1]) * h / 6
        d2 = a * M[i] + b * M[i + 1]
        return value, d1, d2


def parse_waypoints(value: object, duration: float) -> tuple[list[pin.SE3], list[float] | None]:
    """The ``trajectory.waypoints`` list as placements and times (None if none given).

    Raises:
        InvalidValue: not a list of two or more tables ``{ xyz, rpy, t }``; a bad
            number; times given for some waypoints only, not starting at 0, not
            increasing, or not ending at ``duration``.
    """
    if not isinstance(value, list):
        raise InvalidValue(FIELD, value, "expected a list of placements { xyz = [x, y, z], "
                           "rpy = [r, p, y] } (optionally with t = time [s])")
    if len(value) < 2:
        raise InvalidValue(FIELD, value, f"a waypoint path needs two or more poses, got "
                           f"{len(value)}")
    poses, times = [], []
    for i, item in enumerate(value):
        where = f"{FIELD}[{i}]"
        if not isinstance(item, dict):
            raise InvalidValue(where, item, "expected a table { xyz, rpy, t }")
        for key in item:
            if key not in ("xyz", "rpy", "t"):
                raise InvalidValue(f"{where}.{key}", item[key], "unknown key; known: xyz, rpy, t")
        xyz = _numbers(f"{where}.xyz", item.get("xyz", [0.0, 0.0, 0.0]), 3)
        rpy = _numbers(f"{where}.rpy", item.get("rpy", [0.0, 0.0, 0.0]), 3)
        poses.append(pin.SE3(pin.rpy.rpyToMatrix(*rpy), np.array(xyz)))
        times.append(_numbers(f"{where}.t", [item["t"]], 1)[0] if "t" in item else None)
    given = [t is not None for t in times]
    if not any(given):
        return poses, None
    if not all(given):
        missing = given.index(False)
        raise InvalidValue(f"{FIELD}[{missing}].t", None, "give a time t for every waypoint "
                           "or for none")
    if times[0] != 0.0:
        raise InvalidValue(f"{FIELD}[0].t", times[0], "the first waypoint's time must be 0 s")
    for i in range(1, len(times)):
        if not times[i] > times[i - 1]:
            raise InvalidValue(f"{FIELD}[{i}].t", times[i], f"times must increase: waypoint "
                               f"{i - 1} is at t = {times[i - 1]:g} s")
    if abs(times[-1] - duration) > 1e-9 * max(1.0, duration):
        raise InvalidValue(f"{FIELD}[{len(times) - 1}].t", times[-1],
                           f"the last waypoint's time must equal trajectory.duration "
                           f"({duration:g} s)")
    return poses, times


def _numbers(field: str, value: object, size: int) -> list[float]:
    if not isinstance(value, list) or len(value) != size or any(
            isinstance(x, bool) or not isinstance(x, (int, float)) for x in value):
        raise InvalidValue(field, value, f"expected {size} number(s)")
    out = [float(x) for x in value]
    if not all(math.isfinite(x) for x in out):
        raise InvalidValue(field, value, "values must be finite")
    return out


@register_trajectory
class Waypoints(Trajectory):
    """The object through placements, C² in position and rotation (see the module).

    Args:
        poses: World placements of O, two or more.
        duration: Length of the motion [s], > 0.
        times: Time at each pose [s] (first 0, increasing, last ``duration``), or
            None for the minimum-jerk law over the chord-length path.
    """

    type_name = "waypoints"
    summary = "the object through placements, C² in position and rotation (cubic splines)"
    KEYS = {
        "waypoints": Key("any", None, "object placements [{ xyz = [x, y, z] m, rpy = [r, p, y] "
                         "rad, t = time s }, ...], two or more; t for all (first 0, increasing, "
                         "last = duration) or none", required=True),
        "timing": Key("str", "auto", "\"min-jerk\" (rest to rest over duration along the "
                      "chord-length path), \"times\" (each waypoint at its t), \"auto\" "
                      "(\"times\" when times are given), or \"fastest\" (the path of "
                      "\"auto\", retimed by `run` and `check` as `masterhelper retime` does)"),
    }
    TIMINGS = TIMINGS  # the module's (the class body reads the global here)

    @classmethod
    def from_spec(cls, spec: dict, duration: float) -> Waypoints:
        poses, times = parse_waypoints(spec["waypoints"], duration)
        timing = spec.get("timing", "auto")
        if timing not in TIMINGS:
            raise InvalidValue("trajectory.timing", timing, f"expected one of {TIMINGS} for a "
                               "waypoint path")
        if timing == "times" and times is None:
            raise InvalidValue("trajectory.timing", timing, "needs a time t on every waypoint")
        if timing == "min-jerk" and times is not None:
            raise InvalidValue("trajectory.timing", timing, "the waypoints give times; use "
                               "timing = \"times\" or remove them")
        return cls(poses, duration, times)

    def __init__(self, poses: Sequence[pin.SE3], duration: float,
                 times: Sequence[float] | None = None):
        self.poses = [pin.SE3(p) for p in poses]
        self.duration = float(duration)
        if not self.duration > 0:
            raise InvalidValue("trajectory.duration", duration, "duration must be > 0 s")
        if len(self.poses) < 2:
            raise InvalidValue(FIELD, len(self.poses), "a waypoint path needs two or more poses")
        self.times = None if times is None else [float(t) for t in times]
        self.R0 = self.poses[0].rotation.copy()
        rotvecs = np.array([pin.log3(self.R0.T @ p.rotation) for p in self.poses])
        positions = np.array([p.translation for p in self.poses])
        if self.times is not None:
            knots = np.array(self.times) / self.times[-1]
            ends = "clamped"
            self.timing = LinearTiming(self.duration)
        else:
            knots = self._chord_knots()
            ends = "natural"
            self.timing = MinimumJerkTiming(self.duration)
        self.knots = knots
        self.position = CubicSpline(knots, positions, ends)
        self.rotation = CubicSpline(knots, rotvecs, ends)
        self._check_rotation()

    def _chord_knots(self) -> np.ndarray:
        steps = []
        for i in range(len(self.poses) - 1):
            a, b = self.poses[i], self.poses[i + 1]
            step = (np.linalg.norm(b.translation - a.translation)
                    + ROTATION_LENGTH * np.linalg.norm(pin.log3(a.rotation.T @ b.rotation)))
            if step < 1e-12:
                raise InvalidValue(f"{FIELD}[{i + 1}]", _describe(b), f"the same placement as "
                                   f"waypoint {i}; remove it (or give times to pause there)")
            steps.append(step)
        return np.concatenate([[0.0], np.cumsum(steps)]) / float(np.sum(steps))

    def _check_rotation(self) -> None:
        for s in np.linspace(0.0, 1.0, 50 * len(self.poses) + 1):
            angle = float(np.linalg.norm(self.rotation(s)[0]))
            if angle > MAX_ROTATION:
                i = int(min(np.searchsorted(self.knots, s), len(self.poses) - 1))
                raise InvalidValue(f"{FIELD}[{i}].rpy", _describe(self.poses[i])["rpy"],
                                   f"the path turns {angle:.3g} rad from the first waypoint's "
                                   "orientation near here; a waypoint path stays within pi of "
                                   "it (split the motion)")

    def path(self, s: float):
        """See :meth:`Trajectory.path` (and the module for the construction)."""
        p, dp, ddp = self.position(s)
        r, dr, ddr = self.rotation(s)
        R_rel = pin.exp3(r)
        R = self.R0 @ R_rel
        J = pin.Jexp3(r)
        w = J @ dr  # body angular rate per unit s
        h = JEXP3_STEP / max(1.0, float(np.linalg.norm(dr)))
        dJ = (pin.Jexp3(r + h * dr) - pin.Jexp3(r - h * dr)) / (2 * h)  # d Jexp3 / ds
        dw = J @ ddr + dJ @ dr
        v = R.T @ dp  # body linear rate per unit s
        dv = R.T @ ddp - np.cross(w, v)
        return pin.SE3(R, p), np.concatenate([v, w]), np.concatenate([dv, dw])


def _describe(pose: pin.SE3) -> dict:
    return {"xyz": [round(float(x), 6) + 0.0 for x in pose.translation],
            "rpy": [round(float(x), 6) + 0.0 for x in pin.rpy.matrixToRpy(pose.rotation)]}

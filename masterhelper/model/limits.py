"""Joint velocity and position limits of an arm: parsed from a scenario's value or the model.

Both follow ``torque_limit``'s style: ``"urdf"`` (the model's limits, the
default), ``"none"`` (unlimited), or numbers per joint. Velocity limits are
``|v_j| <= limit_j``; position limits are a ``[lower, upper]`` pair per joint,
or one number x for ``|q_j| <= x``.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import pinocchio as pin

from ..errors import InvalidValue, JointCountError

#: A model limit beyond this magnitude means "no limit" (URDFs write 1e10 or similar).
UNSET = 1e6


def check_velocity_limit(field: str, limit, model: pin.Model,
                         joints: tuple[list[str], list[str]]) -> np.ndarray | None:
    """``|v_j| <= limit_j`` [rad/s or m/s] per velocity coordinate, shape (nv,), or None.

    Args:
        field: Name of the field, for messages (``arm 'left'.velocity_limit``).
        limit: ``"urdf"``, ``"none"``, None, or nv numbers > 0 (inf: unlimited).
        model: The arm's model (its ``velocityLimit`` for ``"urdf"``).
        joints: ``(names per coordinate, locked joint names)``, for messages.

    Raises:
        InvalidValue: an unknown word, a non-numeric, NaN, zero or negative limit.
        JointCountError: a list of the wrong length.
    """
    if limit is None or (isinstance(limit, str) and limit == "none"):
        return None
    if isinstance(limit, str):
        if limit != "urdf":
            raise InvalidValue(field, limit, "expected a list of numbers, 'urdf' or 'none'")
        v = np.array(model.velocityLimit, dtype=float)
        usable = (v > 0) & np.isfinite(v) & (v < UNSET)
        if v.size != model.nv or not usable.any():
            return None
        return np.where(usable, v, np.inf)
    arr = _floats(field, limit)
    if arr.size != model.nv:
        raise JointCountError(field, joints, arr.size)
    if np.any(np.isnan(arr)) or np.any(arr <= 0):
        raise InvalidValue(field, arr.tolist(), "velocity limits must be > 0 (inf for unlimited)")
    return arr


def check_position_limit(field: str, limit, model: pin.Model,
                         joints: tuple[list[str], list[str]]
                         ) -> tuple[np.ndarray, np.ndarray] | None:
    """``(lower, upper)`` per configuration coordinate, shape (nq,) each, or None.

    Args:
        field: Name of the field, for messages.
        limit: ``"urdf"``, ``"none"``, None, or one entry per joint: ``[lower, upper]``
            (lower < upper) or a number x > 0 for ``[-x, x]`` [rad or m].
        model: The arm's model (its position limits for ``"urdf"``); numbers need
            one configuration coordinate per joint (``nq == nv``).
        joints: ``(names per coordinate, locked joint names)``, for messages.

    Raises:
        InvalidValue: an unknown word, a bad number or pair.
        JointCountError: a list of the wrong length.
    """
    if limit is None or (isinstance(limit, str) and limit == "none"):
        return None
    if isinstance(limit, str):
        if limit != "urdf":
            raise InvalidValue(field, limit, "expected a list of [lower, upper] pairs or "
                               "numbers, 'urdf' or 'none'")
        lower = np.array(model.lowerPositionLimit, dtype=float)
        upper = np.array(model.upperPositionLimit, dtype=float)
        unset = ~(lower < upper) | (np.abs(lower) > UNSET) | (np.abs(upper) > UNSET)
        if unset.all():
            return None
        lower[unset], upper[unset] = -np.inf, np.inf
        return lower, upper
    if not isinstance(limit, (list, tuple, np.ndarray)):
        raise InvalidValue(field, limit, "expected a list of [lower, upper] pairs or numbers, "
                           "'urdf' or 'none'")
    if len(limit) != model.nv:
        raise JointCountError(field, joints, len(limit))
    if model.nq != model.nv:
        raise InvalidValue(field, list(limit), "numeric position limits need one configuration "
                           "coordinate per joint (this arm has a continuous joint); use 'urdf'")
    lower, upper = np.empty(model.nq), np.empty(model.nq)
    for j, item in enumerate(limit):
        where = f"{field}[{j}]"
        pair = _floats(where, item)
        if pair.size == 1:
            if not pair[0] > 0:
                raise InvalidValue(where, float(pair[0]), "a single number x means |q| <= x "
                                   "and must be > 0; give [lower, upper] for another range")
            lower[j], upper[j] = -pair[0], pair[0]
        elif pair.size == 2:
            if np.any(np.isnan(pair)) or not pair[0] < pair[1]:
                raise InvalidValue(where, pair.tolist(), "expected [lower, upper] with "
                                   "lower < upper")
            lower[j], upper[j] = pair
        else:
            raise InvalidValue(where, pair.tolist(), "expected [lower, upper] or one number")
    return lower, upper


def _floats(field: str, value) -> np.ndarray:
    items = value if isinstance(value, (list, tuple, np.ndarray)) else [value]
    if any(isinstance(x, (bool, str)) or not isinstance(x, (int, float, np.number))
           for x in np.asarray(items, dtype=object).reshape(-1)):
        raise InvalidValue(field, value, "expected numbers")
    return np.asarray(items, dtype=float).reshape(-1)


def joint_limits_summary(names: Sequence[str], velocity: np.ndarray | None,
                         position: tuple[np.ndarray, np.ndarray] | None) -> dict:
    """The limits as the summary states them: per joint, lists (None: unlimited)."""
    def floats(x):
        return [None if not np.isfinite(v) else float(v) for v in x]
    out = {"velocity_limit": None if velocity is None else floats(velocity),
           "position_limit": None}
    if position is not None:
        out["position_limit"] = [[lo, hi] for lo, hi in zip(floats(position[0]),
                                                             floats(position[1]))]
    return out


# ------------------------------------------------------------ motions against limits
@dataclass(frozen=True)
class LimitCrossing:
    """A joint beyond its velocity or position limit during a motion.

    Attributes:
        arm: Arm name.
        joint: Joint name.
        kind: "velocity" or "position".
        t: Time of the worst instant [s].
        value: The joint's velocity [rad/s] or position [rad] there.
        limit: The limit it crossed (the bound on that side for a position).
        first_t: First instant beyond the limit [s].
    """

    arm: str
    joint: str
    kind: str
    t: float
    value: float
    limit: float
    first_t: float

    def describe(self) -> str:
        """One line naming arm, joint, time, value and limit."""
        unit = "rad/s" if self.kind == "velocity" else "rad"
        since = f" (beyond it from t = {self.first_t:.4g} s)" if self.first_t != self.t else ""
        return (f"arm {self.arm!r} joint {self.joint}: {self.kind} {self.value:.4g} {unit} at "
                f"t = {self.t:.4g} s, beyond its limit {self.limit:.4g} {unit}{since}")

    def as_json(self) -> dict:
        return {"arm": self.arm, "joint": self.joint, "kind": self.kind, "t": self.t,
                "value": self.value, "limit": self.limit, "first_t": self.first_t,
                "message": self.describe()}


def motion_limits(arm, times: np.ndarray, q: np.ndarray, v: np.ndarray
                  ) -> tuple[dict, list[LimitCrossing]]:
    """How close a sampled motion of one arm comes to its velocity and position limits.

    Args:
        arm: The :class:`~masterhelper.model.arm.Arm` (its ``velocity_limit``,
            ``position_limit`` and ``joint_names``).
        times: Sample times, shape (N,) [s].
        q: Configurations, shape (N, nq) [rad].
        v: Joint velocities, shape (N, nv) [rad/s].

    Returns:
        ``(margins, crossings)``: ``{"max_velocity_ratio": max |v_j| / limit_j (None
        without velocity limits), "min_position_margin_rad": min distance to the
        nearer bound, negative beyond it (None without position limits)}`` and one
        :class:`LimitCrossing` per joint and kind that crosses (its worst instant).
    """
    times = np.asarray(times, dtype=float)
    out: dict = {"max_velocity_ratio": None, "min_position_margin_rad": None}
    crossings: list[LimitCrossing] = []
    if len(times) == 0:
        return out, crossings
    q_names = _q_names(arm)
    if arm.velocity_limit is not None:
        ratio = np.abs(v) / arm.velocity_limit
        out["max_velocity_ratio"] = float(ratio.max())
        for j in np.nonzero((ratio > 1.0).any(axis=0))[0]:
            k, first = int(np.argmax(ratio[:, j])), int(np.argmax(ratio[:, j] > 1.0))
            crossings.append(LimitCrossing(arm.name, arm.joint_names[j], "velocity",
                                           float(times[k]), float(v[k, j]),
                                           float(arm.velocity_limit[j]), float(times[first])))
    if arm.position_limit is not None:
        lower, upper = arm.position_limit
        below, above = q - lower, upper - q
        margin = np.minimum(below, above)
        finite = np.isfinite(margin)
        if finite.any():
            out["min_position_margin_rad"] = float(margin[finite].min())
        for j in np.nonzero((margin < 0).any(axis=0))[0]:
            k, first = int(np.argmin(margin[:, j])), int(np.argmax(margin[:, j] < 0))
            bound = lower[j] if below[k, j] < above[k, j] else upper[j]
            crossings.append(LimitCrossing(arm.name, q_names[j], "position", float(times[k]),
                                           float(q[k, j]), float(bound), float(times[first])))
    return out, crossings


def first_crossing(arms: Sequence, t: float, qs: Sequence[np.ndarray],
                   vs: Sequence[np.ndarray]) -> LimitCrossing | None:
    """The first joint (arm by arm) beyond a limit in one team state, or None.

    Args:
        arms: The team's arms.
        t: The state's time [s].
        qs, vs: Per arm, configuration (nq_i,) and velocity (nv_i,).
    """
    for arm, q, v in zip(arms, qs, vs):
        _, crossed = motion_limits(arm, np.array([t]), np.asarray(q)[None], np.asarray(v)[None])
        if crossed:
            return crossed[0]
    return None


def _q_names(arm) -> list[str]:
    model = arm.model
    names = []
    for jid in range(1, model.njoints):
        names += [model.names[jid]] * model.nqs[jid]
    return names

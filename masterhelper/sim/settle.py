"""Start from rest: the hold at the start pose, settled before the motion begins.

A real team holds a load before it moves it. On a compliant plant (MuJoCo's
soft welds) the grasps start undeflected, and without a settle the object
sags while the arms begin to move. :func:`settle` runs the controller on the
hold (the reference's first sample, its velocity and acceleration zero) until
the plant is at rest, and the motion then starts from that state, the
controller's own state (an object feedback's integral) carried over.

When it is at rest: at the end of a control step at least ``window_s`` into
the hold, when the object's true pose has moved less than ``tolerance_m`` and
``tolerance_rad`` (``log6`` of the pose ``window_s`` ago in the pose now) over
the last ``window_s``; at ``max_s`` it stops unsettled (``reached: false`` in
the summary). The settle's steps are logged apart (``settle.npz``) and are not
in the motion's error.

``simulation.settle``: ``"auto"`` (the default) settles on a compliant plant
engine (:attr:`PlantEngine.compliant`) when object or squeeze feedback is on;
``true`` always; ``false`` never.
"""

from __future__ import annotations

from collections import deque
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
import pinocchio as pin

from ..errors import InvalidValue
from ..keys import Key
from ..motion.planning import Reference
from .log import Log
from .simulator import Simulator

#: The ``[simulation]`` keys of the settle.
KEYS: dict[str, Key] = {
    "settle": Key("any", "auto", "start from rest: \"auto\" (on a compliant plant engine "
                  "with object or squeeze feedback), true or false (README, \"Compliant grasps\")"),
    "settle_max_s": Key("float", 3.0, "longest settle [s]", positive=True),
    "settle_window_s": Key("float", 0.05, "the settle ends when the object moved less than "
                           "the tolerances over this long [s]", positive=True),
    "settle_tolerance_m": Key("float", 1e-6, "position change over the window that counts "
                              "as at rest [m]", positive=True),
    "settle_tolerance_rad": Key("float", 1e-5, "orientation change over the window that "
                                "counts as at rest [rad]", positive=True),
}


@dataclass(frozen=True)
class SettleParams:
    """The settle's ``[simulation]`` keys (:data:`KEYS`)."""

    mode: object = "auto"
    max_s: float = 3.0
    window_s: float = 0.05
    tolerance_m: float = 1e-6
    tolerance_rad: float = 1e-5

    def wanted(self, compliant: bool, feedback: bool) -> bool:
        """Whether a run settles first, on this plant and with this feedback."""
        if self.mode == "auto":
            return compliant and feedback
        return bool(self.mode)

    def as_dict(self) -> dict:
        return {"mode": self.mode, "max_s": self.max_s, "window_s": self.window_s,
                "tolerance_m": self.tolerance_m, "tolerance_rad": self.tolerance_rad}


def check_mode(value: object) -> object:
    """``simulation.settle``: ``"auto"``, true or false.

    Raises:
        InvalidValue: anything else.
    """
    if value == "auto" or isinstance(value, bool):
        return value
    raise InvalidValue("simulation.settle", value, "expected \"auto\", true or false")


def hold_reference(ref: Reference, duration: float, control_dt: float) -> Reference:
    """The reference's first sample held still for ``duration`` [s]: same q, zero
    velocity and acceleration (for the arms and the object)."""
    n = int(np.floor(duration / control_dt + 1e-9)) + 1
    m = len(ref.q)
    return Reference(times=np.arange(n) * control_dt,
                     object_poses=[ref.object_poses[0]] * n,
                     object_twists=np.zeros((n, 6)), object_accelerations=np.zeros((n, 6)),
                     q=[np.repeat(ref.q[i][:1], n, axis=0) for i in range(m)],
                     v=[np.zeros((n, ref.v[i].shape[1])) for i in range(m)],
                     a=[np.zeros((n, ref.a[i].shape[1])) for i in range(m)])


@dataclass
class SettleResult:
    """What :func:`settle` found.

    Attributes:
        log: The settle's steps (the error against the start pose).
        reached: Whether the plant came to rest before ``max_s``.
        duration_s: How long it took (or ``max_s``) [s].
        change_m, change_rad: The object's pose change over the last window.
        interrupted: Stopped by the caller's ``should_stop``.
    """

    log: Log
    reached: bool
    duration_s: float
    change_m: float
    change_rad: float
    interrupted: bool = False

    def report(self, params: SettleParams) -> dict:
        """The summary's ``settle`` entry."""
        log = self.log
        err = log.position_error
        return {**params.as_dict(), "ran": True, "reached": self.reached,
                "duration_s": self.duration_s, "steps": int(len(log.t)),
                "criterion": (f"object pose change over the last {params.window_s:g} s below "
                              f"{params.tolerance_m:g} m and {params.tolerance_rad:g} rad, "
                              f"at most {params.max_s:g} s"),
                "final_change_m": self.change_m, "final_change_rad": self.change_rad,
                "max_position_error_m": float(err.max()) if len(err) else 0.0,
                "final_position_error_m": float(err[-1]) if len(err) else 0.0,
                "final_orientation_error_rad": float(log.orientation_error[-1])
                if len(err) else 0.0,
                "interrupted": self.interrupted}


def settle(sim: Simulator, ref: Reference, params: SettleParams,
           should_stop: Callable[[], bool] | None = None) -> SettleResult:
    """Run ``sim`` on the hold at ``ref``'s start until the plant is at rest.

    The plant is reset onto the reference's first sample; afterwards it is where
    the settle left it (run the motion with ``sim.run(ref, reset=False)``).
    """
    dt = sim.control_dt
    window = max(1, int(round(params.window_s / dt)))
    poses: deque = deque(maxlen=window + 1)
    state = {"change": (np.inf, np.inf), "reached": False, "interrupted": False}

    def at_rest() -> bool:
        if should_stop is not None and should_stop():
            state["interrupted"] = True
            return True
        poses.append(sim.plant.object_pose())
        if len(poses) <= window:
            return False
        d = pin.log6(poses[0].actInv(poses[-1])).vector
        state["change"] = (float(np.linalg.norm(d[:3])), float(np.linalg.norm(d[3:])))
        state["reached"] = (state["change"][0] < params.tolerance_m
                            and state["change"][1] < params.tolerance_rad)
        return state["reached"]

    log = sim.run(hold_reference(ref, params.max_s, dt), should_stop=at_rest)
    if state["reached"] or state["interrupted"]:  # stopped by us, not by a failure
        log.complete, log.stop_reason = not state["interrupted"], (
            "interrupted during the settle" if state["interrupted"] else "")
    return SettleResult(log=log, reached=state["reached"], duration_s=len(log.t) * dt,
                        change_m=state["change"][0], change_rad=state["change"][1],
                        interrupted=state["interrupted"])

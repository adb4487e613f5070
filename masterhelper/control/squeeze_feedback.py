r"""Squeeze feedback: the measured wrist wrenches close the loop on the member tensions.

``control.squeeze_feedback = true`` (with ``control.squeeze_N``). It needs the
wrist force/torque sensors (``[sensors.wrist_ft]``); a scenario that asks for
it without them, or without a set-point, fails at load time.

Why: the open-loop squeeze (:mod:`masterhelper.control.squeeze`) makes the
*model's* tensions the set-point. On a compliant plant (MuJoCo's soft welds)
the object does not feel exactly that: the squeeze's torques also move the arms
against their own joint feedback before the welds take them up, and the welds'
deflection under the load adds tension the model has no term for.

The loop, at each control step (internal-force control with wrist F/T sensors,
as in Caccavale, Chiacchio, Marino & Villani, IEEE/ASME T-Mech 13(5), 2008; the
wrenches split by the virtual linkage, Williams & Khatib 1993):

1. The measured tensions ``t_m``: the virtual linkage's decomposition of the
   sensors' readings (each arm's wrench on the object at its tool, in T_i). The
   linkage is the object's: its members join the grasp frames on the object. A
   compliant grasp rotates under load (on ``ur5_pair_box``'s default welds the
   master's tool sits 40 mrad off its grasp), and a reading in the tool frame
   decomposed as if it were in the grasp frame turns part of the load into
   tension (2.3 N there). With an object pose sensor (``[sensors.object_pose]``)
   each reading is first moved into its grasp frame, ``X_m g_i`` (``X_m`` the
   measured object pose, ``g_i`` the grasp) seen from the tool's placement from
   the measured joints; without one, the grasps are taken as rigid.
2. A PI law on the error ``e = t_set - t_m``: ``t_cmd = t_set + K_P e + z``,
   ``z = K_I \int e dt`` (explicit Euler at the control period, each component
   clamped to ``[-windup, windup]``). A member's integral stands still while
   the model could not make the last command its tension (its
   :attr:`Step.squeeze` more than :data:`REALIZED_TOL_N` off: a clip took part
   of it): more command would only go to the clips (conditional integration).
3. ``t_cmd`` is the tension the allocator makes the model's at the next step
   (:meth:`~masterhelper.control.squeeze.Squeezing.retarget_squeeze`); the
   resultant, hence the motion, is untouched (grasp-map null space).

What it cannot remove: without an object pose sensor, the grasps' rotation
under load (above); the sensors' noise (``K_P`` passes it straight into the
command; the integral averages it), a tension that changes faster than the
loop's bandwidth (about ``K_I`` rad/s: the load's inertial forces along a
member while the object accelerates), and whatever a clip takes where no
internal moments keep the squeeze off an arm's limits.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import pinocchio as pin

from ..keys import Key
from ..model.team import Team
from .squeeze import Squeezing
from .state import TeamState

#: The ``[control]`` keys of the squeeze feedback.
KEYS: dict[str, Key] = {
    "squeeze_feedback": Key("bool", False, "close the loop on the member tensions measured "
                            "by the wrist F/T sensors (needs control.squeeze_N and "
                            "[sensors.wrist_ft]; uses [sensors.object_pose] where present; "
                            "README, \"Commanded squeeze\")"),
    "squeeze_kp": Key("float", 0.2, "squeeze feedback: proportional gain on the tension "
                      "error [1]", nonnegative=True),
    "squeeze_ki": Key("float", 50.0, "squeeze feedback: integral gain [1/s]",
                      nonnegative=True),
    "squeeze_windup_N": Key("float", 100.0, "squeeze feedback: bound on each member's "
                            "integral term [N]", positive=True),
}

#: A member's command counts as realized by the model within this [N].
REALIZED_TOL_N = 1e-3

#: The sensors the feedback reads, by ``[sensors.<name>]``.
REQUIRES = ("wrist_ft",)


@dataclass(frozen=True)
class SqueezeFeedbackParams:
    """The squeeze feedback's keys as run (:data:`KEYS`).

    Attributes:
        active: ``control.squeeze_feedback``.
        kp: K_P [1], >= 0.
        ki: K_I [1/s], >= 0.
        windup: Bound on each component of ``z`` [N], > 0.
    """

    active: bool = False
    kp: float = KEYS["squeeze_kp"].default
    ki: float = KEYS["squeeze_ki"].default
    windup: float = KEYS["squeeze_windup_N"].default

    def as_dict(self) -> dict:
        return {"kp": self.kp, "ki": self.ki, "windup_N": self.windup,
                "requires": list(REQUIRES)}


class SqueezeFeedback:
    """The PI loop on the measured member tensions (module docstring).

    Args:
        team: The controller's team (its virtual linkage).
        params: Gains.
        control_dt: Control period [s] (the integral's step).
        set_N: The set-point, one tension per member [N].
        controller: The allocator whose squeeze it retargets.
    """

    def __init__(self, team: Team, params: SqueezeFeedbackParams, control_dt: float,
                 set_N: Sequence[float] | np.ndarray, controller: Squeezing):
        self.team, self.params, self.dt = team, params, float(control_dt)
        self.controller = controller
        self.linkage = controller.linkage
        self.set = np.asarray(set_N, dtype=float)
        self.z = np.zeros(self.set.size)
        self._last: np.ndarray | None = None  # the command the last step ran on
        self.measured: list[np.ndarray] = []
        self.commands: list[np.ndarray] = []

    def begin(self) -> None:
        """Start recording a new run (the integral goes on: a settle hands it over)."""
        self.measured, self.commands = [], []

    def in_grasp_frames(self, wrenches: np.ndarray, state: TeamState,
                        object_pose: pin.SE3) -> np.ndarray:
        """The readings moved from the tool frames into the grasp frames on the object.

        Args:
            wrenches: Per arm, at its tool in T_i, task rows, shape (m, dim).
            state: The arms' measured state (tool placements by forward kinematics).
            object_pose: The measured world placement of O.

        Returns:
            Per arm, the same wrench at the grasp frame ``X_m g_i``, task rows, (m, dim).
        """
        rows = self.team.rows
        out = np.empty_like(np.asarray(wrenches, dtype=float))
        for i, g in enumerate(self.team.grasps):
            tool_M_grasp = state.tool_placement(i).actInv(object_pose * g)
            f = np.zeros(6)
            f[rows] = wrenches[i]
            out[i] = tool_M_grasp.actInv(pin.Force(f)).vector[rows]
        return out

    def correct(self, wrenches: np.ndarray, state: TeamState | None = None,
                object_pose: pin.SE3 | None = None) -> np.ndarray:
        """Retarget the controller's squeeze from this step's wrist readings.

        Args:
            wrenches: The F/T readings: each arm's wrench on the object at its tool,
                in T_i, task rows, shape (m, dim) [N; N m].
            state: The arms' measured state (with ``object_pose``).
            object_pose: The object pose sensor's reading, or None (rigid grasps).

        Returns:
            The commanded tensions, shape (n_members,) [N].
        """
        p = self.params
        if object_pose is not None and state is not None:
            wrenches = self.in_grasp_frames(wrenches, state, object_pose)
        measured = self.linkage.decompose(wrenches).tensions
        e = self.set - measured
        model = self.controller.model_tensions()
        last = self._last
        grow = np.ones(e.size, bool) if model is None or last is None else \
            np.abs(model - last) <= REALIZED_TOL_N
        self.z = np.where(grow, np.clip(self.z + p.ki * e * self.dt, -p.windup, p.windup),
                          self.z)
        command = self.set + p.kp * e + self.z
        self.controller.retarget_squeeze(command)
        self._last = command
        self.measured.append(measured)
        self.commands.append(command)
        return command

    def arrays(self, n: int) -> dict[str, np.ndarray]:
        """``squeeze_feedback/measured`` (the sensors' tensions) and ``/command``,
        (n, n_members) [N]."""
        k = self.set.size
        return {"squeeze_feedback/measured": np.array(self.measured[:n]).reshape(-1, k),
                "squeeze_feedback/command": np.array(self.commands[:n]).reshape(-1, k)}

    def report(self) -> dict:
        """The summary's entry: the gains and the integral term at the end."""
        return {**self.params.as_dict(), "final_integral_N": [float(x) for x in self.z]}

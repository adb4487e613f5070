r"""Object-level feedback: the measured object pose corrects the arms' references.

``control.object_feedback = "pose"`` (or a ``[control.object_feedback]`` table
with ``mode = "pose"`` and gains). It needs an object pose sensor
(``[sensors.object_pose]``); a scenario that asks for it without one fails at
load time. Joint states stay what the controller reads of the arms; the object
pose is what the sensor gives, never the plant's truth.

Why: the cascade makes each tool track its joint reference, and the object is
where the tools put it only through rigid grasps. A compliant grasp deflects
under the load it carries (a soft weld, a gripper's pads), so the object sits
off its reference by that deflection while every arm tracks perfectly.

The loop, at each control step (all twists LOCAL, ``[linear; angular]``):

1. The error of the object on SE(3), from the reference ``X_d`` (world
   placement of O) and the measured ``X_m``: ``e = log6(X_d^-1 X_m)`` (in O_d).
2. A PI law, ``u = K_P e + z``, ``z = K_I \int e dt`` (explicit Euler at the
   control period, each component of ``z`` clamped to ``[-windup, windup]``).
   The integral removes the static grasp deflection; ``K_P`` speeds the
   answer to a changing one. The defaults (0.5, 5 /s) keep the loop well below
   the joint feedback's bandwidth: at (1, 10 /s) the ring of six UR5s, whose
   wrists sit at their limits, went into a growing orientation oscillation
   (README, "Compliant grasps").
3. The object-level reference the arms' references are derived from moves
   against the error: ``X_c = X_d exp6(-u)``.
4. Through the grasp map: arm i's tool reference is ``X_c g_i`` with ``g_i``
   the grasp (T_i in O). Since ``g exp6(xi) g^-1 = exp6(Ad_g xi)``,
   ``X_c g_i = X_d g_i exp6(-Ad_{g_i^-1} u)``: a displacement of the tool in its
   own frame, ``delta_i = -Ad_{g_i^-1} u`` (``g_i.actInv(Motion(u))``).
5. To first order in ``delta_i`` (the correction is the size of the
   deflection, millimetres), the joint reference moves by
   ``dq_i = J_i^+ delta_i`` (J_i the LOCAL tool Jacobian's task rows at the
   measured q; ``^+`` the pseudo-inverse, least-norm for redundant arms):
   ``q_ref,i = q_d,i (+) dq_i`` (``pin.integrate``). The velocity reference
   moves with the integral's rate, ``v_ref,i = v_d,i - J_i^+ Ad_{g_i^-1} K_I e``
   (the proportional part's rate would need the derivative of a noisy
   reading and is left out); the acceleration reference is unchanged.

The cascade stays the cascade: every arm's reference is moved by the same rigid
displacement of the object, so the references stay those of one rigidly held
object, and the allocator shares the load of tracking them as before (it sees
only a reference sample). What it cannot remove: a deflection that changes
faster than the loop answers (its bandwidth is below the joint feedback's,
``sqrt(kp)`` rad/s), the lag of the weld's own dynamics, and the sensor's noise
times ``K_P`` (README, "Compliant grasps").
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pinocchio as pin

from ..errors import InvalidValue
from ..keys import Key
from ..model.team import Team
from .state import ReferenceSample, TeamState

#: ``control.object_feedback`` values.
MODES = ("none", "pose")

#: The keys of a ``[control.object_feedback]`` table.
KEYS: dict[str, Key] = {
    "mode": Key("str", "pose", "\"pose\": the measured object pose corrects the arms' "
                "references (needs [sensors.object_pose]); \"none\": off"),
    "kp": Key("float", 0.5, "proportional gain K_P on the object's pose error [1]",
              nonnegative=True),
    "ki": Key("float", 5.0, "integral gain K_I [1/s]", nonnegative=True),
    "windup": Key("float", 0.05, "bound on each component of the integral term [m or rad]",
                  positive=True),
}

#: What each mode needs: sensors by ``[sensors.<name>]``.
REQUIRES = {"none": (), "pose": ("object_pose",)}


@dataclass(frozen=True)
class ObjectFeedbackParams:
    """``control.object_feedback`` as run.

    Attributes:
        mode: One of :data:`MODES`.
        kp: K_P [1], >= 0.
        ki: K_I [1/s], >= 0.
        windup: Bound on each component of ``z`` [m or rad], > 0.
    """

    mode: str = "none"
    kp: float = KEYS["kp"].default
    ki: float = KEYS["ki"].default
    windup: float = KEYS["windup"].default

    @property
    def active(self) -> bool:
        return self.mode != "none"

    @property
    def requires(self) -> tuple[str, ...]:
        """The sensors this mode reads."""
        return REQUIRES[self.mode]

    def as_dict(self) -> dict:
        return {"mode": self.mode, "kp": self.kp, "ki": self.ki, "windup": self.windup,
                "requires": list(self.requires)}


def check_mode(mode: object) -> str:
    """``mode`` if it is one of :data:`MODES`.

    Raises:
        InvalidValue: field ``control.object_feedback``.
    """
    if mode not in MODES:
        raise InvalidValue("control.object_feedback", mode, f"expected one of {MODES}")
    return str(mode)


class ObjectPoseFeedback:
    """The PI loop on the object's measured pose (module docstring).

    Args:
        team: The controller's team (grasps, task rows).
        params: Gains.
        control_dt: Control period [s] (the integral's step).
    """

    def __init__(self, team: Team, params: ObjectFeedbackParams, control_dt: float):
        self.team, self.params = team, params
        self.dt = float(control_dt)
        self.z = np.zeros(6)
        self.rows = team.rows
        self.corrections: list[np.ndarray] = []
        self.errors: list[np.ndarray] = []

    def begin(self) -> None:
        """Start recording a new run (the integral goes on: a settle hands it over)."""
        self.corrections, self.errors = [], []

    def correct(self, state: TeamState, sample: ReferenceSample, reference: pin.SE3,
                measured: pin.SE3) -> ReferenceSample:
        """The reference sample moved by the correction of this step.

        Args:
            state: The arms' measured state (its tool Jacobians are reused).
            sample: Each arm's joint reference now.
            reference: The object's reference pose now (world placement of O).
            measured: The object pose sensor's reading now.

        Returns:
            The corrected sample (new arrays; ``a`` unchanged).
        """
        p = self.params
        e = np.zeros(6)
        e[self.rows] = pin.log6(reference.actInv(measured)).vector[self.rows]
        self.z = np.clip(self.z + p.ki * e * self.dt, -p.windup, p.windup)
        u = p.kp * e + self.z
        rate = p.ki * e
        q, v = [], []
        for i, (arm, g) in enumerate(zip(self.team.arms, self.team.grasps)):
            J_pinv = np.linalg.pinv(state.task_jacobian(i))
            delta = -g.actInv(pin.Motion(u)).vector[self.rows]
            delta_rate = -g.actInv(pin.Motion(rate)).vector[self.rows]
            q.append(pin.integrate(arm.model, sample.q[i], J_pinv @ delta))
            v.append(sample.v[i] + J_pinv @ delta_rate)
        self.corrections.append(u)
        self.errors.append(e)
        return ReferenceSample(q, v, sample.a)

    def arrays(self, n: int) -> dict[str, np.ndarray]:
        """``object_feedback/correction`` u and ``/error`` e (measured), (n, 6)."""
        return {"object_feedback/correction": np.array(self.corrections[:n]).reshape(-1, 6),
                "object_feedback/error": np.array(self.errors[:n]).reshape(-1, 6)}

    def report(self) -> dict:
        """The summary's entry: the gains and the integral term at the end."""
        return {**self.params.as_dict(), "final_integral": [float(x) for x in self.z]}

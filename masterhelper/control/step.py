"""What one control step produces: each arm's torques and their diagnostics."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np


@dataclass
class ArmStep:
    """One arm's part of a control step. Torques in joint coordinates [N m].

    Attributes:
        tau: Applied torques, shape (nv,).
        required: Torques before clipping, ``tau_hat``, shape (nv,).
        zero_payload: The arm's own computed torque without payload or help, shape (nv,)
            (for the master: with the payload, i.e. ``tau_hat_1``).
        help: Torques added to take over the previous arm's deficit, shape (nv,).
        deficit: ``tau_hat - tau``, shape (nv,).
        wrench_missing: Wrench the arm could not apply at its tool, in T_i,
            task rows, shape (dim,) [N; N m].
        handed_on: That wrench at the next arm's tool, in T_i+1, shape (dim,).
        saturated: Joints at their limit (in limit coordinates), shape (nv,) bool.
        untransmitted: Part of the deficit the tool cannot pass on (redundant
            or singular arm), shape (nv,).
        condition: Condition number of the tool Jacobian's task rows.
    """

    tau: np.ndarray
    required: np.ndarray
    zero_payload: np.ndarray
    help: np.ndarray
    deficit: np.ndarray
    wrench_missing: np.ndarray
    handed_on: np.ndarray
    saturated: np.ndarray
    untransmitted: np.ndarray
    condition: float


@dataclass
class Step:
    """A control step's output.

    Attributes:
        arms: Per arm (cascade order), its :class:`ArmStep`.
        unmet: Joint torques no arm could supply, per arm, shape (nv_i,) each:
            the last arm's clipped deficit, any deficit that could not be
            transmitted, and (master-only) the master's dropped deficit.
        squeeze: With a commanded squeeze (``control.squeeze_N``), the model's tension
            of each virtual-linkage member under the applied torques (the plain
            pass's own, :meth:`Squeezing.own_wrenches`, plus what the squeeze added,
            :meth:`Squeezing.realized_squeeze`), shape (n_members,) [N]; None
            without one. The controller's account, not the plant's.
    """

    arms: list[ArmStep]
    unmet: list[np.ndarray] = field(default_factory=list)
    squeeze: np.ndarray | None = None

    @property
    def torques(self) -> list[np.ndarray]:
        """Applied joint torques per arm."""
        return [a.tau for a in self.arms]

    @property
    def unmet_norm(self) -> float:
        """Euclidean norm of all unmet torques [N m]."""
        return float(np.sqrt(sum(float(u @ u) for u in self.unmet)))

    @property
    def saturated(self) -> bool:
        """Whether any joint of any arm was clipped."""
        return any(bool(a.saturated.any()) for a in self.arms)


def condition_number(J: np.ndarray) -> float:
    """cond_2 of a Jacobian's task rows (``s_max / s_min``); inf if rank-deficient."""
    return singular_condition(np.linalg.svd(J, compute_uv=False))


def singular_condition(s: np.ndarray) -> float:
    """Condition number from singular values (largest first); inf if rank-deficient."""
    return float(s[0] / s[-1]) if s[-1] > 0 else np.inf

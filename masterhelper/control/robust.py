"""Robust variants of the cascade's feedback (Gao & Cheng 1991, Remark 3), and their registry.

A scenario's ``control.robust`` names a registered :class:`RobustVariant`
(:func:`register_robust`): it declares its ``[control.<name>]`` keys, the
allocators it applies to, how it builds the controller, and what it adds to a
run's summary and output files. Built in: ``"none"`` (the allocator as is),
``"sliding"`` and ``"adaptive"``.

Computed torque is exact only with an exact model. Two answers to a wrong one:

* :class:`SlidingFeedback` — a boundary-layer variable-structure term added to
  every arm's feedback reference, ``- k sat(s / phi)`` with the sliding
  variable ``s = (q̇ - q̇_d) + lambda (q ⊖ q_d)`` (Slotine & Li, *Applied
  Nonlinear Control*, 1991, ch. 7). It is a demand like any other: the master
  is still clipped and the helpers take what it cannot give.
* :class:`AdaptivePayload` — the master's payload model (its 10 inertial
  parameters) estimated online by a Slotine–Li style gradient update driven by
  the same sliding variable, with Pinocchio's joint-torque regressor
  (``pin.computeJointTorqueRegressor``). The estimate lives in log-Cholesky
  coordinates (``pin.LogCholeskyParameters``, Rucker & Wensing 2022), so every
  estimate is a physically consistent inertia (positive mass, positive
  definite pseudo-inertia) by construction, with no projection step.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from collections.abc import Sequence
from typing import ClassVar

import numpy as np
import pinocchio as pin

from ..errors import InvalidValue
from ..keys import Key
from ..model.team import Team
from ..registry import Registry
from .allocator import Allocator, make_controller
from .feedback import Feedback
from .state import ReferenceSample, TeamState
from .step import Step

#: Defaults of ``[control.sliding]``: gain k [rad/s^2], boundary layer phi [rad/s],
#: slope lambda [1/s] (measured on the bundled scenarios; README, "Robustness").
SLIDING_DEFAULTS = {"gain": 5.0, "boundary": 0.01, "slope": 20.0}

#: Defaults of ``[control.adaptive]``: adaptation gain gamma (on the log-Cholesky
#: coordinates) and the sliding slope lambda [1/s].
ADAPTIVE_DEFAULTS = {"gain": 2e-2, "slope": 20.0}


class SlidingFeedback(Feedback):
    """PD feedback plus a boundary-layer sliding term, per arm and joint.

    ``a_i = q̈_d - K_D ė - K_P e - k sat((ė + lambda e) / phi)`` with
    ``e = q ⊖ q_d``, ``ė = q̇ - q̇_d`` and ``sat`` the unit clip: a switching
    term of size k outside the layer ``|s| <= phi``, linear inside it (no
    chatter once the state is in the layer).

    Args:
        team: The team.
        kp: Position gains [1/s^2], a number or one per arm.
        kd: Velocity gains [1/s], a number or one per arm.
        gain: k [rad/s^2], >= 0.
        boundary: phi [rad/s], > 0.
        slope: lambda [1/s], >= 0.
    """

    name = "sliding"

    def __init__(self, team: Team, kp: float | Sequence[float] = 100.0,
                 kd: float | Sequence[float] = 20.0, *, gain: float = SLIDING_DEFAULTS["gain"],
                 boundary: float = SLIDING_DEFAULTS["boundary"],
                 slope: float = SLIDING_DEFAULTS["slope"]):
        super().__init__(team, kp, kd)
        self.gain = _number("control.sliding.gain", gain, minimum=0.0)
        self.boundary = _number("control.sliding.boundary", boundary, minimum=0.0, strict=True)
        self.slope = _number("control.sliding.slope", slope, minimum=0.0)

    def acceleration(self, i: int, q, v, q_d, v_d, a_d) -> np.ndarray:
        e = pin.difference(self.team.arms[i].model, q_d, q)
        de = v - v_d
        s = de + self.slope * e
        return a_d - self.kd[i] * de - self.kp[i] * e \
            - self.gain * np.clip(s / self.boundary, -1.0, 1.0)


class AdaptivePayload(Allocator):
    """A cascade allocator whose master's payload model adapts online.

    Each step, before the cascade runs, the master's payload parameters ``θ``
    (10 numbers: mass, first moment, rotational inertia, in the master's tool
    joint frame) move along ``-Γ Y^T s``: ``Y`` the columns of
    ``pin.computeJointTorqueRegressor`` at the master's feedback reference that
    belong to the joint carrying the payload, ``s = ė + lambda e`` the master's
    sliding variable. The update is taken in log-Cholesky coordinates ``η``
    (``θ = θ(η)``, ``η̇ = -γ (∂θ/∂η)^T Y^T s``), which keeps every estimate
    physically consistent. The master's augmented model then carries the
    estimate, and the cascade (clip, hand-on) runs as usual.

    The update pauses while the team cannot supply what it is asked (the last
    step left torque unmet, e.g. master-only with the master clipped): the
    tracking error then comes from the limits, not from the model, and adapting
    to it would inflate the estimate without bound.

    Args:
        inner: The cascade allocator (its reference implementation), whose
            ``master_model`` the estimate is written into.
        control_dt: Control period [s] (the update's step).
        gain: γ, > 0.
        slope: lambda [1/s], >= 0.

    Attributes:
        history: Per step, the estimate's ``[mass kg, com x, y, z m (in O)]``.
    """

    name = "adaptive"

    def __init__(self, inner, control_dt: float, *, gain: float = ADAPTIVE_DEFAULTS["gain"],
                 slope: float = ADAPTIVE_DEFAULTS["slope"]):
        if not hasattr(inner, "master_model"):
            raise InvalidValue("control.robust", "adaptive",
                               f"applies to the cascade allocators (master-helper, master-only),"
                               f" not {inner.name!r}")
        self.inner = inner
        self.team, self.feedback = inner.team, inner.feedback
        self.kp, self.kd = inner.kp, inner.kd
        self.dt = float(control_dt)
        self.gain = _number("control.adaptive.gain", gain, minimum=0.0, strict=True)
        self.slope = _number("control.adaptive.slope", slope, minimum=0.0)
        team, master = self.team, self.team.arms[0]
        self.joint = master.tool_joint_id
        joint_M_tool = master.model.frames[master.tool_frame_id].placement
        #: The object frame O in the tool joint's frame (fixed by the grasp).
        self.joint_M_object = joint_M_tool * team.grasps[0].inverse()
        self.link = pin.Inertia(master.model.inertias[self.joint])
        start = self.joint_M_object.act(team.payload.inertia)
        self.eta = _log_cholesky(start)
        self.model = inner.master_model
        self.data = self.model.createData()
        self.history: list[np.ndarray] = []
        #: Whether the last step left torque unmet (the next update is skipped).
        self.paused = False
        #: Steps at which the update was skipped.
        self.paused_steps = 0

    @property
    def allocator(self) -> str:
        return self.inner.allocator

    def retarget_squeeze(self, tensions: np.ndarray) -> None:
        """The inner cascade's squeeze (:meth:`Squeezing.retarget_squeeze`)."""
        self.inner.retarget_squeeze(tensions)

    def model_tensions(self) -> np.ndarray | None:
        """The inner cascade's (:meth:`Squeezing.model_tensions`)."""
        return self.inner.model_tensions()

    def payload_estimate(self) -> pin.Inertia:
        """The current estimate, expressed in the object frame O."""
        return self.joint_M_object.actInv(pin.LogCholeskyParameters(self.eta).toInertia())

    def allocate(self, state: TeamState, ref: ReferenceSample) -> Step:
        q, v = state.q[0], state.v[0]
        model = self.team.arms[0].model
        e = pin.difference(model, ref.q[0], q)
        s = (v - ref.v[0]) + self.slope * e
        a = self.feedback.acceleration(0, q, v, ref.q[0], ref.v[0], ref.a[0])
        if self.paused:
            self.paused_steps += 1
        else:
            Y = pin.computeJointTorqueRegressor(self.model, self.data, q, v, a)
            cols = slice(10 * (self.joint - 1), 10 * self.joint)
            lc = pin.LogCholeskyParameters(self.eta)
            self.eta = self.eta - self.dt * self.gain * (lc.calculateJacobian().T
                                                         @ (Y[:, cols].T @ s))
            self.model.inertias[self.joint] = self.link + pin.LogCholeskyParameters(
                self.eta).toInertia()
        estimate = self.payload_estimate()
        self.history.append(np.concatenate([[estimate.mass], estimate.lever]))
        step = self.inner.allocate(state, ref)
        scale = max(1.0, max(float(np.abs(a.required).max()) for a in step.arms))
        self.paused = step.unmet_norm > 1e-9 * scale
        return step


def _log_cholesky(inertia: pin.Inertia) -> np.ndarray:
    """Log-Cholesky coordinates of a physically consistent inertia (Rucker & Wensing 2022):
    the pseudo-inertia ``J = U U^T`` with U upper triangular, positive diagonal."""
    J = pin.PseudoInertia.FromInertia(inertia).toMatrix()
    # Upper-triangular U with J = U U^T: the Cholesky factor of the index-reversed J.
    P = np.eye(4)[::-1]
    U = P @ np.linalg.cholesky(P @ J @ P) @ P
    a = np.log(U[3, 3])
    d = np.log(np.diag(U)[:3] / U[3, 3])
    s12, s23, s13 = U[0, 1] / U[3, 3], U[1, 2] / U[3, 3], U[0, 2] / U[3, 3]
    t = U[:3, 3] / U[3, 3]
    return np.array([a, d[0], d[1], d[2], s12, s23, s13, t[0], t[1], t[2]])


def _number(field: str, value, *, minimum: float, strict: bool = False) -> float:
    try:
        x = float(value)
    except (TypeError, ValueError):
        raise InvalidValue(field, value, "expected a number") from None
    if not np.isfinite(x) or x < minimum or (strict and x == minimum):
        op = ">" if strict else ">="
        raise InvalidValue(field, value, f"expected a finite number {op} {minimum:g}")
    return x


# ------------------------------------------------------------------ registry
class RobustVariant(ABC):
    """One ``control.robust`` value: its keys, where it applies, how it builds.

    Subclasses registered with :func:`register_robust` set ``name``, ``summary``,
    ``KEYS`` (the ``[control.<name>]`` table; empty: no table) and
    ``ALLOCATORS`` (the allocators it applies to; None: every one), and
    implement :meth:`build`.
    """

    #: ``control.robust`` value.
    name: ClassVar[str] = ""
    #: One line for the README.
    summary: ClassVar[str] = ""
    #: Keys of its ``[control.<name>]`` table.
    KEYS: ClassVar[dict[str, Key]] = {}
    #: Allocators it applies to; None: every one. Others run without it
    #: (``compare``), and a scenario naming one of them with it is rejected.
    ALLOCATORS: ClassVar[tuple[str, ...] | None] = None

    @classmethod
    def applies_to(cls, allocator: str) -> bool:
        """Whether a run of ``allocator`` uses this variant (else it runs without one)."""
        return cls.ALLOCATORS is None or allocator in cls.ALLOCATORS

    @classmethod
    def not_applicable(cls, allocator: str) -> str:
        """Why a scenario may not pair this variant with ``allocator`` (one line)."""
        names = " or ".join(cls.ALLOCATORS or ())
        return f"{cls.name!r} applies to {names}, not allocator {allocator!r}"

    @classmethod
    @abstractmethod
    def build(cls, team: Team, allocator: str, kp: Sequence[float], kd: Sequence[float], *,
              control_dt: float, squeeze_N: Sequence[float] | None, options: dict,
              settings: dict) -> Allocator:
        """The controller: allocator ``allocator`` on ``team`` with this variant.

        Args:
            team: The nominal team (the controller's model).
            allocator: A registered allocator name.
            kp, kd: Gains per arm [1/s^2], [1/s].
            control_dt: Control period [s] (the squeeze's hold, an update's step).
            squeeze_N: The commanded squeeze per member [N], or None.
            options: The allocator's options.
            settings: This variant's ``[control.<name>]`` values (defaults filled in).
        """

    @classmethod
    def report(cls, controller: Allocator, true_team: Team, model_team: Team) -> dict:
        """Entries this variant adds to a run's summary (none by default)."""
        return {}

    @classmethod
    def figures(cls, controller: Allocator, t: np.ndarray, true_team: Team,
                title: str) -> dict[str, bytes]:
        """PNG files this variant adds to a run's outputs, by file name (none by default)."""
        return {}


#: ``control.robust`` when a scenario names none: the allocator as it is.
DEFAULT_VARIANT = "none"

#: Robust variants by ``control.robust`` value, in registration order.
ROBUST_VARIANTS: Registry[RobustVariant] = Registry("robust variant", "control.robust")


def register_robust(cls: type[RobustVariant]) -> type[RobustVariant]:
    """Class decorator: make ``cls`` available as ``control.robust = cls.name``.

    Raises:
        DuplicateName: another variant holds the name.
    """
    return ROBUST_VARIANTS.register(cls)


def robust_variant(name: str) -> type[RobustVariant]:
    """The variant registered as ``name``.

    Raises:
        InvalidValue: no such variant (field ``control.robust``, with close matches).
    """
    return ROBUST_VARIANTS.lookup(name)


@register_robust
class Plain(RobustVariant):
    """The allocator as it is: PD feedback on the nominal model."""

    name = DEFAULT_VARIANT
    summary = "the allocator's computed torque on the nominal model"

    @classmethod
    def build(cls, team, allocator, kp, kd, *, control_dt, squeeze_N, options, settings):
        return make_controller(team, allocator, kp, kd, squeeze_N=squeeze_N,
                               squeeze_hold=control_dt, **options)


@register_robust
class Sliding(RobustVariant):
    """:class:`SlidingFeedback` on every arm, whatever the allocator."""

    name = "sliding"
    summary = "boundary-layer variable structure on every arm, Remark 3"
    KEYS = {
        "gain": Key("float", SLIDING_DEFAULTS["gain"], "k of the term -k sat(s / phi) [rad/s^2]",
                    nonnegative=True),
        "boundary": Key("float", SLIDING_DEFAULTS["boundary"], "boundary layer phi [rad/s]",
                        positive=True),
        "slope": Key("float", SLIDING_DEFAULTS["slope"],
                     "lambda of s = (q̇ - q̇_d) + lambda (q ⊖ q_d) [1/s]", nonnegative=True),
    }

    @classmethod
    def build(cls, team, allocator, kp, kd, *, control_dt, squeeze_N, options, settings):
        feedback = SlidingFeedback(team, kp, kd, **settings)
        return make_controller(team, allocator, feedback=feedback, squeeze_N=squeeze_N,
                               squeeze_hold=control_dt, **options)


@register_robust
class Adaptive(RobustVariant):
    """:class:`AdaptivePayload` around a cascade allocator (its reference implementation)."""

    name = "adaptive"
    summary = "the master's payload estimated online; cascade allocators"
    KEYS = {
        "gain": Key("float", ADAPTIVE_DEFAULTS["gain"], "adaptation gain gamma (log-Cholesky "
                    "coordinates of the payload's inertia)", positive=True),
        "slope": Key("float", ADAPTIVE_DEFAULTS["slope"], "lambda of the sliding variable that "
                     "drives the update [1/s]", nonnegative=True),
    }
    #: Allocators with a master model to adapt.
    ALLOCATORS = ("master-helper", "master-only")

    @classmethod
    def not_applicable(cls, allocator: str) -> str:
        return (f"\"adaptive\" estimates the cascade master's payload; allocator {allocator!r} "
                "has no master model (use master-helper or master-only, or robust = "
                "\"sliding\")")

    @classmethod
    def build(cls, team, allocator, kp, kd, *, control_dt, squeeze_N, options, settings):
        inner = make_controller(team, allocator, kp, kd, squeeze_N=squeeze_N,
                                squeeze_hold=control_dt, **{**options, "reference": True})
        return AdaptivePayload(inner, control_dt, **settings)

    @classmethod
    def report(cls, controller, true_team, model_team):
        est, true = controller.payload_estimate(), true_team.payload
        return {"payload_estimate": {
            "mass_kg": float(est.mass), "com_m": [float(x) for x in est.lever],
            "rotational_inertia_kgm2": [[float(x) for x in row] for row in est.inertia],
            "true_mass_kg": float(true.mass), "true_com_m": [float(x) for x in true.com],
            "model_mass_kg": float(model_team.payload.mass),
            "mass_error_percent": float(100 * (est.mass - true.mass) / true.mass)}}

    @classmethod
    def figures(cls, controller, t, true_team, title):
        if not controller.history:
            return {}
        return {"payload_estimate.png": estimate_figure(t, controller.history,
                                                        true_team.payload, title=title)}


def estimate_figure(t: np.ndarray, history: list, true_payload, *, title: str = "") -> bytes:
    """The adaptive payload estimate over time next to the true value, as PNG bytes.

    Args:
        t: Log times, shape (N,) [s].
        history: Per control step, ``[mass kg, com x, y, z m]`` of the estimate (in O).
        true_payload: The plant's payload (``mass``, ``com``).
        title: Prefix of the figure's title.
    """
    from ..figures import column, finish_time_axis, note, png_bytes, titled

    H = np.asarray(history, dtype=float)[: len(t)]
    tt = t[: len(H)]
    fig, axes = column(2, row_height=2.2)
    axes[0].plot(tt, H[:, 0], color="C0", lw=1.5, label="estimate")
    axes[0].axhline(true_payload.mass, color="k", ls="--", lw=1, label="true (plant)")
    axes[0].set_ylabel("mass [kg]")
    axes[0].legend(fontsize=8, loc="lower right")
    note(axes[0], f"end: {H[-1, 0]:.3g} kg, true {true_payload.mass:.3g} kg "
                  f"({100 * (H[-1, 0] / true_payload.mass - 1):+.1f} %)")
    for k, axis in enumerate("xyz"):
        axes[1].plot(tt, 1e3 * H[:, 1 + k], color=f"C{k + 1}", lw=1.2, label=f"com {axis}")
        axes[1].axhline(1e3 * true_payload.com[k], color=f"C{k + 1}", ls="--", lw=0.8)
    axes[1].set_ylabel("centre of mass in O [mm]")
    axes[1].legend(fontsize=8, loc="lower right", ncol=3)
    finish_time_axis(axes, tt)
    fig.suptitle(titled(title.strip(), "adaptive payload estimate (dashed: true)"))
    return png_bytes(fig)

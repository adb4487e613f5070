"""``control.time_scaling``: its modes, the keys of a ``[control.time_scaling]`` table,
and the settings as run (:class:`TimeScalingParams`) of the online time scaling of
:mod:`masterhelper.control.time_scaling`."""

from __future__ import annotations

from dataclasses import dataclass

from ..errors import InvalidValue
from ..keys import Key

#: ``control.time_scaling`` modes.
MODES = ("none", "online")

#: The keys of a ``[control.time_scaling]`` table.
KEYS: dict[str, Key] = {
    "mode": Key("str", "online", "\"online\": the path parameter's acceleration is chosen "
                "each control step within what the team can give; \"none\": the "
                "scenario's timing as planned"),
    "kp": Key("float", 400.0, "gain on the path parameter's lag s_n - s [1/s^2] (default: "
              "20 rad/s, critically damped with kd)", nonnegative=True),
    "kd": Key("float", 40.0, "gain on its rate's lag ṡ_n - ṡ [1/s]", nonnegative=True),
    "margin": Key("float", 0.05, "fraction of every torque and joint velocity limit kept "
                  "free for the joint feedback terms when choosing s̈ and ṡ [1], in [0, 1)",
                  nonnegative=True),
    "max_delay_s": Key("float", None, "longest the run may go on past the nominal end to "
                       "arrive [s] (default: 3 x trajectory.duration)", positive=True),
}


@dataclass(frozen=True)
class TimeScalingParams:
    """``control.time_scaling`` as run (:data:`KEYS`).

    Attributes:
        mode: One of :data:`MODES`.
        kp: Gain on ``s_n - s`` [1/s^2].
        kd: Gain on ``ṡ_n - ṡ`` [1/s].
        margin: Fraction of each torque limit kept free [1], in [0, 1).
        max_delay_s: Longest run past the nominal end [s]; None: 3 x the duration.
    """

    mode: str = "none"
    kp: float = KEYS["kp"].default
    kd: float = KEYS["kd"].default
    margin: float = KEYS["margin"].default
    max_delay_s: float | None = None

    @property
    def active(self) -> bool:
        return self.mode != "none"

    def delay_cap(self, duration: float) -> float:
        """:attr:`max_delay_s`, or its default for a motion of ``duration`` [s]."""
        return self.max_delay_s if self.max_delay_s is not None else 3.0 * float(duration)

    def as_dict(self) -> dict:
        return {"mode": self.mode, "kp": self.kp, "kd": self.kd, "margin": self.margin,
                "max_delay_s": self.max_delay_s}


def check_params(spec: dict) -> TimeScalingParams:
    """The table's values (:data:`KEYS`, defaults filled) as :class:`TimeScalingParams`.

    Raises:
        InvalidValue: a mode not in :data:`MODES` (field ``control.time_scaling``), or a
            margin not below 1 (``control.time_scaling.margin``).
    """
    if spec["mode"] not in MODES:
        raise InvalidValue("control.time_scaling", spec["mode"], f"expected one of {MODES}")
    if not spec["margin"] < 1.0:
        raise InvalidValue("control.time_scaling.margin", spec["margin"],
                           "must be below 1 (a fraction of the limits kept free)")
    return TimeScalingParams(**spec)

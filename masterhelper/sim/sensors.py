"""Sensors beyond the joints: the object's pose and the wrist wrenches, and their registry.

A scenario's ``[sensors]`` table holds one table per sensor it has
(``[sensors.object_pose]``, ``[sensors.wrist_ft]``); a sensor that is absent is
not there, and nothing may read it (a feedback that needs it fails at load
time). Each sensor states its noise (standard deviations), its rate (the
control rate by default; a divisor of it, the last reading held in between)
and its seed (the plant's, ``plant.seed``, by default; each sensor draws from
its own stream of it).

The simulator reads every sensor once per control step, at the instant the
joints are measured (:meth:`SensorSuite.read`); the run's log keeps each
reading next to the truth it was taken from (``sensor/<name>/reading``,
``sensor/<name>/true``). Sensors are registered by name
(:func:`register_sensor`, :data:`SENSORS`); the built-in ones are in
:mod:`masterhelper.sim.sensor_models`.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from typing import ClassVar

import numpy as np

from ..errors import InvalidValue
from ..keys import Key
from ..model.team import Team
from ..registry import Registry
from .plant import Plant

#: Keys every sensor has, besides its noise.
COMMON_KEYS: dict[str, Key] = {
    "rate_hz": Key("float", None, "sampling rate [Hz], a divisor of control.rate_hz (the "
                   "last reading is held in between); the control rate if absent",
                   positive=True),
    "seed": Key("int", None, "seed of its noise (its own stream); plant.seed if absent",
                nonnegative=True),
}


class SensorModel(ABC):
    """One sensor: what it measures on the plant, its noise, rate and seed.

    Subclasses registered with :func:`register_sensor` set ``name``, ``summary``,
    ``STREAM`` (a number of its own, so that sensors with one seed draw
    independent noise) and ``KEYS`` (their noise keys; :data:`COMMON_KEYS` are
    added), and implement :meth:`truth`, :meth:`perturb`, :meth:`as_row` and
    :meth:`noise_report`.

    Args:
        team: The team the controller models (rows and arm order).
        options: Its ``[sensors.<name>]`` values, checked (defaults filled).
        control_dt: Control period [s].
        seed: The seed to use when the table sets none (the plant's).
    """

    name: ClassVar[str] = ""
    summary: ClassVar[str] = ""
    STREAM: ClassVar[int] = 0
    KEYS: ClassVar[dict[str, Key]] = {}

    def __init__(self, team: Team, options: dict, control_dt: float, seed: int):
        self.team = team
        self.options = {k: options.get(k, spec.default) for k, spec in self.keys().items()}
        self.period = self.period_steps(self.options, control_dt)
        self.rate_hz = 1.0 / (self.period * control_dt)
        self.seed = int(seed if self.options["seed"] is None else self.options["seed"])
        self.rng = np.random.default_rng([self.seed, self.STREAM])
        self.calls = 0
        self.held = None
        self.readings: list = []
        self.truths: list = []

    @classmethod
    def keys(cls) -> dict[str, Key]:
        """Its ``[sensors.<name>]`` keys: the noise keys, then :data:`COMMON_KEYS`."""
        return {**cls.KEYS, **COMMON_KEYS}

    @classmethod
    def period_steps(cls, options: dict, control_dt: float) -> int:
        """Control periods between two samples (1 at the control rate).

        Raises:
            InvalidValue: a rate above the control rate or not dividing it.
        """
        rate = options.get("rate_hz")
        if rate is None:
            return 1
        ratio = 1.0 / (control_dt * rate)
        if ratio < 1 - 1e-9 or abs(ratio - round(ratio)) > 1e-6:
            raise InvalidValue(f"sensors.{cls.name}.rate_hz", rate,
                               f"must divide the control rate {1.0 / control_dt:g} Hz")
        return int(round(ratio))

    def check_plant(self, plant: Plant) -> None:
        """Raise if ``plant`` cannot carry this sensor (none by default)."""
        return None

    @abstractmethod
    def truth(self, plant: Plant):
        """The quantity measured, exactly, now."""

    @abstractmethod
    def perturb(self, value):
        """``value`` with this sensor's noise (the value itself when noise-free)."""

    @abstractmethod
    def as_row(self, value) -> np.ndarray:
        """A reading or truth as one row of the log."""

    @abstractmethod
    def noise_report(self, readings: np.ndarray, truths: np.ndarray) -> dict:
        """The stated noise and the noise measured on these rows, for the summary."""

    def begin(self) -> None:
        """Start recording a new run (the held reading and the noise stream go on)."""
        self.readings, self.truths = [], []

    def read(self, plant: Plant):
        """Sample the plant (at this sensor's rate; the last sample held between) and
        return the reading; the reading and the truth are recorded."""
        if self.held is None or self.calls % self.period == 0:
            value = self.truth(plant)
            self.held = (self.perturb(value), value)
        self.calls += 1
        reading, value = self.held
        self.readings.append(self.as_row(reading))
        self.truths.append(self.as_row(value))
        return reading

    def arrays(self, n: int) -> dict[str, np.ndarray]:
        """The first ``n`` recorded rows: ``sensor/<name>/reading`` and ``/true``."""
        empty = np.zeros((0,))
        return {f"sensor/{self.name}/reading": np.array(self.readings[:n]) if n else empty,
                f"sensor/{self.name}/true": np.array(self.truths[:n]) if n else empty}

    def report(self, n: int) -> dict:
        """The summary's entry: rate, seed, the stated and the measured noise."""
        out = {"rate_hz": self.rate_hz, "seed": self.seed}
        if n:
            out.update(self.noise_report(np.array(self.readings[:n]),
                                         np.array(self.truths[:n])))
        return out


#: Sensors by ``[sensors.<name>]``, in registration order.
SENSORS: Registry[SensorModel] = Registry("sensor", "sensors")


def register_sensor(cls: type[SensorModel]) -> type[SensorModel]:
    """Class decorator: make ``cls`` available as ``[sensors.<cls.name>]``.

    Raises:
        DuplicateName: another sensor holds the name.
    """
    return SENSORS.register(cls)


class SensorSuite:
    """The scenario's sensors, read together once per control step.

    Args:
        sensors: The sensors by name.
    """

    def __init__(self, sensors: dict[str, SensorModel]):
        self.sensors = dict(sensors)

    def __contains__(self, name: str) -> bool:
        return name in self.sensors

    def check_plant(self, plant: Plant) -> None:
        """Raise if the plant cannot carry one of the sensors."""
        for s in self.sensors.values():
            s.check_plant(plant)

    def begin(self) -> None:
        """Start recording a new run."""
        for s in self.sensors.values():
            s.begin()

    def read(self, plant: Plant) -> dict:
        """Every sensor's reading now, by name."""
        return {name: s.read(plant) for name, s in self.sensors.items()}

    def arrays(self, n: int) -> dict[str, np.ndarray]:
        """Every sensor's first ``n`` readings and truths (:meth:`SensorModel.arrays`)."""
        out = {}
        for s in self.sensors.values():
            out.update(s.arrays(n))
        return out

    def report(self, n: int) -> dict:
        """The summary's ``sensors`` entry, by sensor name."""
        return {name: s.report(n) for name, s in self.sensors.items()}


def make_sensors(team: Team, specs: dict[str, dict], control_dt: float,
                 seed: int) -> SensorSuite | None:
    """The sensors a scenario's ``[sensors]`` names (None if it names none).

    Args:
        team: The controller's team.
        specs: Per sensor name, its checked options.
        control_dt: Control period [s].
        seed: The plant's seed (the default of every sensor's).
    """
    if not specs:
        return None
    return SensorSuite({name: SENSORS.lookup(name)(team, opts, control_dt, seed)
                        for name, opts in specs.items()})

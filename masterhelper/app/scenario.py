"""Scenario files: TOML → a validated team, reference motion and run settings.

Everything is checked before anything runs. A bad file raises one
:class:`ScenarioError` naming the file, the key and the bad value. The keys,
their types, units and defaults are declared once (:mod:`.schema` and each
registered extension's own keys), which the README documents key by key.

The checks live in :mod:`.scenario_build` (section by section; the arms in
:mod:`.scenario_arms`, typed access in :mod:`.checker`); this module holds the
:class:`Scenario` and finds and reads the file.
"""

from __future__ import annotations

import copy
import json
import math
import os
import re
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

try:
    import tomllib
except ModuleNotFoundError:  # Python 3.10
    import tomli as tomllib  # type: ignore[no-redef]

from ..control.object_feedback import ObjectFeedbackParams
from ..control.robust import DEFAULT_VARIANT
from ..control.squeeze_feedback import SqueezeFeedbackParams
from ..control.time_scaling_params import TimeScalingParams
from ..errors import ScenarioError, close_matches
from ..model.team import Team
from ..motion.trajectories import Trajectory
from ..sim.plants import PlantParams
from ..sim.settle import SettleParams
from .bundled import bundled_scenarios, scenarios_dir
from .checker import short
from .scenario_build import Builder


@dataclass
class Scenario:
    """A validated scenario.

    Attributes:
        path: The file.
        name: Scenario name.
        description: One line.
        team: The team (arms in cascade order).
        trajectory: The object's desired motion.
        allocator: Load-sharing method.
        kp, kd: Gains per arm (cascade order).
        control_dt: Control period [s].
        sim_dt: Simulation step [s].
        duration: Simulated time [s].
        baumgarte: Constraint stabilisation gains.
        max_residual: Tool-grasp gap that stops a run [m].
        output_dir: Output folder, or None for runs/<name>.
        plots, replay: What `run` writes.
        options: Allocator options by allocator name (``[control.options.<name>]``).
        plant: The simulated world where it differs from the model (``[plant]``).
        robust: ``control.robust``: a registered robust variant's name.
        robust_options: That variant's settings (its ``[control.<name>]`` table).
        order_auto: ``control.order = "auto"``: the team is in file order here; the
            runner reorders it (:func:`masterhelper.app.order.resolve_order`) before it runs.
        squeeze_N: ``control.squeeze_N`` as one tension per linkage member [N], or None.
        sensors: ``[sensors]``: per sensor present, its values (defaults filled).
        object_feedback: ``control.object_feedback`` (mode ``"none"``: off).
        squeeze_feedback: ``control.squeeze_feedback`` and its gains (inactive: off).
        time_scaling: ``control.time_scaling`` (mode ``"none"``: off).
        settle: The settle's ``[simulation]`` keys (:mod:`masterhelper.sim.settle`).
        on_violation: ``limits.on_violation``: "report" or "stop".
        tolerance_m: ``tracking.tolerance_m``, the object error a followed run stays within [m].
        unmet_tolerance_Nm: ``tracking.unmet_tolerance_Nm`` [N m].
        timing: ``trajectory.timing``: "fastest" (``run`` and ``check`` retime the path
            first, :func:`masterhelper.app.retime.fastest_scenario`) or the type's own.
        duration_given: ``simulation.duration`` is set (else it follows the trajectory's).
        overrides: The ``--set`` overrides applied to the file (dotted key -> value).
        raw: The parsed TOML (overrides applied).
    """

    path: Path
    name: str
    description: str
    team: Team
    trajectory: Trajectory
    allocator: str
    kp: list[float]
    kd: list[float]
    control_dt: float
    sim_dt: float
    duration: float
    baumgarte: tuple[float, float]
    max_residual: float
    output_dir: str | None
    plots: bool
    replay: bool
    options: dict = field(default_factory=dict)
    plant: PlantParams = field(default_factory=PlantParams)
    robust: str = DEFAULT_VARIANT
    robust_options: dict = field(default_factory=dict)
    order_auto: bool = False
    squeeze_N: list[float] | None = None
    sensors: dict = field(default_factory=dict)
    object_feedback: ObjectFeedbackParams = field(default_factory=ObjectFeedbackParams)
    squeeze_feedback: SqueezeFeedbackParams = field(default_factory=SqueezeFeedbackParams)
    time_scaling: TimeScalingParams = field(default_factory=TimeScalingParams)
    settle: SettleParams = field(default_factory=SettleParams)
    on_violation: str = "report"
    tolerance_m: float = 0.01
    unmet_tolerance_Nm: float = 1e-6
    timing: str = "auto"
    duration_given: bool = False
    overrides: dict = field(default_factory=dict)
    raw: dict = field(repr=False, default_factory=dict)

    def allocator_options(self, allocator: str) -> dict:
        """The scenario's options for ``allocator`` (empty if it sets none)."""
        return dict(self.options.get(allocator, {}))

    def sample_times(self) -> np.ndarray:
        """Control instants from 0 to the duration, shape (N,) [s]."""
        n = int(math.floor(self.duration / self.control_dt + 1e-9))
        return np.arange(n + 1) * self.control_dt


# --------------------------------------------------------------- loading
def bundled() -> list[Path]:
    """The scenario files shipped with the package."""
    return bundled_scenarios()


def resolve(path: str | os.PathLike) -> Path:
    """A scenario path, or a name: ``NAME.toml`` in the working directory first, then
    the bundled scenario of that name (``paper_planar``)."""
    p = Path(path)
    if p.is_file():
        return p
    local = p.with_name(p.name + ".toml")
    if p.suffix != ".toml" and local.is_file():
        return local
    bundled_dir = scenarios_dir()
    for cand in (bundled_dir / p, bundled_dir / f"{p}.toml", bundled_dir / p.name):
        if cand.is_file():
            return cand
    names = [b.stem for b in bundled()]
    hint = close_matches(p.stem, names)
    extra = f"; did you mean {hint[0]!r}?" if hint else (f"; bundled: {', '.join(names)}"
                                                         if names else "")
    raise ScenarioError(str(p), "", f"file not found{extra}")


def load(path: str | os.PathLike, overrides: dict[str, object] | None = None) -> Scenario:
    """Read and validate a scenario file.

    Args:
        path: TOML file (or a bundled scenario's name), or a run's ``summary.json``
            (the resolved scenario it holds, :func:`load_resolved`).
        overrides: Dotted keys to set before validation, e.g. ``{"ring.m": 4}``.

    Raises:
        ScenarioError: anything wrong, in one line naming file, key and value.
    """
    path = resolve(path)
    try:
        data = path.read_bytes()
    except OSError as exc:
        raise ScenarioError(str(path), "", f"cannot read: {exc.strerror}") from None
    if path.suffix == ".json":  # a run's summary.json: the scenario it ran, resolved
        return load_resolved(_resolved_of(path, data), overrides, origin=path)
    try:
        raw = tomllib.loads(data.decode("utf-8"))
    except UnicodeDecodeError as exc:
        line = data.count(b"\n", 0, exc.start) + 1
        raise ScenarioError(str(path), "", f"not UTF-8 text: byte 0x{data[exc.start]:02x} "
                            f"at line {line}") from None
    except tomllib.TOMLDecodeError as exc:
        raise ScenarioError(str(path), "", f"TOML syntax error: {exc}"
                            f"{_quote_line(data, str(exc))}") from None
    for dotted, value in (overrides or {}).items():
        _set_dotted(raw, dotted, value, path)
    return Scenario(**Builder(path, raw).build(), overrides=dict(overrides or {}))


def load_resolved(resolved: dict, overrides: dict[str, object] | None = None, *,
                  origin: str | os.PathLike = "<resolved scenario>") -> Scenario:
    """A scenario from its resolved form (``summary.json`` ``provenance.scenario``).

    Args:
        resolved: Every key's value, as :func:`masterhelper.app.provenance.resolved_scenario`
            gives it (robot paths absolute).
        overrides: More dotted keys to set.
        origin: Where it came from, for messages.
    """
    path = Path(origin)
    if not isinstance(resolved, dict):
        raise ScenarioError(str(path), "", "a resolved scenario is a table, got "
                            f"{type(resolved).__name__}")
    raw = copy.deepcopy(resolved)
    for dotted, value in (overrides or {}).items():
        _set_dotted(raw, dotted, value, path)
    return Scenario(**Builder(path, raw).build(), overrides=dict(overrides or {}))


def _resolved_of(path: Path, data: bytes) -> dict:
    """The resolved scenario a summary.json holds."""
    try:
        resolved = json.loads(data.decode("utf-8"))["provenance"]["scenario"]
    except (ValueError, KeyError, TypeError):
        raise ScenarioError(str(path), "provenance.scenario", "not a summary.json holding its "
                            "resolved scenario (written by `masterhelper run`)") from None
    return resolved


def _quote_line(data: bytes, message: str) -> str:
    """The offending line of a TOML syntax error, quoted (the message gives its number)."""
    found = re.search(r"at line (\d+)", message)
    lines = data.decode("utf-8").splitlines()
    if not found or not 0 < int(found.group(1)) <= len(lines):
        return ""
    return f": {lines[int(found.group(1)) - 1].strip()[:80]!r}"


def _set_dotted(raw: dict, dotted: str, value, path: Path) -> None:
    parts = dotted.split(".")
    node = raw
    for i, p in enumerate(parts[:-1]):
        node = node.setdefault(p, {})
        if not isinstance(node, dict):
            inside = ".".join(parts[:i + 1])
            raise ScenarioError(str(path), dotted, f"cannot override inside a non-table: "
                                f"{inside} = {short(node)}")
    node[parts[-1]] = value

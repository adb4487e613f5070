"""What produced a result: the resolved scenario, the command line, the package versions.

``summary.json`` ``provenance`` holds them. The resolved scenario is the
scenario file with the overrides applied and every default written out (the
simulated duration, the Baumgarte gains, the payload mass, robot paths made
absolute), so that :func:`masterhelper.app.scenario.load_resolved` (or
``masterhelper run runs/X/summary.json``) runs the same scenario again.
"""

from __future__ import annotations

import copy
import os
import platform
import shlex
import sys
from collections.abc import Sequence
from importlib import metadata

from .. import __version__
from ..motion.trajectories import TRAJECTORIES
from .scenario import Scenario
from .schema import schema

#: Distributions whose versions a result records.
PACKAGES = ("pin", "numpy", "mujoco", "proxsuite", "meshcat", "example-robot-data",
            "matplotlib", "dask", "distributed", "toppra")

#: Sections whose keys are filled with their defaults.
_SECTIONS = ("world", "control", "simulation", "plant", "output", "limits", "tracking")


def package_versions() -> dict:
    """``{"masterhelper", "python", "platform", <distribution>: version or None}``."""
    out = {"masterhelper": __version__, "python": platform.python_version(),
           "platform": platform.platform()}
    for dist in PACKAGES:
        try:
            out[dist] = metadata.version(dist)
        except metadata.PackageNotFoundError:
            out[dist] = None
    return out


def command_line(argv: Sequence[str] | None = None) -> str:
    """The command line as a shell would read it (``masterhelper`` and its arguments;
    this process's own arguments if ``argv`` is None)."""
    args = list(sys.argv[1:] if argv is None else argv)
    return shlex.join(["masterhelper", *args])


def _fill(table: dict, keys: dict) -> None:
    for key, spec in keys.items():
        if key not in table and spec.default is not None and spec.kind != "table":
            table[key] = copy.deepcopy(spec.default)


def _absolute_robot(table: dict, scenario: Scenario) -> None:
    robot = table.get("robot")
    if isinstance(robot, str) and (robot.endswith(".urdf") or "/" in robot or os.sep in robot):
        table["robot"] = str((scenario.path.parent / robot).resolve())


def resolved_scenario(scenario: Scenario) -> dict:
    """The scenario as a table holding every value it ran with (overrides applied,
    defaults written out, robot paths absolute); loadable by ``load_resolved``."""
    sections = schema()  # the registries as they are now
    raw = copy.deepcopy(scenario.raw)
    raw["name"] = scenario.name
    raw.setdefault("description", scenario.description)
    for section in _SECTIONS:
        _fill(raw.setdefault(section, {}), sections[section])
    variant = f"control.{scenario.robust}"
    if variant in sections:  # the chosen robust variant's own table
        _fill(raw["control"].setdefault(scenario.robust, {}), sections[variant])
    engine = f"plant.{scenario.plant.engine}"
    if engine in sections:  # the chosen engine's own table
        _fill(raw["plant"].setdefault(scenario.plant.engine, {}), sections[engine])
    simulation = raw["simulation"]
    simulation.setdefault("duration", float(scenario.duration))
    simulation.setdefault("baumgarte", [float(x) for x in scenario.baumgarte])
    if "arms" in raw:
        for arm in raw["arms"]:
            _fill(arm, sections["arms"])
            _absolute_robot(arm, scenario)
    if "ring" in raw:
        _fill(raw["ring"], sections["ring"])
        _absolute_robot(raw["ring"], scenario)
    trajectory = raw["trajectory"]
    kind = trajectory.get("type")
    if kind in TRAJECTORIES:
        _fill(trajectory, TRAJECTORIES[kind].schema())
    return raw


def provenance(scenario: Scenario, command: str | None = None) -> dict:
    """The summary's ``provenance``: ``{"command", "scenario_file", "overrides",
    "scenario" (resolved), "versions"}``."""
    return {"command": command if command is not None else command_line(),
            "scenario_file": str(scenario.path.resolve()),
            "overrides": copy.deepcopy(scenario.overrides),
            "scenario": resolved_scenario(scenario),
            "versions": package_versions()}

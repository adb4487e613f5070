"""The scenarios and robots shipped with the package, found with importlib.resources.

In the source tree they live at the top of the repository (``scenarios/``,
``robots/``); the build maps them into the package as
``masterhelper.scenarios`` and ``masterhelper.robots``, so an installed wheel
finds them the same way, from any working directory. A source checkout used
without installing (``PYTHONPATH=.``) finds them at the top of the tree.
"""

from __future__ import annotations

from importlib import resources
from pathlib import Path

#: The repository's top folder, when the package is used from a source checkout.
SOURCE_TREE = Path(__file__).resolve().parents[2]


def _data_dir(name: str) -> Path:
    try:
        return Path(str(resources.files(f"masterhelper.{name}")))
    except ModuleNotFoundError:  # not installed: the source tree's top-level folder
        return SOURCE_TREE / name


def scenarios_dir() -> Path:
    """The folder of the bundled scenario files."""
    return _data_dir("scenarios")


def robots_dir() -> Path:
    """The folder of the bundled robot files (URDFs)."""
    return _data_dir("robots")


def bundled_scenarios() -> list[Path]:
    """The bundled scenario files, sorted by name."""
    return sorted(scenarios_dir().glob("*.toml"))

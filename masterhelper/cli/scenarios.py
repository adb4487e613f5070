"""``masterhelper scenarios``: the bundled scenarios, one line each."""

from __future__ import annotations

import argparse

try:
    import tomllib
except ModuleNotFoundError:  # Python 3.10
    import tomli as tomllib  # type: ignore[no-redef]

from ..app.scenario import bundled
from .common import EXIT_OK

HELP = "list the bundled scenarios"


def add_parser(sub) -> argparse.ArgumentParser:
    return sub.add_parser("scenarios", help=HELP, description=HELP)


def run(args: argparse.Namespace) -> int:
    for path in bundled():
        try:
            desc = tomllib.loads(path.read_text()).get("description", "")
        except (OSError, tomllib.TOMLDecodeError):
            desc = "(unreadable)"
        print(f"{path.stem:<28} {desc}")
    return EXIT_OK

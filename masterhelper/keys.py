"""Declared keys: what an extension (plant engine, robust variant, trajectory type)
or a scenario section accepts, with its type, default and meaning.

The scenario loader checks tables against these declarations and the README's
scenario tables are generated from them (``python -m masterhelper.app.schema``).
"""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class Key:
    """One scenario key: its type, default and meaning (for docs and checks).

    Attributes:
        kind: One of "str", "float", "int", "bool", "vec3", "floats", "placement",
            "table", "any".
        default: Its value when absent (None: no value).
        doc: One line for the README, units in brackets.
        required: Absent is an error.
        positive: A number that must be > 0.
        nonnegative: A number that must be >= 0.
    """

    kind: str
    default: object = None
    doc: str = ""
    required: bool = False
    positive: bool = False
    nonnegative: bool = False

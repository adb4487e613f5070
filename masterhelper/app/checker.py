r"""Typed access to a parsed TOML table: values checked against declared :class:`Key`\ s,
every failure one :class:`ScenarioError` naming the file, the key and the bad value."""

from __future__ import annotations

import math
from collections.abc import Callable
from pathlib import Path

import numpy as np
import pinocchio as pin

from ..errors import InvalidValue, MasterHelperError, ScenarioError, close_matches
from ..keys import Key
from ..model.team import check_placement


class TableChecker:
    """Checks tables of one scenario file against declared keys.

    Args:
        path: The file (named in every error).
        raw: Its parsed TOML.
    """

    def __init__(self, path: Path, raw: dict):
        self.path, self.raw = path, raw

    def fail(self, key: str, reason: str):
        raise ScenarioError(str(self.path), key, reason)

    # ---------------------------------------------------------- typed access
    def section(self, table: dict, schema: dict[str, Key], where: str, what: str = "") -> dict:
        """Known keys with defaults filled in; unknown or missing keys fail.

        Args:
            table: The table as parsed.
            schema: Its keys.
            where: Its dotted key ("" at the top level).
            what: What the table is, for the messages (e.g. "a sinusoid").
        """
        of = f" for {what}" if what else ""
        if not isinstance(table, dict):
            self.fail(where, f"expected a table, got {type_name(table)}")
        for key in table:
            if key not in schema:
                hint = close_matches(key, schema)
                sug = f"; did you mean {hint[0]!r}?" if hint else \
                    f"; known keys: {', '.join(schema)}"
                self.fail(join_key(where, key), f"unknown key{of}{sug}")
        out = {}
        for key, spec in schema.items():
            k = join_key(where, key)
            if key not in table:
                if spec.required:
                    self.fail(k, f"missing required key{of}")
                out[key] = spec.default
                continue
            out[key] = self.value(table[key], spec, k)
        return out

    def mode_or_table(self, value, schema: dict[str, Key], where: str) -> tuple[dict, str]:
        """A key that is a mode, or a table of ``mode`` and settings (e.g.
        ``control.object_feedback``): its values with defaults filled in, and the
        dotted key that names the mode in messages."""
        if isinstance(value, dict):
            return self.section(value, schema, where), f"{where}.mode"
        spec = {k: key.default for k, key in schema.items()}
        spec["mode"] = value
        return spec, where

    def value(self, value, spec: Key, key: str):
        kind = spec.kind
        if kind == "str":
            if not isinstance(value, str):
                self.fail(key, f"expected a string, got {value!r}")
            return value
        if kind == "bool":
            if not isinstance(value, bool):
                self.fail(key, f"expected true or false, got {value!r}")
            return value
        if kind == "int":
            if isinstance(value, bool) or not isinstance(value, int):
                self.fail(key, f"expected an integer, got {value!r}")
            if spec.positive and value <= 0:
                self.fail(key, f"must be > 0, got {value!r}")
            if spec.nonnegative and value < 0:
                self.fail(key, f"must be >= 0, got {value!r}")
            return value
        if kind == "float":
            x = self.number(value, key)
            if spec.positive and not x > 0:
                self.fail(key, f"must be > 0, got {value!r}")
            if spec.nonnegative and not x >= 0:
                self.fail(key, f"must be >= 0, got {value!r}")
            return x
        if kind in ("vec3", "floats"):
            arr = self.numbers(value, key)
            if kind == "vec3" and len(arr) != 3:
                self.fail(key, f"expected 3 numbers, got {len(arr)}: {value!r}")
            return arr
        if kind == "placement":
            return self.placement(value, key)
        if kind == "table":
            if not isinstance(value, (dict, list)):
                self.fail(key, f"expected a table, got {value!r}")
            return value
        return value

    def number(self, value, key: str) -> float:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            self.fail(key, f"expected a number, got {value!r}")
        x = float(value)
        if not math.isfinite(x):
            self.fail(key, f"must be finite, got {value!r}")
        return x

    def numbers(self, value, key: str) -> list[float]:
        if not isinstance(value, list):
            self.fail(key, f"expected a list of numbers, got {value!r}")
        return [self.number(x, f"{key}[{i}]") for i, x in enumerate(value)]

    def placement(self, value, key: str) -> pin.SE3:
        spec = {"xyz": Key("vec3", [0.0, 0.0, 0.0]), "rpy": Key("vec3", [0.0, 0.0, 0.0]),
                "rotation": Key("any", None)}
        table = self.section(value, spec, key)
        if table["rotation"] is not None:
            R = table["rotation"]
            if "rpy" in value:
                self.fail(key, f"give rpy or rotation, not both: rpy = {value['rpy']!r}, "
                          f"rotation = {R!r}")
            if not (isinstance(R, list) and len(R) == 3 and all(isinstance(r, list) for r in R)):
                self.fail(join_key(key, "rotation"), f"expected a 3x3 list of lists, got {R!r}")
            R = np.array([self.numbers(r, f"{join_key(key, 'rotation')}[{i}]")
                          for i, r in enumerate(R)])
            if R.shape != (3, 3):
                self.fail(join_key(key, "rotation"), f"expected 3x3, got shape {R.shape}")
        else:
            R = pin.rpy.rpyToMatrix(*table["rpy"])
        H = np.eye(4)
        H[:3, :3], H[:3, 3] = R, table["xyz"]
        try:
            return check_placement(key, H)
        except MasterHelperError as exc:
            self.fail(key, str(exc))

    def guard(self, key: str, make: Callable):
        """Run a constructor, turning its named errors into a ScenarioError at ``key``."""
        try:
            return make()
        except ScenarioError:
            raise
        except MasterHelperError as exc:
            if isinstance(exc, InvalidValue) and exc.field.startswith(key + "."):
                key = exc.field  # e.g. payload.inertia, named by the constructor
            self.fail(key, str(exc))

    # ---------------------------------------------------------------- build

def short(value) -> str:
    """``repr(value)``, cut to 60 characters."""
    text = repr(value)
    return text if len(text) <= 60 else text[:57] + "..."


def join_key(where: str, key: str) -> str:
    """``where.key`` (``key`` alone at the top level)."""
    return f"{where}.{key}" if where else key


def type_name(value) -> str:
    return type(value).__name__

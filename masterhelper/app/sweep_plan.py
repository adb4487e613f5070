"""A sweep's plan: ``--grid`` options parsed, the points listed (grids x seeds x
allocators) and every point's scenario loaded (validated) before anything runs."""

from __future__ import annotations

import itertools
import json
import math
import os
import re
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..control.allocator import allocator_names
from ..errors import MasterHelperError, close_matches
from .overrides import toml_value
from .scenario import load

#: Override that carries a point's seed (the plant keys of issue #7). Until a
#: scenario knows it, ``--seeds`` is rejected by the validation like any unknown key.
SEED_KEY = "plant.seed"

class GridError(MasterHelperError):
    """A ``--grid`` (or another sweep option) that cannot be swept.

    Attributes:
        grid: The option as given, e.g. ``"payload.mass=1:2:0"``.
        reason: What is wrong with it.
    """

    def __init__(self, grid: str, reason: str):
        self.grid, self.reason = grid, reason
        super().__init__(f"{grid}: {reason}")


@dataclass(frozen=True)
class Grid:
    """One swept key and its values (in sweep order)."""

    key: str
    values: tuple
    text: str = ""


_RANGE = re.compile(r"^([^:,\"'\[\]{}]+):([^:,\"'\[\]{}]+):([^:,\"'\[\]{}]+)$")


def split_top_level(text: str) -> list[str]:
    """``text`` split at commas outside brackets, braces and quotes."""
    parts, depth, quote, start = [], 0, "", 0
    for i, ch in enumerate(text):
        if quote:
            quote = "" if ch == quote else quote
        elif ch in "\"'":
            quote = ch
        elif ch in "[{":
            depth += 1
        elif ch in "]}":
            depth -= 1
        elif ch == "," and depth == 0:
            parts.append(text[start:i])
            start = i + 1
    parts.append(text[start:])
    return [p.strip() for p in parts]


def parse_grid(text: str) -> Grid:
    """A ``--grid`` option: ``KEY=V1,V2,...`` or ``KEY=START:STOP:N``.

    Values are read as ``--set`` reads them (TOML values; bare words are
    strings; lists such as ``[1e7, 1e4]`` are one value). ``START:STOP:N`` gives
    N evenly spaced numbers from START to STOP inclusive (``numpy.linspace``),
    integers when START and STOP are integers and the step is whole.

    Raises:
        GridError: no ``=``, no key, an empty value, N < 1, a non-numeric range,
            or a value given twice.
    """
    where = f"--grid {text!r}"
    key, sep, rest = text.partition("=")
    key = key.strip()
    if not sep or not key or not re.fullmatch(r"[A-Za-z0-9_.\[\]-]+", key):
        raise GridError(where, "expected KEY=V1,V2,... or KEY=START:STOP:N, "
                        "e.g. payload.mass=8,10,12")
    rest = rest.strip()
    found = _RANGE.match(rest)
    if found:
        start, stop, n = (toml_value(g.strip()) for g in found.groups())
        numeric = all(isinstance(x, (int, float)) and not isinstance(x, bool)
                      for x in (start, stop))
        if not numeric or isinstance(n, bool) or not isinstance(n, int):
            raise GridError(where, "START:STOP:N needs numbers START, STOP and an integer N")
        if n < 1:
            raise GridError(where, f"N = {n}: the range is empty; N must be >= 1")
        if not (math.isfinite(start) and math.isfinite(stop)):
            raise GridError(where, "START and STOP must be finite")
        values = [float(v) for v in np.linspace(start, stop, n)]
        if isinstance(start, int) and isinstance(stop, int) and \
                (n == 1 or (stop - start) % (n - 1) == 0):
            values = [int(round(v)) for v in values]
    else:
        items = split_top_level(rest)
        if any(not item for item in items):
            raise GridError(where, "empty value; expected KEY=V1,V2,... e.g. payload.mass=8,10")
        values = [toml_value(item) for item in items]
    cells = [cell(v) for v in values]
    for i, c in enumerate(cells):
        if c in cells[:i]:
            raise GridError(where, f"value {c} appears twice")
    return Grid(key, tuple(values), text)


@dataclass(frozen=True)
class Point:
    """One run of the sweep: swept values, seed and allocator."""

    values: tuple  # ((key, value), ...) in grid order
    seed: int | None
    allocator: str

    def overrides(self, sets: dict) -> dict:
        """The ``--set`` overrides of this point: the fixed ones, its values, its seed."""
        out = dict(sets)
        out.update(self.values)
        if self.seed is not None:
            out[SEED_KEY] = self.seed
        return out

    @property
    def ident(self) -> tuple[str, ...]:
        """The point as the cells of its results.csv columns (resume matches on these)."""
        return tuple(cell(v) for _, v in self.values) + (cell(self.seed), self.allocator)

    def describe(self) -> str:
        parts = [f"{k}={cell(v)}" for k, v in self.values]
        if self.seed is not None:
            parts.append(f"{SEED_KEY}={self.seed}")
        return ", ".join(parts + [f"allocator {self.allocator}"])


@dataclass
class Plan:
    """A validated sweep: what runs, before anything runs."""

    scenario: str  # what workers load: an absolute path, or a bundled name
    name: str
    sets: dict
    grids: list[Grid]
    seeds: int | None
    allocators: list[str]
    points: list[Point]

    @property
    def keys(self) -> list[str]:
        return [g.key for g in self.grids]

    def identity(self) -> dict:
        """What must match for a folder's results to be reused."""
        return {"scenario": self.scenario, "sets": {k: cell(v) for k, v in self.sets.items()},
                "grid_keys": self.keys, "seeded": self.seeds is not None}


def plan_sweep(scenario: str | os.PathLike, grids: Sequence[str | Grid], *,
               sets: dict | None = None, seeds: int | None = None,
               allocators: Sequence[str] | None = None,
               progress: Callable[[int, int], None] | None = None) -> Plan:
    """Check a sweep and list its points; load (validate) every point's scenario.

    Args:
        scenario: Scenario file or bundled name.
        grids: ``--grid`` texts (or parsed :class:`Grid`), in sweep order.
        sets: Fixed ``--set`` overrides applied to every point.
        seeds: Run each point for seeds 0..seeds-1 (override :data:`SEED_KEY`); None: no seed.
        allocators: Allocator names (``"all"`` for every one); None: the scenario's.
        progress: Called as ``progress(k, n)`` while the points are validated.

    Returns:
        The plan; points in product order (grids, then seeds, then allocators).

    Raises:
        GridError, ScenarioError: the first problem, in one line, before anything runs.
    """
    known = allocator_names()

    sets = dict(sets or {})
    grids = [g if isinstance(g, Grid) else parse_grid(g) for g in grids]
    seen: set[str] = set()
    for g in grids:
        if g.key in seen:
            raise GridError(f"--grid {g.text!r}", f"key {g.key!r} is swept twice; "
                            "give all its values in one --grid")
        if g.key in sets:
            raise GridError(f"--grid {g.text!r}", f"key {g.key!r} is also given by --set")
        seen.add(g.key)
    if seeds is not None:
        if isinstance(seeds, bool) or not isinstance(seeds, int) or seeds < 1:
            raise GridError(f"--seeds {seeds!r}", "must be an integer >= 1")
        if SEED_KEY in seen or SEED_KEY in sets:
            raise GridError(f"--seeds {seeds}", f"{SEED_KEY} is also given by --grid or --set")
    names = list(allocators or [])
    if "all" in names:
        names = list(known)
    for name in names:
        if name not in known:
            hint = close_matches(name, known)
            sug = f"did you mean {hint[0]!r}?" if hint else \
                f"expected one of {', '.join(known)}"
            raise GridError(f"--allocator {name!r}", f"unknown; {sug}")
    if len(set(names)) != len(names):
        raise GridError("--allocator", f"a name is given twice: {names}")
    if names and "control.allocator" in seen | set(sets):
        raise GridError("--allocator", "control.allocator is set too; give one of the two")

    base = load(scenario, sets)  # a bad scenario or --set fails here, in one line
    path = Path(scenario)
    scenario_arg = str(path.resolve()) if path.is_file() else str(scenario)

    combos = list(itertools.product(*[[(g.key, v) for v in g.values] for g in grids]))
    seed_list = list(range(seeds)) if seeds is not None else [None]
    points, total = [], len(combos) * len(seed_list)
    for k, (values, seed) in enumerate(itertools.product(combos, seed_list)):
        probe = Point(values, seed, "")
        try:
            sc = load(scenario, probe.overrides(sets))
        except MasterHelperError as exc:
            where = ", ".join(probe.describe().split(", ")[:-1]) or "the scenario"
            raise GridError(f"sweep point {where}", str(exc)) from None
        if progress is not None:
            progress(k + 1, total)
        for name in names or [sc.allocator]:
            points.append(Point(values, seed, name))
    return Plan(scenario_arg, base.name, sets, grids, seeds, names or [base.allocator], points)


def cell(v) -> str:
    """A value as a results.csv cell; floats round-trip exactly (``repr``)."""
    if v is None:
        return ""
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, float):
        return repr(float(v))
    if isinstance(v, (int, str)):
        return str(v)
    return json.dumps(v)


def one_line(text: str) -> str:
    return " ".join(text.split())

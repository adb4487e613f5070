"""What every command shares: exit codes, the argument parser, ``--set``, loading the
scenario named on the command line, and progress lines on stderr."""

from __future__ import annotations

import argparse
import contextlib
import sys
import time
from collections.abc import Callable, Iterator

from ..app.overrides import parse_set
from ..app.scenario import Scenario, load
from ..control.allocator import REGISTRY, allocator_names
from ..errors import IKError, MasterHelperError, ScenarioError, close_matches

__all__ = ["EXIT_BAD_INPUT", "EXIT_FAILED", "EXIT_OK", "Parser", "add_scenario_arguments",
           "allocator_help", "check_allocator", "live_progress", "load_scenario",
           "on_trajectory", "parse_set", "run_progress"]

EXIT_OK, EXIT_FAILED, EXIT_BAD_INPUT = 0, 1, 2


class Parser(argparse.ArgumentParser):
    """argparse, but a usage error is one line and exit code 2."""

    def error(self, message: str):  # noqa: D401
        root = self.prog.split()[0]  # subcommands too: "masterhelper: error: ..."
        self.exit(EXIT_BAD_INPUT, f"{root}: error: {message} (see {self.prog} --help)\n")


def add_scenario_arguments(p: argparse.ArgumentParser) -> argparse.ArgumentParser:
    """SCENARIO and ``--set``, as every scenario command takes them."""
    p.add_argument("scenario", metavar="SCENARIO",
                   help="scenario file, NAME.toml in this folder, or a bundled name")
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                   help="override a scenario key, e.g. --set ring.m=4 (repeatable)")
    return p


def add_output_arguments(p: argparse.ArgumentParser, default: str,
                         overwrite_help: str | None = None) -> argparse.ArgumentParser:
    """``--out DIR`` (``default`` says where it goes otherwise) and ``--overwrite``."""
    p.add_argument("--out", metavar="DIR", help=f"output folder (default {default})")
    p.add_argument("--overwrite", action="store_true",
                   help=overwrite_help or "replace the output folder's results (else a folder "
                   "holding results is refused)")
    return p


def allocator_help() -> str:
    """``--allocator``'s help: every registered allocator with its summary."""
    return "override the scenario's allocator: " + "; ".join(
        f"{name} ({cls.summary})" if cls.summary else name for name, cls in REGISTRY.items())


def load_scenario(args: argparse.Namespace) -> Scenario:
    """The scenario named by ``args.scenario`` with ``args.set`` applied."""
    return load(args.scenario, parse_set(getattr(args, "set", [])))


def check_allocator(name: str | None) -> None:
    """Fail on an ``--allocator`` the registry does not hold (None: the scenario's)."""
    names = allocator_names()
    if name and name not in names:
        hint = close_matches(name, names)
        sug = f"did you mean {hint[0]!r}?" if hint else f"expected one of {', '.join(names)}"
        raise MasterHelperError(f"--allocator {name!r}: unknown; {sug}")


@contextlib.contextmanager
def on_trajectory(sc: Scenario) -> Iterator[None]:
    """An IK failure is bad input too: name the trajectory and where the object was."""
    try:
        yield
    except IKError as exc:
        xyz = [round(float(x), 4) for x in sc.trajectory.sample(exc.time)[0].translation]
        raise ScenarioError(str(sc.path), "trajectory",
                            f"{exc}; object at xyz = {xyz} m") from None


def run_progress(label: str = "simulating") -> Callable[[int, int], None]:
    """A run's progress on stderr: one redrawn line on a terminal, else a line every 10 %."""
    tty = sys.stderr.isatty()
    state = {"decile": -1, "start": None}

    def report(k: int, n: int) -> None:
        if state["start"] is None:
            state["start"] = time.perf_counter()
        frac = k / max(n, 1)
        elapsed = time.perf_counter() - state["start"]
        if tty:
            bar = "#" * int(30 * frac)
            sys.stderr.write(f"\r{label} [{bar:<30}] {100 * frac:5.1f}% {elapsed:6.1f} s")
            if k == n:
                sys.stderr.write("\n")
        else:
            decile = int(10 * frac)
            if decile == state["decile"]:
                return
            state["decile"] = decile
            sys.stderr.write(f"{label}: {100 * frac:3.0f}% ({k}/{n} steps, {elapsed:.1f} s)\n")
        sys.stderr.flush()

    return report


def live_progress(label: str, unit: str = "") -> Callable[[int, int], None] | None:
    """One line on stderr redrawn in place (``\\r``) while a job goes, or None when
    stderr is not a terminal (then nothing is printed per step).

    Args:
        label: What is going on, e.g. ``"paper_planar sweep"``.
        unit: Counted items, shown as ``k/n unit`` (e.g. "points"); a percentage if "".
    """
    if not sys.stderr.isatty():
        return None
    start = time.perf_counter()

    def report(k: int, n: int) -> None:
        frac = k / max(n, 1)
        count = f"{k}/{n} {unit}" if unit else f"{100 * frac:5.1f}%"
        sys.stderr.write(f"\r{label} [{'#' * int(30 * frac):<30}] {count} "
                         f"{time.perf_counter() - start:6.1f} s")
        if k == n:
            sys.stderr.write("\n")
        sys.stderr.flush()

    return report

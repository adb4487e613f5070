"""What the sweep tests share: Dask's command line, the CLI in a subprocess, and the
check that a results.csv row is a direct run of its point."""

from __future__ import annotations

import subprocess
import sys

from masterhelper.app import sweep as sw

#: Dask's command line, of this Python's own dask (``dask scheduler``, ``dask worker``).
DASK = (sys.executable, "-m", "dask")
SKIP = ("wall_time_s", "worker")  # the only cells that differ between two runs of a point


def cli(*args, **kw):
    return subprocess.Popen([sys.executable, "-m", "masterhelper", *args],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, **kw)


def same_as_direct(row: dict[str, str], overrides: dict, allocator: str) -> None:
    """A results.csv row holds the cells of a direct run_point of the same point."""
    direct = {k: sw.cell(v) for k, v in sw.run_point("paper_planar", overrides,
                                                       allocator).items()}
    mine = {k: v for k, v in row.items() if k in direct and k not in SKIP}
    assert mine == {k: v for k, v in direct.items() if k not in SKIP}
    assert not [k for k, v in row.items() if k not in direct and v and
                k not in SKIP + ("seed",) and k not in overrides], "cells not from the run"

"""Run a fixed set of scenarios and compare their outputs with an earlier set.

A refactoring of the run path (controller, simulator, log) must not change
what a run computes. This script runs every case below with one tree's code
(``--tree``, default this checkout) into ``--out/<case>``, and with
``--against DIR`` compares each case's summary.json (every number, to
``--rtol`` relative; ``wall_time_s`` and the run's own bookkeeping keys are
skipped) and log.npz (every array, to the same relative tolerance of the
array's largest entry) with those in DIR. It prints one line per case and the
simulation wall time of both, and exits 1 if anything differs.

Usage::

    python benchmarks/compare_runs.py --out /tmp/before --tree /path/to/old/checkout
    python benchmarks/compare_runs.py --out /tmp/after --against /tmp/before
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]

#: name -> command-line arguments of ``masterhelper run``.
CASES = {
    "paper_planar": ["paper_planar"],
    "ur5_pair_box": ["ur5_pair_box"],
    "panda_pair": ["panda_pair"],
    "ur5_ring": ["ur5_ring"],
    "qp_squeeze": ["ur5_pair_box", "--allocator", "qp", "--set", "control.squeeze_N=-20"],
    "cascade_squeeze": ["ur5_pair_box", "--set", "control.squeeze_N=-20"],
    "cascade_squeeze_reference": ["ur5_pair_box", "--set", "control.squeeze_N=-20", "--set",
                                  "control.options.master-helper.reference=true"],
    "sensor_friction": ["ur5_pair_box", "--set", "plant.noise_q=1e-4",
                        "--set", "plant.noise_v=1e-3", "--set", "plant.delay_steps=2",
                        "--set", "plant.friction_viscous=0.5",
                        "--set", "plant.friction_coulomb=0.2"],
    "mujoco": ["paper_planar", "--set", "plant.engine=mujoco"],
}

#: Summary keys that are bookkeeping of the run, not its result.
SKIP = {"wall_time_s", "compiled"}


def run_case(tree: Path, name: str, out: Path) -> None:
    env = {**os.environ, "PYTHONPATH": str(tree)}
    scenario, *rest = CASES[name]
    path = tree / "scenarios" / f"{scenario}.toml"
    cmd = [sys.executable, "-m", "masterhelper", "run", str(path),
           *rest, "--out", str(out / name),
           "--no-plots", "--no-replay", "--quiet"]
    proc = subprocess.run(cmd, cwd=tree, env=env, capture_output=True, text=True)
    if proc.returncode != 0:
        raise SystemExit(f"{name}: {' '.join(cmd)} failed:\n{proc.stderr}")


def leaves(x, prefix=""):
    """(path, value) of every leaf of a JSON document."""
    if isinstance(x, dict):
        for k, v in x.items():
            if k not in SKIP:
                yield from leaves(v, f"{prefix}.{k}" if prefix else k)
    elif isinstance(x, list):
        for i, v in enumerate(x):
            yield from leaves(v, f"{prefix}[{i}]")
    else:
        yield prefix, x


def differences(a: Path, b: Path, rtol: float, atol: float = 0.0) -> list[str]:
    out = []
    sa = dict(leaves(json.loads((a / "summary.json").read_text())))
    sb = dict(leaves(json.loads((b / "summary.json").read_text())))
    for key in sorted(set(sa) | set(sb)):
        x, y = sa.get(key), sb.get(key)
        if isinstance(x, (int, float)) and isinstance(y, (int, float)) \
                and not isinstance(x, bool):
            if not abs(x - y) <= rtol * max(abs(x), abs(y)) + atol and not (x != x and y != y):
                out.append(f"summary {key}: {x!r} vs {y!r}")
        elif x != y:
            out.append(f"summary {key}: {x!r} vs {y!r}")
    la, lb = np.load(a / "log.npz"), np.load(b / "log.npz")
    for key in sorted(set(la.files) | set(lb.files)):
        if key not in la.files or key not in lb.files:
            out.append(f"log {key}: only in one")
            continue
        x, y = la[key], lb[key]
        if x.dtype.kind in "fc":
            scale = max(float(np.abs(y).max()) if y.size else 0.0, 1e-300)
            if x.shape != y.shape or not np.allclose(x, y, rtol=0, atol=rtol * scale + atol,
                                                      equal_nan=True):
                err = float(np.abs(x - y).max()) / scale if x.shape == y.shape else "shape"
                out.append(f"log {key}: differs (max relative {err})")
        elif key != "meta" and not np.array_equal(x, y):
            out.append(f"log {key}: differs")
    return out


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--out", type=Path, required=True, help="folder for the runs")
    parser.add_argument("--tree", type=Path, default=ROOT, help="checkout whose code runs")
    parser.add_argument("--against", type=Path, default=None, help="earlier runs to compare")
    parser.add_argument("--rtol", type=float, default=1e-9)
    parser.add_argument("--atol", type=float, default=0.0,
                        help="absolute tolerance added (round-off-sized numbers)")
    parser.add_argument("--cases", nargs="+", default=list(CASES), choices=list(CASES))
    args = parser.parse_args(argv)
    bad = 0
    for name in args.cases:
        run_case(args.tree.resolve(), name, args.out)
        wall = json.loads((args.out / name / "summary.json").read_text())["wall_time_s"]
        line = f"{name:16s} wall {wall:7.3f} s"
        if args.against is not None:
            before = json.loads((args.against / name / "summary.json").read_text())
            diffs = differences(args.against / name, args.out / name, args.rtol, args.atol)
            line += f" (before {before['wall_time_s']:7.3f} s, ratio " \
                    f"{wall / before['wall_time_s']:.2f})"
            line += ": same" if not diffs else f": {len(diffs)} differences"
            bad += bool(diffs)
            print(line, flush=True)
            for d in diffs[:20]:
                print("    " + d)
        else:
            print(line, flush=True)
    return 1 if bad else 0


if __name__ == "__main__":
    sys.exit(main())

"""``capacity`` against its own lean ``run``: the target ``capacity / run <= 3``.

Times ``masterhelper capacity SCENARIO`` against ``masterhelper run SCENARIO
--no-plots --no-replay`` two ways:

* in one process (``masterhelper.cli.main``, after one warm-up run and one
  warm-up capacity that pay the imports), wall and CPU (``time.process_time``),
  median of ``--repeats``;
* as two commands (``python -m masterhelper ...``, start-up included), wall,
  median of ``--repeats``.

``--no-plots`` times ``capacity --no-plots`` (no PNG, as lean as the run),
``--every-step`` times capacity with every allocator step made (the affine table
of ``app/capacity_affine.py`` off), ``--reference`` with the ``qp`` allocator's
Python reference instead of its compiled split (``control.options.qp.reference =
true``), for comparison. Outputs go to a temporary folder; ``uptime`` is printed
with the numbers (the machine is shared).

Usage::

    python benchmarks/bench_capacity.py [--scenario ur5_pair_box] [--repeats 3]
        [--no-commands] [--every-step] [--reference] [--no-plots] [--json out.json]
"""

from __future__ import annotations

import argparse
import contextlib
import io
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from masterhelper.app.capacity_eval import Evaluator  # noqa: E402
from masterhelper.cli import main  # noqa: E402


def timed(fn) -> tuple[float, float]:
    """Wall and CPU seconds of ``fn()``, which must return exit code 0."""
    wall, cpu = time.perf_counter(), time.process_time()
    with contextlib.redirect_stdout(io.StringIO()):
        rc = fn()
    if rc != 0:
        raise SystemExit(f"exit code {rc}")
    return time.perf_counter() - wall, time.process_time() - cpu


def uptime() -> str:
    """The machine's load averages (1, 5, 15 min)."""
    return " ".join(Path("/proc/loadavg").read_text().split()[:3])


def bench(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scenario", default="ur5_pair_box")
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--no-commands", action="store_true", help="skip the two-command timing")
    ap.add_argument("--every-step", action="store_true",
                    help="capacity with every step made (Evaluator.AFFINE off)")
    ap.add_argument("--reference", action="store_true",
                    help="capacity with the Python qp reference (control.options.qp.reference)")
    ap.add_argument("--no-plots", action="store_true",
                    help="capacity with --no-plots (no PNG, as the lean run it is timed against)")
    ap.add_argument("--json", type=Path)
    args = ap.parse_args(argv)
    if args.every_step and not args.no_commands:
        ap.error("--every-step is in-process only: give --no-commands too")
    Evaluator.AFFINE = not args.every_step
    tmp = Path(tempfile.mkdtemp(prefix="bench-capacity-"))
    count = iter(range(10 ** 6))
    extra = ["--set", "control.options.qp.reference=true"] if args.reference else []
    extra += ["--no-plots"] if args.no_plots else []

    def cap_argv():
        return ["capacity", args.scenario, "--out", str(tmp / f"c{next(count)}"), *extra]

    def run_argv():
        return ["run", args.scenario, "--no-plots", "--no-replay",
                "--out", str(tmp / f"r{next(count)}")]

    load = [uptime()]
    timed(lambda: main(run_argv()))  # warm-up: imports, first plan
    timed(lambda: main(cap_argv()))  # warm-up: matplotlib, fonts
    rows = {"capacity": [], "run": []}
    for r in range(args.repeats):
        rows["run"].append(timed(lambda: main(run_argv())))
        rows["capacity"].append(timed(lambda: main(cap_argv())))
        print(f"repeat {r + 1}/{args.repeats} done", file=sys.stderr)
    med = {k: (statistics.median(w for w, _ in v), statistics.median(c for _, c in v))
           for k, v in rows.items()}
    out = {"scenario": args.scenario, "every_step": args.every_step,
           "reference": args.reference, "no_plots": args.no_plots,
           "in_process": {k: {"wall_s": w, "cpu_s": c} for k, (w, c) in med.items()},
           "in_process_ratio_wall": med["capacity"][0] / med["run"][0],
           "in_process_ratio_cpu": med["capacity"][1] / med["run"][1]}
    print(f"in one process: capacity {med['capacity'][0]:.2f} s wall / "
          f"{med['capacity'][1]:.2f} s CPU, run {med['run'][0]:.2f} s / {med['run'][1]:.2f} s:"
          f" ratio {out['in_process_ratio_wall']:.1f} (wall), "
          f"{out['in_process_ratio_cpu']:.1f} (CPU)")
    if not args.no_commands:
        cmd = [sys.executable, "-m", "masterhelper"]
        env = {**os.environ, "PYTHONPATH": str(ROOT)}
        walls = {"capacity": [], "run": []}
        for _ in range(args.repeats):
            for key, make in (("run", run_argv), ("capacity", cap_argv)):
                t = time.perf_counter()
                subprocess.run(cmd + make(), check=True, cwd=ROOT, stdout=subprocess.DEVNULL,
                               env=env)
                walls[key].append(time.perf_counter() - t)
        cw, rw = statistics.median(walls["capacity"]), statistics.median(walls["run"])
        out["commands"] = {"capacity_wall_s": cw, "run_wall_s": rw, "ratio": cw / rw}
        print(f"as two commands: capacity {cw:.2f} s, run {rw:.2f} s: ratio {cw / rw:.1f}")
    load.append(uptime())
    out["load_before_after"] = load
    print(f"load average (1, 5, 15 min) before: {load[0]}; after: {load[1]}")
    if args.json:
        args.json.write_text(json.dumps(out, indent=2))
    return 0


if __name__ == "__main__":
    raise SystemExit(bench())

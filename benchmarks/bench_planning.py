"""Planning against simulation: the time to plan each scenario's reference, Python
and compiled, next to the time to simulate it.

For each scenario (default: every bundled one), plans the reference with
``plan(..., compiled=False)`` (the Python specification, once) and with the
compiled planner (median of ``--repeats``), reports the largest difference
between the two (q, v, a over every arm and sample), then simulates the
scenario once and reports planning / simulation. Wall and CPU (process) times
are both given: on a shared machine the CPU time is the steadier one.

Usage::

    python benchmarks/bench_planning.py [--scenarios paper_planar ur5_pair_box]
        [--repeats 5] [--no-python] [--json out.json]

The table goes to stdout, progress to stderr.
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

import numpy as np  # noqa: E402

from masterhelper.app import scenario as scenario_mod  # noqa: E402
from masterhelper.app.runner import simulator_for  # noqa: E402
from masterhelper.motion.planning import plan  # noqa: E402


def _timed(fn):
    wall, cpu = time.perf_counter(), time.process_time()
    out = fn()
    return out, time.perf_counter() - wall, time.process_time() - cpu


def bench(path: Path, repeats: int, python: bool) -> dict:
    sc = scenario_mod.load(path)
    times = sc.sample_times()
    row = {"scenario": sc.name, "arms": sc.team.m, "samples": len(times)}
    runs = [_timed(lambda: plan(sc.team, sc.trajectory, times)) for _ in range(repeats)]
    ref = runs[0][0]
    row["plan_wall_s"] = statistics.median(r[1] for r in runs)
    row["plan_cpu_s"] = statistics.median(r[2] for r in runs)
    if python:
        spec, row["python_wall_s"], row["python_cpu_s"] = _timed(
            lambda: plan(sc.team, sc.trajectory, times, compiled=False))
        row["max_diff"] = max(float(np.abs(getattr(ref, x)[i] - getattr(spec, x)[i]).max())
                              for x in ("q", "v", "a") for i in range(sc.team.m))
    sim = simulator_for(sc)
    _, row["sim_wall_s"], row["sim_cpu_s"] = _timed(lambda: sim.run(ref))
    row["plan_over_sim_wall"] = row["plan_wall_s"] / row["sim_wall_s"]
    row["plan_over_sim_cpu"] = row["plan_cpu_s"] / row["sim_cpu_s"]
    return row


def table(rows: list[dict]) -> str:
    lines = ["| scenario | samples x arms | Python plan wall / CPU [s] | compiled plan wall / "
             "CPU [s] | max diff | simulation wall / CPU [s] | plan / sim (wall, CPU) |",
             "|---|---:|---:|---:|---:|---:|---:|"]
    for r in rows:
        py = (f"{r['python_wall_s']:.3f} / {r['python_cpu_s']:.3f}" if "python_wall_s" in r
              else "—")
        diff = f"{r['max_diff']:.1e}" if "max_diff" in r else "—"
        lines.append(
            f"| {r['scenario']} | {r['samples']} x {r['arms']} | {py} | "
            f"{r['plan_wall_s']:.3f} / {r['plan_cpu_s']:.3f} | {diff} | "
            f"{r['sim_wall_s']:.3f} / {r['sim_cpu_s']:.3f} | "
            f"{r['plan_over_sim_wall']:.3f}, {r['plan_over_sim_cpu']:.3f} |")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--scenarios", nargs="+", metavar="NAME",
                   help="bundled scenario names (default: all)")
    p.add_argument("--repeats", type=int, default=5, help="compiled plans timed (median)")
    p.add_argument("--no-python", action="store_true", help="skip the Python planner")
    p.add_argument("--json", metavar="PATH", help="also write the rows as JSON")
    args = p.parse_args(argv)
    folder = ROOT / "scenarios"
    names = args.scenarios or sorted(f.stem for f in folder.glob("*.toml"))
    rows = []
    for name in names:
        print(f"bench_planning: {name}", file=sys.stderr, flush=True)
        rows.append(bench(folder / f"{name}.toml", max(1, args.repeats), not args.no_python))
    print(table(rows))
    if args.json:
        tmp = Path(args.json).with_suffix(".json.tmp")
        tmp.write_text(json.dumps({"results": rows}, indent=2))
        tmp.replace(args.json)
    return 0


if __name__ == "__main__":
    sys.exit(main())

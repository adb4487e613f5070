"""The README's robustness table: the plant is not the model.

For the paper case and ``ur5_pair_box``, each plant perturbation (payload mass
x0.8 and x1.2, a 2 cm centre-of-mass offset, joint friction, measurement noise,
a one-period delay) is run with master-helper, master-only and qp, and each
robust variant where it applies (adaptive: the cascade allocators only).
Reported per run: max and rms object position error, the largest torque over a
limit (commanded or applied), the largest unmet torque, completion.

Usage::

    python benchmarks/robustness.py --json benchmarks/results/robustness.json

writes the JSON (with machine and versions) and a markdown table next to it.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(Path(__file__).resolve().parent))

from machine_info import machine, versions  # noqa: E402

from masterhelper.app.outputs import summarize, write_bytes  # noqa: E402
from masterhelper.app.runner import reference_for, simulator_for  # noqa: E402
from masterhelper.app.scenario import load  # noqa: E402

PERTURBATIONS = {
    "mass x0.8": {"plant.payload_mass_scale": 0.8},
    "mass x1.2": {"plant.payload_mass_scale": 1.2},
    "COM +2 cm": {"plant.payload_com_offset": [0.02, 0.0, 0.0]},
    "friction": {"plant.friction_viscous": 1.0, "plant.friction_coulomb": 2.0},
    "noise": {"plant.noise_q": 1e-4, "plant.noise_v": 1e-3},
    "delay 1": {"plant.delay_steps": 1},
}
RUNS = [("master-helper", "none"), ("master-helper", "sliding"), ("master-helper", "adaptive"),
        ("master-only", "none"), ("master-only", "sliding"), ("master-only", "adaptive"),
        ("qp", "none"), ("qp", "sliding")]


def one(scenario: str, perturbation: str, allocator: str, robust: str) -> dict:
    sc = load(scenario, {**PERTURBATIONS[perturbation], "control.allocator": allocator,
                         "control.robust": robust})
    t0 = time.perf_counter()
    log = simulator_for(sc).run(reference_for(sc))
    s = summarize(scenario=sc.name, allocator=allocator, team=sc.team, log=log,
                  control_dt=sc.control_dt, sim_dt=sc.sim_dt, wall_time_s=0.0)
    return {"scenario": scenario, "plant": perturbation, "allocator": allocator,
            "robust": robust, "max_error_mm": 1e3 * s["tracking"]["max_position_error_m"],
            "rms_error_mm": 1e3 * s["tracking"]["rms_position_error_m"],
            "over_limit_Nm": max(a["max_limit_violation"] for a in s["arms"]),
            "unmet_Nm": s["unmet_deficit"]["max_norm"], "complete": log.complete,
            "wall_s": time.perf_counter() - t0}


def markdown(rows: list[dict]) -> str:
    lines = ["| scenario | plant | allocator | robust | max err [mm] | rms err [mm] "
             "| over limit [N m] | unmet [N m] |", "|---|---|---|---|---:|---:|---:|---:|"]
    for r in rows:
        flag = "" if r["complete"] else " (stopped)"
        lines.append(f"| {r['scenario']} | {r['plant']} | {r['allocator']} | {r['robust']} "
                     f"| {r['max_error_mm']:.3g}{flag} | {r['rms_error_mm']:.3g} "
                     f"| {r['over_limit_Nm']:.2g} | {r['unmet_Nm']:.3g} |")
    return "\n".join(lines) + "\n"


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--scenarios", nargs="+", default=["paper_planar", "ur5_pair_box"])
    parser.add_argument("--json", type=Path, default=None)
    args = parser.parse_args(argv)
    rows = []
    for scenario in args.scenarios:
        for perturbation in PERTURBATIONS:
            for allocator, robust in RUNS:
                rows.append(one(scenario, perturbation, allocator, robust))
                print(json.dumps(rows[-1]), file=sys.stderr, flush=True)
    table = markdown(rows)
    print(table)
    if args.json is not None:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        report = {"machine": machine(), "versions": versions(), "rows": rows}
        write_bytes(args.json, (json.dumps(report, indent=2) + "\n").encode())
        write_bytes(args.json.with_suffix(".md"), table.encode())
    return 0


if __name__ == "__main__":
    sys.exit(main())

"""Wall time of the closed-chain simulation next to its physics floor and its accuracy.

For each scenario (default: the paper's and the UR5 pair), plans the reference
(``motion.planning.plan``, timed on its own: the median of ``--repeats`` plans),
then, for each integrator
(``plant.pinocchio.integrator``; default: the plant's default and the first
plant's "euler" at the scenario's ``simulation.dt``), runs the simulation
``--repeats`` times and reports:

* the median wall time, and the controller's share of it;
* the physics floor: the run's ``pin.constraintDynamics`` calls (plant sub-steps
  times the method's stages) times one such call on the plant's own closed chain
  (same constraints and solver settings), timed from Python at the run's first
  logged state (constraints satisfied) under its first held torques; and the
  ratio wall / floor (everything above 1 is overhead: controller, log, Python);
* the accuracy: the run's tracking error, and the object's largest distance from
  a converged run of the same scenario (RK4, ``--converged-steps`` steps per
  control period), which is the plant's own integration error.

Usage::

    python benchmarks/bench_sim.py --json out.json [--scenarios paper_planar ur5_pair_box]

writes ``out.json`` and ``out.md`` (markdown table). Progress goes to stderr.
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
import time
from pathlib import Path

import numpy as np
import pinocchio as pin

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(Path(__file__).resolve().parent))

from machine_info import machine, versions  # noqa: E402

from masterhelper.app import scenario as scenario_mod  # noqa: E402
from masterhelper.app.outputs import summarize, write_bytes  # noqa: E402
from masterhelper.app.runner import simulator_for  # noqa: E402
from masterhelper.motion.planning import plan  # noqa: E402
from masterhelper.sim.integrators import DEFAULT_INTEGRATOR, TABLEAUS  # noqa: E402
from masterhelper.sim.rigid_plant import RigidChain  # noqa: E402


def constraint_dynamics_calls(sc, periods: int) -> int:
    """``pin.constraintDynamics`` calls of a run of ``periods`` control periods."""
    options = RigidChain.check(sc.plant.options)
    tableau = TABLEAUS.get(options["integrator"])
    if tableau is None:  # "euler": one call per sub-step of simulation.dt
        return periods * int(round(sc.control_dt / sc.sim_dt))
    return periods * options["rk_steps"] * tableau.stages


def one_call_seconds(plant, log, ref, batch: int = 2000, batches: int = 7) -> float:
    """Median time of one ``pin.constraintDynamics`` call from Python on the plant's
    chain at the run's first logged state and torques [s]."""
    q, v = plant.state_on_reference(ref, 0)  # the state the run starts (and logs) at
    tau = plant.full_torque([log.tau[i][0] for i in range(plant.team.m)])
    args = (plant.model, plant.data, q, v, tau, plant.constraints, plant.constraint_datas,
            plant.settings)
    times = []
    for _ in range(batches):
        tic = time.perf_counter()
        for _ in range(batch):
            pin.constraintDynamics(*args)
        times.append((time.perf_counter() - tic) / batch)
    return statistics.median(times)


def object_positions(log) -> np.ndarray:
    """The object's position at the end of every control period, (N, 3) [m]."""
    return np.asarray(log.object_poses)[:, :3, 3]


def bench(name: str, overrides: dict, ref, repeats: int, converged: np.ndarray) -> dict:
    """Median timings, physics floor and accuracy of one scenario and integrator."""
    sc = scenario_mod.load(name, overrides)
    walls, ctrl = [], []
    for _ in range(repeats):
        sim = simulator_for(sc)
        tic = time.perf_counter()
        log = sim.run(ref)
        walls.append(time.perf_counter() - tic)
        ctrl.append(log.controller_seconds)
    wall = statistics.median(walls)
    periods = len(log.t)
    simulated = periods * sc.control_dt
    calls = constraint_dynamics_calls(sc, periods)
    call_s = one_call_seconds(sim.plant, log, ref)
    floor = calls * call_s
    s = summarize(scenario=sc.name, allocator=sc.allocator, team=sc.team, log=log,
                  control_dt=sc.control_dt, sim_dt=sc.sim_dt, wall_time_s=wall)
    error = float(np.linalg.norm(object_positions(log) - converged, axis=1).max())
    return {
        "scenario": sc.name, "arms": sc.team.m, "integrator": sim.plant.integrator,
        "rk_steps": sim.plant.steps if sim.plant.tableau is not None else None,
        "control_dt_s": sc.control_dt, "sim_dt_s": sc.sim_dt, "simulated_s": simulated,
        "wall_s": wall, "wall_per_sim_s": wall / simulated,
        "faster_than_real_time": simulated / wall,
        "controller": type(sim.controller).__name__,
        "controller_share": statistics.median(ctrl) / wall,
        "constraint_dynamics_calls": calls, "one_call_s": call_s, "floor_s": floor,
        "wall_over_floor": wall / floor,
        "max_position_error_m": s["tracking"]["max_position_error_m"],
        "error_vs_converged_m": error,
        "max_position_residual_m": s["constraint"]["max_position_residual_m"],
        "repeats": repeats,
    }


def markdown(report: dict) -> str:
    lines = ["| scenario | integrator | calls | one call [µs] | floor [s] | simulation [s] "
             "| simulation / floor | controller share | x real time | tracking error [mm] "
             "| error vs converged [mm] | max residual [m] | planning [s] "
             "| planning / simulation |",
             "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for r in report["results"]:
        integ = r["integrator"] + (f" x{r['rk_steps']}" if r["rk_steps"] else
                                   f" @ {1e3 * r['sim_dt_s']:g} ms")
        plan_s = report["planning_s"][r["scenario"]]
        lines.append(f"| {r['scenario']} | {integ} | {r['constraint_dynamics_calls']} | "
                     f"{1e6 * r['one_call_s']:.2f} | {r['floor_s']:.3f} | {r['wall_s']:.3f} | "
                     f"{r['wall_over_floor']:.2f} | {100 * r['controller_share']:.0f} % | "
                     f"{r['faster_than_real_time']:.1f} | "
                     f"{1e3 * r['max_position_error_m']:.5f} | "
                     f"{1e3 * r['error_vs_converged_m']:.2g} | "
                     f"{r['max_position_residual_m']:.2g} | {plan_s:.3f} | "
                     f"{plan_s / r['wall_s']:.2f} |")
    return ("\n".join(lines) + f"\n\nConverged: rk4 x{report['converged_steps']} per control "
            f"period. Machine: {report['machine']}; versions: {report['versions']}\n")


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--scenarios", nargs="+", default=["paper_planar", "ur5_pair_box"],
                        help="bundled scenario names or files (default: paper_planar "
                             "ur5_pair_box)")
    parser.add_argument("--integrators", nargs="+", default=[DEFAULT_INTEGRATOR, "euler"],
                        help="plant.pinocchio.integrator values, one row each (default: "
                             f"{DEFAULT_INTEGRATOR} euler)")
    parser.add_argument("--repeats", type=int, default=3, help="runs per row (default 3)")
    parser.add_argument("--converged-steps", type=int, default=16,
                        help="rk4 steps per control period of the converged run (default 16)")
    parser.add_argument("--json", type=Path, default=Path("benchmarks/results/sim.json"))
    parser.add_argument("--markdown", type=Path, help="default: the JSON path with .md")
    args = parser.parse_args(argv)
    results, planning = [], {}
    for name in args.scenarios:
        sc = scenario_mod.load(name)
        walls = []
        for _ in range(max(1, args.repeats)):  # timed as the simulation is: the median
            tic = time.perf_counter()
            ref = plan(sc.team, sc.trajectory, sc.sample_times())
            walls.append(time.perf_counter() - tic)
        planning[sc.name] = statistics.median(walls)
        print(f"bench_sim: {name}: planning {planning[sc.name]:.3f} s (first call "
              f"{walls[0]:.3f} s); converged run ...", file=sys.stderr, flush=True)
        fine = scenario_mod.load(name, {"plant.pinocchio.integrator": "rk4",
                                        "plant.pinocchio.rk_steps": args.converged_steps})
        converged = object_positions(simulator_for(fine).run(ref))
        for integrator in args.integrators:
            label = f"{name} with {integrator}"
            print(f"bench_sim: {label} ...", file=sys.stderr, flush=True)
            results.append(bench(name, {"plant.pinocchio.integrator": integrator}, ref,
                                 args.repeats, converged))
            r = results[-1]
            print(f"bench_sim: {label}: {r['wall_s']:.3f} s, floor {r['floor_s']:.3f} s "
                  f"({r['wall_over_floor']:.2f}x), error vs converged "
                  f"{1e3 * r['error_vs_converged_m']:.2g} mm", file=sys.stderr)
    report = {"machine": machine(), "versions": versions(), "planning_s": planning,
              "converged_steps": args.converged_steps, "results": results}
    args.json.parent.mkdir(parents=True, exist_ok=True)
    write_bytes(args.json, (json.dumps(report, indent=2) + "\n").encode())
    md = args.markdown or args.json.with_suffix(".md")
    write_bytes(md, markdown(report).encode())
    print(markdown(report))
    return 0


if __name__ == "__main__":
    sys.exit(main())

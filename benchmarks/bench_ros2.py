"""A scenario through ROS 2 (``masterhelper ros2-sim`` + ``masterhelper ros2``, two
processes on loopback) against the same scenario in one process (``masterhelper run``).

For each scenario, each scheduling (normal, and SCHED_FIFO where the system
allows it, the simulated team 10 levels above the controller) and with and
without the controller's latency compensation (``--no-predict``): the object's
largest position error, the controller loop's period p50/p99, its deadline
misses, the age of the joint state it used (transport latency plus the phase
between the two loops), p50/p99, and the plant loop's period p99 and misses.
Discovery stays on this machine (``ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST``, domain ``--domain``).

Usage::

    python benchmarks/bench_ros2.py --json out.json [--scenarios ur5_pair_box panda_pair]
        [--stale-periods N]

writes ``out.json`` and ``out.md`` (markdown table). Progress goes to stderr.
"""

from __future__ import annotations

import argparse
import json
import os
import signal
import subprocess
import sys
import tempfile
import time
from importlib import metadata
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(Path(__file__).resolve().parent))

from machine_info import machine, versions  # noqa: E402

from masterhelper.app import scenario as scenario_mod  # noqa: E402
from masterhelper.app.outputs import write_bytes  # noqa: E402
from masterhelper.app.runner import run  # noqa: E402


def in_process(name: str, out: Path) -> dict:
    result = run(scenario_mod.load(ROOT / "scenarios" / f"{name}.toml"), out, plots=False,
                 replay=False)
    s = result.summary
    return {"object_error_m": s["tracking"]["max_position_error_m"],
            "unmet_Nm": s["unmet_deficit"]["max_norm"], "complete": s["complete"],
            "wall_time_s": s["wall_time_s"]}


def through_ros2(name: str, out: Path, rt: int, domain: str, predict: bool,
                 stale: int) -> dict:
    env = {**os.environ, "PYTHONPATH": str(ROOT), "ROS_DOMAIN_ID": domain,
           "ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST"}
    path = str(ROOT / "scenarios" / f"{name}.toml")
    cmd = [sys.executable, "-m", "masterhelper"]
    prio = ["--rt-priority", str(rt)] if rt else []
    sim_prio = ["--rt-priority", str(rt + 10)] if rt else []  # the hardware above the loop
    watch = ["--stale-periods", str(stale)]
    sim = subprocess.Popen(cmd + ["ros2-sim", path, *sim_prio, *watch], env=env,
                           stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True)
    try:
        ctrl = subprocess.run(cmd + ["ros2", path, "--autostart", "--no-plots", "--no-replay",
                                     "--out", str(out), *prio, *watch,
                                     *([] if predict else ["--no-predict"])],
                              env=env, capture_output=True,
                              text=True, timeout=300)
        time.sleep(0.2)
    finally:
        sim.send_signal(signal.SIGTERM)
        sim_out, _ = sim.communicate(timeout=60)
    s = json.loads((out / "summary.json").read_text())
    loop = s["ros2"]["loop"]
    plant = json.loads(sim_out.strip().splitlines()[-1])["loop"]
    return {"object_error_m": s["tracking"]["max_position_error_m"],
            "unmet_Nm": s["unmet_deficit"]["max_norm"], "complete": s["complete"],
            "stop_reason": s.get("stop_reason", ""), "exit_code": ctrl.returncode,
            "steps": loop["steps"], "period_s": loop["period_s"],
            "jitter_s": loop["jitter_s"], "deadline_misses": loop["deadline_misses"],
            "state_age_s": loop["state_age_s"], "compute_s": loop["compute_s"],
            "plant_period_s": plant["period_s"], "plant_deadline_misses":
                plant["deadline_misses"], "load_average": os.getloadavg()}


def _ms(x) -> str:
    return "—" if x is None else f"{1e3 * x:.2f}"


def table(rows: list[dict]) -> str:
    lines = ["| scenario | run | object error [mm] | loop period p50 / p99 [ms] | "
             "deadline misses | state age p50 / p99 [ms] | plant period p99 [ms], misses | "
             "load avg |", "|---|---|---|---|---|---|---|---|"]
    for r in rows:
        if r["run"] == "in-process":
            lines.append(f"| {r['scenario']} | in-process | {1e3 * r['object_error_m']:.4f} "
                         "| — (simulated time) | — | 0 | — | — |")
            continue
        p, a, pp = r["period_s"], r["state_age_s"], r["plant_period_s"]
        lines.append(
            f"| {r['scenario']} | {r['run']} | {1e3 * r['object_error_m']:.4f}"
            f"{'' if r['complete'] else ' (stopped: ' + r['stop_reason'] + ')'} | "
            f"{_ms(p['p50'])} / {_ms(p['p99'])} | {r['deadline_misses']} of {r['steps']} | "
            f"{_ms(a['p50'])} / {_ms(a['p99'])} | {_ms(pp['p99'])}, "
            f"{r['plant_deadline_misses']} | {r['load_average'][0]:.1f} |")
    return "\n".join(lines)


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--json", required=True, help="output JSON (a .md table beside it)")
    parser.add_argument("--scenarios", nargs="+", default=["ur5_pair_box", "panda_pair"])
    parser.add_argument("--rt-priority", type=int, default=20,
                        help="SCHED_FIFO priority of the second ROS 2 run (0: skip it)")
    parser.add_argument("--domain", default=str(1 + os.getpid() % 100))
    parser.add_argument("--stale-periods", type=int, default=3,
                        help="both watchdogs' periods (default 3, the commands' default)")
    args = parser.parse_args()
    rows = []
    with tempfile.TemporaryDirectory(prefix="bench-ros2-") as tmp:
        for name in args.scenarios:
            print(f"{name}: in-process", file=sys.stderr, flush=True)
            rows.append({"scenario": name, "run": "in-process",
                         **in_process(name, Path(tmp) / f"{name}-run")})
            for rt in (0, args.rt_priority) if args.rt_priority else (0,):
                for predict in (True, False):
                    label = (f"ROS 2, SCHED_FIFO {rt}" if rt else "ROS 2, normal priority") \
                        + ("" if predict else ", --no-predict")
                    print(f"{name}: {label}", file=sys.stderr, flush=True)
                    rows.append({"scenario": name, "run": label, **through_ros2(
                        name, Path(tmp) / f"{name}-ros2-{rt}-{predict}", rt, args.domain,
                        predict, args.stale_periods)})
    doc = {"machine": machine(), "versions": {**versions(),
                                              "ros-rclpy": metadata.version("ros-rclpy"),
                                              "ros-rmw-fastrtps-cpp":
                                                  metadata.version("ros-rmw-fastrtps-cpp")},
           "rows": rows}
    out = Path(args.json)
    out.parent.mkdir(parents=True, exist_ok=True)
    write_bytes(out, (json.dumps(doc, indent=2) + "\n").encode())
    write_bytes(out.with_suffix(".md"), (table(rows) + "\n").encode())
    print(table(rows))
    return 0


if __name__ == "__main__":
    sys.exit(main())

"""``masterhelper ros2 SCENARIO``: the scenario's controller as a ROS 2 node on the
team's ros2_control topics; writes the run folder as ``run`` does.

Without the ROS 2 wheels: one line naming what to install, exit 2
(:func:`masterhelper.ros2.require`), before anything loads.
"""

from __future__ import annotations

import argparse
import json

from ..errors import MasterHelperError
from ..ros2 import require
from .common import (
    EXIT_FAILED,
    EXIT_OK,
    add_scenario_arguments,
    allocator_help,
    check_allocator,
    load_scenario,
    on_trajectory,
)

HELP = ("run the scenario's controller as a ROS 2 node on the team's ros2_control topics; "
        "write the run folder as `run` does")


def positive_int(text: str) -> int:
    """An argparse type: an integer >= 1."""
    value = int(text)
    if value < 1:
        raise argparse.ArgumentTypeError(f"must be >= 1, got {value}")
    return value


def add_loop_arguments(p: argparse.ArgumentParser) -> argparse.ArgumentParser:
    """What both ROS 2 commands take: the watchdog and the scheduling."""
    p.add_argument("--stale-periods", type=positive_int, default=3, metavar="N",
                   help="watchdog: more than N periods without a new message stops "
                   "(default 3)")
    p.add_argument("--rt-priority", type=int, default=0, metavar="P",
                   help="run the loop under SCHED_FIFO at priority P (1-99), as "
                   "ros2_control's controller manager does (default 0: off)")
    return p


def add_parser(sub) -> argparse.ArgumentParser:
    p = add_loop_arguments(add_scenario_arguments(sub.add_parser("ros2", help=HELP,
                                                                 description=HELP)))
    p.add_argument("--out", metavar="DIR", help="run folder (default: the scenario's "
                   "output.dir, else runs/<scenario name>-ros2)")
    p.add_argument("--allocator", metavar="NAME", help=allocator_help())
    p.add_argument("--autostart", action="store_true", help="start as soon as the team is "
                   "at the start pose (default: on the /masterhelper/start service)")
    p.add_argument("--start-tolerance", type=float, default=0.01, metavar="RAD",
                   help="largest joint distance from the start pose to start (default 0.01)")
    p.add_argument("--start-timeout", type=float, default=0.0, metavar="S",
                   help="stop if not started within S seconds (default 0: wait)")
    p.add_argument("--unmet-tolerance", type=float, default=1e-6, metavar="NM",
                   help="unmet torque norm that stops the run [N m] (default 1e-6)")
    p.add_argument("--no-predict", action="store_true",
                   help="use the newest joint states as they are (default: predict each "
                   "forward over its age, now minus its header stamp, at the reference "
                   "acceleration; needs the stamps on this node's clock)")
    p.add_argument("--no-plots", action="store_true", help="skip the PNG plots")
    p.add_argument("--no-replay", action="store_true", help="skip replay.html")
    return p


def run(args: argparse.Namespace) -> int:
    require("ros2")
    from ..ros2.controller_node import control  # rclpy: only once require() has passed

    for name in ("start_tolerance", "unmet_tolerance", "start_timeout"):
        if not getattr(args, name) >= 0:
            raise MasterHelperError(f"--{name.replace('_', '-')} = {getattr(args, name)}: "
                                    "must be >= 0")
    check_allocator(args.allocator)
    sc = load_scenario(args)
    with on_trajectory(sc):
        result = control(sc, args.out, args.allocator, stale_periods=args.stale_periods,
                         start_tolerance=args.start_tolerance,
                         unmet_tolerance=args.unmet_tolerance, autostart=args.autostart,
                         start_timeout=args.start_timeout, rt_priority=args.rt_priority,
                         predict=not args.no_predict,
                         plots=False if args.no_plots else None,
                         replay=False if args.no_replay else None)
    s = result.summary
    loop = s["ros2"]["loop"]
    print(json.dumps({"complete": s["complete"], "stop_reason": s.get("stop_reason", ""),
                      "steps": loop["steps"],
                      "max_object_error_m": s["tracking"]["max_position_error_m"],
                      "unmet_max_Nm": s["unmet_deficit"]["max_norm"],
                      "period_s": loop["period_s"], "deadline_misses": loop["deadline_misses"],
                      "state_age_s": loop["state_age_s"]}))
    print(f"results in {result.out_dir}/: " + ", ".join(f.name for f in result.files))
    return EXIT_OK if s["complete"] else EXIT_FAILED

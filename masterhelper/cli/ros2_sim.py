"""``masterhelper ros2-sim SCENARIO``: the scenario's plant served at real time on the
team's ros2_control topics (zero effort after N periods without a command).

Without the ROS 2 wheels: one line naming what to install, exit 2.
"""

from __future__ import annotations

import argparse
import json

from ..ros2 import require
from .common import EXIT_FAILED, EXIT_OK, add_scenario_arguments, load_scenario
from .ros2 import add_loop_arguments

HELP = ("serve the scenario's plant at real time on the team's ros2_control topics "
        "(zero effort after N periods without a command)")


def add_parser(sub) -> argparse.ArgumentParser:
    p = add_loop_arguments(add_scenario_arguments(sub.add_parser("ros2-sim", help=HELP,
                                                                 description=HELP)))
    p.add_argument("--duration", type=float, default=0.0, metavar="S",
                   help="stop after S seconds of wall time (default 0: until Ctrl-C/SIGTERM)")
    p.add_argument("--sensors", action="store_true", help="also publish each tool's "
                   "WrenchStamped and the object's PoseStamped every period")
    return p


def run(args: argparse.Namespace) -> int:
    require("ros2-sim")
    from ..ros2.plant_node import serve  # rclpy: only once require() has passed

    sc = load_scenario(args)
    report = serve(sc, stale_periods=args.stale_periods, duration=args.duration,
                   sensors=args.sensors, rt_priority=args.rt_priority)
    print(json.dumps(report), flush=True)
    failed = report["stop_reason"] and not report["stop_reason"].startswith("interrupted")
    return EXIT_FAILED if failed else EXIT_OK

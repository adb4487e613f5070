"""The ``ros2`` and ``ros2-sim`` commands: parsing and printing only.

Both fail in one line with exit code 2, naming what to install, when the ROS 2
wheels are missing (:func:`masterhelper.ros2.require`), before anything loads.
"""

from __future__ import annotations

import argparse
import json
import sys
from collections.abc import Callable

from ..errors import MasterHelperError
from . import require

EXIT_OK, EXIT_FAILED = 0, 1


def _positive_int(text: str) -> int:
    value = int(text)
    if value < 1:
        raise argparse.ArgumentTypeError(f"must be >= 1, got {value}")
    return value


def add_parsers(sub) -> None:
    """Add ``ros2`` and ``ros2-sim`` to the subcommands ``sub``."""
    def scenario_cmd(name: str, help_: str) -> argparse.ArgumentParser:
        p = sub.add_parser(name, help=help_, description=help_)
        p.add_argument("scenario", metavar="SCENARIO", help="scenario file or bundled name")
        p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                       help="override a scenario key, e.g. --set simulation.duration=1 "
                       "(repeatable)")
        p.add_argument("--stale-periods", type=_positive_int, default=3, metavar="N",
                       help="watchdog: more than N periods without a new message stops "
                       "(default 3)")
        p.add_argument("--rt-priority", type=int, default=0, metavar="P",
                       help="run the loop under SCHED_FIFO at priority P (1-99), as "
                       "ros2_control's controller manager does (default 0: off)")
        return p

    p = scenario_cmd("ros2", "run the scenario's controller as a ROS 2 node on the team's "
                     "ros2_control topics; write the run folder as `run` does")
    p.add_argument("--out", metavar="DIR", help="run folder (default: the scenario's "
                   "output.dir, else runs/<scenario name>-ros2)")
    p.add_argument("--allocator", metavar="NAME", help="override the scenario's allocator")
    p.add_argument("--autostart", action="store_true", help="start as soon as the team is "
                   "at the start pose (default: on the /masterhelper/start service)")
    p.add_argument("--start-tolerance", type=float, default=0.01, metavar="RAD",
                   help="largest joint distance from the start pose to start (default 0.01)")
    p.add_argument("--start-timeout", type=float, default=0.0, metavar="S",
                   help="stop if not started within S seconds (default 0: wait)")
    p.add_argument("--unmet-tolerance", type=float, default=1e-6, metavar="NM",
                   help="unmet torque norm that stops the run [N m] (default 1e-6)")
    p.add_argument("--no-plots", action="store_true", help="skip the PNG plots")
    p.add_argument("--no-replay", action="store_true", help="skip replay.html")

    p = scenario_cmd("ros2-sim", "serve the scenario's plant at real time on the team's "
                     "ros2_control topics (zero effort after N periods without a command)")
    p.add_argument("--duration", type=float, default=0.0, metavar="S",
                   help="stop after S seconds of wall time (default 0: until Ctrl-C/SIGTERM)")
    p.add_argument("--sensors", action="store_true", help="also publish each tool's "
                   "WrenchStamped and the object's PoseStamped every period")


def cmd_ros2(args, load: Callable) -> int:
    """``masterhelper ros2``; ``load(args)`` reads the scenario with its ``--set``."""
    require("ros2")
    from .controller_node import control  # rclpy: only once require() has passed

    if not args.start_tolerance >= 0:
        raise MasterHelperError(f"--start-tolerance = {args.start_tolerance}: must be >= 0")
    if not args.unmet_tolerance >= 0:
        raise MasterHelperError(f"--unmet-tolerance = {args.unmet_tolerance}: must be >= 0")
    sc = load(args)
    result = control(sc, args.out, args.allocator, stale_periods=args.stale_periods,
                     start_tolerance=args.start_tolerance,
                     unmet_tolerance=args.unmet_tolerance, autostart=args.autostart,
                     start_timeout=args.start_timeout, rt_priority=args.rt_priority,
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


def cmd_ros2_sim(args, load: Callable) -> int:
    """``masterhelper ros2-sim``."""
    require("ros2-sim")
    from .plant_node import serve  # rclpy: only once require() has passed

    sc = load(args)
    report = serve(sc, stale_periods=args.stale_periods, duration=args.duration,
                   sensors=args.sensors, rt_priority=args.rt_priority)
    print(json.dumps(report), file=sys.stdout, flush=True)
    failed = report["stop_reason"] and not report["stop_reason"].startswith("interrupted")
    return EXIT_FAILED if failed else EXIT_OK

"""Motion: object trajectories, inverse kinematics, and each arm's planned joint reference."""

from .ik import solve_ik
from .planning import Reference, joint_rates, plan
from .timing import LinearTiming, MinimumJerkTiming, Timing
from .trajectories import TRAJECTORIES, MinimumJerk, Sinusoid, Trajectory, register_trajectory
from .waypoints import Waypoints

__all__ = ["TRAJECTORIES", "LinearTiming", "MinimumJerk", "MinimumJerkTiming", "Reference",
           "Sinusoid", "Timing", "Trajectory", "Waypoints", "joint_rates", "plan",
           "register_trajectory", "solve_ik"]

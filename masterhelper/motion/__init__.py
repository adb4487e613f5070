"""Motion: object trajectories, inverse kinematics, and each arm's planned joint reference."""

from .ik import solve_ik
from .planning import PlanCache, Reference, joint_rates, plan, plan_once
from .timing import LinearTiming, MinimumJerkTiming, Timing
from .trajectories import TRAJECTORIES, MinimumJerk, Sinusoid, Trajectory, register_trajectory
from .waypoints import Waypoints

__all__ = ["TRAJECTORIES", "LinearTiming", "MinimumJerk", "MinimumJerkTiming", "PlanCache",
           "Reference", "Sinusoid", "Timing", "Trajectory", "Waypoints", "joint_rates", "plan",
           "plan_once", "register_trajectory", "solve_ik"]

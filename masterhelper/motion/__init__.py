"""Motion: object trajectories, inverse kinematics, and each arm's planned joint reference."""

from .ik import solve_ik
from .planning import PlanCache, Reference, joint_rates, plan, plan_once
from .trajectories import TRAJECTORIES, MinimumJerk, Sinusoid, Trajectory, register_trajectory

__all__ = ["TRAJECTORIES", "MinimumJerk", "PlanCache", "Reference", "Sinusoid", "Trajectory",
           "joint_rates", "plan", "plan_once", "register_trajectory", "solve_ik"]

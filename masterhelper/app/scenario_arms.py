"""The scenario's arms: ``[[arms]]`` tables or a ``[ring]``, checked and loaded."""

from __future__ import annotations

import math
import os
import re

import numpy as np
import pinocchio as pin

from ..errors import FrameNotFound, InvalidValue, MasterHelperError, ShapeError
from ..model.arm import LIMIT_COORDINATES, Arm
from .checker import TableChecker, join_key
from .schema import CORE


class ArmBuilder(TableChecker):
    """The arm part of the scenario builder."""

    def arm_specs(self, arms) -> list[tuple[str, dict]]:
        if not isinstance(arms, list) or not arms:
            self.fail("arms", "expected one or more [[arms]] tables")
        specs = []
        for i, table in enumerate(arms):
            key = f"arms[{i}]"
            spec = self.section(table, CORE["arms"], key)
            if spec["base"] is None:
                spec["base"] = pin.SE3.Identity()
            specs.append((key, spec))
        names = [s["name"] for _, s in specs]
        for i, n in enumerate(names):
            if not n.strip():
                self.fail(f"arms[{i}].name", f"empty arm name {n!r}")
            if names.index(n) != i:
                self.fail(f"arms[{i}].name", f"duplicate arm name {n!r}")
        return specs

    def ring_specs(self, ring: dict, world: dict) -> list[tuple[str, dict]]:
        """m arms evenly on a circle about the world z axis through the object's
        start, each base facing the centre, each grasp on the object's rim."""
        m = ring["m"]
        specs = []
        for i in range(m):
            phi = 2 * math.pi * i / m
            radial = np.array([math.cos(phi), math.sin(phi), 0.0])
            base = pin.SE3(pin.utils.rotate("z", phi + math.pi + ring["base_yaw"]),
                           ring["radius"] * radial)
            # Tool z axis points at the object centre, tool x axis down.
            z = -radial
            x = np.array([0.0, 0.0, -1.0])
            R = np.column_stack([x, np.cross(z, x), z]) @ pin.rpy.rpyToMatrix(*ring["grasp_rpy"])
            grasp = pin.SE3(R, ring["grasp_radius"] * radial
                            + np.array([0.0, 0.0, ring["grasp_height"]]))
            limit = ring["torque_limit"]
            if ring["last_unlimited"] and i == m - 1:
                limit = "none"
            specs.append((f"ring (arm {i + 1})", {
                "name": f"arm{i + 1}", "robot": ring["robot"], "tool_frame": ring["tool_frame"],
                "base": base, "grasp": grasp, "torque_limit": limit,
                "limit_coordinates": "joint", "kp": ring["kp"], "kd": ring["kd"],
                "ik_seed": ring["ik_seed"], "locked_joints": ring["locked_joints"]}))
        return specs

    def arm(self, spec: dict, key: str, world: dict) -> Arm:
        robot = spec["robot"]
        looks_like_path = robot.endswith(".urdf") or "/" in robot or os.sep in robot
        source = str((self.path.parent / robot).resolve()) if looks_like_path else robot
        limit = spec["torque_limit"]
        if not (isinstance(limit, str) or isinstance(limit, list)):
            self.fail(join_key(key, "torque_limit"),
                      f"expected a list of numbers, \"urdf\" or \"none\", got {limit!r}")
        if isinstance(limit, list):
            limit = self.numbers(limit, join_key(key, "torque_limit"))
        elif limit not in ("urdf", "none"):
            self.fail(join_key(key, "torque_limit"),
                      f"expected a list of numbers, \"urdf\" or \"none\", got {limit!r}")
        coords = spec["limit_coordinates"]
        if coords not in LIMIT_COORDINATES:
            self.fail(join_key(key, "limit_coordinates"),
                      f"expected one of {LIMIT_COORDINATES}, got {coords!r}")
        locked = spec["locked_joints"] or ()
        names_ok = isinstance(locked, (list, tuple)) and all(isinstance(n, str) for n in locked)
        table_ok = isinstance(locked, dict) and all(
            isinstance(v, (int, float)) and not isinstance(v, bool) for v in locked.values())
        if not (names_ok or table_ok):
            self.fail(join_key(key, "locked_joints"),
                      f"expected a list of joint names or a table name = value, got {locked!r}")
        kwargs = dict(name=spec["name"], tool_frame=spec["tool_frame"], base_placement=spec["base"],
                      torque_limit=limit, limit_coordinates=coords, planar=world["planar"],
                      gravity=world["gravity"], ik_seed=spec["ik_seed"], locked_joints=locked)
        for gain in ("kp", "kd"):
            if spec[gain] < 0:
                self.fail(join_key(key, gain), f"gains must be >= 0, got {spec[gain]!r}")
        load = Arm.from_urdf if looks_like_path else Arm.from_robot_data
        try:
            return load(source, **kwargs)
        except MasterHelperError as exc:
            error = exc
        reason = str(error)
        k = arm_key(key, error, [(key, spec)])
        name = k.rsplit(".", 1)[-1]
        if isinstance(error, ShapeError) and name in spec:
            reason += f": {spec[name]!r}"
        self.fail(k, reason)


def arm_key(default: str, exc: MasterHelperError, specs: list[tuple[str, dict]]) -> str:
    """The scenario key of an arm's error: ``arms[i].<key>`` for a field the Arm or
    Team names (``"arm 'left'.torque_limit"``), else ``default``."""
    names = {spec["name"]: key for key, spec in specs}
    if isinstance(exc, FrameNotFound) and exc.arm in names:
        return join_key(names[exc.arm], "tool_frame")
    if isinstance(exc, InvalidValue):
        found = re.fullmatch(r"arm '(.*)'\.(\w+)", exc.field)
        if found and found.group(1) in names and found.group(2) in CORE["arms"]:
            return join_key(names[found.group(1)], found.group(2))
    if len(specs) == 1 and default == specs[0][0]:
        return join_key(default, "robot")
    return default

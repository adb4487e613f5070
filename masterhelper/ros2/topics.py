"""Which ROS 2 topics carry each arm, and how a message's joints map onto the model.

The names follow ros2_control: ``joint_state_broadcaster`` publishes
``sensor_msgs/msg/JointState`` (joints matched by name, in any order; several
arms may share one topic), an ``effort_controllers/JointGroupEffortController``
takes ``std_msgs/msg/Float64MultiArray`` on ``/<controller>/commands`` in its
configured joint order. A scenario's ``[arms.ros2]`` table overrides them per
arm (:data:`masterhelper.app.schema.SCHEMA` ``"arms.ros2"``). Nothing here
imports rclpy.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from ..app.scenario import Scenario
from ..app.schema import SCHEMA
from ..errors import MasterHelperError, ScenarioError, close_matches
from ..model.arm import Arm

#: The node's status (diagnostic_msgs/DiagnosticArray, the ROS convention that
#: rqt_robot_monitor and diagnostic_aggregator read).
STATUS_TOPIC = "/diagnostics"
#: std_srvs/Trigger that starts the reference.
START_SERVICE = "/masterhelper/start"
#: geometry_msgs/PoseStamped of the object (a motion-capture system's), world frame.
OBJECT_POSE_TOPIC = "/object/pose"


class JointMismatch(MasterHelperError):
    """A joint-state message that lacks one of the arm's joints (renamed or missing).

    Attributes:
        arm: The arm.
        joint: The joint the message lacks.
        topic: Where the message came from.
        received: The names the message had.
        expected: The arm's joints (a name among them is no candidate for a rename).
    """

    def __init__(self, arm: str, joint: str, topic: str, received: Sequence[str],
                 expected: Sequence[str] = ()):
        self.arm, self.joint, self.topic, self.received = arm, joint, topic, list(received)
        strangers = [n for n in self.received if n not in expected]  # not the arm's own
        hint = close_matches(joint, strangers, n=1)
        sug = f" (renamed to {hint[0]!r}?)" if hint else ""
        super().__init__(f"arm {arm!r}: joint {joint!r} missing from {topic}{sug}; "
                         f"the message names {', '.join(map(repr, self.received)) or 'none'}")


@dataclass(frozen=True)
class ArmTopics:
    """One arm's ROS 2 interface.

    Attributes:
        arm: The arm's name.
        joints: Its joint names on ROS, in the model's velocity order (one
            one-dof joint each).
        joint_states: sensor_msgs/JointState topic.
        commands: std_msgs/Float64MultiArray effort topic, values in ``joints`` order.
        wrench: geometry_msgs/WrenchStamped topic of its wrist F/T sensor.
    """

    arm: str
    joints: tuple[str, ...]
    joint_states: str
    commands: str
    wrench: str


def model_joint_names(arm: Arm) -> list[str]:
    """The arm model's joint names in velocity order; every joint must be one-dof
    (revolute or prismatic: one position, one velocity), as ros2_control's are."""
    names = []
    for jid in range(1, arm.model.njoints):
        joint = arm.model.joints[jid]
        if joint.nq != 1 or joint.nv != 1:
            raise MasterHelperError(f"arm {arm.name!r}: joint {arm.model.names[jid]!r} has "
                                    f"nq = {joint.nq}, nv = {joint.nv}; a JointState carries "
                                    "one position per joint (only one-dof joints)")
        names.append(arm.model.names[jid])
    return names


def arm_topics(scenario: Scenario) -> list[ArmTopics]:
    """Every arm's topics, cascade order: the ``[arms.ros2]`` table where the scenario
    gives one, else the defaults of :data:`SCHEMA` ``"arms.ros2"``.

    Raises:
        ScenarioError: an unknown key or a bad value in an ``[arms.ros2]`` table.
    """
    tables = {}
    raw_arms = scenario.raw.get("arms")
    if isinstance(raw_arms, list):
        for i, table in enumerate(raw_arms):
            if isinstance(table, dict):
                tables[table.get("name")] = (f"arms[{i}].ros2", table.get("ros2", {}))
    out = []
    for arm in scenario.team.arms:
        where, table = tables.get(arm.name, ("", {}))
        spec = _section(scenario, where, table)
        joints = spec["joints"]
        model_names = model_joint_names(arm)
        if joints is None:
            joints = model_names
        elif not (isinstance(joints, list) and all(isinstance(j, str) and j for j in joints)):
            raise ScenarioError(str(scenario.path), f"{where}.joints",
                                f"expected a list of joint names, got {joints!r}")
        elif len(joints) != len(model_names) or len(set(joints)) != len(joints):
            raise ScenarioError(str(scenario.path), f"{where}.joints",
                                f"expected {len(model_names)} distinct names (the model's "
                                f"{model_names}), got {joints!r}")
        controller = spec["controller"]
        default = SCHEMA["arms.ros2"]
        state = spec["joint_states"].replace("<arm>", arm.name)
        commands = spec["commands"].replace("<arm>", arm.name).replace("<controller>", controller)
        wrench = spec["wrench"].replace("<arm>", arm.name)
        for key, topic in (("joint_states", state), ("commands", commands), ("wrench", wrench)):
            if not _valid_topic(topic):
                raise ScenarioError(str(scenario.path), f"{where or 'arms.ros2'}.{key}",
                                    f"{topic!r} is not a ROS 2 topic name (letters, digits, "
                                    f"_ and /, default {default[key].default!r})")
        out.append(ArmTopics(arm.name, tuple(joints), state, commands, wrench))
    return out


def _section(scenario: Scenario, where: str, table) -> dict:
    spec = SCHEMA["arms.ros2"]
    if not isinstance(table, dict):
        raise ScenarioError(str(scenario.path), where, f"expected a table, got {table!r}")
    for key, value in table.items():
        if key not in spec:
            hint = close_matches(key, spec)
            sug = f"did you mean {hint[0]!r}?" if hint else f"known keys: {', '.join(spec)}"
            raise ScenarioError(str(scenario.path), f"{where}.{key}", f"unknown key; {sug}")
        if spec[key].kind == "str" and not isinstance(value, str):
            raise ScenarioError(str(scenario.path), f"{where}.{key}",
                                f"expected a string, got {value!r}")
    return {key: table.get(key, k.default) for key, k in spec.items()}


def _valid_topic(name: str) -> bool:
    body = name.lstrip("/")
    return bool(body) and all(c.isalnum() or c in "_/" for c in body) \
        and not body[0].isdigit() and "//" not in name and not name.endswith("/")


class JointMap:
    """Picks one arm's joints out of JointState messages, by name.

    The index map is rebuilt only when a message's name list changes (a
    publisher keeps its order), so a steady stream costs one comparison.

    Args:
        topics: The arm's topics (its ``joints`` in model order).
    """

    def __init__(self, topics: ArmTopics):
        self.topics = topics
        self._names: tuple[str, ...] | None = None
        self._index: np.ndarray | None = None

    def index(self, names: Sequence[str]) -> np.ndarray:
        """Positions in ``names`` of the arm's joints, model order.

        Raises:
            JointMismatch: a joint of the arm is not in ``names``.
        """
        names = tuple(names)
        if names != self._names:
            where = {n: i for i, n in enumerate(names)}
            for joint in self.topics.joints:
                if joint not in where:
                    raise JointMismatch(self.topics.arm, joint, self.topics.joint_states, names,
                                        self.topics.joints)
            self._index = np.array([where[j] for j in self.topics.joints], dtype=int)
            self._names = names
        return self._index

    def pick(self, names: Sequence[str], values: Sequence[float], what: str) -> np.ndarray:
        """The arm's entries of a JointState field (``position``, ``velocity``, ``effort``).

        Raises:
            JointMismatch: a joint missing from ``names``.
            MasterHelperError: ``values`` shorter than ``names``.
        """
        idx = self.index(names)
        values = np.asarray(values, dtype=float)
        if len(values) != len(names):
            raise MasterHelperError(f"arm {self.topics.arm!r}: {self.topics.joint_states} "
                                    f"has {len(names)} names but {len(values)} {what} values")
        return values[idx]

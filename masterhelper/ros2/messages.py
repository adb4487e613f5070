"""Conversions between the toolkit's arrays and the standard ROS 2 messages.

- ``sensor_msgs/msg/JointState``: names, positions [rad], velocities [rad/s],
  efforts [N m], header stamp;
- ``std_msgs/msg/Float64MultiArray``: one arm's effort command [N m];
- ``geometry_msgs/msg/PoseStamped`` ↔ ``pin.SE3`` (object pose, world frame);
- ``geometry_msgs/msg/WrenchStamped``: a tool's wrench ``[f; tau]`` in the tool
  frame (LOCAL) [N; N m];
- ``diagnostic_msgs/msg/DiagnosticArray``: a node's status, one
  ``DiagnosticStatus`` whose values are ``key = str(value)`` pairs.

Importing this module needs the ROS 2 wheels (``masterhelper[ros2]``).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence

import numpy as np
import pinocchio as pin
from builtin_interfaces.msg import Time
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from geometry_msgs.msg import PoseStamped, WrenchStamped
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray

#: DiagnosticStatus levels.
OK, WARN, ERROR = DiagnosticStatus.OK, DiagnosticStatus.WARN, DiagnosticStatus.ERROR


def seconds(stamp: Time) -> float:
    """A header stamp in seconds."""
    return stamp.sec + 1e-9 * stamp.nanosec


def stamp_of(t: float) -> Time:
    """Seconds as a header stamp."""
    sec = int(np.floor(t))
    return Time(sec=sec, nanosec=int((t - sec) * 1e9))


def joint_state(names: Sequence[str], q: np.ndarray, v: np.ndarray, effort: np.ndarray,
                t: float, frame: str = "") -> JointState:
    """A JointState: per joint name, position, velocity and effort, stamped ``t`` [s]."""
    msg = JointState()
    msg.header.stamp = stamp_of(t)
    msg.header.frame_id = frame
    msg.name = list(names)
    msg.position = [float(x) for x in q]
    msg.velocity = [float(x) for x in v]
    msg.effort = [float(x) for x in effort]
    return msg


def effort_command(tau: np.ndarray) -> Float64MultiArray:
    """One arm's effort command, values in its controller's joint order [N m]."""
    msg = Float64MultiArray()
    msg.data = [float(x) for x in tau]
    return msg


def pose_stamped(pose: pin.SE3, t: float, frame: str = "world") -> PoseStamped:
    """A world placement as a PoseStamped (quaternion x, y, z, w)."""
    msg = PoseStamped()
    msg.header.stamp = stamp_of(t)
    msg.header.frame_id = frame
    p = msg.pose.position
    p.x, p.y, p.z = (float(x) for x in pose.translation)
    quat = pin.Quaternion(pose.rotation)
    o = msg.pose.orientation
    o.x, o.y, o.z, o.w = float(quat.x), float(quat.y), float(quat.z), float(quat.w)
    return msg


def se3_of(msg: PoseStamped) -> pin.SE3:
    """A PoseStamped's placement."""
    p, o = msg.pose.position, msg.pose.orientation
    quat = pin.Quaternion(o.w, o.x, o.y, o.z)
    quat.normalize()
    return pin.SE3(quat.toRotationMatrix(), np.array([p.x, p.y, p.z]))


def wrench_stamped(wrench: np.ndarray, t: float, frame: str) -> WrenchStamped:
    """A 6-D wrench ``[f; tau]`` [N; N m] in ``frame`` as a WrenchStamped."""
    msg = WrenchStamped()
    msg.header.stamp = stamp_of(t)
    msg.header.frame_id = frame
    f, tau = msg.wrench.force, msg.wrench.torque
    f.x, f.y, f.z = (float(x) for x in wrench[:3])
    tau.x, tau.y, tau.z = (float(x) for x in wrench[3:6])
    return msg


def wrench_of(msg: WrenchStamped) -> np.ndarray:
    """A WrenchStamped as ``[f; tau]``, shape (6,) [N; N m], in its header's frame."""
    f, tau = msg.wrench.force, msg.wrench.torque
    return np.array([f.x, f.y, f.z, tau.x, tau.y, tau.z])


def diagnostics(name: str, level: int, message: str, values: Mapping[str, object],
                t: float, hardware_id: str = "") -> DiagnosticArray:
    """One status as a DiagnosticArray (``/diagnostics``): ``message`` is one line."""
    status = DiagnosticStatus(level=level, name=name, message=message,
                              hardware_id=hardware_id)
    status.values = [KeyValue(key=k, value=str(v)) for k, v in values.items()]
    arr = DiagnosticArray(status=[status])
    arr.header.stamp = stamp_of(t)
    return arr


def values_of(status: DiagnosticStatus) -> dict[str, str]:
    """A status's key-value pairs."""
    return {kv.key: kv.value for kv in status.values}

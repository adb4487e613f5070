"""ROS 2: the cascade as a node driving a ros2_control team, and a simulated team.

- :mod:`.topics`: each arm's topics (``[arms.ros2]``), joints matched by name;
- :mod:`.pacing`: the real-time loop's deadlines and self-measurement;
- :mod:`.session`: the controller's watchdogs, start check, safe action and log;
- :mod:`.messages`: arrays ↔ standard messages;
- :mod:`.context`: rclpy set-up with SIGINT/SIGTERM as a polled flag;
- :mod:`.controller_node`, :mod:`.plant_node`: the two nodes and their loops;
- :mod:`.outputs`: the controller's run folder, as ``masterhelper run`` writes it.

The package imports without rclpy: only :mod:`.messages`, :mod:`.context` and
the node modules need the ROS 2 wheels (``pip install 'masterhelper[ros2]'``);
:func:`require` says in one line what is missing.
"""

from __future__ import annotations

import importlib

from ..errors import MissingDependency

#: The ROS 2 wheels the nodes use (the ``ros2`` extra).
ROS2_WHEELS = ("ros-rclpy", "ros-rmw-fastrtps-cpp", "ros-sensor-msgs", "ros-std-msgs",
               "ros-geometry-msgs", "ros-std-srvs", "ros-diagnostic-msgs")
#: The Python modules they provide, in the order :func:`require` tries them.
ROS2_MODULES = ("rclpy", "sensor_msgs.msg", "std_msgs.msg", "geometry_msgs.msg",
                "std_srvs.srv", "diagnostic_msgs.msg")


def require(command: str = "ros2") -> None:
    """Fail in one line, naming what to install, unless the ROS 2 wheels import.

    Raises:
        MissingDependency: a module of :data:`ROS2_MODULES` does not import.
    """
    for module in ROS2_MODULES:
        try:
            importlib.import_module(module)
        except Exception as exc:  # ImportError, or a missing shared library (OSError)
            why = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
            raise MissingDependency(
                "masterhelper[ros2]",
                f"`masterhelper {command}` ({module}: {why}; the wheels "
                f"{' '.join(ROS2_WHEELS)})") from None

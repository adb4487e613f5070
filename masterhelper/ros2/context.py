"""rclpy set-up for a command: its own context, an events executor pumped from the
control loop, and SIGINT/SIGTERM as a polled flag.

The loop runs in one thread and serves its callbacks (messages, the start
service) while it waits for its next deadline, with rclpy's events executor
(``rclpy.experimental.EventsExecutor``, C++). Measured here: an idle
``spin_once`` of rclpy's Python ``SingleThreadedExecutor`` costs about
0.45 ms, half a control period; the events executor's about 0.08 ms, and a
message's callback with it about 0.1 ms. (Spinning the events executor in a
second thread does not work: it keeps the GIL and the loop starves.)
rclpy's own signal handlers would raise inside the executor; here a signal
only sets :attr:`RosContext.interrupted`, which the loops poll each period, so
a node stops the same way on Ctrl-C, on SIGTERM and on a watchdog: it
commands its safe action, says why, and writes what it has.
"""

from __future__ import annotations

import signal

import rclpy
from rclpy.context import Context
from rclpy.experimental import EventsExecutor
from rclpy.node import Node
from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy
from rclpy.signals import SignalHandlerOptions

#: Joint states and other sensor streams: only the newest matters. Best effort
#: subscribes to reliable and best-effort publishers alike.
SENSOR_QOS = QoSProfile(depth=1, history=HistoryPolicy.KEEP_LAST,
                        reliability=ReliabilityPolicy.BEST_EFFORT)
#: Commands and status: reliable, newest only (what ros2_control's
#: forward_command_controller subscribes with, the system default, accepts).
COMMAND_QOS = QoSProfile(depth=1, history=HistoryPolicy.KEEP_LAST,
                         reliability=ReliabilityPolicy.RELIABLE)


class RosContext:
    """An rclpy context and a single-threaded executor for one node; a context manager.

    Attributes:
        interrupted: The name of the signal received (SIGINT, SIGTERM), or "".
    """

    SIGNALS = (signal.SIGINT, signal.SIGTERM)

    def __init__(self):
        self.context = Context()
        self.executor = None
        self.interrupted = ""
        self._old = {}

    def __enter__(self) -> RosContext:
        rclpy.init(context=self.context, signal_handler_options=SignalHandlerOptions.NO)
        self.executor = EventsExecutor(context=self.context)
        for signum in self.SIGNALS:
            self._old[signum] = signal.signal(signum, self._handle)
        return self

    def _handle(self, signum, frame) -> None:
        self.interrupted = signal.Signals(signum).name

    def add(self, node: Node) -> Node:
        """Serve ``node``'s callbacks from :meth:`pump`."""
        self.executor.add_node(node)
        return node

    def pump(self, timeout: float) -> None:
        """Serve a ready callback, waiting at most ``timeout`` [s] for one."""
        self.executor.spin_once(timeout_sec=max(timeout, 0.0))

    def __exit__(self, *exc) -> bool:
        for signum, old in self._old.items():
            if old is not None:
                signal.signal(signum, old)
        self._old = {}
        if self.executor is not None:
            self.executor.shutdown()
        if self.context.ok():
            rclpy.shutdown(context=self.context)
        return False

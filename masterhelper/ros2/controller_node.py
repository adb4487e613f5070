"""``masterhelper ros2``: the scenario's controller as a ROS 2 node, at the control rate.

The controller is :func:`masterhelper.app.runner.controller_for`'s, so every
allocator, its options and its robust variant run as in ``masterhelper run``
(and options that factory gains later, with it); the object-level feedback
(``control.object_feedback``) is ``object_feedback_for``'s, fed by the object
pose topic, and the squeeze feedback (``control.squeeze_feedback``)
``squeeze_feedback_for``'s, fed by the wrench topics. Per period (:class:`Pacer`,
absolute deadlines): serve messages until the deadline, then
:meth:`ControlSession.tick` on the newest joint states, publish each arm's
effort, record what the loop measured of itself. Topics: :mod:`.topics`.
"""

from __future__ import annotations

import math
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass
from functools import partial
from pathlib import Path

import numpy as np
from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import PoseStamped, WrenchStamped
from rclpy.node import Node
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray
from std_srvs.srv import Trigger

from ..app.assemble import object_feedback_for, squeeze_feedback_for
from ..app.order import resolve_order
from ..app.outputs import check_writable
from ..app.runner import controller_for, reference_for
from ..app.scenario import Scenario
from ..sim.log import Log
from . import messages
from .context import COMMAND_QOS, SENSOR_QOS, RosContext
from .outputs import write_run
from .pacing import LoopStats, Pacer, set_realtime
from .session import ControlSession, measurements_of
from .topics import OBJECT_POSE_TOPIC, START_SERVICE, STATUS_TOPIC, arm_topics

#: The status's name on /diagnostics.
STATUS_NAME = "masterhelper: controller"
#: Status messages per second while running.
STATUS_RATE_HZ = 10.0
#: How long a stopping node waits for its last messages to leave [s].
LINGER_S = 0.05


class ControllerNode(Node):
    """Subscriptions, publishers and the start service around a :class:`ControlSession`.

    Args:
        session: The session the messages feed.
        context: The rclpy context.
        measurements: Extra measurements to subscribe to (:data:`EXTRA_MEASUREMENTS`).
    """

    def __init__(self, session: ControlSession, context, measurements: tuple[str, ...] = ()):
        super().__init__("masterhelper_controller", context=context)
        self.session = session
        topics = session.topics
        for topic in dict.fromkeys(t.joint_states for t in topics):  # shared topics once
            self.create_subscription(JointState, topic, partial(self._on_state, topic),
                                     SENSOR_QOS)
        self.commands = [self.create_publisher(Float64MultiArray, t.commands, COMMAND_QOS)
                         for t in topics]
        self.status = self.create_publisher(DiagnosticArray, STATUS_TOPIC, 10)
        self.create_service(Trigger, START_SERVICE, self._on_start)
        self.start_replies: list[str] = []
        if "wrench" in measurements:
            team = session.team
            self._wrenches = np.zeros((team.m, team.dim))
            for i, t in enumerate(topics):
                self.create_subscription(WrenchStamped, t.wrench, partial(self._on_wrench, i),
                                         SENSOR_QOS)
        if "object_pose" in measurements:
            self.create_subscription(PoseStamped, OBJECT_POSE_TOPIC, self._on_pose, SENSOR_QOS)

    def _on_state(self, topic: str, msg: JointState) -> None:
        self.session.receive(topic, msg.name, msg.position, msg.velocity, msg.effort,
                             messages.seconds(msg.header.stamp))

    def _on_wrench(self, i: int, msg: WrenchStamped) -> None:
        self._wrenches[i] = messages.wrench_of(msg)[self.session.team.rows]
        self.session.receive_extra("wrench", self._wrenches.copy())

    def _on_pose(self, msg: PoseStamped) -> None:
        self.session.receive_extra("object_pose", messages.se3_of(msg))

    def _on_start(self, request, response):
        response.success, response.message = self.session.request_start()
        self.start_replies.append(response.message)
        return response

    def publish(self, torques: list[np.ndarray]) -> None:
        """Each arm's effort command, in its ``joints`` order."""
        for pub, tau in zip(self.commands, torques):
            pub.publish(messages.effort_command(tau))

    def publish_status(self, stats: LoopStats, k: int) -> None:
        """The session's state on /diagnostics (one line, and the loop's numbers)."""
        s = self.session
        state = "stopped" if s.stopped else ("running" if s.started else "waiting for start")
        level = messages.OK
        if s.stopped and not s.complete:
            level = messages.ERROR
        recent = np.diff(stats.wake[-1000:]) if len(stats.wake) > 1 else np.zeros(0)
        saturated = [f"{t.arm}/{t.joints[j]}" for t, sat in zip(s.topics, s.saturated)
                     for j in np.flatnonzero(sat)]
        values = {"state": state, "step": max(k, 0), "loop_period_s": stats.last_period(),
                  "jitter_s": float(np.std(recent)) if len(recent) else 0.0,
                  "deadline_misses": stats.misses, "unmet_torque_Nm": s.unmet_norm,
                  "saturated_joints": " ".join(saturated), "stop_reason": s.stop_reason,
                  "complete": s.complete}
        message = s.stop_reason or ("complete" if s.complete else state)
        self.status.publish(messages.diagnostics(STATUS_NAME, level, message, values,
                                                 time.time()))


@dataclass
class ControlResult:
    """What :func:`control` produced."""

    out_dir: Path
    summary: dict
    log: Log
    files: list[Path]


def control(scenario: Scenario, out_dir: str | Path | None = None, allocator: str | None = None,
            *, stale_periods: int = 3, start_tolerance: float = 0.01,
            unmet_tolerance: float = 1e-6, autostart: bool = False,
            start_timeout: float = 0.0, rt_priority: int = 0, predict: bool = True,
            plots: bool | None = None, replay: bool | None = None,
            say: Callable[[str], None] | None = None) -> ControlResult:
    """Run the scenario's controller as a ROS 2 node until the reference ends or it stops.

    Args:
        scenario: The scenario.
        out_dir: Run folder; the scenario's ``output.dir`` or runs/<name>-ros2 if None.
        allocator: Override the scenario's allocator.
        stale_periods: Control periods without a new joint state that stop the run.
        start_tolerance: Largest joint distance from the start pose at the start [rad].
        unmet_tolerance: Unmet torque that stops the run [N m].
        autostart: Start by itself as soon as the team is at the start pose (else
            on the std_srvs/Trigger service ``/masterhelper/start``).
        start_timeout: Stop if not started after this long [s]; 0: wait forever.
        rt_priority: SCHED_FIFO priority of the loop (:func:`set_realtime`); 0: off.
        predict: Predict each joint state forward over its age (latency
            compensation, :mod:`.session`); False: use the states as they are.
        plots, replay: Override the scenario's output switches.
        say: Where one-line messages go (stderr if None).

    Returns:
        The run folder, summary, log and files, written as ``masterhelper run`` does
        (``complete`` false and ``stop_reason`` when a watchdog or a signal stopped it).
    """
    say = say or (lambda line: print(f"masterhelper ros2: {line}", file=sys.stderr, flush=True))
    allocator = allocator or scenario.allocator
    out_dir = Path(out_dir or scenario.output_dir or Path("runs") / f"{scenario.name}-ros2")
    check_writable(out_dir)
    scenario, _ = resolve_order(scenario)  # control.order = "auto": the chosen order
    topics = arm_topics(scenario)
    ref = reference_for(scenario)
    ctrl = controller_for(scenario, allocator)
    feedback = object_feedback_for(scenario)
    squeeze = squeeze_feedback_for(scenario, ctrl)
    measurements = (measurements_of(ctrl) + (("object_pose",) if feedback is not None else ())
                    + (("wrench",) if squeeze is not None else ()))
    session = ControlSession(scenario.team, topics, ref, ctrl, stale_periods=stale_periods,
                             start_tolerance=start_tolerance, unmet_tolerance=unmet_tolerance,
                             object_feedback=feedback, squeeze_feedback=squeeze,
                             predict=predict)
    session.warm_up()
    set_realtime(rt_priority)
    stats = LoopStats(scenario.control_dt)
    wall = time.perf_counter()
    with RosContext() as ros:
        node = ros.add(ControllerNode(session, ros.context, tuple(dict.fromkeys(measurements))))
        say(f"{scenario.name}: {allocator} at {1 / scenario.control_dt:g} Hz; reading "
            + ", ".join(dict.fromkeys(t.joint_states for t in topics)) + "; start: "
            + ("automatic at the start pose" if autostart else
               f"call {START_SERVICE} (std_srvs/Trigger)"))
        _loop(node, ros, session, stats, scenario.control_dt, autostart, start_timeout, say)
        node.publish_status(stats, session.k)
        time.sleep(LINGER_S)  # let the last command and status leave before shutdown
    wall = time.perf_counter() - wall
    log = session.log()
    say(f"stopped: {session.stop_reason}" if session.stop_reason else
        f"complete: {len(log.t)} steps")
    loop = {**stats.summary(), "latency_compensation": predict}
    summary, files = write_run(scenario, out_dir, allocator, ctrl, log, loop,
                               topics, wall, plots=plots, replay=replay,
                               wrenches_measured="wrench" in measurements)
    return ControlResult(out_dir, summary, log, files)


def _loop(node: ControllerNode, ros: RosContext, session: ControlSession, stats: LoopStats,
          dt: float, autostart: bool, start_timeout: float, say: Callable[[str], None]) -> None:
    """The control loop: one :meth:`ControlSession.tick` per period until it stops."""
    pacer = Pacer(dt, ros.pump, drain=len(session.topics) + 1)
    status_every = max(1, int(round(1.0 / (STATUS_RATE_HZ * dt))))
    k_start, k_prev, refused, replies = None, 0, "", 0
    while not session.stopped:
        k_wall = pacer.wait_next()
        wake = time.perf_counter()
        if ros.interrupted:
            k = k_wall - k_start if k_start is not None else 0
            node.publish(session.stop(f"{_where(session, k)}: interrupted ({ros.interrupted})"))
            break
        if autostart and not session.started and not math.isinf(session.start_distance()[0]):
            ok, message = session.request_start()
            if not ok and message != refused:
                say(message)
                refused = message
            if ok:
                say(message)
        for message in node.start_replies[replies:]:
            say(message)
        replies = len(node.start_replies)
        if session.started and k_start is None:
            k_start = k_wall
        if (not session.started and start_timeout > 0
                and k_wall * dt > start_timeout):
            node.publish(session.stop(f"before the start: no start signal within "
                                      f"{start_timeout:g} s"))
            break
        k = k_wall - k_start if k_start is not None else 0
        torques = session.tick(k)
        if torques is not None:
            node.publish(torques)
        if k_start is not None:
            age = time.time() - session.newest_stamp()
            stats.add(wake, time.perf_counter() - wake, age,
                      skipped=max(0, k_wall - k_prev - 1) if k > 0 else 0)
        k_prev = k_wall
        if k_wall % status_every == 0:
            node.publish_status(stats, k)


def _where(session: ControlSession, k: int) -> str:
    if not session.started:
        return "before the start"
    return f"t = {session.ref.times[min(k, len(session.ref.times) - 1)]:.4g} s"

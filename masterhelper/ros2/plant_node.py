"""``masterhelper ros2-sim``: the scenario's plant served at real time on the team's topics.

The plant is :func:`masterhelper.app.runner.plant_for`'s (rigid closed chain or
MuJoCo, every ``[plant]`` perturbation), read through the scenario's sensor
(noise, delay). It starts at the reference's start pose, **braked** (held
still) until the first effort command arrives, as a real arm waits on its
brakes. Then, each control period: hold every arm's newest command over the
period (zero-order hold, the plant's own sub-steps), publish each arm's
JointState (the efforts the plant applied), its tool wrench (WrenchStamped,
tool frame) and the object pose (PoseStamped, world), as a team with
joint_state_broadcaster, wrist F/T sensors and motion capture would.

Real time: simulated time follows the wall clock; after an overrun the plant
catches up (several periods back to back under the held command). Each state is
stamped with the instant it is the state at (the period's deadline, on the
system clock), not with when it was sent, as a hardware interface stamps what
it read at the start of its cycle: a publication held up by the host does not
make the state look newer than it is.

Watchdog: no new command for an arm for more than ``stale_periods`` periods
puts every arm on zero effort, said in one line and on /diagnostics; fresh
commands from every arm resume it.
"""

from __future__ import annotations

import sys
import threading
import time
from collections.abc import Callable
from functools import partial

import numpy as np
from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import PoseStamped, WrenchStamped
from rclpy.node import Node
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray

from ..app.assemble import sensors_for
from ..app.runner import plant_for, reference_for
from ..app.scenario import Scenario
from ..sim.plants import make_sensor
from . import messages
from .context import COMMAND_QOS, RosContext
from .pacing import LoopStats, Pacer, set_realtime
from .topics import OBJECT_POSE_TOPIC, STATUS_TOPIC, ArmTopics, arm_topics

STATUS_NAME = "masterhelper: ros2-sim"
STATUS_RATE_HZ = 10.0


class PlantNode(Node):
    """Command subscriptions and state publishers of a simulated team.

    Args:
        topics: Per arm (cascade order), its topics.
        context: The rclpy context.
    """

    def __init__(self, topics: list[ArmTopics], context):
        super().__init__("masterhelper_sim", context=context)
        self.topics = topics
        m = len(topics)
        self.command: list[np.ndarray | None] = [None] * m
        self.fresh = [False] * m
        self.bad = ""  # the first malformed command, reported once
        self.lock = threading.Lock()  # for executors that serve it from another thread
        for i, t in enumerate(topics):
            self.create_subscription(Float64MultiArray, t.commands, partial(self._on_command, i),
                                     COMMAND_QOS)
        self.states = {topic: self.create_publisher(JointState, topic, COMMAND_QOS)
                       for topic in dict.fromkeys(t.joint_states for t in topics)}
        self.wrenches = [self.create_publisher(WrenchStamped, t.wrench, COMMAND_QOS)
                         for t in topics]
        self.pose = self.create_publisher(PoseStamped, OBJECT_POSE_TOPIC, COMMAND_QOS)
        self.status = self.create_publisher(DiagnosticArray, STATUS_TOPIC, 10)

    def _on_command(self, i: int, msg: Float64MultiArray) -> None:
        tau = np.asarray(msg.data, dtype=float)
        n = len(self.topics[i].joints)
        if tau.shape != (n,) or not np.all(np.isfinite(tau)):
            self.bad = self.bad or (f"arm {self.topics[i].arm!r}: ignored a command on "
                                    f"{self.topics[i].commands} with {len(tau)} values "
                                    f"(expected {n} finite)")
            return
        with self.lock:
            self.command[i] = tau
            self.fresh[i] = True

    def take(self) -> tuple[list[np.ndarray | None], list[bool]]:
        """The newest command of every arm, and which are new since the last take."""
        with self.lock:
            fresh = list(self.fresh)
            self.fresh = [False] * len(self.fresh)
            return list(self.command), fresh

    def publish_state(self, qs, vs, applied, t: float) -> None:
        """Every arm's JointState (shared topics carry every arm on them), stamped ``t`` [s]."""
        by_topic: dict[str, tuple[list, list, list, list]] = {}
        for i, top in enumerate(self.topics):
            names, q, v, e = by_topic.setdefault(top.joint_states, ([], [], [], []))
            names += top.joints
            q += list(qs[i])
            v += list(vs[i])
            e += list(applied[i])
        for topic, (names, q, v, e) in by_topic.items():
            self.states[topic].publish(messages.joint_state(names, q, v, e, t))

    def publish_sensors(self, wrenches: np.ndarray, pose, t: float) -> None:
        """Each tool's wrench (task rows padded to 6, tool frame) and the object pose."""
        for i, top in enumerate(self.topics):
            self.wrenches[i].publish(messages.wrench_stamped(wrenches[i], t,
                                                             f"{top.arm}/tool"))
        self.pose.publish(messages.pose_stamped(pose, t))


def serve(scenario: Scenario, *, stale_periods: int = 3, duration: float = 0.0,
          sensors: bool = False, rt_priority: int = 0,
          say: Callable[[str], None] | None = None) -> dict:
    """Serve the scenario's plant until a signal (or ``duration`` [s] of wall time, if > 0).

    Args:
        scenario: The scenario (its plant, sensor, rates and topics).
        stale_periods: More periods than this without a command: zero effort.
        duration: Stop after this long [s, wall time]; 0: until a signal.
        sensors: Also publish each tool's wrench and the object pose every period
            (three more messages a period). A scenario with ``[sensors]`` always
            publishes them, as its sensors read them (noise, rate).
        rt_priority: SCHED_FIFO priority of the loop (:func:`set_realtime`); 0: off.
        say: Where one-line messages go (stderr if None).

    Returns:
        Its account: ``steps``, ``zero_effort_events`` (one-line reasons),
        ``stop_reason`` and the loop's measurements (:meth:`LoopStats.summary`).
    """
    say = say or (lambda line: print(f"masterhelper ros2-sim: {line}", file=sys.stderr,
                                     flush=True))
    team = scenario.team
    topics = arm_topics(scenario)
    start = reference_for(scenario, np.array([0.0]))
    plant = plant_for(scenario)
    sensor = make_sensor(team, scenario.plant)
    q0 = [start.q[i][0] for i in range(team.m)]
    v0 = [start.v[i][0] for i in range(team.m)]
    # One period simulated and undone: what the plant builds on first use is not
    # built inside the first period after the release.
    plant.reset(q0, v0, start.object_poses[0], start.object_twists[0])
    plant.advance([np.zeros(a.nv) for a in team.arms], scenario.control_dt, scenario.sim_dt)
    plant.reset(q0, v0, start.object_poses[0], start.object_twists[0])
    dt = scenario.control_dt
    suite = sensors_for(scenario)  # [sensors]: served with their noise and rate
    set_realtime(rt_priority)
    stats = LoopStats(dt)
    events: list[str] = []
    stop_reason = ""
    with RosContext() as ros:
        node = ros.add(PlantNode(topics, ros.context))
        say(f"{scenario.name}: {scenario.plant.engine} plant at {1 / dt:g} Hz on "
            + ", ".join(t.joint_states for t in topics) + "; braked until the first command")
        pacer = Pacer(dt, ros.pump, drain=len(topics) + 1)
        since = [0] * team.m
        zero = [np.zeros(a.nv) for a in team.arms]
        released, zeroed, bad_said = False, False, ""
        applied = zero
        wrenches = np.zeros((team.m, 6))
        k_prev, t_sim = 0, 0.0
        status_every = max(1, int(round(1.0 / (STATUS_RATE_HZ * dt))))
        qs, vs = plant.measure()
        epoch = time.time() - time.perf_counter()  # perf_counter -> system clock [s]
        while True:
            k = pacer.wait_next()
            wake = time.perf_counter()
            periods = k - k_prev
            k_prev = k
            if ros.interrupted:
                stop_reason = f"interrupted ({ros.interrupted})"
                break
            if duration > 0 and k * dt >= duration:
                break
            if node.bad and node.bad != bad_said:
                say(node.bad)
                bad_said = node.bad
            command, fresh = node.take()
            for i in range(team.m):
                since[i] = 0 if fresh[i] else since[i] + periods
            released = released or all(c is not None for c in command)
            if released:
                worst = int(np.argmax(since))
                if since[worst] > stale_periods and not zeroed:
                    zeroed = True
                    top = topics[worst]
                    events.append(f"t = {t_sim:.4g} s: no command on {top.commands} for "
                                  f"{since[worst]} periods (watchdog: {stale_periods}): "
                                  "zero effort")
                    say(events[-1])
                elif zeroed and max(since) == 0:
                    zeroed = False
                    say(f"t = {t_sim:.4g} s: commands back on every arm: resumed")
                torques = zero if zeroed else command
                for _ in range(periods):  # real time: catch up after an overrun
                    adv = plant.advance(torques, dt, scenario.sim_dt)
                    t_sim += dt
                applied = adv.applied
                wrenches = np.zeros((team.m, 6))
                wrenches[:, team.rows] = adv.wrenches
                qs, vs = plant.measure()
                if not all(np.all(np.isfinite(x)) for x in qs + vs):
                    stop_reason = f"t = {t_sim:.4g} s: the plant's state became NaN or infinite"
                    break
            read_q, read_v = sensor.read(qs, vs)
            now = epoch + pacer.t0 + k * dt  # the instant the state is at
            node.publish_state(read_q, read_v, applied, now)
            if suite is not None:
                readings = suite.read(plant)
                pose = readings.get("object_pose", plant.object_pose())
                ft = readings.get("wrist_ft")
                if ft is not None:
                    wrenches = np.zeros((team.m, 6))
                    wrenches[:, team.rows] = ft
                node.publish_sensors(wrenches, pose, now)
            elif sensors or suite is not None:
                node.publish_sensors(wrenches, plant.object_pose(), now)
            stats.add(wake, time.perf_counter() - wake, skipped=max(0, periods - 1))
            if k % status_every == 0:
                _status(node, stats, released, zeroed, since, events, stop_reason)
        _status(node, stats, released, zeroed, since, events, stop_reason)
        time.sleep(0.05)  # let the last status leave before shutdown
    if stop_reason:
        say(f"stopped: {stop_reason}")
    return {"steps": stats.summary()["steps"], "zero_effort_events": events,
            "stop_reason": stop_reason, "loop": stats.summary()}


def _status(node: PlantNode, stats: LoopStats, released: bool, zeroed: bool,
            since: list[int], events: list[str], stop_reason: str) -> None:
    state = "braked" if not released else ("zero effort" if zeroed else "running")
    level = messages.ERROR if stop_reason else (messages.WARN if zeroed else messages.OK)
    message = stop_reason or (events[-1] if zeroed and events else state)
    values = {"state": state, "step": len(stats.wake), "loop_period_s": stats.last_period(),
              "deadline_misses": stats.misses,
              "periods_since_command": max(since) if since else 0,
              "zero_effort_events": len(events), "stop_reason": stop_reason}
    node.status.publish(messages.diagnostics(STATUS_NAME, level, message, values, time.time()))

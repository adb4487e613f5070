"""The controller's side of a ROS 2 loop, on arrays: newest measurements in,
effort commands out, the watchdogs, the start check and the run's log.

:class:`ControlSession` knows nothing of rclpy; the node
(:mod:`masterhelper.ros2.controller_node`) feeds it the messages' contents and
publishes what :meth:`ControlSession.tick` returns, once per control period.

**Safe action: gravity hold.** When the session stops (a watchdog, a signal,
or the end of the reference) it commands, once, the torques that hold the team
and its payload still at the last valid measured configuration: the scenario's
own controller on the reference ``(q, 0, 0)`` at state ``(q, 0)``, i.e. the
static weight of arms and payload, shared by the allocator within the limits.
Zero effort would drop the payload (the arms of ``ur5_pair_box`` cannot hold
12 kg without torque), and ros2_control's forward command controllers keep the
last command they got, so the last command must be one that is safe to keep.
Without any valid state (none received, or only non-finite ones) it commands
zero effort.

**Latency compensation.** A joint state is some time old when a period uses it:
the transport, the period it waited, a stall of either process. Computed torque
on an old state pushes the team ahead of the reference by that age (the
feedback sees the reference of now against a state of then). So each arm's
newest state is first predicted forward over its age (now minus its header
stamp), at the reference acceleration: ``q (+) (v s + a s^2 / 2)``, ``v + a s``,
with ``s`` clipped to ``[0, (stale_periods + 1) dt]`` (a state older than that
is the stale watchdog's). That needs the stamps on
this node's clock (one host, or hosts synchronized by chrony or PTP, as
ros2_control's ``joint_state_broadcaster`` stamps with system time); the start
is refused when they are not, and ``predict=False`` (``--no-predict``) uses the
states as they are.

**What the log says.** Rows hold the states as measured, and the object error
of a row is the measured pose against the reference at the instant of the
measurement (its stamp), not at the period's: a state 20 ms old compared with
the reference of now would show the reference's 20 ms of motion as error.
"""

from __future__ import annotations

import math
import threading
import time
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import pinocchio as pin

from ..control.compiled import CompiledCascade
from ..control.state import ReferenceSample, TeamState
from ..errors import MasterHelperError
from ..model.team import Team
from ..motion.planning import Reference
from ..sim.log import Log, Recorder
from ..sim.reference_source import ArraySource
from .topics import ArmTopics, JointMap

#: Measurements beyond joint states that a controller may ask for in its
#: ``measurements`` attribute (a tuple of these names); the node subscribes to
#: their topics only then.
EXTRA_MEASUREMENTS = ("wrench", "object_pose")


@dataclass
class Reading:
    """One arm's newest joint state.

    Attributes:
        q: Positions, model order, shape (nq,) [rad or m].
        v: Velocities, shape (nv,) [rad/s or m/s].
        effort: Efforts the hardware reports, shape (nv,) [N m], or None.
        stamp: The message's header stamp [s, system time].
    """

    q: np.ndarray
    v: np.ndarray
    effort: np.ndarray | None
    stamp: float


def measurements_of(controller) -> tuple[str, ...]:
    """The extra measurements (:data:`EXTRA_MEASUREMENTS`) a controller reads."""
    wanted = tuple(getattr(controller, "measurements", ()))
    unknown = [w for w in wanted if w not in EXTRA_MEASUREMENTS]
    if unknown:
        raise MasterHelperError(f"controller asks for unknown measurements {unknown}; "
                                f"known: {EXTRA_MEASUREMENTS}")
    return wanted


class ControlSession:
    """The controller's watchdogs, start check and log around its allocator.

    Args:
        team: The controller's team (cascade order).
        topics: Per arm (cascade order), its topics.
        ref: The reference at the control instants.
        controller: The allocator (``masterhelper.app.runner.controller_for``).
        stale_periods: A joint state older than this many control steps stops the run.
        start_tolerance: Largest joint distance from the start pose at which the
            reference may start [rad or m].
        unmet_tolerance: Unmet torque norm above which the run stops [N m] (on a
            step from fresh states; steps on a stale one are the stale watchdog's).
        object_feedback: The scenario's object-level feedback
            (:class:`~masterhelper.control.object_feedback.ObjectPoseFeedback`, as
            ``masterhelper.app.runner`` builds it) or None; it corrects each step's
            reference from the newest ``object_pose`` measurement, as in a run.
        squeeze_feedback: The scenario's squeeze feedback
            (:class:`~masterhelper.control.squeeze_feedback.SqueezeFeedback`) or None;
            it retargets the controller's squeeze from the newest ``wrench``
            measurement (and ``object_pose`` where received), as in a run.
        predict: Predict each state forward over its age (module docstring); False:
            use the newest states as they are.
    """

    def __init__(self, team: Team, topics: Sequence[ArmTopics], ref: Reference, controller,
                 *, stale_periods: int = 3, start_tolerance: float = 0.01,
                 unmet_tolerance: float = 1e-6, object_feedback=None, squeeze_feedback=None,
                 predict: bool = True):
        self.team, self.topics, self.ref, self.controller = team, list(topics), ref, controller
        self.object_feedback = object_feedback
        self.squeeze_feedback = squeeze_feedback
        self.predict = bool(predict)
        self.src = ArraySource(ref)
        self.dt = float(ref.times[1] - ref.times[0]) if len(ref.times) > 1 else 0.0
        # The simulator's flat path: the compiled cascade with no outer loop to feed.
        self._flat = (isinstance(controller, CompiledCascade) and object_feedback is None
                      and squeeze_feedback is None)
        self.maps = [JointMap(t) for t in self.topics]
        self.stale_periods = int(stale_periods)
        self.start_tolerance = float(start_tolerance)
        self.unmet_tolerance = float(unmet_tolerance)
        m = team.m
        self.latest: list[Reading | None] = [None] * m
        self._fresh = [False] * m
        self.stale = [0] * m
        self.valid_q: list[np.ndarray] | None = None  # the last finite full configuration
        self.fault = ""  # the first problem a message showed, stops at the next tick
        self.extra: dict[str, object] = {}  # newest extra measurements by name
        self.started = self.stopped = self.complete = False
        self.stop_reason = ""
        self.k = -1  # the reference sample of the latest step
        self.saturated = [np.zeros(a.nv, bool) for a in team.arms]
        self.unmet_norm = 0.0
        self.rec = Recorder(team, len(ref.times) - 1)
        self.max_age = (self.stale_periods + 1) * self.dt  # the prediction's horizon [s]
        self._zero_wrench = np.zeros((team.m, team.dim))
        #: Held by every entry point, for executors that serve callbacks from another thread.
        self.lock = threading.RLock()

    def warm_up(self) -> None:
        """One allocation on the reference's first sample, so that what the controller
        builds on first use (caches, solvers) is not built inside the first period."""
        with self.lock:
            m = self.team.m
            q = [self.ref.q[i][0] for i in range(m)]
            v = [self.ref.v[i][0] for i in range(m)]
            self.controller.allocate(TeamState(self.team, q, v), ReferenceSample.of(self.ref, 0))

    # ------------------------------------------------------------ messages
    def receive(self, topic: str, names: Sequence[str], position: Sequence[float],
                velocity: Sequence[float], effort: Sequence[float], stamp: float) -> None:
        """A JointState message on ``topic``: take each arm's joints out of it by name.
        A problem (a missing joint, no velocities, a non-finite value) is kept as
        :attr:`fault` and stops the run at the next tick."""
        with self.lock:
            self._receive(topic, names, position, velocity, effort, stamp)

    def _receive(self, topic, names, position, velocity, effort, stamp) -> None:
        for i, (t, jmap) in enumerate(zip(self.topics, self.maps)):
            if t.joint_states != topic:
                continue
            try:
                q = jmap.pick(names, position, "position")
                if len(velocity) == 0:
                    raise MasterHelperError(f"arm {t.arm!r}: {topic} has no velocities")
                v = jmap.pick(names, velocity, "velocity")
                eff = jmap.pick(names, effort, "effort") if len(effort) else None
            except MasterHelperError as exc:
                self.fault = self.fault or str(exc)
                continue
            bad = [t.joints[j] for j in range(len(q)) if not (math.isfinite(q[j])
                                                              and math.isfinite(v[j]))]
            if bad:
                self.fault = self.fault or (f"arm {t.arm!r}: non-finite position or velocity "
                                            f"of joint {bad[0]!r} on {topic}")
                continue
            self.latest[i] = Reading(q, v, eff, float(stamp))
            self._fresh[i] = True
        if all(r is not None for r in self.latest) and not self.fault:
            self.valid_q = [r.q.copy() for r in self.latest]

    def receive_extra(self, name: str, value) -> None:
        """The newest value of an extra measurement (:data:`EXTRA_MEASUREMENTS`)."""
        with self.lock:
            self.extra[name] = value

    def newest_stamp(self) -> float:
        """The oldest of the arms' newest stamps [s] (NaN before every arm has one)."""
        if any(r is None for r in self.latest):
            return math.nan
        return min(r.stamp for r in self.latest)

    # --------------------------------------------------------------- start
    def start_distance(self) -> tuple[float, str]:
        """How far the team is from the reference's start pose: the largest joint
        distance [rad or m] and a sentence naming the arm and joint (``inf`` and
        the missing arm before every arm has a state)."""
        worst, where = -1.0, ""
        for i, (arm, r) in enumerate(zip(self.team.arms, self.latest)):
            if r is None:
                return math.inf, f"no joint state yet from arm {arm.name!r} on " \
                                 f"{self.topics[i].joint_states}"
            d = np.abs(pin.difference(arm.model, self.ref.q[i][0], r.q))
            j = int(np.argmax(d))
            if d[j] > worst:
                worst = float(d[j])
                where = f"arm {arm.name!r} joint {self.topics[i].joints[j]!r} is " \
                        f"{worst:.4g} rad from the start pose"
        return worst, where

    def request_start(self) -> tuple[bool, str]:
        """The start signal: start if the team is at the start pose within
        :attr:`start_tolerance`; else refuse, saying how far off it is."""
        with self.lock:
            return self._request_start()

    def _request_start(self) -> tuple[bool, str]:
        if self.stopped:
            return False, f"stopped: {self.stop_reason}"
        if self.started:
            return True, "already running"
        if self.fault:
            return False, self.fault
        dist, where = self.start_distance()
        if math.isinf(dist):
            return False, f"refused: {where}"
        if self.object_feedback is not None and "object_pose" not in self.extra:
            return False, "refused: the object feedback has no object pose yet"
        if self.squeeze_feedback is not None and "wrench" not in self.extra:
            return False, "refused: the squeeze feedback has no wrist F/T reading yet"
        if not dist <= self.start_tolerance:
            return False, f"refused: {where} (tolerance {self.start_tolerance:g} rad)"
        if self.predict:
            off = self._clock_offset(time.time())
            if off:
                return False, f"refused: {off}"
        self.started = True
        for x in (self.object_feedback, self.squeeze_feedback):
            if x is not None:
                x.begin()
        return True, f"started: {where} (tolerance {self.start_tolerance:g} rad)"

    def _clock_offset(self, now: float) -> str:
        """Why the stamps are not on this clock, or "": the newest state of an arm
        stamped in the future or older than the prediction's horizon."""
        for t, r in zip(self.topics, self.latest):
            age = now - r.stamp
            if not -self.max_age <= age <= self.max_age:
                return (f"arm {t.arm!r}: its newest joint state on {t.joint_states} is stamped "
                        f"{abs(age):.4g} s {'before' if age > 0 else 'after'} this node's clock "
                        "(latency compensation needs the stamps on one clock: synchronize the "
                        "hosts, or --no-predict)")
        return ""

    def predicted(self, k: int, now: float) -> tuple[list[np.ndarray], list[np.ndarray],
                                                      list[float]]:
        """Every arm's newest state predicted to ``now`` [s] (module docstring; the
        states as measured if not :attr:`predict`), and the states' ages [s, >= 0,
        not clipped: what the log's error is judged at]."""
        ages = [max(now - r.stamp, 0.0) for r in self.latest]
        if not self.predict:
            return [r.q for r in self.latest], [r.v for r in self.latest], ages
        qs, vs = [], []
        for i, (arm, r) in enumerate(zip(self.team.arms, self.latest)):
            s = min(ages[i], self.max_age)
            a = self.ref.a[i][k]
            qs.append(pin.integrate(arm.model, r.q, r.v * s + (0.5 * s * s) * a))
            vs.append(r.v + s * a)
        return qs, vs, ages

    # ---------------------------------------------------------------- ticks
    def _watch(self) -> str:
        """The reason to stop now, or ""."""
        if self.fault:
            return self.fault
        for i, r in enumerate(self.latest):
            if r is None:
                if self.started:  # cannot happen: start needs every arm
                    return f"arm {self.topics[i].arm!r}: no joint state"
                continue
            self.stale[i] = 0 if self._fresh[i] else self.stale[i] + 1
            self._fresh[i] = False
            if self.stale[i] > self.stale_periods:
                return (f"arm {self.topics[i].arm!r}: no new joint state on "
                        f"{self.topics[i].joint_states} for {self.stale[i]} control periods "
                        f"(watchdog: {self.stale_periods})")
        return ""

    def tick(self, k: int, now: float | None = None) -> list[np.ndarray] | None:
        """One control period: the commands to publish, or None (nothing to send).

        Args:
            k: Control periods since the start (the reference sample to track);
                ignored before the start.
            now: This period's instant [s, the stamps' clock]; ``time.time()`` if None.

        Returns:
            Per arm, effort in model joint order [N m]: the controller's torques
            for sample k, or once, when the session stops, the safe action.
        """
        with self.lock:
            return self._tick(k, time.time() if now is None else now)

    def _tick(self, k: int, now: float) -> list[np.ndarray] | None:
        if self.stopped:
            return None
        where = f"t = {self.ref.times[min(k, len(self.ref.times) - 1)]:.4g} s" \
            if self.started else "before the start"
        reason = self._watch()
        if reason:
            return self.stop(f"{where}: {reason}")
        if not self.started:
            return None
        if k >= len(self.ref.times) - 1:
            self.complete = True
            return self.stop("")
        self.k = k
        qs, vs, ages = self.predicted(k, now)
        if self._flat:
            return self._tick_flat(k, qs, vs, ages, where)
        sample = ReferenceSample.of(self.ref, k)
        state = TeamState(self.team, qs, vs)
        if self.object_feedback is not None:
            measured = self.extra.get("object_pose")
            if measured is None:
                return self.stop(f"{where}: the object feedback has no object pose yet "
                                 "(nothing received on its PoseStamped topic)")
            sample = self.object_feedback.correct(state, sample, self.ref.object_poses[k],
                                                  measured)
        if self.squeeze_feedback is not None:
            wrenches = self.extra.get("wrench")
            if wrenches is None:
                return self.stop(f"{where}: the squeeze feedback has no wrist F/T reading yet")
            self.squeeze_feedback.correct(np.asarray(wrenches, dtype=float), state,
                                          self.extra.get("object_pose"))
        try:
            step = self.controller.allocate(state, sample)
        except MasterHelperError as exc:
            return self.stop(f"{where}: {exc}")
        torques = step.torques
        if not all(np.all(np.isfinite(x)) for x in torques):
            return self.stop(f"{where}: the controller returned non-finite torques")
        stop = self._judge(step.unmet_norm, [a.saturated for a in step.arms], where)
        if stop is not None:
            return stop
        applied = [r.effort if r.effort is not None else s.tau
                   for r, s in zip(self.latest, step.arms)]
        self.rec.add(self.rec.filled, float(self.ref.times[k]), [r.q for r in self.latest],
                     [r.v for r in self.latest], sample.q, step, *self._measured(k, ages[0]),
                     applied)
        return torques

    def _tick_flat(self, k: int, qs, vs, ages, where: str) -> list[np.ndarray] | None:
        """The step of the compiled cascade on flat arrays (as the simulator runs it)."""
        cat = np.concatenate
        q_d, v_d, a_d = self.src.flat(k)
        try:
            out = self.controller.compute_flat(cat(qs), cat(vs), q_d, v_d, a_d)
        except MasterHelperError as exc:
            return self.stop(f"{where}: {exc}")
        tau, slices = out.tau, self.rec.v_slices
        if not np.isfinite(tau).all():
            return self.stop(f"{where}: the controller returned non-finite torques")
        u = out.untransmitted
        stop = self._judge(float(np.sqrt(u @ u)), [out.saturated[s].copy() for s in slices],
                           where)
        if stop is not None:
            return stop
        torques = [tau[s].copy() for s in slices]
        applied = cat([r.effort if r.effort is not None else t
                       for r, t in zip(self.latest, torques)])
        self.rec.add_flat(self.rec.filled, float(self.ref.times[k]),
                          cat([r.q for r in self.latest]), cat([r.v for r in self.latest]), q_d,
                          out, *self._measured(k, ages[0]), applied)
        return torques

    def _judge(self, unmet_norm: float, saturated: list[np.ndarray], where: str):
        """Keep the step's unmet torque and saturated joints; the safe action if the
        unmet torque stops the run, else None."""
        self.unmet_norm = unmet_norm
        self.saturated = saturated
        # Judged on steps from a fresh state: a state that stopped coming makes the
        # reference run away from it, and that is the stale watchdog's to stop.
        if unmet_norm > self.unmet_tolerance and not any(self.stale):
            return self.stop(f"{where}: unmet torque {unmet_norm:.3g} N m exceeds the "
                             f"tolerance {self.unmet_tolerance:g} N m")
        return None

    def _measured(self, k: int, age: float) -> tuple:
        """What a log row takes from the measured states: ``(err, res_p, res_r,
        wrenches, pose)``, the error against the reference at the master's measurement
        instant (``age`` [s] before sample k's)."""
        team = self.team
        poses = [team.arms[i].tool_placement(r.q) * team.grasps[i].inverse()
                 for i, r in enumerate(self.latest)]
        pose = poses[0]  # the master's tool and grasp (a measurement may be noisy)
        err = pin.log6(self._object_reference(k, age).actInv(pose)).vector
        gaps = [pin.log6(poses[0].actInv(p)).vector for p in poses[1:]]
        res_p = max((float(np.linalg.norm(g[:3])) for g in gaps), default=0.0)
        res_r = max((float(np.linalg.norm(g[3:])) for g in gaps), default=0.0)
        wrenches = self.extra.get("wrench")
        wrenches = self._zero_wrench if wrenches is None else np.asarray(wrenches)
        return err, res_p, res_r, wrenches, pose

    def _object_reference(self, k: int, age: float) -> pin.SE3:
        """The reference object pose ``age`` [s] before sample k (interpolated on SE(3)
        between samples; sample 0 before the start)."""
        poses = self.ref.object_poses
        if age <= 0.0 or self.dt <= 0.0:
            return poses[k]
        back = age / self.dt
        j = int(math.floor(k - back))
        if j < 0:
            return poses[0]
        return pin.SE3.Interpolate(poses[j], poses[j + 1], (k - back) - j)

    def safe_action(self) -> list[np.ndarray]:
        """Gravity hold at the last valid configuration, or zero effort without one."""
        if self.valid_q is None:
            return [np.zeros(a.nv) for a in self.team.arms]
        zeros = [np.zeros(a.nv) for a in self.team.arms]
        hold = ReferenceSample(self.valid_q, zeros, zeros)
        try:
            torques = self.controller.allocate(TeamState(self.team, self.valid_q, zeros),
                                               hold).torques
        except MasterHelperError:
            torques = zeros
        if not all(np.all(np.isfinite(x)) for x in torques):
            return zeros
        return torques

    def stop(self, reason: str) -> list[np.ndarray]:
        """Stop with ``reason`` ("" when complete); returns the safe action to send."""
        with self.lock:
            if not self.stopped:
                self.stopped = True
                self.stop_reason = reason
            return self.safe_action()

    def log(self) -> Log:
        """The run's log so far (rows of the steps computed)."""
        log = self.rec.finish(self.rec.filled, complete=self.complete,
                              stop_reason=self.stop_reason)
        for x in (self.object_feedback, self.squeeze_feedback):
            if x is not None:
                log.sensors.update(x.arrays(len(log.t)))
        return log

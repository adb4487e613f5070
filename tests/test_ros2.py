"""ROS 2: the controller node and the simulated team, over real topics.

The session tests (topics, joint matching, start check, watchdog) run without
ROS. The loop tests start ``masterhelper ros2-sim`` and ``masterhelper ros2``
as processes on this machine only (``ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST``,
a domain id of this test run's own); they are skipped only where rclpy cannot
be imported. The without-the-wheels test hides rclpy from a subprocess.
"""

from __future__ import annotations

import copy
import dataclasses
import importlib.util
import json
import os
import re
import shutil
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest

from masterhelper.app import scenario
from masterhelper.app.runner import controller_for, reference_for
from masterhelper.control.state import ReferenceSample, TeamState
from masterhelper.errors import ScenarioError
from masterhelper.ros2.session import ControlSession
from masterhelper.ros2.topics import JointMap, JointMismatch, arm_topics

ROOT = Path(__file__).resolve().parent.parent
UR5_PAIR = ROOT / "scenarios" / "ur5_pair_box.toml"
HAVE_RCLPY = importlib.util.find_spec("rclpy") is not None
needs_ros = pytest.mark.skipif(not HAVE_RCLPY, reason="rclpy not importable (pip install "
                               "'masterhelper[ros2]')")
#: A domain id of this run's own, so that concurrent test runs do not meet.
DOMAIN = str(1 + os.getpid() % 100)
#: The watchdogs' threshold the acceptance asks to act within: 5 periods.
ACT_WITHIN = 5


# ------------------------------------------------------------- no ROS needed
@pytest.fixture(scope="module")
def short():
    """ur5_pair_box cut to 50 ms (a short reference), and its session parts."""
    sc = scenario.load(UR5_PAIR, {"simulation.duration": 0.05})
    return sc, arm_topics(sc), reference_for(sc)


def session_of(short, **kwargs) -> ControlSession:
    sc, topics, ref = short
    return ControlSession(sc.team, topics, ref, controller_for(sc), **kwargs)


def feed(session, topics, qs, names=None, t=None, vs=None):
    """Joint states ``qs`` (velocities ``vs``, else zero) stamped ``t`` (now if None)."""
    t = time.time() if t is None else t
    for i, (top, q) in enumerate(zip(topics, qs)):
        n = list(names or top.joints)
        v = np.zeros(len(q)) if vs is None else vs[i]
        session.receive(top.joint_states, n, q, v, [], t)


def test_default_topics_follow_ros2_control_and_arms_ros2_overrides(short, tmp_path):
    sc, topics, _ = short
    assert [(t.joint_states, t.commands) for t in topics] == [
        ("/left/joint_states", "/left/effort_controller/commands"),
        ("/right/joint_states", "/right/effort_controller/commands")]
    assert topics[0].joints[0] == "shoulder_pan_joint"
    text = UR5_PAIR.read_text().replace(
        'torque_limit = "urdf"                        # 150',
        'ros2 = { joint_states = "/joint_states", controller = "arm_effort", joints = '
        '["l_j1", "l_j2", "l_j3", "l_j4", "l_j5", "l_j6"] }\ntorque_limit = "urdf"  # 150', 1)
    path = tmp_path / "shared.toml"
    path.write_text(text)
    t = arm_topics(scenario.load(path))[0]
    assert (t.joint_states, t.commands, t.joints[0]) == ("/joint_states",
                                                         "/left/arm_effort/commands", "l_j1")
    raw = copy.deepcopy(sc.raw)
    raw["arms"][1]["ros2"] = {"controler": "x"}
    with pytest.raises(ScenarioError, match=r"arms\[1\]\.ros2\.controler.*did you mean "
                                            r"'controller'"):
        arm_topics(dataclasses.replace(sc, raw=raw))


def test_a_renamed_or_missing_joint_is_named_in_one_line(short):
    sc, topics, ref = short
    jmap = JointMap(topics[0])
    names = list(topics[0].joints)
    shuffled = names[::-1]
    np.testing.assert_array_equal(jmap.pick(shuffled, np.arange(6.0), "position"),
                                  np.arange(6.0)[::-1])  # matched by name, not order
    renamed = names.copy()
    renamed[2] = "elbow"
    with pytest.raises(JointMismatch) as exc:
        jmap.pick(renamed, np.zeros(6), "position")
    assert "'elbow_joint'" in str(exc.value) and "\n" not in str(exc.value)
    s = session_of(short)
    feed(s, topics[:1], [ref.q[0][0]], names=renamed)
    feed(s, topics[1:], [ref.q[1][0]])
    hold = s.tick(0)
    assert s.stopped and "joint 'elbow_joint' missing from /left/joint_states" in s.stop_reason
    assert all(np.all(h == 0) for h in hold)  # no valid state ever: zero effort


def test_start_is_refused_away_from_the_start_pose_and_says_how_far(short):
    sc, topics, ref = short
    s = session_of(short, start_tolerance=0.01)
    ok, message = s.request_start()
    assert not ok and "no joint state yet from arm 'left'" in message
    off = ref.q[1][0].copy()
    off[3] += 0.05
    feed(s, topics, [ref.q[0][0], off])
    ok, message = s.request_start()
    assert not ok and re.search(r"arm 'right' joint 'wrist_1_joint' is 0\.05 rad", message)
    feed(s, topics, [ref.q[0][0], ref.q[1][0] + 0.002])
    ok, message = s.request_start()
    assert ok and s.started


def test_a_stale_state_stops_with_gravity_hold_and_a_non_finite_one_too(short):
    sc, topics, ref = short
    s = session_of(short, stale_periods=3)
    feed(s, topics, [ref.q[0][0], ref.q[1][0]])
    assert s.request_start()[0]
    ticks = 0
    while not s.stopped:
        torques = s.tick(ticks)
        ticks += 1
    assert ticks == 5  # the first tick had a fresh state, then 4 without one (> 3)
    assert "no new joint state on /left/joint_states for 4 control periods" in s.stop_reason
    # The safe action holds the team and the 12 kg box still: static torques, not zero.
    assert np.abs(torques[0]).max() > 10.0
    s = session_of(short)
    q = ref.q[0][0].copy()
    q[1] = np.nan
    feed(s, topics, [q, ref.q[1][0]])
    s.tick(0)
    assert "non-finite position or velocity of joint 'shoulder_lift_joint'" in s.stop_reason


@pytest.fixture(scope="module")
def whole():
    """ur5_pair_box's whole 3-s reference, and its session parts."""
    sc = scenario.load(UR5_PAIR)
    return sc, arm_topics(sc), reference_for(sc)


def test_an_old_state_is_predicted_over_its_age_and_judged_at_its_own_instant(whole):
    sc, topics, ref = whole
    # Mid-move (the box at its top speed), a state 3 periods old (the default
    # watchdog's 3 periods bound the prediction's horizon).
    k, lag = 1500, 3
    dt = ref.times[1] - ref.times[0]
    j = k - lag
    exact = controller_for(sc).allocate(
        TeamState(sc.team, [ref.q[i][k] for i in range(2)], [ref.v[i][k] for i in range(2)]),
        ReferenceSample.of(ref, k)).torques
    used, logged = {}, {}
    for predict in (True, False):
        s = ControlSession(sc.team, topics, ref, controller_for(sc), predict=predict)
        feed(s, topics, [ref.q[i][0] for i in range(2)])
        assert s.request_start()[0]
        t = time.time()
        feed(s, topics, [ref.q[i][j] for i in range(2)], t=t,
             vs=[ref.v[i][j] for i in range(2)])
        used[predict] = np.concatenate(s.tick(k, now=t + lag * dt))
        logged[predict] = s.log().position_error[0]
    # Predicted over its 3 ms, the old state gives the torques of the state of now...
    off = {p: np.linalg.norm(used[p] - np.concatenate(exact)) for p in used}
    assert off[True] < 1e-2 * off[False], off
    # ...and either way the log judges it against the reference of its own instant, not
    # against the reference of now (3 ms of the box's motion further on).
    moved = np.linalg.norm(ref.object_poses[k].translation - ref.object_poses[j].translation)
    assert moved > 1e-4
    assert max(logged.values()) < 1e-3 * moved, (logged, moved)


def test_stamps_off_this_clock_refuse_the_start_unless_prediction_is_off(short):
    sc, topics, ref = short
    start = [ref.q[0][0], ref.q[1][0]]
    s = session_of(short)
    feed(s, topics, start, t=time.time() - 10.0)
    ok, message = s.request_start()
    assert not ok and re.search(r"arm 'left': its newest joint state on /left/joint_states "
                                r"is stamped 10(\.\d+)? s before this node's clock", message)
    assert "--no-predict" in message
    s = session_of(short, predict=False)
    feed(s, topics, start, t=time.time() - 10.0)
    assert s.request_start()[0]


def test_an_out_of_range_rt_priority_is_refused_in_one_line():
    from masterhelper.errors import MasterHelperError
    from masterhelper.ros2.pacing import set_realtime

    with pytest.raises(MasterHelperError, match=r"--rt-priority = 100: expected 1 to 99"):
        set_realtime(100)


def test_without_the_ros2_wheels_both_commands_print_one_line_and_exit_2():
    hide = ("import sys, importlib.abc\n"
            "class Hide(importlib.abc.MetaPathFinder):\n"
            "    def find_spec(self, name, path=None, target=None):\n"
            "        if name.split('.')[0] == 'rclpy':\n"
            "            raise ModuleNotFoundError(\"No module named 'rclpy'\")\n"
            "sys.meta_path.insert(0, Hide())\n"
            "from masterhelper.cli import main\n"
            "sys.exit(main(sys.argv[1:]))\n")
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    for cmd in ("ros2", "ros2-sim"):
        out = subprocess.run([sys.executable, "-c", hide, cmd, str(UR5_PAIR)], env=env,
                             capture_output=True, text=True, timeout=120)
        assert out.returncode == 2, out.stderr
        lines = out.stderr.strip().splitlines()
        assert len(lines) == 1 and "masterhelper[ros2]" in lines[0] and "rclpy" in lines[0]
        assert out.stdout == ""


# --------------------------------------------------------- over ROS 2 topics
class Proc:
    """A masterhelper command in a subprocess, its stderr lines collected as they come."""

    def __init__(self, *args: str):
        env = {**os.environ, "PYTHONPATH": str(ROOT), "ROS_DOMAIN_ID": DOMAIN,
               "ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST"}
        self.p = subprocess.Popen([sys.executable, "-m", "masterhelper", *args], env=env,
                                  stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        self.lines: list[str] = []
        self._reader = threading.Thread(target=self._read, daemon=True)
        self._reader.start()

    def _read(self):
        for line in self.p.stderr:
            self.lines.append(line.rstrip("\n"))

    def wait_line(self, pattern: str, timeout: float = 90.0, after: int = 0) -> str:
        """The first line matching ``pattern`` among those from the ``after``-th on."""
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            for line in self.lines[after:]:
                if re.search(pattern, line):
                    return line
            if self.p.poll() is not None and not self._reader.is_alive():
                break
            time.sleep(0.02)
        raise AssertionError(f"no line matching {pattern!r}; got {self.lines}")

    def finish(self, timeout: float = 120.0) -> tuple[int, str]:
        """Wait for the exit; the exit code and stdout (stderr stays with the reader)."""
        out = self.p.stdout.read()
        self.p.wait(timeout)
        self._reader.join(10)
        return self.p.returncode, out

    def exited(self) -> bool:
        """Whether the process has exited; if so, every line it said has been read."""
        if self.p.poll() is None:
            return False
        self._reader.join(10)
        return True

    def kill(self):
        if self.p.poll() is None:
            self.p.kill()
            self.p.wait(10)


def _fifo_allowed() -> bool:
    """Whether this system lets a process run under SCHED_FIFO (tried on a thread)."""
    result = []

    def probe():
        try:
            os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(1))
            os.sched_setscheduler(0, os.SCHED_OTHER, os.sched_param(0))
            result.append(True)
        except (AttributeError, OSError):
            result.append(False)

    t = threading.Thread(target=probe)
    t.start()
    t.join()
    return result[0]


#: The kill tests run the pair under SCHED_FIFO where the system allows it (as
#: ros2_control's controller manager runs its loop), the simulated hardware above the
#: controller: with the default 3-period watchdogs, a pair at normal priority here is
#: stopped by a watchdog within its first second in most starts. The 3-s loop test
#: runs at normal priority with 50-period watchdogs: measured on this shared 2-core VM
#: with the loop alone, under SCHED_FIFO a state was over 20 ms old or a period over
#: 20 ms long in 8 of 16 runs of ur5_pair_box (up to 46 ms; the kernel's RT
#: throttling, dmesg: "sched: RT throttling activated"), at normal priority in 2 of 22
#: (up to 26 ms).
FIFO = _fifo_allowed()
RT_SIM = ["--rt-priority", "30"] if FIFO else []
RT = ["--rt-priority", "20"] if FIFO else []


@pytest.fixture(scope="module")
def ros():
    """An rclpy node of the test's own on the test domain, spinning in a thread."""
    if not HAVE_RCLPY:
        pytest.skip("rclpy not importable")
    old = {k: os.environ.get(k) for k in ("ROS_DOMAIN_ID", "ROS_AUTOMATIC_DISCOVERY_RANGE")}
    os.environ.update(ROS_DOMAIN_ID=DOMAIN, ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST")
    import rclpy
    from rclpy.context import Context
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.signals import SignalHandlerOptions

    ctx = Context()
    rclpy.init(context=ctx, signal_handler_options=SignalHandlerOptions.NO)
    node = rclpy.create_node("masterhelper_test", context=ctx)
    ex = SingleThreadedExecutor(context=ctx)
    ex.add_node(node)
    from rclpy.executors import ExternalShutdownException

    def spin():
        try:
            ex.spin()
        except ExternalShutdownException:
            pass

    thread = threading.Thread(target=spin, daemon=True)
    thread.start()
    yield node
    rclpy.shutdown(context=ctx)
    thread.join(5)
    ex.shutdown()
    for k, v in old.items():
        if v is None:
            os.environ.pop(k, None)
        else:
            os.environ[k] = v


@pytest.fixture
def collect(ros):
    """``collect(type, topic)``: a list the test's node appends that topic's messages
    to, until the test ends (the subscription goes with it: rclpy's Python executor
    spends about half a millisecond a message, too much to keep for the next test)."""
    subs = []

    def make(msg_type, topic: str) -> list:
        got: list = []
        subs.append(ros.create_subscription(msg_type, topic, got.append, 10))
        return got

    yield make
    for sub in subs:
        ros.destroy_subscription(sub)


#: A period this much longer than nominal, or a state this much older, means the host
#: held a loop off its core (this shared 2-core VM stalls 4-20 ms now and then).
HOST_STALL_PERIODS = 5


def _loop_once(ros, collect, out: Path) -> tuple[int, list[str], list[str], list]:
    """ros2-sim and ros2 on ur5_pair_box for its 3 s, started through the start
    service; the controller's exit code and lines, the sim's lines, /diagnostics."""
    from diagnostic_msgs.msg import DiagnosticArray
    from std_srvs.srv import Trigger

    status = collect(DiagnosticArray, "/diagnostics")
    # The watchdogs at 50 periods, not 3: on this shared 2-core machine a loop is
    # now and then held off its core for 4-40 ms, and a 3-period watchdog then stops a
    # healthy 3-s run, or the sim's drops the box on zero effort (the kill tests below
    # check that the default 3 acts within 5 periods).
    watch = ["--stale-periods", "50"]
    sim = Proc("ros2-sim", str(UR5_PAIR), *watch)
    ctrl = Proc("ros2", str(UR5_PAIR), "--out", str(out), *watch)
    try:
        ctrl.wait_line(r"start: call /masterhelper/start")
        client = ros.create_client(Trigger, "/masterhelper/start")
        assert client.wait_for_service(timeout_sec=60)
        reply = None
        for attempt in range(1, 101):  # until the controller has both arms' states
            try:  # a reply can be lost while the service's reply path is still matching
                reply = client.call(Trigger.Request(), timeout_sec=3)
            except TimeoutError:
                # The request may have started it and only the reply got lost: the node
                # says each start on stderr, so no second request then.
                if ctrl.exited() or any("started: " in line for line in ctrl.lines):
                    break
                if attempt % 10 == 0:  # a client whose reply path never matched: anew
                    ros.destroy_client(client)
                    client = ros.create_client(Trigger, "/masterhelper/start")
                    client.wait_for_service(timeout_sec=10)
                continue
            if reply.success or "no joint state yet" not in reply.message:
                break
            time.sleep(0.1)
        ros.destroy_client(client)
        assert (reply is not None and reply.success) or any(
            "started: " in line for line in ctrl.lines), "\n".join(
                [f"reply {reply}; controller:", *ctrl.lines, "sim:", *sim.lines])
        # The node says each start reply on stderr, the first as it was given.
        started = ctrl.wait_line(r"started: ")
        assert re.search(r"started: .* rad from the start pose \(tolerance 0.01 rad\)", started)
        code, _ = ctrl.finish()
        sim.wait_line(r"no command on .* zero effort")
    finally:
        ctrl.kill()
        sim.p.send_signal(signal.SIGTERM)
    assert sim.finish()[0] == 0
    return code, ctrl.lines, sim.lines, status


def _host_stall(summary: dict) -> str:
    """How the host held a loop off its core in this run ("" if it did not): the
    controller's longest period, or the oldest state it used (the sim's stall)."""
    loop = summary["ros2"]["loop"]
    dt = loop["nominal_period_s"]
    longest = loop["period_s"]["max"] or 0.0
    oldest = loop["state_age_s"]["max"] or 0.0
    if max(longest, oldest) > HOST_STALL_PERIODS * dt:
        return (f"longest period {1e3 * longest:.1f} ms, oldest state {1e3 * oldest:.1f} ms "
                f"(nominal {1e3 * dt:g} ms)")
    return ""


@needs_ros
def test_the_loop_runs_ur5_pair_box_for_its_3_s_at_real_time(ros, collect, tmp_path):
    # What is checked is the loop, not the host: a run that misses the object error or
    # the exit in which the host held either process off its core for more than
    # HOST_STALL_PERIODS periods (the stall, not the loop, is then what it shows) is run
    # again, up to 3 runs; the last run is checked whatever happened in it.
    stalls = []
    for attempt in range(1, 4):
        out = tmp_path / f"run{attempt}"
        code, lines, sim_lines, status = _loop_once(ros, collect, out)
        summary_path = out / "summary.json"
        summary = json.loads(summary_path.read_text()) if summary_path.exists() else None
        stall = _host_stall(summary) if summary is not None else ""
        met = (code == 0 and summary is not None
               and summary["tracking"]["max_position_error_m"] <= 1e-3)
        if met or attempt == 3 or (summary is not None and not stall):
            break
        stalls.append(f"{stall} (exit {code}: {lines[-1:]})")
    assert code == 0, (lines, stalls)
    loop = summary["ros2"]["loop"]
    print(f"\nROS 2 loop, ur5_pair_box (run {attempt}; runs missed on host stalls: {stalls}):",
          json.dumps({"object_error_m": summary["tracking"]["max_position_error_m"], **loop}))
    names = {p.name for p in out.iterdir()}
    assert {"summary.json", "log.npz", "replay.html", "tracking.png"} <= names, names
    assert summary["complete"]
    from masterhelper.app.outputs import load_log

    _, arrays = load_log(out / "log.npz")
    # The reference ran to its end on wall time (rows of skipped periods are missing).
    assert arrays["t"][-1] == pytest.approx(2.998, abs=0.002)
    assert summary["tracking"]["max_position_error_m"] <= 1e-3, (stalls, _host_stall(summary))
    assert summary["unmet_deficit"]["max_norm"] <= 1e-6
    assert isinstance(loop["deadline_misses"], int) and loop["period_s"]["p50"] > 0
    mine = [s for a in status for s in a.status if s.name == "masterhelper: controller"]
    keys = {kv.key for kv in mine[-1].values}
    assert {"step", "loop_period_s", "jitter_s", "deadline_misses", "unmet_torque_Nm",
            "saturated_joints", "stop_reason"} <= keys
    assert any(kv.key == "saturated_joints" and "left/" in kv.value
               for s in mine for kv in s.values)  # the master's wrist saturates


def _running_pair(tmp_path, seen: list, duration: float = 6.0, attempts: int = 6):
    """ros2-sim and a controller that starts by itself, running until the test's own
    node has collected a message of this start into ``seen`` (not one of an earlier
    start's: discovery of the new processes takes a while), and for at least 0.3 s.

    With the default 3-period watchdogs, a loop held off its core for 4 ms at start-up
    on this shared machine stops the pair before the test's node has seen it (the sim
    says "no command ... zero effort"); such a start is tried again, up to ``attempts``
    times. What the tests check (the watchdog acting after a kill) is unchanged."""
    for attempt in range(1, attempts + 1):
        before = len(seen)

        def ready(before=before):
            return len(seen) > before

        sim = Proc("ros2-sim", str(UR5_PAIR), *RT_SIM)
        ctrl = Proc("ros2", str(UR5_PAIR), "--autostart", "--no-plots", "--no-replay",
                    "--set", f"simulation.duration={duration}", "--out",
                    str(tmp_path / "run"), *RT)
        try:
            try:
                ctrl.wait_line(r"started: ")
                started = True
            except AssertionError:  # it stopped before the start
                started = False
            if started:
                end = time.monotonic() + duration - 1.0
                time.sleep(0.3)
                while not ready() and time.monotonic() < end and ctrl.p.poll() is None:
                    time.sleep(0.02)
            # Running: seen by the test's node, the controller alive and the sim not on
            # zero effort (a 3-period watchdog may have acted at start-up and resumed).
            zeroed = sum("zero effort" in line for line in sim.lines) > \
                sum("resumed" in line for line in sim.lines)
            if started and ready() and ctrl.p.poll() is None and not zeroed:
                return sim, ctrl
            acted = any("watchdog" in line for line in sim.lines + ctrl.lines)
            assert acted and attempt < attempts, (
                "the test's node saw nothing of the running loop", ctrl.lines[-3:],
                sim.lines[-3:])
        except BaseException:  # no process outlives a failed start (it would take a core)
            ctrl.kill()
            sim.kill()
            raise
        ctrl.kill()
        sim.kill()
        shutil.rmtree(tmp_path / "run", ignore_errors=True)  # the stalled start's output
    raise AssertionError("unreachable")


@needs_ros
def test_killing_the_sim_stops_the_controller_within_5_periods(collect, tmp_path):
    from std_msgs.msg import Float64MultiArray

    commands = collect(Float64MultiArray, "/left/effort_controller/commands")
    sim, ctrl = _running_pair(tmp_path, commands)
    try:
        sim.p.kill()
        code, _ = ctrl.finish()
        time.sleep(0.2)
    finally:
        ctrl.kill()
        sim.kill()
    assert code == 1
    # Its last command is the gravity hold: the master's shoulder holds its share of
    # the arms and the 12 kg box (zero effort would drop them).
    last = np.asarray(commands[-1].data)
    assert np.all(np.isfinite(last)) and np.abs(last).max() > 10.0
    summary = json.loads((tmp_path / "run" / "summary.json").read_text())
    assert summary["complete"] is False
    found = re.search(r"no new joint state on /\w+/joint_states for (\d+) control periods",
                      summary["stop_reason"])
    assert found and int(found.group(1)) <= ACT_WITHIN, summary["stop_reason"]
    assert any(found.group(0) in line for line in ctrl.lines)  # said in its log too
    from masterhelper.app.outputs import load_log

    meta, _ = load_log(tmp_path / "run" / "log.npz")
    assert meta["complete"] is False and meta["stop_reason"] == summary["stop_reason"]


@needs_ros
def test_killing_the_controller_puts_the_sim_on_zero_effort_within_5_periods(collect,
                                                                           tmp_path):
    from sensor_msgs.msg import JointState

    states = collect(JointState, "/left/joint_states")
    sim, ctrl = _running_pair(tmp_path, states)
    try:
        said_before = len(sim.lines)  # a start-up stall may have said it already
        ctrl.p.kill()
        line = sim.wait_line(r"no command on .* zero effort", after=said_before)
        said = time.time()  # the sim said it before this
        time.sleep(0.3)
    finally:
        ctrl.kill()
        sim.p.send_signal(signal.SIGTERM)
    assert sim.finish()[0] == 0
    periods = int(re.search(r"for (\d+) periods", line).group(1))
    assert periods <= ACT_WITHIN, line
    stamp = [m.header.stamp.sec + 1e-9 * m.header.stamp.nanosec for m in states]
    after = [(t, list(m.effort)) for m, t in zip(states, stamp) if t > said]  # after the line
    assert after and all(np.all(np.asarray(e) == 0.0) for _, e in after), (
        [(t - said, e) for t, e in after if np.any(np.asarray(e) != 0.0)][:3], sim.lines)
    # (The line comes only after the sim was released by commands: it was driven.)


@needs_ros
def test_a_renamed_joint_on_the_wire_stops_the_node_with_one_line(ros, tmp_path):
    from sensor_msgs.msg import JointState

    ctrl = Proc("ros2", str(UR5_PAIR), "--no-plots", "--no-replay", "--set",
                "simulation.duration=0.1", "--out", str(tmp_path / "run"))
    pub = ros.create_publisher(JointState, "/right/joint_states", 10)
    names = ["shoulder_pan_joint", "shoulder_lift_joint", "elbow_joint", "wrist_1_joint",
             "wrist2", "wrist_3_joint"]  # wrist_2_joint renamed
    try:
        ctrl.wait_line(r"start: call")
        for _ in range(600):
            if ctrl.p.poll() is not None:
                break
            pub.publish(JointState(name=names, position=[0.0] * 6, velocity=[0.0] * 6))
            time.sleep(0.01)
        code, _ = ctrl.finish()
    finally:
        ctrl.kill()
    assert code == 1
    reason = [line for line in ctrl.lines if "stopped:" in line]
    assert len(reason) == 1 and "arm 'right': joint 'wrist_2_joint' missing from " \
        "/right/joint_states (renamed to 'wrist2'?)" in reason[0]


@needs_ros
def test_sigterm_stops_the_controller_with_its_reason_and_run_folder(tmp_path):
    ctrl = Proc("ros2", str(UR5_PAIR), "--no-plots", "--no-replay", "--set",
                "simulation.duration=0.1", "--out", str(tmp_path / "run"))
    try:
        ctrl.wait_line(r"start: call")
        ctrl.p.send_signal(signal.SIGTERM)
        code, _ = ctrl.finish()
    finally:
        ctrl.kill()
    assert code == 1
    summary = json.loads((tmp_path / "run" / "summary.json").read_text())
    assert summary["complete"] is False
    assert summary["stop_reason"] == "before the start: interrupted (SIGTERM)"
    assert ctrl.lines[-1].endswith("stopped: before the start: interrupted (SIGTERM)")

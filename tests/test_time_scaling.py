"""Online time scaling (control.time_scaling = "online") and the warning
before a run (item 5).

Tiers: the scaler against closed forms on a team-free feasibility (a box of s̈ and ṡ²,
whose braking curve is ``2 a (s_end - s)``); the compiled pre-run evaluation against
the Evaluator's, instant by instant; and runs of ``ur5_pair_box``: at 0.5 s, where the
plan leaves torque unmet (the same run without scaling loses the object), and at
16 kg, beyond what the team can hold.
"""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from masterhelper.app.assemble import reference_for
from masterhelper.app.capacity_eval import Evaluator, Violation
from masterhelper.app.outputs import load_log
from masterhelper.app.prerun import compiled_violations, forecast
from masterhelper.app.runner import run
from masterhelper.app.scenario import load
from masterhelper.app.time_scaling import time_scaling_figure
from masterhelper.cli import main
from masterhelper.control.time_scaling import OnlineScaler
from masterhelper.control.time_scaling_params import TimeScalingParams
from masterhelper.motion.timing import MinimumJerkTiming

FAST = {"trajectory.duration": 0.5}
ONLINE = {"control.time_scaling": "online"}
#: ur5_pair_box's move the other way: its start can be held at 16 kg, its end cannot.
REVERSED = {"trajectory.start": {"xyz": [0.6, 0.15, 0.45], "rpy": [0.0, 0.0, 0.3]},
            "trajectory.goal": {"xyz": [0.6, 0.0, 0.3]}, "trajectory.duration": 1.0}


# ------------------------------------------------------- the scaler, team-free
class Box:
    """Feasible path states ``|u| <= a`` and ``x <= x_max``; holding still fails from
    ``s_fail`` on (a stand-in for PathFeasibility with closed-form answers)."""

    def __init__(self, a: float, x_max: float, s_fail: float = 2.0):
        self.a, self.x_max, self.s_fail = a, x_max, s_fail
        self.seen: list[tuple[float, float, float]] = []

    def check(self, s: float, u: float, x: float):
        self.seen.append((s, u, x))
        if s >= self.s_fail:
            return Violation(-1, math.nan, "arm", "joint", "unmet", 1.0, s)
        return None if abs(u) <= self.a and x <= self.x_max * 1.5 else \
            Violation(-1, math.nan, "arm", "joint", "unmet", 1.0, s)

    def u_range(self, s: float, x: float, lo: float, hi: float):
        if self.check(s, 0.0, x) is not None:
            return None
        return max(lo, -self.a), min(hi, self.a)

    def x_velocity(self, s: float) -> float:
        return self.x_max


def drive(scaler: OnlineScaler, T: float, dt: float) -> np.ndarray:
    """``(t, s, ṡ, s̈)`` rows of the scaler run for T seconds."""
    rows = []
    for k in range(int(round(T / dt))):
        t = k * dt
        u = scaler.choose(t)
        rows.append((t, scaler.s, scaler.ds, u))
        scaler.advance(u, t)
    return np.array(rows)


GRID = np.linspace(0.0, 1.0, 101)
NO_MARGIN = TimeScalingParams(mode="online", margin=0.0)


def test_a_feasible_timing_is_followed_as_it_is():
    timing = MinimumJerkTiming(2.0)
    scaler = OnlineScaler(Box(a=10.0, x_max=100.0), timing, GRID, NO_MARGIN, 1e-3)
    rows = drive(scaler, 2.5, 1e-3)
    nominal = np.array([timing.at(t)[0] for t in rows[:, 0]])
    # s̈ held over each period against the continuous law: a lag of O(dt²) per step
    assert np.max(np.abs(rows[:, 1] - nominal)) < 1e-4
    assert scaler.stopped_at == pytest.approx(2.0, abs=2e-3) and scaler.s == 1.0


def test_the_braking_curve_is_the_closed_form_and_the_limits_hold():
    a, x_max = 0.5, 0.3
    box = Box(a=a, x_max=x_max)
    timing = MinimumJerkTiming(0.5)  # peak s̈ 23 /s², peak ṡ 3.75 /s: far beyond the box
    scaler = OnlineScaler(box, timing, GRID, NO_MARGIN, 1e-3)
    closed = np.minimum(x_max, 2 * a * (1.0 - GRID))
    # B_i: the bisection stops at X_TOL = 1e-4, and its shortfalls add up backwards
    np.testing.assert_allclose(scaler.brake, closed, rtol=3e-3, atol=1e-9)
    rows = drive(scaler, 6.0, 1e-3)
    _, s, ds, u = rows.T
    assert np.all(np.abs(u) <= a + 1e-12)
    assert np.all(ds * ds <= np.minimum(x_max, 2 * a * (1 - s)) * (1 + 1e-2) + 1e-9)
    assert np.all(np.diff(s) >= 0)
    assert scaler.stopped_at is not None and scaler.s == 1.0
    # At best: accelerate at a, cruise at sqrt(x_max), brake at a.
    v = math.sqrt(x_max)
    fastest = 2 * v / a + (1 - v * v / a) / v
    assert fastest <= scaler.stopped_at <= 1.1 * fastest


def test_where_holding_still_fails_it_brakes_to_rest_before_and_stays():
    box = Box(a=0.5, x_max=0.3, s_fail=0.6137)
    scaler = OnlineScaler(box, MinimumJerkTiming(0.5), GRID, NO_MARGIN, 1e-3)
    assert scaler.static is not None and not scaler.static.at_start
    assert 0.6137 - 1e-5 <= scaler.static.s_fail <= 0.6137 + 1e-5
    assert scaler.s_end <= scaler.static.s_stop < 0.6137
    rows = drive(scaler, 5.0, 1e-3)
    assert np.all(rows[:, 1] <= scaler.s_end)
    assert scaler.stopped_at is not None and scaler.ds == 0.0
    after = rows[rows[:, 0] > scaler.stopped_at]
    assert len(after) and np.all(after[:, 2] == 0.0) and np.all(after[:, 1] == scaler.s_end)
    # It never asked for a state beyond the team: every checked s below the failure
    # except the static search's own probes.
    assert all(s < 0.6137 for s, u, x in box.seen if x > 0 or u != 0)


class Stuck(Box):
    """A box whose s̈ must be 0 from s = 0.7 on: it holds, but cannot brake there."""

    def check(self, s: float, u: float, x: float):
        if s >= 0.7 and u != 0.0:
            return Violation(-1, math.nan, "arm", "joint", "unmet", 1.0, s)
        return super().check(s, u, x)


def test_where_nothing_brakes_into_the_rest_of_the_path_it_stops_before_it():
    scaler = OnlineScaler(Stuck(a=0.5, x_max=0.3), MinimumJerkTiming(1.0), GRID, NO_MARGIN,
                          1e-3)
    # the last grid step into 0.7 must brake at both its ends: it cannot at 0.7
    assert scaler.static is None and scaler.short and scaler.s_end == pytest.approx(0.69)
    assert "braking curve closes" in scaler.why_short()
    drive(scaler, 6.0, 1e-3)
    assert scaler.stopped_at is not None and scaler.s == scaler.s_end and scaler.ds == 0.0


def test_time_scaling_settings_are_checked():
    sc = load("ur5_pair_box", {"control.time_scaling": {"mode": "online", "margin": 0.1,
                                                        "max_delay_s": 2.0}})
    assert sc.time_scaling == TimeScalingParams("online", 400.0, 40.0, 0.1, 2.0)
    assert load("ur5_pair_box").time_scaling.mode == "none"


# -------------------------------------------------------- before the run
@pytest.fixture(scope="module")
def fast_reference():
    sc = load("ur5_pair_box", FAST)
    return sc, reference_for(sc)


def test_the_compiled_forecast_is_the_evaluators_instant_by_instant(fast_reference):
    sc, ref = fast_reference
    ev = Evaluator(sc, ref, "master-helper")
    ctrl = ev.controller(sc.team.payload.mass)
    fast = compiled_violations(ev, ctrl)
    slow = [ev.violation(ev.step(ctrl, k), k) for k in range(len(ref.times))]
    assert fast == slow
    assert sum(v is not None for v in fast) > 10  # the 0.5 s plan does leave torque unmet


def test_the_forecast_finds_the_fast_plan_unmet_and_the_files_plan_carried(fast_reference):
    sc, ref = fast_reference
    f = forecast(sc, ref, "master-helper")
    assert f.unmet and f.first.t < f.worst.t <= f.last_t
    assert (f.worst.arm, f.worst.joint) == ("right", "wrist_1_joint")
    line = f.line()
    assert "\n" not in line and "wrist_1_joint" in line and "'right'" in line
    assert "masterhelper retime ur5_pair_box" in line and 'time_scaling = "online"' in line
    slow = load("ur5_pair_box")  # the file's 3 s
    carried = forecast(slow, reference_for(slow), "master-helper")
    assert not carried.unmet and carried.instants == len(slow.sample_times())


def test_run_warns_once_and_strict_refuses_before_simulating(tmp_path, capsys):
    out = tmp_path / "runs" / "fast"
    base = ["run", "ur5_pair_box", "--set", "trajectory.duration=0.5", "--quiet",
            "--no-plots", "--no-replay", "--out", str(out)]
    assert main([*base, "--strict", "--set", "simulation.duration=0.2"]) == 1
    err = capsys.readouterr().err
    lines = [x for x in err.splitlines() if "would leave torque unmet" in x]
    assert len(lines) == 1 and lines[0].startswith("masterhelper: error: ")
    assert not (tmp_path / "runs").exists()  # nothing written
    assert main([*base, "--set", "simulation.duration=0.2"]) == 0
    err = capsys.readouterr().err
    warned = [x for x in err.splitlines() if "would leave torque unmet" in x]
    assert len(warned) == 1 and warned[0].startswith("masterhelper: warning: ")
    summary = json.loads((out / "summary.json").read_text())
    assert summary["prerun"]["unmet"] and summary["prerun"]["worst"]["arm"] == "right"
    # Online scaling: no forecast (the scaler keeps the plan carried), and it says so.
    assert main([*base, "--set", "simulation.duration=0.05", "--set",
                 "control.time_scaling=online", "--overwrite"]) == 0
    err = capsys.readouterr().err
    assert "would leave torque unmet" not in err
    summary = json.loads((out / "summary.json").read_text())
    assert summary["prerun"] == {"checked": False, "why": 'control.time_scaling = "online"'}


# ------------------------------------------------------------------ runs
@pytest.fixture(scope="module")
def fast_runs(tmp_path_factory):
    """ur5_pair_box at 0.5 s, with and without online scaling."""
    root = tmp_path_factory.mktemp("fast")
    return {mode: run(load("ur5_pair_box", {**FAST, "control.time_scaling": mode}),
                      root / mode, plots=False, replay=False)
            for mode in ("none", "online")}


def test_scaled_fast_run_keeps_its_path_and_arrives_late(fast_runs):
    r = fast_runs["online"]
    s = r.summary
    ts = s["time_scaling"]
    assert s["complete"] and s["followed"], s["followed_reasons"]
    worst = max(float(np.max(np.abs(u))) for u in r.log.unmet_by_arm)
    assert worst <= 1e-6
    assert s["tracking"]["max_position_error_m"] <= 1e-3 and ts["path_error_m"] <= 1e-3
    assert ts["arrived"] and 0.0 < ts["delay_s"] < 0.5
    assert ts["arrival_s"] == pytest.approx(0.5 + ts["delay_s"])
    assert 0.0 < ts["min_speed_ratio"] < 1.0
    # Against the original timing it is late, so farther off than on its path.
    assert ts["nominal_timing_error"]["max_position_error_m"] > 10 * ts["path_error_m"]
    for arm in s["arms"]:
        assert arm["max_velocity_ratio"] <= 1.0 and arm["max_limit_violation"] == 0.0


def test_the_same_fast_run_without_scaling_loses_the_object(fast_runs):
    s = fast_runs["none"].summary
    assert not s["followed"] and "time_scaling" not in s
    assert s["tracking"]["max_position_error_m"] > 0.1
    assert s["unmet_deficit"]["max_norm"] > 1.0


def test_the_log_keeps_the_path_parameter(fast_runs):
    r = fast_runs["online"]
    meta, arrays = load_log(r.out_dir / "log.npz")
    s, ds, dds = (arrays[f"time_scaling/{k}"] for k in ("s", "ds", "dds"))
    n = len(arrays["t"])
    assert len(s) == len(ds) == len(dds) == n
    assert np.all(np.diff(s) >= 0) and s[0] == 0.0 and np.all(ds >= 0)
    # s advances by its rate and acceleration held over each period
    dt = 1e-3
    np.testing.assert_allclose(s[1:], s[:-1] + ds[:-1] * dt + 0.5 * dds[:-1] * dt * dt,
                               atol=1e-6)
    png = time_scaling_figure(MinimumJerkTiming(0.5), r.log)
    assert png[:8] == b"\x89PNG\r\n\x1a\n"


@pytest.fixture(scope="module")
def heavy_runs(tmp_path_factory):
    """ur5_pair_box at 16 kg with online scaling: the file's path (its start cannot be
    held) and the reversed one (it can, up to s = 0.57)."""
    root = tmp_path_factory.mktemp("heavy")
    heavy = {**ONLINE, "payload.mass": 16.0}
    return {name: run(load("ur5_pair_box", {**heavy, **extra}), root / name, plots=False,
                      replay=False)
            for name, extra in (("file", {}), ("reversed", REVERSED))}


@pytest.mark.parametrize("name", ["file", "reversed"])
def test_beyond_statics_the_run_stops_cleanly(heavy_runs, name):
    r = heavy_runs[name]
    s, log = r.summary, r.log
    ts = s["time_scaling"]
    assert not s["complete"] and not s["followed"]
    assert ts["stopped"] and ts["stop_arm"] == "right" and ts["stop_joint"] == "wrist_1_joint"
    assert "arm 'right' joint wrist_1_joint" in s["stop_reason"]
    assert any("time scaling" in x for x in s["followed_reasons"])
    for name_, x in vars(log).items():
        if isinstance(x, np.ndarray) and x.dtype.kind == "f":
            assert np.isfinite(x).all(), name_
    for arm in s["arms"]:
        assert arm["max_limit_violation"] == 0.0 and arm["max_velocity_ratio"] <= 1.0
        assert arm["min_position_margin_rad"] >= 0.0


def test_a_start_that_cannot_be_held_ends_the_run_at_once(heavy_runs):
    s = heavy_runs["file"].summary
    assert len(heavy_runs["file"].log.t) == 1 and s["time_scaling"]["stop_s"] == 0.0
    assert "at the start" in s["stop_reason"]


def test_where_it_can_hold_it_brakes_stops_and_holds_with_nothing_unmet(heavy_runs):
    r = heavy_runs["reversed"]
    ts, log = r.summary["time_scaling"], r.log
    assert 0.3 < ts["stop_s"] <= ts["hold_limit_s"] < 1.0
    assert ts["final_s"] == ts["stop_s"] and ts["min_speed_ratio"] == 0.0
    assert max(float(np.max(np.abs(u))) for u in log.unmet_by_arm) <= 1e-6
    assert r.summary["tracking"]["max_position_error_m"] <= 1e-3
    ds = log.timing["time_scaling/ds"]
    assert ds[-1] < 1e-3 < ds.max()  # the last step's start: within it the path rests


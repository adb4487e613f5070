"""Time one control step of the master–helper cascade, its baselines and the floor.

For m UR5 arms evenly on a circle around a box (every arm facing the box, the
same reach for all), one state per m on a minimum-jerk reference: the median
microseconds per control step of

* ``reference``: :class:`masterhelper.control.cascade.MasterHelperController.compute`
  (the plain per-arm implementation);
* ``cascade``: the compiled cascade (the default),
  :meth:`masterhelper.control.compiled.CompiledCascade.compute_flat` on flat arrays
  (torques and every per-arm diagnostic into preallocated flat arrays, condition
  numbers only where a hand-on needs them; what the simulator calls); also with
  every condition number (``cascade_cond``), and
  :meth:`~masterhelper.control.compiled.CompiledCascade.compute`, returning the
  :class:`~masterhelper.control.step.Step` API, on the same flat arrays
  (``cascade_step``: the Step's per-arm objects are made on first access), with
  every per-arm object made (``cascade_step_arms``: ``step.arms`` read), and from
  per-arm lists (``cascade_step_lists``: the lists concatenated first);
* every other allocator in the registry (``masterhelper.control.allocator_names()``:
  ``qp``, ``pseudo-inverse``, ``erhart-hirche``, and any registered later), ``compute``;
* ``floor``: for each arm one ``pin.rnea`` on its own model and one
  ``pin.computeFrameJacobian`` of its tool, each timed alone in its own loop,
  summed over the arms: the least Pinocchio work any allocator must do from Python;
* ``floor_cpp``: the same rnea and computeFrameJacobian per arm in one C++ loop
  (:meth:`masterhelper.control.compiled.CompiledCascade.floor`, ``src/floor.cpp``),
  one call for the team.

Targets (benchmarks/README.md): ``cascade_step / cascade`` <= 1.3 at m = 8,
``cascade / floor_cpp`` <= 1.3 at m = 8 and 64; the table prints both ratios.

Arms 1..m-1 have the UR5's URDF effort limits, arm m is unlimited (the
cascade's last arm takes what is left, Eq. 29 of Gao & Cheng 1991). The payload
is made heavier with m until every limited arm saturates under the cascade.

Every number is the median over samples of the mean time per call in a batch
of calls (``time.perf_counter_ns``; about 2 ms per batch, after one untimed
call), the same way for every column; the columns of one m are sampled
round-robin, so that a change of the machine's load hits them alike (the
1-minute load average is recorded with each row).

Usage::

    python benchmarks/bench_cascade.py --arms 2 8 64 --json out.json

writes ``out.json``, a log-log plot (``out.png`` unless ``--plot``) and a
markdown table (``out.md`` unless ``--markdown``). Progress goes to stderr.
"""

from __future__ import annotations

import argparse
import io
import json
import math
import os
import sys
import time
from pathlib import Path

import numpy as np
import pinocchio as pin

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(Path(__file__).resolve().parent))

from machine_info import machine, versions  # noqa: E402

from masterhelper.app.outputs import write_bytes  # noqa: E402
from masterhelper.control import allocator_names, make_controller  # noqa: E402
from masterhelper.control.cascade import MasterHelperController  # noqa: E402
from masterhelper.control.compiled import CompiledCascade  # noqa: E402
from masterhelper.model import Arm, Payload, Team  # noqa: E402
from masterhelper.motion import MinimumJerk, plan  # noqa: E402

DEFAULT_ARMS = (1, 2, 4, 8, 16, 32, 64)

#: JSON keys of the baselines (others in the registry get "<name>_us").
BASELINES = {"qp": "qp_us", "pseudo-inverse": "pinv_us", "erhart-hirche": "eh_us"}
#: The cascade's own names (timed as reference, cascade and default).
CASCADE = ("master-helper", "master-only")

#: UR5 configuration the IK starts from: elbow up, tool pointing forward.
UR5_SEED = np.array([0.0, -1.2, 1.8, -0.6, 1.57, 0.0])
#: Horizontal distance from an arm's base to its grasp [m], and the box's height.
REACH, HEIGHT = 0.4, 0.3
#: Spacing of the grasps along the ring [m] (keeps the bases apart for large m).
SPACING = 0.25
#: Payload per arm to start from [kg]; raised until every limited arm saturates.
MASS_PER_ARM = 20.0
#: Time on the minimum-jerk move where the state is taken [s] (of 2 s).
SAMPLE_TIME = 0.4
#: Target time per timing batch [s]; most time spent on one column per m [s].
BATCH_TIME, MEASURE_TIME = 2e-3, 1.0
#: Seed of the small state perturbation (tracking error) off the reference.
SEED = 7


def log(msg: str) -> None:
    print(msg, file=sys.stderr, flush=True)


# ------------------------------------------------------------------ the team
def ring(m: int) -> tuple[float, list[float]]:
    """Radius of the grasp ring [m] and each arm's angle around it [rad]."""
    radius = max(0.2, m * SPACING / (2 * math.pi))
    return radius, [2 * math.pi * i / m + math.pi for i in range(m)]


def build_arms(m: int) -> list[Arm]:
    """m UR5s on a circle, each facing the centre; the last one unlimited."""
    radius, angles = ring(m)
    arms = []
    for i, theta in enumerate(angles):
        c, s = math.cos(theta), math.sin(theta)
        base = pin.SE3(pin.utils.rotate("z", theta + math.pi),
                       np.array([(radius + REACH) * c, (radius + REACH) * s, 0.0]))
        arms.append(Arm.from_robot_data("ur5", tool_frame="tool0", name=f"ur5_{i}",
                                        base_placement=base, ik_seed=UR5_SEED,
                                        torque_limit=None if i == m - 1 else "urdf",
                                        with_visuals=False))
    return arms


def build_team(arms: list[Arm], mass: float) -> Team:
    """The arms grasping a box at the centre of their circle, tools pointing in."""
    m = len(arms)
    radius, angles = ring(m)
    grasps = [pin.SE3(pin.utils.rotate("z", t + math.pi) @ pin.utils.rotate("y", math.pi / 2),
                      np.array([radius * math.cos(t), radius * math.sin(t), 0.0]))
              for t in angles]
    box = Payload.box(mass, [2 * radius, 2 * radius, 0.2])
    return Team(arms, box, grasps)


def reference_state(team: Team):
    """One state on a minimum-jerk move of the box, slightly off the reference.

    Returns:
        ``(q, v, q_d, v_d, a_d)``, per arm lists.
    """
    start = pin.SE3(np.eye(3), np.array([0.0, 0.0, HEIGHT]))
    goal = pin.SE3(pin.utils.rotate("z", 0.1), np.array([0.1, 0.05, HEIGHT + 0.1]))
    ref = plan(team, MinimumJerk(start, goal, 2.0), np.array([SAMPLE_TIME]))
    rng = np.random.default_rng(SEED)
    q_d = [ref.q[i][0] for i in range(team.m)]
    v_d = [ref.v[i][0] for i in range(team.m)]
    a_d = [ref.a[i][0] for i in range(team.m)]
    q = [x + 1e-3 * rng.standard_normal(x.shape) for x in q_d]
    v = [x + 1e-2 * rng.standard_normal(x.shape) for x in v_d]
    return q, v, q_d, v_d, a_d


def saturating_team(m: int, arms: list[Arm]):
    """The team, its state and the number of saturated limited arms, the payload
    raised (x1.5 at a time) until every limited arm saturates under the cascade."""
    mass = MASS_PER_ARM * m
    state = None
    for _ in range(12):
        team = build_team(arms, mass)
        if state is None:
            state = reference_state(team)  # the reference does not depend on the mass
        step = MasterHelperController(team).compute(*state)
        limited = [i for i, a in enumerate(team.arms) if a.torque_limit is not None]
        saturated = sum(bool(step.arms[i].saturated.any()) for i in limited)
        if saturated == len(limited):
            break
        mass *= 1.5
    return team, state, saturated, len(limited), mass


# ----------------------------------------------------------------- timing
def _batch(fn, args, k: int) -> float:
    """Mean time of one call over a batch of k calls [ns], after one untimed
    call (so that every sample is of a warm loop, whatever ran before it)."""
    fn(*args)
    t0 = time.perf_counter_ns()
    for _ in range(k):
        fn(*args)
    return (time.perf_counter_ns() - t0) / k


class Timer:
    """One thing to time: ``fn(*args)``, in batches of about :data:`BATCH_TIME`."""

    def __init__(self, name: str, fn, args, repeats: int):
        self.name, self.fn, self.args = name, fn, tuple(args)
        fn(*args)
        t0 = time.perf_counter()
        fn(*args)
        one = max(time.perf_counter() - t0, 1e-7)
        self.k = max(1, int(BATCH_TIME / one))
        # At most MEASURE_TIME per thing (at least 5 samples), for the slow ones.
        self.max_samples = max(5, min(repeats, int(MEASURE_TIME / (self.k * one))))
        self.samples: list[float] = []

    def sample(self) -> None:
        if len(self.samples) < self.max_samples:
            self.samples.append(_batch(self.fn, self.args, self.k))

    #: How the samples are summarised: "median", or "min" (the fastest batch: on a
    #: machine loaded by others, the closest to the unloaded time).
    statistic = "median"

    @property
    def median_us(self) -> float:
        reduce = np.min if Timer.statistic == "min" else np.median
        return float(reduce(self.samples)) / 1e3


def measure(timers: list[Timer], repeats: int) -> dict[str, float]:
    """Median µs per call of each timer, sampled round-robin so that a change
    of the machine's load hits every column alike."""
    for _ in range(repeats):
        for t in timers:
            t.sample()
    return {t.name: t.median_us for t in timers}


def floor_timers(team: Team, state, repeats: int) -> list[Timer]:
    """Per arm, one rnea on its model and one computeFrameJacobian of its tool."""
    q, v, _, _, a_d = state
    timers = []
    for i, arm in enumerate(team.arms):
        data = arm.model.createData()
        timers.append(Timer(f"rnea_{i}", pin.rnea, (arm.model, data, q[i], v[i], a_d[i]),
                            repeats))
        timers.append(Timer(f"jacobian_{i}", pin.computeFrameJacobian,
                            (arm.model, data, q[i], arm.tool_frame_id, pin.LOCAL), repeats))
    return timers


def max_difference(a, b) -> float:
    """Largest difference of the two steps' torques, relative to their size."""
    x, y = np.concatenate(a.torques), np.concatenate(b.torques)
    return float(np.abs(x - y).max() / max(1.0, np.abs(x).max()))


def run_m(m: int, repeats: int) -> dict:
    t0 = time.perf_counter()
    arms = build_arms(m)
    team, state, saturated, limited, mass = saturating_team(m, arms)
    log(f"m = {m}: payload {mass:.4g} kg, {saturated} of {limited} limited arm(s) saturated "
        f"(arm {m} unlimited)")
    flat = [np.concatenate(x) for x in state]
    ref = MasterHelperController(team)
    comp = CompiledCascade(team)
    expected = ref.compute(*state)
    diff = max_difference(expected, comp.compute(*state))
    out = comp.compute_flat(*flat)
    diff_t = float(np.abs(out.tau - np.concatenate(expected.torques)).max()
                   / max(1.0, np.abs(np.concatenate(expected.torques)).max()))
    log(f"  compiled vs reference: largest torque difference {diff:.1e} (compute), "
        f"{diff_t:.1e} (compute_flat), relative to the largest torque; "
        f"compiled: {out.compiled} {out.routed}")
    timers = floor_timers(team, state, repeats)
    q, v, _, _, a_d = flat
    timers += [Timer("cascade_us", comp.compute_flat, flat, repeats),
               Timer("cascade_cond_us", comp.compute_flat, (*flat, True), repeats),
               Timer("cascade_step_us", comp.compute, flat, repeats),
               Timer("cascade_step_arms_us", lambda *x: comp.compute(*x).arms, flat, repeats),
               Timer("cascade_step_lists_us", comp.compute, state, repeats),
               Timer("floor_cpp_us", comp.floor, (q, v, a_d), repeats),
               Timer("reference_us", ref.compute, state, repeats)]
    row: dict = {"m": m}
    baselines = {name: BASELINES.get(name, f"{name}_us") for name in allocator_names()
                 if name not in CASCADE}
    for key in BASELINES.values():
        row[key] = None
    for name, key in baselines.items():
        try:
            ctrl = make_controller(team, name)
            timers.append(Timer(key, ctrl.compute, state, repeats))
        except Exception as exc:  # a baseline that fails is reported, not timed
            log(f"  {name}: failed on this state ({type(exc).__name__}: {exc}); null")
    load = os.getloadavg()[0]
    times = measure(timers, repeats)
    row["floor_us"] = sum(v for k, v in times.items() if k.startswith(("rnea_", "jacobian_")))
    for key in ("cascade_us", "cascade_cond_us", "cascade_step_us", "cascade_step_arms_us",
                "cascade_step_lists_us", "floor_cpp_us",
                "reference_us", *baselines.values()):
        if key in times:
            row[key] = times[key]
    row["floor_rnea_us"] = sum(v for k, v in times.items() if k.startswith("rnea_"))
    row["floor_jacobian_us"] = sum(v for k, v in times.items() if k.startswith("jacobian_"))
    row.update(saturated_arms=saturated, limited_arms=limited, payload_kg=mass,
               max_relative_difference=max(diff, diff_t),
               load_average=round(max(load, os.getloadavg()[0]), 2))
    row["compiled"] = bool(out.compiled)
    row["cascade_over_floor"] = row["cascade_us"] / row["floor_us"]
    row["cascade_over_floor_cpp"] = row["cascade_us"] / row["floor_cpp_us"]
    row["step_over_cascade"] = row["cascade_step_us"] / row["cascade_us"]
    row["qp_over_cascade"] = row["qp_us"] / row["cascade_us"] if row["qp_us"] else None
    parts = ", ".join(f"{k[:-3]} {v:.1f}" for k, v in row.items()
                      if k.endswith("_us") and v is not None)
    log(f"  µs: {parts}  (load {row['load_average']}, {time.perf_counter() - t0:.1f} s)")
    return row


# ----------------------------------------------------------------- outputs
def _fmt(x, digits: int = 1) -> str:
    return "—" if x is None else f"{x:.{digits}f}"


def markdown(report: dict) -> str:
    lines = [
        f"Machine: {report['machine']}  ",
        "Versions: " + ", ".join(f"{k} {v}" for k, v in report["versions"].items()),
        "",
        "| m | floor µs | floor_cpp µs | cascade µs | cascade / floor | cascade / floor_cpp "
        "| cascade_cond µs | cascade_step µs | cascade_step / cascade | cascade_step_arms µs "
        "| cascade_step_lists µs | reference µs | qp µs | qp / cascade "
        "| pseudo-inverse µs | erhart-hirche µs | saturated |",
        "|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|",
    ]
    for r in report["results"]:
        lines.append(
            f"| {r['m']} | {_fmt(r['floor_us'])} | {_fmt(r['floor_cpp_us'])} "
            f"| {_fmt(r['cascade_us'])} | {_fmt(r['cascade_over_floor'], 2)} "
            f"| {_fmt(r['cascade_over_floor_cpp'], 2)} | {_fmt(r['cascade_cond_us'])} "
            f"| {_fmt(r['cascade_step_us'])} | {_fmt(r['step_over_cascade'], 2)} "
            f"| {_fmt(r['cascade_step_arms_us'])} | {_fmt(r['cascade_step_lists_us'])} "
            f"| {_fmt(r['reference_us'])} "
            f"| {_fmt(r['qp_us'])} | {_fmt(r['qp_over_cascade'], 1)} | {_fmt(r['pinv_us'])} "
            f"| {_fmt(r['eh_us'])} | {r['saturated_arms']}/{r['limited_arms']} |")
    return "\n".join(lines) + "\n"


def plot(report: dict, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    from matplotlib.figure import Figure

    results = report["results"]
    ms = [r["m"] for r in results]
    fig = Figure(figsize=(7, 4.5))
    ax = fig.add_subplot()
    series = [("floor_us", "floor (rnea + Jacobian per arm, from Python)", "k--"),
              ("floor_cpp_us", "floor, C++ loop", "k:"),
              ("cascade_us", "cascade, compiled compute_flat", "C0o-"),
              ("cascade_step_us", "cascade, compiled compute (Step)", "C0s:"),
              ("cascade_step_arms_us", "cascade, compiled compute, arms made", "C0d:"),
              ("reference_us", "cascade, reference", "C1o-"),
              ("qp_us", "qp", "C2^-"), ("pinv_us", "pseudo-inverse", "C3v-"),
              ("eh_us", "erhart-hirche", "C4d-")]
    for key, label, style in series:
        pts = [(m, r[key]) for m, r in zip(ms, results) if r.get(key) is not None]
        if pts:
            ax.loglog(*zip(*pts), style, label=label)
    ax.axhline(1000.0, color="0.6", lw=0.8)
    ax.text(ms[-1], 1000.0, "1 kHz ", ha="right", va="bottom", color="0.4", fontsize=8)
    ax.set_xlabel("arms m")
    ax.set_ylabel("µs per control step (median)")
    ax.set_title("One control step, UR5 arms around a box")
    ax.grid(True, which="both", lw=0.3)
    ax.legend(fontsize=7, loc="upper left")
    fig.tight_layout()
    buf = io.BytesIO()
    fig.savefig(buf, dpi=120, format="png")
    write_bytes(path, buf.getvalue())


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--arms", type=int, nargs="+", default=list(DEFAULT_ARMS),
                        help="team sizes m (default: %(default)s)")
    parser.add_argument("--json", type=Path, default=None, help="write the results here")
    parser.add_argument("--plot", type=Path, default=None,
                        help="log-log plot (default: next to --json, .png)")
    parser.add_argument("--markdown", type=Path, default=None,
                        help="markdown table (default: next to --json, .md)")
    parser.add_argument("--repeats", type=int, default=31,
                        help="timing samples per number, at most (default: %(default)s)")
    parser.add_argument("--min", action="store_true",
                        help="report each column's fastest batch instead of the median "
                             "(a machine loaded by others)")
    args = parser.parse_args(argv)
    if args.min:
        Timer.statistic = "min"
    if any(m < 1 for m in args.arms):
        parser.error("--arms: every team size must be >= 1")
    if args.repeats < 1:
        parser.error("--repeats must be >= 1")
    t0 = time.perf_counter()
    report = {"machine": machine(), "versions": versions(), "results": []}
    log(f"{report['machine']}\n{report['versions']}")
    for m in args.arms:
        report["results"].append(run_m(m, args.repeats))
    table = markdown(report)
    print(table)
    for path in (args.json, args.plot, args.markdown):
        if path is not None:
            path.parent.mkdir(parents=True, exist_ok=True)
    if args.json is not None:
        write_bytes(args.json, (json.dumps(report, indent=2) + "\n").encode())
    plot_path = args.plot or (args.json.with_suffix(".png") if args.json else None)
    md_path = args.markdown or (args.json.with_suffix(".md") if args.json else None)
    if plot_path is not None:
        plot(report, plot_path)
    if md_path is not None:
        write_bytes(md_path, table.encode())
    log(f"done in {time.perf_counter() - t0:.1f} s")
    return 0


if __name__ == "__main__":
    sys.exit(main())

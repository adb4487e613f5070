"""Jobs on a scenario: verify the cascade against Pinocchio, and run it.

``verify`` checks the identity of master-helper.md ("Why the cascade tracks
exactly"): on states on the reference, with no feedback, the closed chain's
constrained forward dynamics under the controller's torques returns the
reference accelerations. ``run`` simulates and writes the outputs.
"""

from __future__ import annotations

import signal
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..control.allocator import make_controller
from ..control.robust import AdaptivePayload, SlidingFeedback
from ..control.state import ReferenceSample, TeamState
from ..model.limits import LimitCrossing, first_crossing, motion_limits
from ..motion.planning import Reference, plan
from ..sim.closed_chain import ClosedChain
from ..sim.log import Log
from ..sim.plants import make_plant, make_sensor
from ..sim.simulator import Simulator
from .outputs import (
    check_fresh,
    check_writable,
    save_log,
    staged_dir,
    summarize,
    write_bytes,
    write_json,
)
from .provenance import provenance
from .scenario import Scenario
from .verdict import Verdict, add_verdict

VERIFY_TOLERANCE = 1e-8


#: Allocators with a master model that ``control.robust = "adaptive"`` can adapt.
ADAPTIVE_ALLOCATORS = ("master-helper", "master-only")


def robust_for(scenario: Scenario, allocator: str) -> str:
    """The robust variant a run of ``allocator`` uses: the scenario's, except that
    "adaptive" applies to the cascade allocators only (others run without it)."""
    if scenario.robust == "adaptive" and allocator not in ADAPTIVE_ALLOCATORS:
        return "none"
    return scenario.robust


def controller_for(scenario: Scenario, allocator: str | None = None):
    """The scenario's controller (or another allocator on the same team), with the
    scenario's options for that allocator and its robust variant (``control.robust``)."""
    name = allocator or scenario.allocator
    options = scenario.allocator_options(name)
    variant = robust_for(scenario, name)
    squeeze = scenario.squeeze_N  # control.squeeze_N, every allocator (Allocator.set_squeeze)
    if variant == "sliding":
        feedback = SlidingFeedback(scenario.team, scenario.kp, scenario.kd,
                                   **scenario.robust_options)
        return make_controller(scenario.team, name, feedback=feedback, squeeze_N=squeeze,
                               squeeze_hold=scenario.control_dt,
                               **options)
    if variant == "adaptive":
        inner = make_controller(scenario.team, name, scenario.kp, scenario.kd,
                                squeeze_N=squeeze,
                               squeeze_hold=scenario.control_dt, **{**options, "reference": True})
        return AdaptivePayload(inner, scenario.control_dt, **scenario.robust_options)
    return make_controller(scenario.team, name, scenario.kp, scenario.kd, squeeze_N=squeeze,
                               squeeze_hold=scenario.control_dt,
                           **options)


def chain_for(scenario: Scenario) -> ClosedChain:
    """The closed chain of the scenario's nominal team (the controller's model)."""
    return ClosedChain(scenario.team, baumgarte=scenario.baumgarte)


def plant_for(scenario: Scenario):
    """The scenario's plant: its engine, simulating the team as ``[plant]`` says."""
    return make_plant(scenario.team, scenario.plant, sim_dt=scenario.sim_dt,
                      baumgarte=scenario.baumgarte)


def simulator_for(scenario: Scenario, allocator: str | None = None) -> Simulator:
    """The scenario's plant driven by its controller (or ``allocator``), at the
    scenario's rates, the controller reading through the scenario's sensor."""
    return Simulator(plant_for(scenario), controller_for(scenario, allocator),
                     scenario.control_dt, scenario.sim_dt, max_residual=scenario.max_residual,
                     sensor=make_sensor(scenario.team, scenario.plant))


def reference_for(scenario: Scenario, times: np.ndarray | None = None) -> Reference:
    """The scenario's joint references at the control instants (or ``times``)."""
    if times is None:
        times = scenario.sample_times()
    return plan(scenario.team, scenario.trajectory, times)


def reference_crossings(scenario: Scenario, ref: Reference) -> list[LimitCrossing]:
    """The planned reference's joint velocity and position limit crossings, arm by arm
    (one per arm, joint and kind, at its worst instant)."""
    out = []
    for i, arm in enumerate(scenario.team.arms):
        out += motion_limits(arm, ref.times, ref.q[i], ref.v[i])[1]
    return out


def verify(scenario: Scenario, allocator: str | None = None, states: int = 50,
           chain: ClosedChain | None = None) -> dict:
    """Acceleration errors of the closed chain on the reference, feedback zero.

    Args:
        scenario: The scenario.
        allocator: Allocator to check; the scenario's if None.
        states: Number of reference states, evenly spread over the motion.
        chain: A prebuilt closed chain; if None, one without Baumgarte
            stabilisation (a feedback on constraint drift, which would act on the
            IK round-off of the reference states and is not part of the identity).

    Returns:
        ``{"max_joint_acc_error", "max_object_acc_error", "states", "saturated_states"}``
        with errors in [rad/s^2 or m/s^2] (max abs over all arms and components).
    """
    # The reference is planned at every control instant (IK warm-started along the
    # path, as in a run), then checked at evenly spread samples of it.
    ref = reference_for(scenario)
    picks = np.unique(np.linspace(0, len(ref.times) - 1, max(int(states), 1)).round().astype(int))
    ctrl = controller_for(scenario, allocator)
    # The identity is instantaneous: the squeeze's torques for this instant, not for a hold.
    for a in (ctrl, getattr(ctrl, "inner", None)):
        if a is not None:
            a.squeeze_hold = 0.0
    chain = chain or ClosedChain(scenario.team, baumgarte=(0.0, 0.0))
    team = scenario.team
    joint_err = object_err = 0.0
    saturated = 0
    for k in picks:
        q, v = chain.state_on_reference(ref, k)
        state = TeamState(team, chain.split(q, chain.q_slices), chain.split(v, chain.v_slices))
        step = ctrl.allocate(state, ReferenceSample.of(ref, k))
        a = chain.forward_dynamics(q, v, chain.full_torque(step.torques))
        for i in range(team.m):
            joint_err = max(joint_err, float(np.abs(a[chain.v_slices[i]] - ref.a[i][k]).max()))
        a_obj = ref.object_accelerations[k][team.rows]
        object_err = max(object_err, float(np.abs(a[chain.object_v] - a_obj).max()))
        saturated += int(step.saturated)
    return {"max_joint_acc_error": joint_err, "max_object_acc_error": object_err,
            "states": len(picks), "saturated_states": saturated}


def model_summary(scenario: Scenario, allocator: str, sim: Simulator) -> dict:
    """The summary's account of the plant against the model: ``plant`` (every
    ``[plant]`` parameter as run, defaults included), ``robust`` (the variant and
    its settings) and, for the adaptive variant, ``payload_estimate`` at the end."""
    plant = scenario.plant.as_dict()
    if scenario.plant.engine == "mujoco":
        plant["mujoco"] = sim.plant.settings()
    variant = robust_for(scenario, allocator)
    out = {"plant": plant,
           "robust": {"variant": variant,
                      **(scenario.robust_options if variant != "none" else {})}}
    ctrl = sim.controller
    if isinstance(ctrl, AdaptivePayload):
        est, true = ctrl.payload_estimate(), sim.plant.team.payload
        out["payload_estimate"] = {
            "mass_kg": float(est.mass), "com_m": [float(x) for x in est.lever],
            "rotational_inertia_kgm2": [[float(x) for x in row] for row in est.inertia],
            "true_mass_kg": float(true.mass), "true_com_m": [float(x) for x in true.com],
            "model_mass_kg": float(scenario.team.payload.mass),
            "mass_error_percent": float(100 * (est.mass - true.mass) / true.mass)}
    return out


@dataclass
class RunResult:
    """What :func:`run` produced."""

    out_dir: Path
    summary: dict
    log: Log
    files: list[Path]
    verdict: Verdict | None = None
    reference_crossings: list[LimitCrossing] | None = None


class _Interrupt:
    """Turns SIGINT and SIGTERM (what ``timeout``, batch schedulers and Dask send)
    into a polled flag while a run is going, so the log so far is kept and written.

    In a thread other than the main one (a Dask worker's task) signals are left alone.
    """

    SIGNALS = (signal.SIGINT, signal.SIGTERM)

    def __init__(self):
        self.flag = False
        self._old = {}

    def __enter__(self):
        for signum in self.SIGNALS:
            try:
                self._old[signum] = signal.signal(signum, self._handle)
            except ValueError:  # not the main thread: leave the signals alone
                break
        return self

    def _handle(self, signum, frame):
        self.flag = True

    def __exit__(self, *exc):
        for signum, old in self._old.items():
            if old is not None:  # None: a handler not installed from Python
                signal.signal(signum, old)
        self._old = {}
        return False


def run(scenario: Scenario, out_dir: str | Path | None = None, allocator: str | None = None,
        *, progress: Callable[[int, int], None] | None = None, plots: bool | None = None,
        replay: bool | None = None, overwrite: bool = True, command: str | None = None,
        warn: Callable[[str], None] | None = None) -> RunResult:
    """Simulate the scenario and write its outputs into ``out_dir``.

    The folder appears whole when the run ends: summary.json, log.npz, the
    plots and replay.html. A run stopped by Ctrl-C, SIGTERM or divergence still
    writes the log up to that point and a summary with ``"complete": false``.

    The planned reference is checked against the joint velocity and position
    limits first (each crossing passed to ``warn``, and listed in the summary's
    ``limits.reference``); with ``limits.on_violation = "stop"`` the run ends
    at the first control instant the plant is beyond a limit. The summary
    holds the verdict (``followed``, :mod:`masterhelper.app.verdict`) and the
    provenance (:mod:`masterhelper.app.provenance`).

    Args:
        scenario: The scenario.
        out_dir: Output folder; the scenario's ``output.dir`` or runs/<name> if None.
        allocator: Override the scenario's allocator.
        progress: Progress callback ``(k, N)``.
        plots, replay: Override the scenario's output switches.
        overwrite: Replace a folder that holds results (else :class:`OutputError`).
        command: The command line to record; this process's if None.
        warn: Called with each line of warning before the simulation starts.
    """
    allocator = allocator or scenario.allocator
    if out_dir is None:
        out_dir = scenario.output_dir or Path("runs") / scenario.name
    out_dir = Path(out_dir)
    check_writable(out_dir)  # fail before minutes of simulation
    check_fresh(out_dir, overwrite)
    order_search = None
    if scenario.order_auto:  # control.order = "auto": the best master-helper order
        from .capacity import resolve_order

        scenario, order_search = resolve_order(scenario)
    ref = reference_for(scenario)
    planned = reference_crossings(scenario, ref)
    if warn is not None:
        for name, choice in ref.starts.items():
            warn(choice.describe(name))
        for c in planned:
            warn(f"the planned reference crosses a joint limit: {c.describe()}")
    sim = simulator_for(scenario, allocator)
    watch = _LimitWatch(scenario, ref, sim) if scenario.on_violation == "stop" else None
    start = time.perf_counter()
    with _Interrupt() as stop:
        log = sim.run(ref, progress=progress,
                      should_stop=lambda: stop.flag or (watch is not None and watch()))
    wall = time.perf_counter() - start
    if watch is not None and watch.crossing is not None:
        c = watch.crossing
        log.stop_reason = f"{c.describe()} (limits.on_violation = \"stop\")"
    summary = summarize(scenario=scenario.name, allocator=allocator, team=scenario.team,
                        log=log, control_dt=scenario.control_dt, sim_dt=scenario.sim_dt,
                        wall_time_s=wall, squeeze_N=scenario.squeeze_N)
    if not log.complete:
        summary["stop_reason"] = log.stop_reason
    summary.update(model_summary(scenario, allocator, sim))
    if order_search is not None:
        summary["order"] = order_search.as_json()
    verdict = add_verdict(summary, scenario.team, log, tolerance_m=scenario.tolerance_m,
                          unmet_tolerance_Nm=scenario.unmet_tolerance_Nm,
                          on_violation=scenario.on_violation, reference_crossings=planned,
                          stop_crossing=None if watch is None else watch.crossing)
    summary["payload_mass_kg"] = float(scenario.team.payload.mass)
    if ref.starts:  # arms without ik_seed: the posture the planner chose
        summary["ik_starts"] = {name: {"q": [float(x) for x in c.q], "start": c.label,
                                       "tried": c.tried, "converged": c.converged}
                                for name, c in ref.starts.items()}
    summary["provenance"] = provenance(scenario, command)
    files = []
    with staged_dir(out_dir) as tmp:
        files.append(write_json(tmp / "summary.json", summary))
        if scenario.plant.engine == "mujoco":  # the model, for MuJoCo's own viewer
            files.append(write_bytes(tmp / "plant.xml", sim.plant.mjcf.encode()))
        files.append(save_log(tmp / "log.npz", log, scenario.team,
                              scenario_path=str(scenario.path.resolve()), allocator=allocator))
        if (scenario.plots if plots is None else plots) and len(log.t) > 1:
            from .plots import write_plots

            files += write_plots(log, scenario.team, tmp,
                                 title=f"{scenario.name} ({allocator})")
            if isinstance(sim.controller, AdaptivePayload) and sim.controller.history:
                from .plots import write_estimate_plot

                files.append(write_estimate_plot(
                    tmp / "payload_estimate.png", log.t, sim.controller.history,
                    sim.plant.team.payload, title=f"{scenario.name} ({allocator})"))
        if (scenario.replay if replay is None else replay) and len(log.t) > 1:
            from .replay import write_replay_html

            files.append(write_replay_html(tmp / "replay.html", scenario.team.arms,
                                           scenario.team.payload.shape, log.t, log.q,
                                           log.object_poses, title=scenario.name))
    files = [out_dir / f.name for f in files]
    return RunResult(out_dir, summary, log, files, verdict, planned)


class _LimitWatch:
    """``limits.on_violation = "stop"``: polled after every control step (the
    simulator's ``should_stop``), True once the plant's state is beyond a joint
    velocity or position limit; :attr:`crossing` says where."""

    def __init__(self, scenario: Scenario, ref: Reference, sim: Simulator):
        self.arms, self.times, self.plant = scenario.team.arms, ref.times, sim.plant
        self.steps = 0
        self.crossing: LimitCrossing | None = None

    def __call__(self) -> bool:
        self.steps += 1  # polled once per step: the state is that of sample ``steps``
        qs, vs = self.plant.measure()
        t = float(self.times[min(self.steps, len(self.times) - 1)])
        self.crossing = first_crossing(self.arms, t, qs, vs)
        return self.crossing is not None

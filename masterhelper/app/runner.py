"""Jobs on a scenario: verify the cascade against Pinocchio, and run it.

``verify`` checks the identity of master-helper.md ("Why the cascade tracks
exactly"): on states on the reference, with no feedback, the closed chain's
constrained forward dynamics under the controller's torques returns the
reference accelerations. ``run`` simulates and writes the outputs.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..control.state import ReferenceSample, TeamState
from ..model.limits import LimitCrossing, first_crossing, motion_limits
from ..motion.planning import Reference
from ..sim.closed_chain import ClosedChain
from ..sim.log import Log
from ..sim.plants import plant_engine
from ..sim.settle import SettleResult, settle
from ..sim.simulator import Simulator
from .assemble import (
    chain_for,
    controller_for,
    object_feedback_for,
    plant_for,
    reference_for,
    robust_for,
    sensors_for,
    simulator_for,
    variant_for,
)
from .interrupt import Interrupt
from .order import resolve_order
from .outputs import (
    check_fresh,
    check_writable,
    save_log,
    staged_dir,
    summarize,
    write_bytes,
    write_json,
)
from .prerun import Forecast, UnmetForecast, forecast
from .provenance import provenance
from .replay import RunView, write_run_replay
from .replay_story import run_arrays
from .retime import fastest_scenario, retime_note
from .scenario import Scenario
from .time_scaling import scaled_reference_for, time_scaling_figure, time_scaling_summary
from .verdict import Verdict, add_verdict

__all__ = ["VERIFY_TOLERANCE", "RunResult", "chain_for", "controller_for", "model_summary",
           "object_feedback_for", "plant_for", "reference_crossings", "reference_for",
           "robust_for", "run", "sensing_summary", "sensors_for", "simulator_for", "verify"]

VERIFY_TOLERANCE = 1e-8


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
    ``[plant]`` parameter as run, defaults included, and what the engine reports),
    ``robust`` (the variant and its settings) and what the variant reports (the
    adaptive one: ``payload_estimate`` at the end)."""
    plant = {**scenario.plant.as_dict(), **plant_engine(scenario.plant.engine).report(sim.plant)}
    variant = variant_for(scenario, allocator)
    settings = scenario.robust_options if variant.name == scenario.robust else {}
    out = {"plant": plant, "robust": {"variant": variant.name, **settings}}
    out.update(variant.report(sim.controller, sim.plant.team, scenario.team))
    return out


def sensing_summary(scenario: Scenario, sim: Simulator, log: Log,
                    settled: SettleResult | None) -> dict:
    """The summary's ``sensors`` (rate, seed, stated and measured noise, per sensor),
    ``object_feedback`` (gains, what it reads, the integral at the end) and ``settle``
    (:meth:`SettleResult.report`) entries, each only where the run has it."""
    out = {}
    if sim.sensors is not None:
        out["sensors"] = sim.sensors.report(len(log.t))
    if sim.object_feedback is not None:
        out["object_feedback"] = sim.object_feedback.report()
    if sim.squeeze_feedback is not None:
        out["squeeze_feedback"] = sim.squeeze_feedback.report()
    if settled is not None:
        out["settle"] = settled.report(scenario.settle)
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


def run(scenario: Scenario, out_dir: str | Path | None = None, allocator: str | None = None,
        *, progress: Callable[[int, int], None] | None = None, plots: bool | None = None,
        replay: bool | None = None, overwrite: bool = True, command: str | None = None,
        warn: Callable[[str], None] | None = None, strict: bool = False) -> RunResult:
    """Simulate the scenario and write its outputs into ``out_dir``.

    The folder appears whole when the run ends: summary.json, log.npz, the
    plots and replay.html. A run stopped by Ctrl-C, SIGTERM or divergence still
    writes the log up to that point and a summary with ``"complete": false``.

    With ``trajectory.timing = "fastest"`` the path is first retimed for the
    run's allocator (:func:`~masterhelper.app.retime.fastest_scenario`; the
    summary's ``retime``). The planned reference is checked against the joint
    velocity and position limits first (each crossing passed to ``warn``, and
    listed in the summary's ``limits.reference``); with ``limits.on_violation =
    "stop"`` the run ends at the first control instant the plant is beyond a limit. The summary
    holds the verdict (``followed``, :mod:`masterhelper.app.verdict`) and the
    provenance (:mod:`masterhelper.app.provenance`).

    Then the allocator is evaluated on the planned reference at the scenario's mass
    (:mod:`masterhelper.app.prerun`): where torque would be unmet, one warning line
    (``strict``: :class:`UnmetForecast`, before anything is simulated or written).
    With ``control.time_scaling = "online"`` neither check warns (the scaler keeps
    the reference within the team's torques and velocity limits; the nominal
    reference's crossings are still listed in the summary) and the reference comes
    from the scaler during the run (:mod:`masterhelper.app.time_scaling`).

    Args:
        scenario: The scenario.
        out_dir: Output folder; the scenario's ``output.dir`` or runs/<name> if None.
        allocator: Override the scenario's allocator.
        progress: Progress callback ``(k, N)``.
        plots, replay: Override the scenario's output switches.
        overwrite: Replace a folder that holds results (else :class:`OutputError`).
        command: The command line to record; this process's if None.
        warn: Called with each line of warning before the simulation starts.
        strict: Raise :class:`UnmetForecast` where torque would be unmet on the plan.
    """
    allocator = allocator or scenario.allocator
    if out_dir is None:
        out_dir = scenario.output_dir or Path("runs") / scenario.name
    out_dir = Path(out_dir)
    check_writable(out_dir)  # fail before minutes of simulation
    check_fresh(out_dir, overwrite)
    # control.order = "auto": the best master-helper order (else the scenario as it is)
    scenario, order_search = resolve_order(scenario)
    retimed = None
    if scenario.timing == "fastest":  # the path on the allocator's fastest timing
        scenario, retimed = fastest_scenario(scenario, allocator)
        if warn is not None:
            warn(retime_note(retimed, scenario))
    ref = reference_for(scenario)
    planned = reference_crossings(scenario, ref)
    scaled = scenario.time_scaling.active
    ahead: Forecast | None = None if scaled else forecast(scenario, ref, allocator)
    if ahead is not None and ahead.unmet and strict:
        raise UnmetForecast(ahead)
    if warn is not None:
        for name, choice in ref.starts.items():
            warn(choice.describe(name))
        for c in planned if not scaled else ():
            warn(f"the planned reference crosses a joint limit: {c.describe()}")
        if ahead is not None and ahead.unmet:
            warn(ahead.line())
    source = scaled_reference_for(scenario, allocator) if scaled else None
    sim = simulator_for(scenario, allocator)
    watch = _LimitWatch(scenario, ref, sim) if scenario.on_violation == "stop" else None
    if watch is not None:  # polled after every step: the Python loop
        sim.compiled_loop = False
    start = time.perf_counter()
    settled: SettleResult | None = None
    with Interrupt() as stop:
        if scenario.settle.wanted(plant_engine(scenario.plant.engine).compliant,
                                  scenario.object_feedback.active
                                  or scenario.squeeze_feedback.active):
            settled = settle(sim, ref, scenario.settle, should_stop=lambda: stop.flag)
        go_on = settled is None or settled.log.complete
        log = sim.run(ref if source is None else source, progress=progress,
                      reset=settled is None,
                      should_stop=(lambda: stop.flag or (watch is not None and watch()))
                      if go_on else (lambda: True))
        if not go_on:
            log.stop_reason = settled.log.stop_reason or "interrupted during the settle"
    wall = time.perf_counter() - start
    if watch is not None and watch.crossing is not None:
        log.stop_reason = f"{watch.crossing.describe()} (limits.on_violation = \"stop\")"
    summary = summarize(scenario=scenario.name, allocator=allocator, team=scenario.team,
                        log=log, control_dt=scenario.control_dt, sim_dt=scenario.sim_dt,
                        wall_time_s=wall, squeeze_N=scenario.squeeze_N)
    if not log.complete:
        summary["stop_reason"] = log.stop_reason
    if log.compiled is not None:  # steps of the compiled cascade, and those it routed
        summary["compiled"] = log.compiled
    summary.update(model_summary(scenario, allocator, sim))
    summary.update(sensing_summary(scenario, sim, log, settled))
    if order_search is not None:
        summary["order"] = order_search.as_json()
    verdict = add_verdict(summary, scenario.team, log, tolerance_m=scenario.tolerance_m,
                          unmet_tolerance_Nm=scenario.unmet_tolerance_Nm,
                          on_violation=scenario.on_violation, reference_crossings=planned,
                          stop_crossing=None if watch is None else watch.crossing)
    summary["payload_mass_kg"] = float(scenario.team.payload.mass)
    summary["prerun"] = (ahead.as_json() if ahead is not None else
                         {"checked": False, "why": "control.time_scaling = \"online\""})
    if source is not None:
        summary["time_scaling"] = time_scaling_summary(scenario, source, log)
    if retimed is not None:
        summary["retime"] = retimed.as_json(profile=False)
    if ref.starts:  # arms without ik_seed: the posture the planner chose
        summary["ik_starts"] = {name: {"q": [float(x) for x in c.q], "start": c.label,
                                       "tried": c.tried, "converged": c.converged}
                                for name, c in ref.starts.items()}
    summary["provenance"] = provenance(scenario, command)
    title = f"{scenario.name} ({allocator})"
    files = []
    with staged_dir(out_dir) as tmp:
        files.append(write_json(tmp / "summary.json", summary))
        for name, data in plant_engine(scenario.plant.engine).files(sim.plant).items():
            files.append(write_bytes(tmp / name, data))
        files.append(save_log(tmp / "log.npz", log, scenario.team,
                              scenario_path=str(scenario.path.resolve()), allocator=allocator))
        if settled is not None:  # the settle's steps, apart from the motion's
            files.append(save_log(tmp / "settle.npz", settled.log, scenario.team,
                                  scenario_path=str(scenario.path.resolve()),
                                  allocator=allocator))
        if (scenario.plots if plots is None else plots) and len(log.t) > 1:
            from .plots import write_plots  # matplotlib takes a second to import: on use

            files += write_plots(log, scenario.team, tmp, title=title)
            figures = variant_for(scenario, allocator).figures(sim.controller, log.t,
                                                               sim.plant.team, title)
            for name, data in figures.items():
                files.append(write_bytes(tmp / name, data))
            if source is not None:
                png = time_scaling_figure(scenario.trajectory.timing, log,
                                          source.scaler.why_short(), source.scaler.s_end, title)
                files.append(write_bytes(tmp / "time_scaling.png", png))
        if (scenario.replay if replay is None else replay) and len(log.t) > 1:
            view = RunView(scenario.team, run_arrays(scenario.team, log), scenario.name,
                           allocator, scenario.plant.engine, control_dt=scenario.control_dt)
            files.append(write_run_replay(tmp / "replay.html", [view]))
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

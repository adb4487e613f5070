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
from .outputs import check_writable, save_log, staged_dir, summarize, write_bytes, write_json
from .replay import RunView, write_run_replay
from .replay_story import run_arrays
from .scenario import Scenario

__all__ = ["VERIFY_TOLERANCE", "RunResult", "chain_for", "controller_for", "model_summary",
           "object_feedback_for", "plant_for", "reference_for", "robust_for", "run",
           "sensing_summary", "sensors_for", "simulator_for", "verify"]

VERIFY_TOLERANCE = 1e-8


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


def run(scenario: Scenario, out_dir: str | Path | None = None, allocator: str | None = None,
        *, progress: Callable[[int, int], None] | None = None, plots: bool | None = None,
        replay: bool | None = None) -> RunResult:
    """Simulate the scenario and write its outputs into ``out_dir``.

    The folder appears whole when the run ends: summary.json, log.npz, the
    plots and replay.html. A run stopped by Ctrl-C, SIGTERM or divergence still
    writes the log up to that point and a summary with ``"complete": false``.

    Args:
        scenario: The scenario.
        out_dir: Output folder; the scenario's ``output.dir`` or runs/<name> if None.
        allocator: Override the scenario's allocator.
        progress: Progress callback ``(k, N)``.
        plots, replay: Override the scenario's output switches.
    """
    allocator = allocator or scenario.allocator
    if out_dir is None:
        out_dir = scenario.output_dir or Path("runs") / scenario.name
    out_dir = Path(out_dir)
    check_writable(out_dir)  # fail before minutes of simulation
    # control.order = "auto": the best master-helper order (else the scenario as it is)
    scenario, order_search = resolve_order(scenario)
    ref = reference_for(scenario)
    sim = simulator_for(scenario, allocator)
    start = time.perf_counter()
    settled: SettleResult | None = None
    with Interrupt() as stop:
        if scenario.settle.wanted(plant_engine(scenario.plant.engine).compliant,
                                  scenario.object_feedback.active):
            settled = settle(sim, ref, scenario.settle, should_stop=lambda: stop.flag)
        go_on = settled is None or settled.log.complete
        log = sim.run(ref, progress=progress, reset=settled is None,
                      should_stop=(lambda: stop.flag) if go_on else (lambda: True))
        if not go_on:
            log.stop_reason = settled.log.stop_reason or "interrupted during the settle"
    wall = time.perf_counter() - start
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
        if (scenario.replay if replay is None else replay) and len(log.t) > 1:
            view = RunView(scenario.team, run_arrays(scenario.team, log), scenario.name,
                           allocator, scenario.plant.engine, control_dt=scenario.control_dt)
            files.append(write_run_replay(tmp / "replay.html", [view]))
    files = [out_dir / f.name for f in files]
    return RunResult(out_dir, summary, log, files)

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
from ..motion.planning import Reference, plan
from ..sim.closed_chain import ClosedChain
from ..sim.log import Log
from ..sim.plants import make_plant, make_sensor
from ..sim.simulator import Simulator
from .outputs import check_writable, save_log, staged_dir, summarize, write_bytes, write_json
from .scenario import Scenario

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
    order_search = None
    if scenario.order_auto:  # control.order = "auto": the best master-helper order
        from .capacity import resolve_order

        scenario, order_search = resolve_order(scenario)
    ref = reference_for(scenario)
    sim = simulator_for(scenario, allocator)
    start = time.perf_counter()
    with _Interrupt() as stop:
        log = sim.run(ref, progress=progress, should_stop=lambda: stop.flag)
    wall = time.perf_counter() - start
    summary = summarize(scenario=scenario.name, allocator=allocator, team=scenario.team,
                        log=log, control_dt=scenario.control_dt, sim_dt=scenario.sim_dt,
                        wall_time_s=wall, squeeze_N=scenario.squeeze_N)
    if not log.complete:
        summary["stop_reason"] = log.stop_reason
    if log.compiled is not None:  # steps of the compiled cascade, and those it routed
        summary["compiled"] = log.compiled
    summary.update(model_summary(scenario, allocator, sim))
    if order_search is not None:
        summary["order"] = order_search.as_json()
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
    return RunResult(out_dir, summary, log, files)

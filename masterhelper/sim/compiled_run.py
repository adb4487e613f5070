"""The whole run in compiled chunks, where nothing needs Python per control step.

:class:`~masterhelper.sim.simulator.Simulator.run`'s Python loop is the
specification. For its default configuration (the compiled cascade,
:class:`~masterhelper.control.compiled.CompiledCascade`, on the rigid closed chain,
:class:`~masterhelper.sim.closed_chain.ClosedChain`, with its compiled sub-steps;
no sensor model, no scenario sensors, no object feedback) every step of that loop
is C++ already, and what remains in Python per step (the plant's wrapper, the
measurement, the log row) costs more than the physics. Here one
``_cascade.RunLoop`` (``src/run_loop.cpp``) runs the steps: the cascade's
``Cascade::step``, the chain's period (the same Runge–Kutta or Euler code as
:meth:`ClosedChain.advance`), the object's pose error and the log row, written
straight into the :class:`~masterhelper.sim.log.Recorder`'s arrays. A step the
kernel routes to the reference is computed by
:meth:`CompiledCascade.route` from inside the loop, into the same outputs.

The loop returns to Python every :data:`CHUNK_SECONDS` of wall time, where
``should_stop`` is polled (Ctrl-C, SIGTERM: the rows computed are kept) and
``progress`` is called. Anything else (a sensor, an outer loop, a plant or
controller subclass, ``Simulator.compiled_loop = False``, e.g. for a per-step
``should_stop`` such as ``limits.on_violation = "stop"``) runs the Python loop.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from ..control.compiled import CompiledCascade
from ..errors import MasterHelperError
from ..native import _cascade
from .closed_chain import ClosedChain
from .log import Log, Recorder
from .plant import JointFriction
from .reference_source import ArraySource

#: Wall time [s] between the loop's returns to Python (interrupts, progress).
CHUNK_SECONDS = 0.1


def applies(sim) -> bool:
    """Whether :func:`run` can run ``sim`` (a
    :class:`~masterhelper.sim.simulator.Simulator`): nothing of it needs Python per step."""
    ctrl, plant = sim.controller, sim.plant
    return (sim.compiled_loop
            and isinstance(ctrl, CompiledCascade)
            and type(ctrl).compute_flat is CompiledCascade.compute_flat
            and type(ctrl).route is CompiledCascade.route
            and isinstance(plant, ClosedChain) and type(plant).advance is ClosedChain.advance
            and plant.compiled and (plant.tableau is not None or plant.friction is None)
            and sim.sensor is None and sim.sensors is None and sim.object_feedback is None
            and sim.squeeze_feedback is None)


def run(sim, src: ArraySource, progress: Callable[[int, int], None] | None = None,
        should_stop: Callable[[], bool] | None = None) -> Log:
    """:meth:`Simulator.run` (after its reset) in compiled chunks; the same log.

    Args:
        sim: A :class:`~masterhelper.sim.simulator.Simulator` that :func:`applies`.
        src: The reference sampled at the control period, with its joint arrays side
            by side.
        progress: Called as ``progress(k, N)`` after every chunk.
        should_stop: Polled after every chunk; True ends the run (log incomplete).
    """
    plant, ctrl = sim.plant, sim.controller
    team = ctrl.team
    ref = src.ref
    Q_d, V_d, A_d = src.joint_arrays
    N = len(ref.times)
    steps = N - 1
    rec = Recorder(team, steps)
    out = ctrl.out
    nqa, nva = ctrl.nq, ctrl.nv
    q_meas, v_meas, q_d, v_d, a_d = (np.zeros(n) for n in (nqa, nva, nqa, nva, nva))
    routed: dict[str, int] = {}

    def route(status: int) -> None:
        reason = ctrl.route(q_meas, v_meas, q_d, v_d, a_d, status).routed
        routed[reason] = routed.get(reason, 0) + 1

    q = np.array(plant.q, float)
    v = np.array(plant.v, float)
    tau_held = np.zeros(plant.model.nv)
    arrays = {
        "times": np.ascontiguousarray(ref.times, float), "q": q, "v": v, "tau_held": tau_held,
        "q_meas": q_meas, "v_meas": v_meas, "q_d": q_d, "v_d": v_d, "a_d": a_d,
        "tau": out.tau, "required": out.required, "zero_payload": out.zero_payload,
        "deficit": out.deficit, "untransmitted": out.untransmitted,
        "saturated": out.saturated, "handed_on": out.handed_on, "squeeze": out.squeeze,
        "Q_d": Q_d, "V_d": V_d, "A_d": A_d,
        "ref_poses": np.ascontiguousarray([p.homogeneous for p in ref.object_poses], float),
        "log_t": rec.t, "log_q": rec.q, "log_v": rec.v, "log_q_d": rec.q_d,
        "log_tau": rec.tau, "log_required": rec.required, "log_zero_payload": rec.zero_payload,
        "log_deficit": rec.deficit, "log_untransmitted": rec.untransmitted,
        "log_saturated": rec.saturated, "log_handed_on": rec.handed_on,
        "log_applied": rec.applied, "log_err": rec.err, "log_pos_err": rec.pos_err,
        "log_rot_err": rec.rot_err, "log_res_p": rec.res_p, "log_res_r": rec.res_r,
        "log_wrenches": rec.wrenches, "log_poses": rec.poses, "log_squeeze": rec.squeeze,
    }
    rk = plant.tableau is not None
    friction = plant.friction if plant.friction is not None else JointFriction()
    if rk:
        A, b = np.ascontiguousarray(plant.tableau.matrix(), float), \
            np.ascontiguousarray(plant.tableau.b, float)
        h, periods = sim.control_dt / plant.steps, plant.steps
    else:
        A, b = np.zeros((0, 0)), np.zeros(0)
        h, periods = sim.sim_dt, int(round(sim.control_dt / sim.sim_dt))
    loop = _cascade.RunLoop(
        ctrl.kernel, route, plant.model, plant.data, plant.constraints, plant.constraint_datas,
        plant.settings, int(plant.object_joint), np.ascontiguousarray(team.rows, np.int64),
        arrays, rk, A, b, np.ascontiguousarray(plant.arm_velocities, np.int64),
        friction.viscous, friction.coulomb, friction.velocity_scale, h, periods,
        sim.max_residual, bool(out.squeezed), float(ctrl.squeeze_hold))
    times = ref.times
    k, stop_reason = 0, ""
    try:
        while k < steps:
            k, stop = loop.run(k, steps, CHUNK_SECONDS)
            if stop == _cascade.RUN_BAD_TORQUE:
                stop_reason = (f"t = {float(times[k]):.4g} s: the controller returned "
                               "non-finite torques")
            elif stop == _cascade.RUN_BAD_STATE:
                stop_reason = (f"t = {float(times[k]) + sim.control_dt:.4g} s: the state "
                               "became NaN or infinite")
            elif stop == _cascade.RUN_RESIDUAL:
                stop_reason = (f"t = {float(times[k - 1]) + sim.control_dt:.4g} s: constraint "
                               f"residual {rec.res_p[k - 1]:.3g} m exceeds {sim.max_residual:g} m "
                               "(the closed chain is coming apart: try a smaller simulation.dt)")
            if stop_reason:
                break
            if progress is not None:
                progress(k, steps)
            if k < steps and should_stop is not None and should_stop():
                stop_reason = f"interrupted at t = {float(times[k - 1]):.4g} s"
                break
    except MasterHelperError as exc:  # a routed step's reference failed (an infeasible QP)
        k = loop.position
        stop_reason = f"t = {float(times[k]):.4g} s: {exc}"
    plant.q, plant.v, plant.tau_held = q, v, tau_held
    filled = k  # rows 0 .. k - 1 are written
    rec.filled = filled
    log = rec.finish(filled, complete=not stop_reason, stop_reason=stop_reason)
    log.controller_seconds = loop.controller_seconds
    log.compiled = {"steps": filled, "routed": sum(routed.values()),
                    "routed_reasons": dict(sorted(routed.items()))}
    return log

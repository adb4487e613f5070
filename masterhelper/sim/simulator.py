"""The control loop: a controller driving a plant at the control rate.

Zero-order hold: at each control instant the plant is measured, the
controller computes every arm's torques from that state and the reference,
and the plant advances one control period under them in sub-steps.

The compiled cascade (:class:`~masterhelper.control.compiled.CompiledCascade`,
the default controller) runs on flat arrays: the measured state and the
reference sample (all arms side by side) go into its ``compute_flat``, and the
log is written from the flat outputs it fills, with no Python object per arm
per step. In the default configuration (that cascade on the rigid closed chain,
no sensor model, no scenario sensors, no object feedback) the whole loop below
runs compiled instead, in chunks (:mod:`~masterhelper.sim.compiled_run`, the
same log); this loop is its specification. Every other allocator runs through ``allocate``
(:class:`~masterhelper.control.state.TeamState`, its kinematics computed once)
and its :class:`~masterhelper.control.step.Step`; the log is the same either way.
"""

from __future__ import annotations

import time as _time
from collections.abc import Callable

import numpy as np
import pinocchio as pin

from ..control.allocator import Allocator
from ..control.compiled import CompiledCascade
from ..control.qp_compiled import CompiledQP
from ..control.state import TeamState
from ..errors import InvalidValue, MasterHelperError
from ..motion.planning import Reference
from . import compiled_run
from .log import Log, Recorder
from .plant import Plant
from .reference_source import ArraySource, ReferenceSource
from .sensor import Sensor
from .sensors import SensorSuite


class Simulator:
    """Runs a controller on a plant: zero-order hold at the control rate, the
    plant's own integration at the simulation rate.

    Args:
        plant: The plant (:class:`~masterhelper.sim.closed_chain.ClosedChain` by default).
        controller: The allocator (master–helper or a baseline).
        control_dt: Control period [s].
        sim_dt: Simulation step [s]; ``control_dt`` must be a whole multiple.
        max_residual: A tool–grasp gap above this [m] stops the run.
        sensor: What the controller reads of the plant's state (noise, delay); the
            state itself if None.
        sensors: The scenario's other sensors (object pose, wrist F/T), read once per
            step (:mod:`masterhelper.sim.sensors`); none if None.
        object_feedback: An outer loop that corrects each step's reference from the
            sensors' readings (:mod:`masterhelper.control.object_feedback`); none if None.
        squeeze_feedback: An outer loop that retargets the controller's squeeze from
            the wrist F/T readings (:mod:`masterhelper.control.squeeze_feedback`);
            none if None.

    Attributes:
        compiled_loop: Whether :meth:`run` may run compiled where nothing needs Python
            per step (:func:`~masterhelper.sim.compiled_run.applies`); False keeps the
            Python loop (e.g. for a ``should_stop`` that must be polled every step).
    """

    def __init__(self, plant: Plant, controller: Allocator,
                 control_dt: float, sim_dt: float, max_residual: float = 1e-2,
                 sensor: Sensor | None = None, sensors: SensorSuite | None = None,
                 object_feedback=None, squeeze_feedback=None):
        if not (control_dt > 0 and sim_dt > 0):
            raise InvalidValue("simulation.dt", (control_dt, sim_dt), "time steps must be > 0 s")
        ratio = control_dt / sim_dt
        if ratio < 1 - 1e-9 or abs(ratio - round(ratio)) > 1e-6:
            raise InvalidValue("simulation.dt", sim_dt,
                               f"control period {control_dt} s must be a whole multiple of it")
        self.plant, self.controller = plant, controller
        self.control_dt, self.sim_dt = float(control_dt), float(sim_dt)
        self.substeps = int(round(ratio))
        self.max_residual = float(max_residual)
        self.sensor = sensor if sensor is not None and not sensor.exact else None
        self.sensors, self.object_feedback = sensors, object_feedback
        self.squeeze_feedback = squeeze_feedback
        self.compiled_loop = True
        if sensors is not None:
            sensors.check_plant(plant)

    def run(self, ref: Reference | ReferenceSource,
            progress: Callable[[int, int], None] | None = None,
            should_stop: Callable[[], bool] | None = None, reset: bool = True) -> Log:
        """Simulate from the reference's first sample to its last.

        Row k of the log is the control step from ``t[k]`` to ``t[k] + control_dt``:
        the plant's true state at ``t[k]`` (the controller may read it noisy and
        late, through the sensor), the torques held over the step, the mean
        constraint wrenches over it, and the errors and residuals reached at its end
        (the plant's object pose compared with reference sample k + 1). N samples
        give N - 1 rows.

        Args:
            ref: Reference sampled at the control period, or a source that gives each
                step's sample during the run (:mod:`masterhelper.sim.reference_source`:
                the loop asks it per step; a planned reference is read as an
                :class:`ArraySource`, which gives today's arrays as they are).
            progress: Called as ``progress(k, N)`` now and then.
            should_stop: Polled each step (by the compiled loop, every ~100 ms of wall
                time; set :attr:`compiled_loop` False to poll every step); True ends the
                run early (log marked incomplete).
            reset: Put the plant on the reference's first sample first (False: go on
                from where it is, e.g. after a settle, :mod:`masterhelper.sim.settle`).

        Returns:
            The :class:`Log`; ``complete`` is False if the run was stopped.

        A non-finite torque or state, or a tool-grasp gap above ``max_residual``,
        ends the run early with ``log.stop_reason`` saying when and what; rows
        already computed are kept (rows with non-finite values are not). A source
        may end the run itself (:meth:`ReferenceSource.done`, with its stop_reason).
        """
        plant, ctrl = self.plant, self.controller
        team = ctrl.team
        src = ref if isinstance(ref, ReferenceSource) else ArraySource(ref)
        src.begin()
        if reset:
            first = src.sample(0)
            plant.reset(list(first.q), list(first.v), src.object_pose(0), src.object_twist(0))
        if type(src) is ArraySource and compiled_run.applies(self):
            return compiled_run.run(self, src, progress, should_stop)
        outer = [x for x in (self.sensors, self.object_feedback, self.squeeze_feedback)
                 if x is not None]
        for x in outer:
            x.begin()
        steps = src.steps
        rec = Recorder(team, steps)
        compiled = isinstance(ctrl, CompiledCascade)
        routed: dict[str, int] = {}
        split_before = ((ctrl.compiled_steps, dict(ctrl.routed))
                        if isinstance(ctrl, CompiledQP) else None)
        vs_ = rec.v_slices
        stop_reason = ""
        controller_time = 0.0
        qs, vs = plant.measure()
        perf_counter, isfinite, cat = _time.perf_counter, np.isfinite, np.concatenate
        for k in range(steps):
            t = src.time(k)
            read_q, read_v = (qs, vs) if self.sensor is None else self.sensor.read(qs, vs)
            if outer or not compiled:
                sample = src.sample(k)
                state = TeamState(team, read_q, read_v)
            if outer:  # the sensors' readings, and the outer loop on them
                readings = self.sensors.read(plant) if self.sensors is not None else {}
                if self.object_feedback is not None:
                    sample = self.object_feedback.correct(state, sample, src.object_pose(k),
                                                          readings["object_pose"])
                if self.squeeze_feedback is not None:
                    self.squeeze_feedback.correct(readings["wrist_ft"], state,
                                                  readings.get("object_pose"))
            if compiled:
                q_d, v_d, a_d = (src.flat(k) if not outer else
                                 (cat(sample.q), cat(sample.v), cat(sample.a)))
            tic = perf_counter()
            try:
                if compiled:
                    out = ctrl.compute_flat(cat(read_q), cat(read_v), q_d, v_d, a_d)
                    if not out.compiled:
                        routed[out.routed] = routed.get(out.routed, 0) + 1
                    tau = out.tau
                    torques = [tau[s] for s in vs_]
                else:
                    step = ctrl.allocate(state, sample)
                    torques = step.torques
                    tau = cat(torques)
            except MasterHelperError as exc:  # e.g. an infeasible QP allocation
                stop_reason = f"t = {t:.4g} s: {exc}"
                break
            controller_time += perf_counter() - tic
            if not isfinite(tau).all():
                stop_reason = f"t = {t:.4g} s: the controller returned non-finite torques"
                break
            adv = plant.advance(torques, self.control_dt, self.sim_dt)
            q_next, v_next = plant.measure()
            if not all(isfinite(x).all() for x in q_next + v_next):
                stop_reason = f"t = {t + self.control_dt:.4g} s: the state became NaN or infinite"
                break
            pose = plant.object_pose()
            err = pin.log6(src.object_pose(k + 1).actInv(pose)).vector
            if compiled:
                rec.add_flat(k, t, cat(qs), cat(vs), q_d, out, err, adv.residual_position,
                             adv.residual_orientation, adv.wrenches, pose, cat(adv.applied))
            else:
                rec.add(k, t, qs, vs, sample.q, step, err, adv.residual_position,
                        adv.residual_orientation, adv.wrenches, pose, adv.applied)
            qs, vs = q_next, v_next  # the next step's measurement: measured once
            if adv.residual_position > self.max_residual:
                stop_reason = (f"t = {t + self.control_dt:.4g} s: constraint residual "
                               f"{adv.residual_position:.3g} m exceeds {self.max_residual:g} m "
                               "(the closed chain is coming apart: try a smaller simulation.dt)")
                break
            if should_stop is not None and should_stop():
                stop_reason = f"interrupted at t = {t:.4g} s"
                break
            if src.done(k):
                stop_reason = src.stop_reason
                break
            if progress is not None and (k % 100 == 0 or k == steps - 1):
                progress(k + 1, steps)
        log = rec.finish(rec.filled, complete=not stop_reason, stop_reason=stop_reason)
        log.controller_seconds = controller_time
        # Every run says it (a sweep's rows keep one set of columns): an allocator
        # that is neither the compiled cascade nor the compiled qp computed no step in
        # C++; the qp's steps are those whose split went through its kernel.
        steps_compiled = rec.filled if compiled else 0
        if split_before is not None:
            done, was = split_before
            routed = {why: n - was[why] for why, n in ctrl.routed.items() if n > was[why]}
            steps_compiled = ctrl.compiled_steps - done + sum(routed.values())
        log.compiled = {"steps": steps_compiled, "routed": sum(routed.values()),
                        "routed_reasons": dict(sorted(routed.items()))}
        for x in outer:
            log.sensors.update(x.arrays(len(log.t)))
        log.timing = src.arrays(len(log.t))
        return log

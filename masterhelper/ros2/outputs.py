"""The ROS 2 controller's run folder: what ``masterhelper run`` writes, from its log.

summary.json (:func:`masterhelper.app.outputs.summarize`, plus ``ros2``: the
topics, the loop's own measurements and the safe action), log.npz
(:func:`~masterhelper.app.outputs.save_log`), the plots and replay.html, in a
folder that appears whole (:func:`~masterhelper.app.outputs.staged_dir`).

What the log holds, measured from ROS: joint states as received; ``applied``
is the effort the joint states report (the commanded torque where they carry
none); the object pose is the master's tool placement times its grasp's
inverse (a measured pose may be noisy; the object feedback reads that); the
constraint residual is the largest gap between the object poses the arms'
tools imply; ``wrenches`` are the F/T sensors' where read, else zero (so the
internal-force entries are then zero too, and ``ros2.wrenches`` says so).
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

from ..app.assemble import variant_for
from ..app.outputs import save_log, staged_dir, summarize, write_bytes, write_json
from ..app.replay import RunView, write_run_replay
from ..app.replay_story import run_arrays
from ..app.runner import robust_for
from ..app.scenario import Scenario
from ..sim.log import Log
from .topics import START_SERVICE, STATUS_TOPIC, ArmTopics

#: The safe action the session commands when it stops (see :mod:`.session`).
SAFE_ACTION = "gravity hold at the last valid configuration (zero effort without one)"


def write_run(scenario: Scenario, out_dir: Path, allocator: str, controller, log: Log,
              loop: dict, topics: Sequence[ArmTopics], wall_time_s: float, *,
              plots: bool | None = None, replay: bool | None = None, wrenches_measured: bool = False
              ) -> tuple[dict, list[Path]]:
    """Write the run folder; returns ``(summary, files)`` (``controller``: the allocator
    that ran, for its variant's own figures, e.g. the adaptive payload estimate)."""
    summary = summarize(scenario=scenario.name, allocator=allocator, team=scenario.team,
                        log=log, control_dt=scenario.control_dt, sim_dt=scenario.sim_dt,
                        wall_time_s=wall_time_s, squeeze_N=scenario.squeeze_N,
                        wrench_source="ft" if wrenches_measured else "none")
    if not log.complete:
        summary["stop_reason"] = log.stop_reason
    variant = robust_for(scenario, allocator)
    summary["robust"] = {"variant": variant,
                         **(scenario.robust_options if variant != "none" else {})}
    summary["ros2"] = {
        "arms": [{"arm": t.arm, "joint_states": t.joint_states, "commands": t.commands,
                  "joints": list(t.joints)} for t in topics],
        "status": STATUS_TOPIC, "start_service": START_SERVICE,
        "loop": loop, "safe_action": SAFE_ACTION,
        "object_pose": "forward kinematics of the master's tool",
        "wrenches": "measured (F/T)" if wrenches_measured else "not measured (zero)",
    }
    files = []
    with staged_dir(out_dir) as tmp:
        files.append(write_json(tmp / "summary.json", summary))
        files.append(save_log(tmp / "log.npz", log, scenario.team,
                              scenario_path=str(scenario.path.resolve()), allocator=allocator))
        title = f"{scenario.name} ({allocator}, ROS 2)"
        if (scenario.plots if plots is None else plots) and len(log.t) > 1:
            from ..app.plots import write_plots  # matplotlib takes a second to import: on use

            files += write_plots(log, scenario.team, tmp, title=title)
            figures = variant_for(scenario, allocator).figures(controller, log.t,
                                                               scenario.team, title)
            for name, data in figures.items():
                files.append(write_bytes(tmp / name, data))
        if (scenario.replay if replay is None else replay) and len(log.t) > 1:
            view = RunView(scenario.team, run_arrays(scenario.team, log), scenario.name,
                           allocator, "ROS 2", control_dt=scenario.control_dt)
            files.append(write_run_replay(tmp / "replay.html", [view]))
    return summary, [out_dir / f.name for f in files]

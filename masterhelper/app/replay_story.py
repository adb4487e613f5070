"""What the replay tells beyond geometry, computed from a run's log.

:func:`run_arrays` reads what a run recorded (a :class:`~masterhelper.sim.log.Log`
or the arrays of a saved ``log.npz``); :func:`build_story` turns it into the
page's data (plain lists, JSON-ready): per drawn frame each joint's torque use
``|tau_j| / limit_j`` (in the coordinates the limits use), the wrench each arm
hands on at the next grasp, the plant's measured wrench at every tool, the
virtual-linkage member tensions, the reference object (the ghost) and the
tool-grasp gaps; per control step, exactly, which joints were clipped and when
a wrench was handed on. The page's script (``replay_overlay.js``) draws it.

Time: row k of a log holds the arms at ``t[k]`` and the object at the end of
the step (``t[k] + dt``). The drawn frames pair them consistently: frame k
(k >= 1) shows the arms ``q[k]`` with the object ``object_poses[k - 1]``, both
at ``t[k]``, and step k's torques, wrenches and flags (held over
``[t[k], t[k + 1])``). Animation time is ``t - t[0]``.

All vectors are in the world frame, [m], [N], [N m].
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field

import numpy as np
import pinocchio as pin

from ..errors import MasterHelperError
from ..sim.log import team_linkage

#: Torque-use colour map: matplotlib's "viridis" at 0, 1/8, ..., 1 (linear between).
TORQUE_COLORMAP_NAME = "viridis"
TORQUE_COLORMAP = (
    (0.267, 0.005, 0.329), (0.279, 0.175, 0.483), (0.230, 0.322, 0.546),
    (0.173, 0.449, 0.558), (0.128, 0.567, 0.551), (0.154, 0.679, 0.506),
    (0.369, 0.789, 0.383), (0.678, 0.864, 0.190), (0.993, 0.906, 0.144),
)
#: RGB of a clipped joint's links (for exactly the control steps the log marks it).
CLIPPED_COLOR = (0.86, 0.0, 0.0)
#: RGB of the links of a joint without a torque limit.
NEUTRAL_COLOR = (0.62, 0.62, 0.64)
#: RGB of the hand-on force arrow and of its moment marker (a double-headed arrow).
HANDON_FORCE_COLOR = (1.0, 0.5, 0.0)
HANDON_MOMENT_COLOR = (0.0, 0.75, 1.0)
#: RGB of the plant's measured constraint wrench (off until toggled on).
MEASURED_COLOR = (0.25, 0.25, 0.28)
#: RGB of a member in tension and in compression (full colour at the run's largest |tension|).
TENSION_COLOR = (0.1, 0.15, 0.75)
COMPRESSION_COLOR = (0.95, 0.7, 0.0)
#: RGB of the ghost (the reference object, wireframe) and of the tool-grasp gap lines.
GHOST_COLOR = (0.1, 0.1, 0.1)
#: The optional error magnification the page offers.
MAGNIFICATION = 100.0
#: Arrow length (fraction of the scene's size) that the run's largest value gets.
ARROW_FRACTION = 0.3


class NoStory(MasterHelperError):
    """A log that lacks what the replay needs."""


@dataclass
class RunArrays:
    """What the replay reads of a run, per arm in cascade order (N control steps)."""

    t: np.ndarray  # (N,) [s]
    q: list  # per arm (N, nq)
    tau_limited: list  # per arm (N, nv), the limits' coordinates [N m]
    required_limited: list  # per arm (N, nv)
    saturated: list  # per arm (N, nv) bool
    handed_on: list  # per arm (N, dim), at the next tool in T_i+1; zeros if not logged
    wrenches: np.ndarray  # (N, m, dim), each arm's measured wrench on the object, in T_i
    tensions: np.ndarray  # (N, n_members) [N]
    object_poses: np.ndarray  # (N, 4, 4), the object at the end of each step
    object_error: np.ndarray | None  # (N, 6), log6(ref^-1 pose), or None if not logged
    unmet: np.ndarray  # (N,) [N m]
    notes: list = field(default_factory=list)  # what the log did not have


def run_arrays(team, source) -> RunArrays:
    """The replay's inputs from a :class:`~masterhelper.sim.log.Log` or a saved log's
    arrays (the mapping :func:`masterhelper.app.outputs.load_log` returns)."""
    names = [a.name for a in team.arms]
    notes = []
    if isinstance(source, Mapping):
        get = source.get

        def per_arm(key):
            return [source.get(f"{n}/{key}") for n in names]
    else:
        def get(key):
            return getattr(source, key, None)

        def per_arm(key):
            value = getattr(source, key, None) or [None] * len(names)
            return list(value)

    t = np.asarray(get("t"), dtype=float)
    n = t.size
    q = per_arm("q")
    if any(x is None for x in q) or get("object_poses") is None:
        raise NoStory("the log has no joint configurations or object poses")
    handed = per_arm("handed_on")
    if any(x is None for x in handed):
        notes.append("no handed-on wrenches in this log (recorded from masterhelper 0.2.1)")
        handed = [np.zeros((n, team.dim)) for _ in names]
    error = get("object_error")
    if error is None:
        notes.append("no object pose error in this log: no ghost")

    def arm_arrays(key, dtype=float):
        out = []
        for i, x in enumerate(per_arm(key)):
            out.append(np.zeros((n, team.arms[i].nv), dtype) if x is None
                       else np.asarray(x, dtype=dtype))
        return out

    tensions = get("tensions")
    return RunArrays(
        t=t, q=[np.asarray(x, dtype=float) for x in q],
        tau_limited=arm_arrays("tau_limited"), required_limited=arm_arrays("required_limited"),
        saturated=arm_arrays("saturated", bool), handed_on=[np.asarray(h, float) for h in handed],
        wrenches=np.asarray(get("wrenches") if get("wrenches") is not None
                            else np.zeros((n, team.m, team.dim)), dtype=float),
        tensions=np.zeros((n, 0)) if tensions is None else np.asarray(tensions, dtype=float),
        object_poses=np.asarray(get("object_poses"), dtype=float),
        object_error=None if error is None else np.asarray(error, dtype=float),
        unmet=np.asarray(get("unmet") if get("unmet") is not None else np.zeros(n), float),
        notes=notes)


def pad_run(run: RunArrays, t: np.ndarray) -> RunArrays:
    """``run`` on the longer timeline ``t`` (a run that stopped early, beside one that did
    not): the arms and object stay where they were, flags and wrenches are zero."""
    n, extra = run.t.size, t.size - run.t.size
    if extra <= 0:
        return run

    def hold(a):
        return np.concatenate([a, np.repeat(a[-1:], extra, axis=0)])

    def zeros(a):
        return np.concatenate([a, np.zeros((extra,) + a.shape[1:], a.dtype)])

    return RunArrays(
        t=np.asarray(t, float), q=[hold(x) for x in run.q],
        tau_limited=[zeros(x) for x in run.tau_limited],
        required_limited=[zeros(x) for x in run.required_limited],
        saturated=[zeros(x) for x in run.saturated], handed_on=[zeros(x) for x in run.handed_on],
        wrenches=zeros(run.wrenches), tensions=zeros(run.tensions),
        object_poses=hold(run.object_poses),
        object_error=None if run.object_error is None else hold(run.object_error),
        unmet=zeros(run.unmet),
        notes=run.notes + [f"the run stopped at t = {float(run.t[n - 1]):.4g} s"])


def drawn_samples(run: RunArrays) -> tuple[np.ndarray, list, np.ndarray, np.ndarray]:
    """Times, arm configurations, object poses and step rows that belong together.

    Returns:
        ``(times, q, poses, rows)``: for k = 1..N-1 the time ``t[k]``, the arms at
        ``t[k]``, the object at ``t[k]`` (row k - 1's end pose) and the row k whose
        torques apply from then on; a one-row log gives row 0 with its end pose.
    """
    n = run.t.size
    if n < 2:
        rows = np.arange(n)
        return run.t.copy(), [q.copy() for q in run.q], run.object_poses.copy(), rows
    rows = np.arange(1, n)
    return run.t[1:], [q[1:] for q in run.q], run.object_poses[:-1], rows


# --------------------------------------------------------------------------- the story
def build_story(team, run: RunArrays, frame_rows: np.ndarray, *, span: float, name: str,
                allocator: str, plant: str, control_dt: float | None = None,
                node_paths: list | None = None, prefix: str = "") -> dict:
    """The page's data for one run.

    Args:
        team: The run's team (arms in cascade order).
        run: From :func:`run_arrays`.
        frame_rows: Log row of each drawn frame, shape (K,) (from
            :func:`drawn_samples`' rows, thinned as the scene's frames are).
        span: The scene's size [m] (arrow lengths are a fraction of it).
        name: The run's name (the scenario's).
        allocator: The allocator's name.
        plant: The plant's engine (e.g. "rigid", "mujoco").
        control_dt: Control period [s]; the log's time step if None.
        node_paths: Per arm, ``[(meshcat path, parent joint id), ...]`` of its drawn
            geometries (:func:`masterhelper.app.replay_scene.build_scene`'s ``links``).
        prefix: Path prefix of the run's story nodes (a side-by-side page's column).

    Returns:
        A JSON-ready dict; its keys are what ``replay_overlay.js`` reads.
    """
    t = run.t
    t0 = float(t[0])
    dt = float(control_dt) if control_dt else (float(np.median(np.diff(t))) if t.size > 1
                                               else 1e-3)
    rows = np.asarray(frame_rows, dtype=int)
    m = team.m
    frame_poses = _object_at(run, rows)
    tools = _tool_placements(team, run, rows)  # per arm (K, 4, 4)
    rows6 = np.asarray(team.rows)

    def world(wrench_rows: np.ndarray, rotations: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        six = np.zeros(wrench_rows.shape[:-1] + (6,))
        six[..., rows6] = wrench_rows
        force = np.einsum("kab,kb->ka", rotations, six[..., :3])
        moment = np.einsum("kab,kb->ka", rotations, six[..., 3:])
        return force, moment

    arms = []
    for i, arm in enumerate(team.arms):
        limit = None if arm.torque_limit is None else np.asarray(arm.torque_limit, float)
        tau = np.abs(run.tau_limited[i][rows])
        req = np.abs(run.required_limited[i][rows])
        if limit is not None:
            finite = np.isfinite(limit)
            use = np.where(finite, tau / np.where(finite, limit, 1.0), np.nan)
            need = np.where(finite, req / np.where(finite, limit, 1.0), np.nan)
        else:
            use = need = np.full(tau.shape, np.nan)
        peak = np.maximum(np.abs(run.tau_limited[i]).max(axis=0) if t.size else 0.0, 1e-12)
        arms.append({
            "name": arm.name, "role": "master" if i == 0 else "helper",
            "limit": None if limit is None else [_num(x) if math.isfinite(x) else None
                                                 for x in limit],
            "labels": _coordinate_labels(arm),
            "nodes": _link_nodes(arm, (node_paths or [[]] * m)[i]),
            "use": _round(use), "need": _round(need),
            "abs": _round(tau / peak), "peak": _round(peak),
            "sat": [_intervals(run.saturated[i][:, j], t, t0, dt)
                    for j in range(run.saturated[i].shape[1])],
            "tool": _round(tools[i][:, :3, 3]),
        })

    handon = []
    for i in range(m - 1):
        f, mom = world(run.handed_on[i][rows], tools[i + 1][:, :3, :3])
        nonzero = np.linalg.norm(run.handed_on[i], axis=1) > 0.0
        handon.append({"from": i, "to": i + 1, "path": f"{prefix}story/handon_{i + 1}",
                       "point": _round(tools[i + 1][:, :3, 3]), "force": _round(f),
                       "moment": _round(mom), "on": _intervals(nonzero, t, t0, dt),
                       "any": bool(nonzero.any())})
    measured = []
    for i in range(m):
        f, mom = world(run.wrenches[rows, i], tools[i][:, :3, :3])
        measured.append({"arm": i, "path": f"{prefix}story/measured_{i}",
                         "point": _round(tools[i][:, :3, 3]), "force": _round(f),
                         "moment": _round(mom)})

    grasp_points = np.stack([np.einsum("kab,b->ka", frame_poses[:, :3, :],
                                       np.append(g.translation, 1.0)) for g in team.grasps],
                            axis=1)  # (K, m, 3)
    linkage = team_linkage(team)
    members = []
    if linkage is not None and run.tensions.shape[1] == linkage.n_members:
        labels = linkage.member_labels([a.name for a in team.arms])
        for c, ((a, b), label) in enumerate(zip(linkage.members, labels)):
            members.append({"a": int(a), "b": int(b), "label": label,
                            "path": f"{prefix}story/member_{c}",
                            "tension": _round(run.tensions[rows, c])})
    gaps = np.stack([tools[i][:, :3, 3] for i in range(m)], axis=1) - grasp_points

    ghost = None
    if run.object_error is not None:
        err = _error_at(run, rows)
        ghost = {"path": f"{prefix}story/ghost",
                 "pose": _poses7([_ghost(P, e, 1.0) for P, e in zip(frame_poses, err)]),
                 "magnified": _poses7([_ghost(P, e, MAGNIFICATION)
                                       for P, e in zip(frame_poses, err)]),
                 "position_error": _round(np.linalg.norm(err[:, :3], axis=1))}

    forces = [np.asarray(h["force"], float) for h in handon]
    moments = [np.asarray(h["moment"], float) for h in handon]
    m_forces = [np.asarray(x["force"], float) for x in measured]
    m_moments = [np.asarray(x["moment"], float) for x in measured]
    target = ARROW_FRACTION * span
    scales = {
        "force": _scale(target, _peak_norm(forces)),
        "moment": _scale(target, _peak_norm(moments)),
        "measured_force": _scale(target, _peak_norm(m_forces)),
        "measured_moment": _scale(target, _peak_norm(m_moments)),
        "tension": _num(max((float(np.max(np.abs(run.tensions))) if run.tensions.size else 0.0),
                            1e-9)),
        "min_arrow": _num(0.06 * span),
    }
    return {
        "name": name, "allocator": allocator, "plant": plant, "prefix": prefix,
        "t0": _num(t0), "dt": _num(dt),
        "arms": arms, "handon": handon, "measured": measured, "members": members,
        "grasp_points": _round(grasp_points), "gaps": _round(gaps),
        "gap_path": f"{prefix}story/gap", "ghost": ghost,
        "unmet": _round(run.unmet[rows]), "scales": scales, "notes": list(run.notes),
    }


def page_style() -> dict:
    """The page-wide constants the script reads (colours, map, magnification)."""
    return {"colormap": {"name": TORQUE_COLORMAP_NAME, "stops": [list(c) for c in
                                                                 TORQUE_COLORMAP]},
            "clipped": list(CLIPPED_COLOR), "neutral": list(NEUTRAL_COLOR),
            "handon_force": list(HANDON_FORCE_COLOR), "handon_moment": list(HANDON_MOMENT_COLOR),
            "measured": list(MEASURED_COLOR), "tension": list(TENSION_COLOR),
            "compression": list(COMPRESSION_COLOR), "ghost": list(GHOST_COLOR),
            "magnification": MAGNIFICATION}


def colormap(value: float) -> tuple[float, float, float]:
    """The torque-use colour of ``value`` in [0, 1] (clamped), as the page computes it."""
    x = min(max(float(value), 0.0), 1.0) * (len(TORQUE_COLORMAP) - 1)
    k = min(int(math.floor(x)), len(TORQUE_COLORMAP) - 2)
    w = x - k
    a, b = np.asarray(TORQUE_COLORMAP[k]), np.asarray(TORQUE_COLORMAP[k + 1])
    return tuple(float(c) for c in (1 - w) * a + w * b)


# --------------------------------------------------------------------------- helpers
def _object_at(run: RunArrays, rows: np.ndarray) -> np.ndarray:
    """The object's pose at the start of each row (the previous row's end pose)."""
    if run.t.size < 2:
        return run.object_poses[rows]
    return run.object_poses[np.maximum(rows - 1, 0)]


def _error_at(run: RunArrays, rows: np.ndarray) -> np.ndarray:
    """The pose error at the start of each row (the previous row's end-of-step error)."""
    if run.t.size < 2:
        return run.object_error[rows]
    return run.object_error[np.maximum(rows - 1, 0)]


def _ghost(pose: np.ndarray, error: np.ndarray, magnify: float) -> np.ndarray:
    """The reference pose ``pose exp6(-error)`` (``error = log6(ref^-1 pose)``), with the
    error magnified ``magnify`` times."""
    return (pin.SE3(pose) * pin.exp6(-magnify * np.asarray(error, float))).homogeneous


def _tool_placements(team, run: RunArrays, rows: np.ndarray) -> list[np.ndarray]:
    """Per arm, the tool's world placement at the start of each row, (K, 4, 4)."""
    return [np.array([arm.tool_placement(x).homogeneous for x in run.q[i][rows]])
            for i, arm in enumerate(team.arms)]


def _link_nodes(arm, nodes) -> list:
    """``[path, coordinate]`` per drawn geometry: the limit coordinate of the joint it
    moves with (-1: fixed to the base, keeps the arm's colour)."""
    model = arm.model
    out = []
    for path, joint in nodes:
        if joint <= 0:
            out.append([path, -1])
            continue
        jm = model.joints[joint]
        out.append([path, int(jm.idx_v) if jm.nv == 1 else -2])
    return out


def _coordinate_labels(arm) -> list[str]:
    names = []
    for j in range(1, arm.model.njoints):
        jm = arm.model.joints[j]
        base = arm.model.names[j]
        names += [base] if jm.nv == 1 else [f"{base}[{k}]" for k in range(jm.nv)]
    return names[:arm.nv]


def _intervals(flags: np.ndarray, t: np.ndarray, t0: float, dt: float) -> list:
    """``[[start, end], ...]`` animation-time intervals of the rows where ``flags``; row k
    covers ``[t[k], t[k + 1])`` (the last ``[t[k], t[k] + dt)``)."""
    flags = np.asarray(flags, dtype=bool)
    if not flags.any():
        return []
    edges = np.diff(np.concatenate([[0], flags.astype(np.int8), [0]]))
    starts, ends = np.nonzero(edges == 1)[0], np.nonzero(edges == -1)[0]
    ends_t = np.where(ends < t.size, t[np.minimum(ends, t.size - 1)], t[-1] + dt)
    return [[_num(float(t[a]) - t0), _num(float(b) - t0)] for a, b in zip(starts, ends_t)]


def _peak_norm(arrays: list) -> float:
    return max((float(np.linalg.norm(a, axis=-1).max()) for a in arrays if a.size), default=0.0)


def _scale(target: float, peak: float) -> float:
    """A round scale (1, 2 or 5 x 10^k per unit) that draws ``peak`` at most ``target`` long."""
    if peak <= 0.0:
        return 0.0
    raw = target / peak
    exponent = math.floor(math.log10(raw))
    for mantissa in (5.0, 2.0, 1.0):
        value = mantissa * 10.0 ** exponent
        if value <= raw:
            return _num(value)
    return _num(10.0 ** exponent)


def _poses7(homogeneous: list) -> list:
    """``[x, y, z, qx, qy, qz, qw]`` per pose (three.js's quaternion order)."""
    out = []
    for H in homogeneous:
        quat = pin.Quaternion(np.ascontiguousarray(H[:3, :3])).coeffs()
        out.append([_num(x) for x in np.concatenate([H[:3, 3], quat])])
    return out


def _num(x: float) -> float:
    return float(f"{float(x):.6g}")


def _round(a) -> list:
    """Nested lists of 6-significant-digit floats (None for NaN)."""
    arr = np.asarray(a, dtype=float)
    if arr.ndim == 0:
        return _num(arr) if np.isfinite(arr) else None
    return [_round(x) for x in arr]

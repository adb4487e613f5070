"""Planning each arm's joint reference q_d, q̇_d, q̈_d from the object's trajectory.

Each arm's joint reference follows from the chains (master-helper.md):

    W M T_i^d = W M O_d · oMg_i                      (inverse kinematics)
    q̇_i^d = J_i^+ (g_iMo).act(nu_O^d)
    q̈_i^d = J_i^+ ((g_iMo).act(a_O^d) - J̇_i q̇_i^d)

with ``J_i^+`` the inverse of the task rows of the LOCAL tool Jacobian (the
pseudo-inverse plus a null-space posture term for redundant arms).

:func:`plan` samples the path in one batch (:meth:`Trajectory.sample_many`)
and runs each arm's path in one compiled call (``_cascade.plan_arm``,
src/ik.cpp); ``plan(..., compiled=False)`` is the readable Python it follows
(sample by sample, :func:`solve_ik` per sample), to round-off and the IK
tolerance (see :func:`_plan_arm_compiled`). Within :func:`plan_once` (a
sweep's points, ``capacity``) each arm's reference is planned once per process
for what it depends on (:func:`arm_key`, :func:`trajectory_key`) and reused.
"""

from __future__ import annotations

import concurrent.futures
import contextlib
import contextvars
import functools
import hashlib
import os
import threading
from collections import OrderedDict
from collections.abc import Iterator, Sequence
from dataclasses import dataclass, field

import numpy as np
import pinocchio as pin

from ..errors import IKError
from ..model.arm import Arm
from ..model.team import Team
from ..native import _cascade
from .ik import DAMPING, MAX_ITER, MAX_STEP, TOL, position_limits, solve_ik
from .ik_start import choose_start
from .trajectories import PathSamples, Trajectory

#: Above this condition number of the task Jacobian, :func:`joint_rates` damps.
MAX_CONDITION = 1e6


@dataclass
class Reference:
    """A sampled reference for the whole team.

    Attributes:
        times: Sample times, shape (N,) [s].
        object_poses: World placement of O at each sample, list of N pin.SE3.
        object_twists: Shape (N, 6), in O.
        object_accelerations: Shape (N, 6), in O.
        q: Per arm (cascade order), desired configurations, shape (N, nq_i).
        v: Per arm, desired joint velocities, shape (N, nv_i).
        a: Per arm, desired joint accelerations, shape (N, nv_i).
    """

    times: np.ndarray
    object_poses: list
    object_twists: np.ndarray
    object_accelerations: np.ndarray
    q: list
    v: list
    a: list
    #: Arm name -> the start IK chose for an arm without ik_seed
    #: (:class:`~masterhelper.motion.ik_start.StartChoice`).
    starts: dict = field(default_factory=dict)

    def arm_sample(self, i: int, k: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``(q_d, v_d, a_d)`` of arm i at sample k."""
        return self.q[i][k], self.v[i][k], self.a[i][k]

    def side_by_side(self, order: Sequence[int] | None = None
                     ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Every arm's ``q``, ``v``, ``a`` side by side (the compiled step's flat input),
        arms in ``order`` (indices; as stored if None): shapes (N, sum nq_i),
        (N, sum nv_i), (N, sum nv_i), C-contiguous."""
        idx = range(len(self.q)) if order is None else order
        return tuple(np.ascontiguousarray(np.concatenate([x[i] for i in idx], axis=1), float)
                     for x in (self.q, self.v, self.a))


def joint_rates(J: np.ndarray, task: np.ndarray,
                max_condition: float = MAX_CONDITION) -> np.ndarray:
    """Least-norm joint vector ``x`` with ``J x = task``, damped near singularity.

    Args:
        J: Task rows of the LOCAL tool Jacobian, shape (d, nv), d <= nv.
        task: Task-space vector, shape (d,).
        max_condition: Above this condition number of J the inverse is damped
            (``J^T (J J^T + lambda^2 I)^-1``) so the result stays finite.
    """
    s = np.linalg.svd(J, compute_uv=False)
    lam2 = 0.0 if s[-1] * max_condition > s[0] else (s[0] / max_condition) ** 2
    return J.T @ np.linalg.solve(J @ J.T + lam2 * np.eye(J.shape[0]), task)


def plan(team: Team, trajectory: Trajectory, times: np.ndarray, *,
         max_joint_step: float = 0.5, posture_gain: float = 1.0,
         max_condition: float = MAX_CONDITION, compiled: bool = True) -> Reference:
    """Each arm's joint reference along the trajectory (IK warm-started sample to sample).

    Redundant arms (more joints than task rows) use the pseudo-inverse and hold
    their spare freedom with a null-space posture term ``N z``,
    ``z = -posture_gain (q_d ⊖ ik_seed)``, in the rates (``ż = -posture_gain q̇_d``
    in the accelerations), and carry it into the next sample's IK guess so that
    ``q_d`` follows its own rates. An arm without a given ``ik_seed`` starts
    from the best of several IK starts (:func:`~masterhelper.motion.ik_start.choose_start`,
    recorded in ``Reference.starts``), which then also serves as its posture.

    Args:
        team: The team (grasps give each tool's target).
        trajectory: The object's desired motion.
        times: Sample times, shape (N,) [s], increasing.
        max_joint_step: A larger change of any joint between two samples [rad]
            is reported as an IK branch jump.
        posture_gain: Null-space posture gain [1/s] for redundant arms.
        max_condition: Above this condition number of an arm's task Jacobian its
            rates are damped (:func:`joint_rates`).
        compiled: The path sampled in one batch and each arm's path in one
            compiled call (src/ik.cpp), the arms side by side in threads (one per
            core); False runs the Python below (the path and :func:`solve_ik` per
            sample, arm after arm), which it equals to round-off and the IK
            tolerance.

    Returns:
        The sampled :class:`Reference`. Within :func:`plan_once`, arms whose
        reference is cached are not planned again (the returned arrays are
        copies either way).

    Raises:
        IKError: a target is out of reach, or the solution jumps branch.
    """
    times = np.array(times, dtype=float).reshape(-1)
    cache = _ACTIVE.get()
    settings = (float(max_joint_step), float(posture_gain), float(max_condition),
                bool(compiled))
    path_key = trajectory_key(trajectory, times) if cache is not None else None
    samples = cache.get(("path", path_key, compiled)) if cache is not None else None
    if samples is None:
        # Compiled: batched (trajectory.sample_many); Python: sample by sample.
        samples = trajectory.sample_many(times) if compiled else _sample(trajectory, times)
        if cache is not None:
            cache.put(("path", path_key, compiled), samples)
    if compiled:
        twists, accs = samples.twists, samples.accelerations
        first = samples.pose(0) if len(times) else None
    else:
        poses, twists, accs = samples
        first = poses[0] if len(times) else None
    starts = {}
    keys, planned, todo = [], [], {}  # todo: arm index -> the call that plans it
    for i, (arm, grasp) in enumerate(zip(team.arms, team.grasps)):
        seed = arm.ik_seed
        if not arm.ik_seed_given and len(times):  # several starts; the posture follows
            starts[arm.name] = choose_start(arm, first * grasp, float(times[0]))
            seed = starts[arm.name].q
        key = (("arm", arm_key(arm, grasp), np.asarray(seed, dtype=float).tobytes(), path_key,
                settings) if cache is not None else None)
        keys.append(key)
        planned.append(cache.get(key) if cache is not None else None)
        if planned[-1] is None and compiled:
            todo[i] = functools.partial(_plan_arm_compiled, arm, grasp, seed, times, samples,
                                        max_joint_step, posture_gain, max_condition)
        elif planned[-1] is None:
            todo[i] = functools.partial(_plan_arm_python, arm, grasp, seed, times, poses,
                                        twists, accs, max_joint_step, posture_gain,
                                        max_condition)
    # The arms' paths are independent: the compiled ones are planned side by side (the
    # compiled planner releases the GIL); a failure is raised for the first arm in order.
    if compiled and len(todo) > 1:
        running = {i: _pool().submit(f) for i, f in todo.items()}
        done = {i: r.result() for i, r in running.items()}
    else:
        done = {i: f() for i, f in todo.items()}
    for i, arrays in done.items():
        planned[i] = arrays
        if cache is not None:
            cache.put(keys[i], arrays)
    # Copies: the cache keeps its own.
    qs, vs, as_ = ([p[j].copy() for p in planned] for j in range(3))
    poses = samples.poses() if compiled else [pin.SE3(p) for p in poses]
    return Reference(times, poses, twists.copy(), accs.copy(), qs, vs, as_, starts)


_POOL: concurrent.futures.ThreadPoolExecutor | None = None
_POOL_LOCK = threading.Lock()


def _pool() -> concurrent.futures.ThreadPoolExecutor:
    """The threads that plan a team's arms side by side, one per core, made once."""
    global _POOL
    with _POOL_LOCK:
        if _POOL is None:
            _POOL = concurrent.futures.ThreadPoolExecutor(
                max_workers=os.cpu_count() or 1, thread_name_prefix="masterhelper-plan")
        return _POOL


def _sample(trajectory: Trajectory, times: np.ndarray
            ) -> tuple[list, np.ndarray, np.ndarray]:
    """The trajectory at ``times``: poses (list of pin.SE3), twists and accelerations
    in O, shape (N, 6) each."""
    samples = [trajectory.sample(float(t)) for t in times]
    poses = [s[0] for s in samples]
    twists = np.array([s[1] for s in samples], dtype=float).reshape(len(times), 6)
    accs = np.array([s[2] for s in samples], dtype=float).reshape(len(times), 6)
    return poses, twists, accs


def _jump_error(arm: Arm, t: float, jump: float) -> IKError:
    return IKError(arm.name, t, 0.0,
                   f"a joint jumped {jump:.3g} rad since the last sample (another "
                   "IK branch or a singularity); sample more finely or check ik_seed")


def _plan_arm_python(arm: Arm, grasp: pin.SE3, seed: np.ndarray, times: np.ndarray,
                     poses: list, twists: np.ndarray, accs: np.ndarray, max_joint_step: float,
                     posture_gain: float, max_condition: float = MAX_CONDITION
                     ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """One arm's ``(q_d, v_d, a_d)``, shapes (N, nq), (N, nv), (N, nv), from ``seed``
    (the first IK start and the redundant arm's posture, shape (nq,)): the
    specification of ``_cascade.plan_arm``."""
    rows = arm.task_rows
    redundant = arm.nv > len(rows)
    q_prev, null_rate = seed, np.zeros(arm.nv)
    Q = np.empty((len(times), arm.nq))
    V = np.empty((len(times), arm.nv))
    A = np.empty((len(times), arm.nv))
    for k, t in enumerate(times):
        guess = q_prev
        if k and redundant:
            guess = pin.integrate(arm.model, q_prev, (t - times[k - 1]) * null_rate)
        q = solve_ik(arm, poses[k] * grasp, guess, posture=seed, time=float(t),
                     start="the previous sample's solution" if k else "")
        jump = float(np.max(np.abs(pin.difference(arm.model, q_prev, q)))) if k else 0.0
        if jump > max_joint_step:
            raise _jump_error(arm, float(t), jump)
        J = arm.tool_jacobian(q)[rows]
        nu_tool = grasp.actInv(pin.Motion(twists[k])).vector
        a_tool = grasp.actInv(pin.Motion(accs[k])).vector
        v = joint_rates(J, nu_tool[rows], max_condition)
        if redundant:
            N = np.eye(arm.nv) - np.linalg.pinv(J) @ J
            null_rate = N @ (-posture_gain * pin.difference(arm.model, seed, q))
            v = v + null_rate
        a = joint_rates(J, (a_tool - arm.tool_drift(q, v))[rows], max_condition)
        if redundant:
            a = a + N @ (-posture_gain * v)
        Q[k], V[k], A[k] = q, v, a
        q_prev = q
    return Q, V, A


def _plan_arm_compiled(arm: Arm, grasp: pin.SE3, seed: np.ndarray, times: np.ndarray,
                       samples: PathSamples, max_joint_step: float, posture_gain: float,
                       max_condition: float = MAX_CONDITION
                       ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """:func:`_plan_arm_python` in one call of ``_cascade.plan_arm`` (src/ik.cpp), on
    the path's :class:`~masterhelper.motion.trajectories.PathSamples`.

    Where the Python warm-starts each sample's IK from the previous solution, a
    non-redundant arm here starts from its second-order extrapolation
    ``q ⊕ (h q̇ + h²/2 q̈)`` (and from the previous solution if that fails): its
    solution near there is unique, so the reference is the same to the IK
    tolerance, in one Newton step per sample instead of two or three.
    """
    n = len(times)
    Q, V, A = np.empty((n, arm.nq)), np.empty((n, arm.nv)), np.empty((n, arm.nv))
    lower, upper = position_limits(arm.model)
    status, k, value = _cascade.plan_arm(
        arm.model, arm.tool_frame_id, np.asarray(arm.task_rows, dtype=np.int64),
        np.ascontiguousarray(grasp.homogeneous), np.ascontiguousarray(samples.rotations),
        np.ascontiguousarray(samples.translations), np.ascontiguousarray(samples.twists),
        np.ascontiguousarray(samples.accelerations), times,
        np.ascontiguousarray(seed, dtype=float), lower, upper, TOL, MAX_ITER, DAMPING,
        MAX_STEP, float(max_joint_step), float(posture_gain), float(max_condition), Q, V, A)
    if status == _cascade.PLAN_NO_CONVERGENCE:
        # The Python solver from the same start fails the same way, and says why.
        guess = seed if k == 0 else Q[k - 1]
        solve_ik(arm, samples.pose(k) * grasp, guess, posture=seed, time=float(times[k]),
                 start="the previous sample's solution" if k else "")
        raise IKError(arm.name, float(times[k]), float(value))
    if status == _cascade.PLAN_JUMP:
        raise _jump_error(arm, float(times[k]), float(value))
    return Q, V, A


# ------------------------------------------------------------- plan once
class PlanCache:
    """Planned arm references (and sampled paths) by what they depend on, least
    recently used dropped beyond ``size`` entries; safe to share between threads.

    Args:
        size: Entries kept (one per arm reference or sampled path).

    Attributes:
        hits, misses: Lookups that found / did not find an entry.
    """

    def __init__(self, size: int = 32):
        self.size = int(size)
        self.hits = self.misses = 0
        self._entries: OrderedDict = OrderedDict()
        self._lock = threading.Lock()

    def get(self, key: tuple):
        """The entry under ``key``, or None."""
        with self._lock:
            if key in self._entries:
                self._entries.move_to_end(key)
                self.hits += 1
                return self._entries[key]
            self.misses += 1
            return None

    def put(self, key: tuple, value) -> None:
        """Keep ``value`` under ``key`` (read-only from then on)."""
        with self._lock:
            self._entries[key] = value
            self._entries.move_to_end(key)
            while len(self._entries) > self.size:
                self._entries.popitem(last=False)

    def clear(self) -> None:
        """Forget every entry (and the counts)."""
        with self._lock:
            self._entries.clear()
            self.hits = self.misses = 0

    def __len__(self) -> int:
        return len(self._entries)


#: The process's cache that :func:`plan_once` switches on by default.
PLANS = PlanCache()
_ACTIVE: contextvars.ContextVar[PlanCache | None] = contextvars.ContextVar(
    "masterhelper_plan_cache", default=None)


@contextlib.contextmanager
def plan_once(cache: PlanCache | None = None) -> Iterator[PlanCache]:
    """Within this block, :func:`plan` reuses each arm's reference planned before
    (in this block or an earlier one on the same cache) for the same
    :func:`arm_key`, :func:`trajectory_key` and settings.

    Args:
        cache: The cache to use; the process's :data:`PLANS` if None.

    Yields:
        The cache.
    """
    cache = PLANS if cache is None else cache
    token = _ACTIVE.set(cache)
    try:
        yield cache
    finally:
        _ACTIVE.reset(token)


def arm_key(arm: Arm, grasp: pin.SE3) -> str:
    """What an arm's planned reference depends on, as a digest: its whole model
    (kinematics, position limits; Pinocchio's serialisation), tool frame, task
    rows, IK seed and grasp. Not its torque limits, its name or the payload."""
    h = hashlib.sha256(arm.model.saveToString().encode())
    h.update(np.int64(arm.tool_frame_id).tobytes())
    for arr in (np.asarray(arm.task_rows, dtype=np.int64), np.asarray(arm.ik_seed, dtype=float),
                np.asarray(grasp.homogeneous, dtype=float)):
        h.update(repr(arr.shape).encode())
        h.update(np.ascontiguousarray(arr).tobytes())
    return h.hexdigest()


def trajectory_key(trajectory: Trajectory, times: np.ndarray) -> str:
    """What the sampled path depends on, as a digest: the sample times, and the
    trajectory's class and attributes (numbers, strings, arrays, placements,
    motions and sequences of them); a trajectory with other attributes is keyed
    by its samples at ``times``."""
    h = hashlib.sha256()
    _digest(h, np.asarray(times, dtype=float))
    cls = type(trajectory)
    h.update(f"{cls.__module__}.{cls.__qualname__}".encode())
    try:
        attributes = sorted(vars(trajectory).items())
        for name, value in attributes:
            h.update(name.encode())
            _digest(h, value)
    except (TypeError, _Unkeyable):
        h = hashlib.sha256(b"samples")
        poses, twists, accs = _sample(trajectory, np.asarray(times, dtype=float))
        for arr in [np.asarray(times, dtype=float), twists, accs] + [p.homogeneous for p in poses]:
            _digest(h, arr)
    return h.hexdigest()


class _Unkeyable(Exception):
    """An attribute :func:`trajectory_key` cannot digest."""


def _digest(h, value) -> None:
    if value is None or isinstance(value, (bool, int, float, str)):
        h.update(f"{type(value).__name__}:{value!r};".encode())
    elif isinstance(value, np.ndarray):
        h.update(f"{value.dtype.str}{value.shape};".encode())
        h.update(np.ascontiguousarray(value).tobytes())
    elif isinstance(value, pin.SE3):
        _digest(h, np.asarray(value.homogeneous, dtype=float))
    elif isinstance(value, pin.Motion):
        _digest(h, np.asarray(value.vector, dtype=float))
    elif isinstance(value, (tuple, list)):
        h.update(f"{type(value).__name__}[{len(value)}];".encode())
        for item in value:
            _digest(h, item)
    else:
        raise _Unkeyable(type(value).__name__)

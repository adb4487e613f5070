"""A compiled control step's outputs: flat arrays, and the Step API over a copy of them.

:class:`FlatStep` is what :meth:`CompiledCascade.compute_flat
<masterhelper.control.compiled.CompiledCascade.compute_flat>` fills: every output
of every arm in preallocated arrays, all arms side by side in cascade order, the
float ones views into one buffer. :class:`CompiledStep` is the
:class:`~masterhelper.control.step.Step` made from a copy of that buffer, its
per-arm objects made on first access.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .step import ArmStep, Step, condition_number

#: The float fields of a :class:`FlatStep`, in the order of their shared buffer.
_FLOAT_FIELDS = ("tau", "required", "zero_payload", "help", "deficit", "untransmitted",
                 "wrench_missing", "handed_on", "condition", "jacobian", "squeeze")


@dataclass
class FlatStep:
    """A control step's outputs as flat arrays, all arms concatenated in cascade order.

    Arm i's joint entries are ``x[v_slices[i]]``, its task-space rows ``wrench_*[i]``.
    Torques in joint coordinates [N m]; wrenches at the arm's tool in T_i, task rows,
    ``[force; torque]`` [N; N m]. The float arrays are views into one buffer
    (:attr:`buffer`), so that a step is kept by copying it and :attr:`saturated`.

    Attributes:
        tau: Applied torques, shape (nv,).
        required: Torques before clipping, shape (nv,).
        zero_payload: Each arm's own computed torque (master: with the payload), (nv,).
        help: Torques taken over from the previous arm's deficit, shape (nv,).
        deficit: ``required - tau``, shape (nv,).
        saturated: Joints at their limit (in limit coordinates), shape (nv,) bool.
        wrench_missing: Wrench each arm could not apply, shape (m, dim).
        handed_on: That wrench at the next arm's tool, in T_i+1, shape (m, dim).
        untransmitted: Deficit no later arm takes (the reference's ``Step.unmet``), (nv,).
        condition: Condition number of each arm's task Jacobian, shape (m,); NaN
            where not computed (:meth:`CompiledCascade.compute_flat`).
        jacobian: Each arm's task Jacobian rows (dim, nv_i), row-major, concatenated.
        squeeze: The model's member tensions with the squeeze, (n_members,) [N]
            (meaningful where :attr:`squeezed`).
        compiled: Whether the compiled kernel computed this step (False: the
            reference did).
        routed: Why the reference computed it: "" (it did not), or the reason
            (see the module docstring).
        squeezed: Whether a squeeze is commanded.
        buffer: The float arrays' shared memory.
    """

    tau: np.ndarray
    required: np.ndarray
    zero_payload: np.ndarray
    help: np.ndarray
    deficit: np.ndarray
    saturated: np.ndarray
    wrench_missing: np.ndarray
    handed_on: np.ndarray
    untransmitted: np.ndarray
    condition: np.ndarray
    jacobian: np.ndarray
    squeeze: np.ndarray
    compiled: bool = True
    routed: str = ""
    squeezed: bool = False
    buffer: np.ndarray | None = None

    @classmethod
    def zeros(cls, nv: int, m: int, dim: int, n_jacobian: int = 0,
              n_members: int = 0) -> FlatStep:
        """Zeroed outputs of a team of ``m`` arms with ``nv`` joint velocities in all."""
        layout = flat_layout(nv, m, dim, n_jacobian, n_members)
        buffer = np.zeros(layout["size"])
        return cls(saturated=np.zeros(nv, bool), buffer=buffer, **views(buffer, layout))

    def arrays(self) -> tuple[np.ndarray, ...]:
        """The arrays in the kernel's ``set_outputs`` order."""
        return (self.tau, self.required, self.zero_payload, self.help, self.deficit,
                self.saturated, self.wrench_missing.reshape(-1), self.handed_on.reshape(-1),
                self.untransmitted, self.condition, self.jacobian, self.squeeze)


def flat_layout(nv: int, m: int, dim: int, n_jacobian: int, n_members: int) -> dict:
    """Offsets and shapes of :class:`FlatStep`'s float fields in its buffer."""
    shapes = {"tau": (nv,), "required": (nv,), "zero_payload": (nv,), "help": (nv,),
              "deficit": (nv,), "untransmitted": (nv,), "wrench_missing": (m, dim),
              "handed_on": (m, dim), "condition": (m,), "jacobian": (n_jacobian,),
              "squeeze": (n_members,)}
    layout, offset = {}, 0
    for name in _FLOAT_FIELDS:
        size = int(np.prod(shapes[name]))
        layout[name] = (offset, offset + size, shapes[name])
        offset += size
    layout["size"] = offset
    return layout


def views(buffer: np.ndarray, layout: dict) -> dict[str, np.ndarray]:
    """The float fields of :class:`FlatStep` as views into ``buffer``."""
    return {name: buffer[a:b].reshape(shape) for name, (a, b, shape) in
            ((n, layout[n]) for n in _FLOAT_FIELDS)}


class CompiledStep(Step):
    """The :class:`~masterhelper.control.step.Step` of a compiled step: a copy of the
    flat outputs; its per-arm :class:`ArmStep` objects (and, where the kernel left
    them out, the condition numbers, from the kept Jacobians with the reference's
    :func:`~masterhelper.control.step.condition_number`) are made on first access.

    Args:
        layout: The buffer's :func:`flat_layout`.
        v_slices: Arm i's joints in the flat arrays.
        dim: Task dimension.
        buffer: A copy of :attr:`FlatStep.buffer`.
        saturated: A copy of :attr:`FlatStep.saturated`.
        squeeze: Whether a squeeze was commanded (:attr:`Step.squeeze` is set).
    """

    def __init__(self, layout: dict, v_slices: list[slice], dim: int, buffer: np.ndarray,
                 saturated: np.ndarray, squeeze: bool):
        self._layout, self._v_slices, self._dim = layout, v_slices, dim
        self._buffer, self._saturated = buffer, saturated
        self._arms: list[ArmStep] | None = None
        self.squeeze = self._field("squeeze") if squeeze else None

    def _field(self, name: str) -> np.ndarray:
        a, b, shape = self._layout[name]
        return self._buffer[a:b].reshape(shape)

    @property
    def arms(self) -> list[ArmStep]:  # type: ignore[override]
        if self._arms is None:
            f = views(self._buffer, self._layout)
            sat, dim = self._saturated, self._dim
            arms, j0 = [], 0
            for i, s in enumerate(self._v_slices):
                nv = s.stop - s.start
                cond = float(f["condition"][i])
                if cond != cond:  # NaN: not computed by the kernel
                    cond = condition_number(f["jacobian"][j0:j0 + dim * nv].reshape(dim, nv))
                j0 += dim * nv
                arms.append(ArmStep(tau=f["tau"][s], required=f["required"][s],
                                    zero_payload=f["zero_payload"][s], help=f["help"][s],
                                    deficit=f["deficit"][s], wrench_missing=f["wrench_missing"][i],
                                    handed_on=f["handed_on"][i], saturated=sat[s],
                                    untransmitted=f["untransmitted"][s], condition=cond))
            self._arms = arms
        return self._arms

    @property
    def unmet(self) -> list[np.ndarray]:  # type: ignore[override]
        u = self._field("untransmitted")
        return [u[s] for s in self._v_slices]

    @property
    def torques(self) -> list[np.ndarray]:
        tau = self._field("tau")
        return [tau[s] for s in self._v_slices]

    @property
    def unmet_norm(self) -> float:
        return float(np.sqrt(sum(float(u @ u) for u in self.unmet)))

    @property
    def saturated(self) -> bool:  # type: ignore[override]
        return bool(self._saturated.any())


__all__ = ["CompiledStep", "FlatStep", "flat_layout", "views"]

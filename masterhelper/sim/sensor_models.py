"""The built-in sensors: the object's pose (motion capture) and the wrist force/torque.

* ``object_pose``: the object frame O's world placement, as a motion-capture
  system gives it. Noise is a small displacement in O (LOCAL),
  ``X_read = X exp6([sigma_position n_p; sigma_orientation n_r])`` with ``n``
  standard normal per component (planar teams: on their in-plane rows only).
* ``wrist_ft``: per arm, the wrench it applies on the object at its tool, in
  the tool frame T_i (LOCAL), ``[force; torque]`` task rows
  (:meth:`Plant.tool_wrenches`: the rigid chain's constraint wrench; MuJoCo's
  own ``force``/``torque`` sensors at the tool sites). Noise is additive,
  ``sigma_force`` on every force row, ``sigma_torque`` on every torque row.
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin

from ..errors import MasterHelperError
from ..keys import Key
from .plant import Plant
from .sensors import SensorModel, register_sensor


@register_sensor
class ObjectPoseSensor(SensorModel):
    """``[sensors.object_pose]``: the object's world placement, with noise in O."""

    name = "object_pose"
    summary = "the object's world pose, like motion capture"
    STREAM = 1
    KEYS = {
        "sigma_position": Key("float", 0.0, "position noise, standard deviation per axis, "
                              "in the object frame [m]", nonnegative=True),
        "sigma_orientation": Key("float", 0.0, "orientation noise, standard deviation per "
                                 "axis of the rotation vector, in the object frame [rad]",
                                 nonnegative=True),
    }

    def truth(self, plant: Plant) -> pin.SE3:
        return plant.object_pose()

    def perturb(self, value: pin.SE3) -> pin.SE3:
        sp, sr = self.options["sigma_position"], self.options["sigma_orientation"]
        if sp == 0.0 and sr == 0.0:
            return value
        noise = np.zeros(6)
        rows = self.team.rows
        sigma = np.concatenate([np.full(3, sp), np.full(3, sr)])[rows]
        noise[rows] = sigma * self.rng.standard_normal(rows.size)
        return value * pin.exp6(noise)

    def as_row(self, value: pin.SE3) -> np.ndarray:
        return value.homogeneous.copy()

    def noise_report(self, readings: np.ndarray, truths: np.ndarray) -> dict:
        err = np.array([pin.log6(pin.SE3(t).actInv(pin.SE3(r))).vector
                        for r, t in zip(readings, truths)])
        rows = self.team.rows
        lin = [i for i in rows if i < 3]
        ang = [i for i in rows if i >= 3]
        return {"sigma_position_m": self.options["sigma_position"],
                "sigma_orientation_rad": self.options["sigma_orientation"],
                "measured_sigma_position_m": float(np.std(err[:, lin])),
                "measured_sigma_orientation_rad": float(np.std(err[:, ang]))}


@register_sensor
class WristForceTorque(SensorModel):
    """``[sensors.wrist_ft]``: each arm's wrench on the object at its tool, in T_i."""

    name = "wrist_ft"
    summary = "the wrench at each tool, in the tool frame"
    STREAM = 2
    KEYS = {
        "sigma_force": Key("float", 0.0, "force noise, standard deviation per axis [N]",
                           nonnegative=True),
        "sigma_torque": Key("float", 0.0, "torque noise, standard deviation per axis [N m]",
                            nonnegative=True),
    }

    def check_plant(self, plant: Plant) -> None:
        if not plant.gives_tool_wrenches:
            raise MasterHelperError(f"sensors.wrist_ft: the plant {type(plant).__name__} "
                                    "gives no tool wrenches")
        if not all(getattr(plant, "massless_tools", [True])):
            raise MasterHelperError("sensors.wrist_ft: a tool site sits on a body with mass "
                                    "(its F/T reading would include that body's inertia)")

    def truth(self, plant: Plant) -> np.ndarray:
        return plant.tool_wrenches()

    def perturb(self, value: np.ndarray) -> np.ndarray:
        sf, st = self.options["sigma_force"], self.options["sigma_torque"]
        if sf == 0.0 and st == 0.0:
            return value
        sigma = np.zeros(self.team.dim)
        sigma[self.team.force_rows] = sf
        sigma[self.team.torque_rows] = st
        return value + sigma * self.rng.standard_normal(value.shape)

    def as_row(self, value: np.ndarray) -> np.ndarray:
        return np.array(value, dtype=float)

    def noise_report(self, readings: np.ndarray, truths: np.ndarray) -> dict:
        err = readings - truths
        return {"sigma_force_N": self.options["sigma_force"],
                "sigma_torque_Nm": self.options["sigma_torque"],
                "measured_sigma_force_N": float(np.std(err[:, :, self.team.force_rows])),
                "measured_sigma_torque_Nm": float(np.std(err[:, :, self.team.torque_rows]))}

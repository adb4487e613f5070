"""The scenario's sensing: ``[sensors]``, ``control.object_feedback``,
``control.squeeze_feedback`` and the settle keys of ``[simulation]``, checked (a
mixin of the scenario builder)."""

from __future__ import annotations

from ..control.object_feedback import KEYS as FEEDBACK_KEYS
from ..control.object_feedback import ObjectFeedbackParams, check_mode
from ..control.squeeze_feedback import REQUIRES as SQUEEZE_FEEDBACK_REQUIRES
from ..control.squeeze_feedback import SqueezeFeedbackParams
from ..errors import InvalidValue
from ..sim.sensors import SENSORS
from ..sim.settle import SettleParams
from ..sim.settle import check_mode as check_settle
from .checker import TableChecker


class SensingBuilder(TableChecker):
    """Checks the sensing part of a scenario."""

    def sensors(self, table, SCHEMA: dict, control_dt: float) -> dict[str, dict]:  # noqa: N803
        """``[sensors]``: per sensor present, its values (defaults filled), checked."""
        given = self.section(table, SCHEMA["sensors"], "sensors")
        out = {}
        for name, value in given.items():
            if value is None:
                continue
            where = f"sensors.{name}"
            cls = SENSORS[name]
            opts = self.section(value, cls.keys(), where)
            try:
                cls.period_steps(opts, control_dt)
            except InvalidValue as exc:
                self.fail(exc.field, f"{exc.value!r} Hz: {exc.reason}")
            out[name] = opts
        return out

    def object_feedback(self, value, sensors: dict) -> ObjectFeedbackParams:
        """``control.object_feedback``: a mode, or a table of mode and gains; the
        sensors the mode reads must be in ``[sensors]``."""
        where = "control.object_feedback"
        if isinstance(value, dict):
            spec = self.section(value, FEEDBACK_KEYS, where)
            mode_key = f"{where}.mode"
        else:
            spec = {k: key.default for k, key in FEEDBACK_KEYS.items()}
            spec["mode"], mode_key = value, where
        try:
            spec["mode"] = check_mode(spec["mode"])
        except InvalidValue as exc:
            self.fail(mode_key, f"{exc.reason}, got {spec['mode']!r}")
        params = ObjectFeedbackParams(**spec)
        for name in params.requires:
            if name not in sensors:
                self.fail(mode_key, f"{params.mode!r} reads the sensor {name!r}, which the "
                          f"scenario does not have: add [sensors.{name}] (e.g. --set "
                          f"sensors.{name}={{}})")
        return params

    def squeeze_feedback(self, control: dict, squeeze: list[float] | None,
                         sensors: dict) -> SqueezeFeedbackParams:
        """``control.squeeze_feedback`` and its gains; on, it needs a set-point
        (``control.squeeze_N``) and the sensors it reads."""
        where = "control.squeeze_feedback"
        params = SqueezeFeedbackParams(control["squeeze_feedback"], control["squeeze_kp"],
                                       control["squeeze_ki"], control["squeeze_windup_N"])
        if not params.active:
            return params
        if squeeze is None:
            self.fail(where, "true needs a set-point to hold: set control.squeeze_N "
                      "(e.g. --set control.squeeze_N=-20)")
        for name in SQUEEZE_FEEDBACK_REQUIRES:
            if name not in sensors:
                self.fail(where, f"true reads the sensor {name!r}, which the scenario does "
                          f"not have: add [sensors.{name}] (e.g. --set sensors.{name}={{}})")
        return params

    def settle(self, sim: dict) -> SettleParams:
        """The settle's ``[simulation]`` keys."""
        try:
            mode = check_settle(sim["settle"])
        except InvalidValue as exc:
            self.fail("simulation.settle", f"{exc.reason}, got {sim['settle']!r}")
        if sim["settle_window_s"] >= sim["settle_max_s"]:
            self.fail("simulation.settle_window_s", f"{sim['settle_window_s']!r} s must be "
                      f"shorter than simulation.settle_max_s = {sim['settle_max_s']!r} s")
        return SettleParams(mode, sim["settle_max_s"], sim["settle_window_s"],
                            sim["settle_tolerance_m"], sim["settle_tolerance_rad"])

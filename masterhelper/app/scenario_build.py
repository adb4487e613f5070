"""The scenario builder: a parsed TOML file checked section by section into the
fields of a :class:`~masterhelper.app.scenario.Scenario`.

Sections that belong to an extension are checked against its own keys: the
``[trajectory]`` table against its type's (:meth:`Trajectory.schema`),
``[control.<variant>]`` against each robust variant's, ``[plant.<engine>]``
against each plant engine's (which then validates the values itself).
"""

from __future__ import annotations

import os

import numpy as np
import pinocchio as pin

from ..control.allocator import allocator_class, allocator_names, check_options
from ..control.robust import ROBUST_VARIANTS
from ..control.time_scaling_params import KEYS as TIME_SCALING_KEYS
from ..control.time_scaling_params import TimeScalingParams, check_params
from ..errors import InvalidValue, MasterHelperError, MissingDependency, ShapeError, close_matches
from ..model.linkage import VirtualLinkage, check_squeeze
from ..model.payload import SHAPE_TYPES, Payload, check_shape
from ..model.team import Team
from ..motion.trajectories import TRAJECTORIES, Trajectory
from ..sim.closed_chain import baumgarte_for
from ..sim.plants import PLANTS, PlantParams
from .checker import join_key
from .scenario_arms import ArmBuilder, arm_key
from .scenario_sensing import SensingBuilder
from .schema import schema

#: ``limits.on_violation`` values.
ON_VIOLATION = ("report", "stop")


class Builder(ArmBuilder, SensingBuilder):
    """Checks the parsed TOML against the schema and builds the scenario's objects."""

    def build(self) -> dict:
        """The :class:`~masterhelper.app.scenario.Scenario`'s fields, checked."""
        SCHEMA = schema()  # noqa: N806  (the registries as they are now)
        top = self.section(self.raw, SCHEMA[""], "")
        world = self.section(top["world"], SCHEMA["world"], "world")
        control = self.section(top["control"], SCHEMA["control"], "control")
        sim = self.section(top["simulation"], SCHEMA["simulation"], "simulation")
        out = self.section(top["output"], SCHEMA["output"], "output")
        limits = self.section(top["limits"], SCHEMA["limits"], "limits")
        if limits["on_violation"] not in ON_VIOLATION:
            hint = close_matches(limits["on_violation"], ON_VIOLATION)
            sug = f"; did you mean {hint[0]!r}?" if hint else ""
            self.fail("limits.on_violation", f"expected one of {ON_VIOLATION}, got "
                      f"{limits['on_violation']!r}{sug}")
        tracking = self.section(top["tracking"], SCHEMA["tracking"], "tracking")
        payload = self.payload(self.section(top["payload"], SCHEMA["payload"], "payload"))
        trajectory = self.trajectory(top["trajectory"])
        if (top["arms"] is None) == (top["ring"] is None):
            self.fail("arms", "give either [[arms]] or [ring], exactly one")
        if top["arms"] is not None:
            specs = self.arm_specs(top["arms"])
        else:
            specs = self.ring_specs(self.section(top["ring"], SCHEMA["ring"], "ring"), world)
        arms, grasps, kp, kd = [], [], {}, {}
        for key, spec in specs:
            arms.append(self.arm(spec, key, world))
            grasps.append(spec["grasp"])
            kp[spec["name"]], kd[spec["name"]] = spec["kp"], spec["kd"]
        names = [a.name for a in arms]
        order = control["order"]
        order_auto = order == "auto"  # resolved by the runner (a capacity search), not here
        if order_auto:
            order = None
        if order is not None:
            if not (isinstance(order, list) and all(isinstance(n, str) for n in order)):
                self.fail("control.order", f"expected a list of arm names or \"auto\", "
                          f"got {order!r}")
            if sorted(order) != sorted(names):
                self.fail("control.order", f"must name each arm once ({names}), got {order!r}")
        try:
            team = Team(arms, payload, grasps, order)
        except MasterHelperError as exc:
            self.fail(arm_key("arms", exc, specs), str(exc))
        allocator = control["allocator"]
        names = allocator_names()
        if allocator not in names:
            hint = close_matches(allocator, names)
            sug = f"; did you mean {hint[0]!r}?" if hint else f"; expected one of {names}"
            self.fail("control.allocator", f"unknown allocator {allocator!r}{sug}")
        options = self.allocator_options(control["options"], team)
        robust, robust_options = self.robust(control, allocator, SCHEMA)
        squeeze = self.squeeze(control["squeeze_N"], team)
        plant = self.plant(top["plant"], SCHEMA)
        control_dt = 1.0 / control["rate_hz"]
        sim_dt = sim["dt"]
        ratio = control_dt / sim_dt
        if ratio < 1 - 1e-9:
            self.fail("simulation.dt", f"{sim_dt!r} s is longer than the control period "
                      f"{control_dt:g} s (control.rate_hz = {control['rate_hz']:g}); "
                      "the simulation must step at least as often as the controller")
        if abs(ratio - round(ratio)) > 1e-6:
            self.fail("simulation.dt", f"{sim_dt!r} s does not divide the control period "
                      f"{control_dt:g} s")
        duration = sim["duration"] if sim["duration"] is not None else trajectory.duration
        if duration < control_dt:
            self.fail("simulation.duration", f"{duration!r} s is shorter than one control period")
        baumgarte = sim["baumgarte"]
        if baumgarte is None:
            baumgarte = baumgarte_for(sim_dt)
        elif len(baumgarte) != 2 or min(baumgarte) < 0:
            self.fail("simulation.baumgarte", f"expected [Kp, Kd] >= 0, got {baumgarte!r}")
        sensors = self.sensors(top["sensors"], SCHEMA, control_dt)
        object_feedback = self.object_feedback(control["object_feedback"], sensors)
        squeeze_feedback = self.squeeze_feedback(control, squeeze, sensors)
        time_scaling = self.time_scaling(control["time_scaling"])
        settle = self.settle(sim)
        name = top["name"] if top["name"] is not None else self.path.stem
        if not name.strip() or name in (".", "..") or "/" in name or os.sep in name:
            self.fail("name", f"{name!r} cannot name the default output folder runs/<name>; "
                      "use a plain non-empty name")
        return dict(
            path=self.path, name=name, description=top["description"], team=team,
            trajectory=trajectory, allocator=allocator,
            kp=[kp[a.name] for a in team.arms], kd=[kd[a.name] for a in team.arms],
            control_dt=control_dt, sim_dt=sim_dt, duration=duration,
            baumgarte=(float(baumgarte[0]), float(baumgarte[1])),
            max_residual=sim["max_residual"], output_dir=out["dir"], plots=out["plots"],
            replay=out["replay"], options=options, plant=plant, robust=robust,
            robust_options=robust_options, order_auto=order_auto, squeeze_N=squeeze,
            sensors=sensors, object_feedback=object_feedback,
            squeeze_feedback=squeeze_feedback, settle=settle,
            time_scaling=time_scaling,
            on_violation=limits["on_violation"], tolerance_m=tracking["tolerance_m"],
            unmet_tolerance_Nm=tracking["unmet_tolerance_Nm"], timing=self.timing,
            duration_given=sim["duration"] is not None, raw=self.raw)

    def time_scaling(self, value) -> TimeScalingParams:
        """``control.time_scaling``: a mode, or a table of mode and the scaler's settings."""
        where = "control.time_scaling"
        if isinstance(value, dict):
            spec = self.section(value, TIME_SCALING_KEYS, where)
            mode_key = f"{where}.mode"
        else:
            spec = {k: key.default for k, key in TIME_SCALING_KEYS.items()}
            spec["mode"], mode_key = value, where
        if not isinstance(spec["mode"], str):
            self.fail(mode_key, f"expected \"none\", \"online\" or a table, got {spec['mode']!r}")
        try:
            return check_params(spec)
        except InvalidValue as exc:
            key = mode_key if exc.field == where else exc.field
            hint = close_matches(str(exc.value), ("none", "online")) if key == mode_key else []
            sug = f"; did you mean {hint[0]!r}?" if hint else ""
            self.fail(key, f"{exc.reason}, got {exc.value!r}{sug}")

    def squeeze(self, value, team: Team) -> list[float] | None:
        """``control.squeeze_N``, one tension per member of the team's virtual linkage."""
        if value is None:
            return None
        link = self.guard("control.squeeze_N", lambda: VirtualLinkage.of(team))
        arr = self.guard("control.squeeze_N", lambda: check_squeeze(value, link.n_members))
        return [float(x) for x in arr]

    def robust(self, control: dict, allocator: str, SCHEMA: dict) -> tuple[str, dict]:  # noqa: N803
        """``control.robust`` and the settings of the variant it names (every
        variant's table is checked, whichever is chosen)."""
        variant = control["robust"]
        if variant not in ROBUST_VARIANTS:
            names = ROBUST_VARIANTS.names()
            hint = close_matches(variant, names)
            sug = f"; did you mean {hint[0]!r}?" if hint else ""
            self.fail("control.robust", f"expected one of {names}, got {variant!r}{sug}")
        tables = {name: self.section(control[name], cls.KEYS, f"control.{name}")
                  for name, cls in ROBUST_VARIANTS.items() if cls.KEYS}
        cls = ROBUST_VARIANTS[variant]
        if not cls.applies_to(allocator):
            self.fail("control.robust", cls.not_applicable(allocator))
        return variant, tables.get(variant, {})

    def plant(self, table, SCHEMA: dict) -> PlantParams:  # noqa: N803
        """The ``[plant]`` table (and the engine's ``[plant.<engine>]``) as
        :class:`PlantParams`; the engine checks its own settings."""
        spec = self.section(table, SCHEMA["plant"], "plant")
        engine = spec["engine"]
        if engine not in PLANTS:
            names = PLANTS.names()
            hint = close_matches(engine, names)
            sug = f"; did you mean {hint[0]!r}?" if hint else ""
            self.fail("plant.engine", f"expected one of {names}, got {engine!r}{sug}")
        given = table if isinstance(table, dict) else {}
        options = {}
        for name, cls in PLANTS.items():
            if not cls.KEYS:
                continue
            where = f"plant.{name}"
            typed = self.section(spec.pop(name), cls.KEYS, where)
            mine = given.get(name, {})
            if mine and engine != name:
                self.fail(where, f"settings of engine {name!r} need plant.engine = "
                          f"\"{name}\" (it is {engine!r})")
            if engine == name:
                try:
                    options = cls.check({k: v for k, v in typed.items() if k in mine})
                except MissingDependency as exc:
                    self.fail("plant.engine", str(exc))
                except ShapeError as exc:  # it names the shape: add the value
                    key = exc.field.rpartition(".")[2]
                    self.fail(exc.field, f"{exc}: {mine.get(key)!r}")
                except InvalidValue as exc:
                    self.fail(exc.field, str(exc))
        spec["payload_com_offset"] = tuple(float(x) for x in spec["payload_com_offset"])
        return PlantParams(**spec, options=options)

    def allocator_options(self, table, team: Team) -> dict[str, dict]:
        """``[control.options.<allocator>]`` tables, each checked by building that allocator."""
        if not isinstance(table, dict):
            self.fail("control.options", f"expected a table of allocator tables, got {table!r}")
        names = allocator_names()
        out = {}
        for name, opts in table.items():
            key = f"control.options.{name}"
            if name not in names:
                hint = close_matches(name, names)
                sug = f"; did you mean {hint[0]!r}?" if hint else f"; expected one of {names}"
                self.fail(key, f"unknown allocator{sug}")
            if not isinstance(opts, dict):
                self.fail(key, f"expected a table of options, got {opts!r}")
            try:
                check_options(name, opts)
            except InvalidValue as exc:
                self.fail(join_key(key, str(exc.value)), exc.reason)
            cls = allocator_class(name)
            for opt, value in opts.items():
                self.guard(join_key(key, opt),
                           lambda c=cls, o=opt, v=value: c.create(team, **{o: v}))
            out[name] = dict(opts)
        return out

    def payload(self, spec: dict) -> Payload:
        shape = spec["shape"]
        if shape is not None:
            if not isinstance(shape, dict):
                self.fail("payload.shape", f"expected a table, got {shape!r}")
            kind = shape.get("type")
            if kind not in SHAPE_TYPES:
                self.fail("payload.shape.type", f"expected one of {SHAPE_TYPES}, got {kind!r}")
            allowed = {"box": {"type", "size"}, "cylinder": {"type", "radius", "length"},
                       "sphere": {"type", "radius"}}[kind]
            for k in shape:
                if k not in allowed:
                    self.fail(f"payload.shape.{k}", f"unknown key for a {kind}; "
                              f"known: {', '.join(sorted(allowed))}")
        if spec["inertia"] is not None and spec["inertia_diag"] is not None:
            self.fail("payload.inertia", "give inertia or inertia_diag, not both")
        mass = spec["mass"]
        if spec["inertia"] is not None:
            rows = spec["inertia"]
            if not (isinstance(rows, list) and len(rows) == 3):
                self.fail("payload.inertia", f"expected a 3x3 list of lists, got {rows!r}")
            inertia = np.array([self.numbers(r, f"payload.inertia[{i}]")
                                for i, r in enumerate(rows)])
            if inertia.shape != (3, 3):
                self.fail("payload.inertia", f"expected 3x3, got {rows!r}")
        elif spec["inertia_diag"] is not None:
            inertia = np.diag(spec["inertia_diag"])
        elif shape is not None:
            p = self.guard("payload.shape", lambda: _shape_payload(mass, shape))
            inertia = p.rotational_inertia
        else:
            self.fail("payload", "give inertia, inertia_diag or a shape")
        return self.guard("payload", lambda: Payload(mass, inertia, shape))

    def trajectory(self, table) -> Trajectory:
        """``[trajectory]``, checked against its type's own keys."""
        if not isinstance(table, dict):
            self.fail("trajectory", f"expected a table, got {table!r}")
        kind = table.get("type")
        if kind not in TRAJECTORIES:
            names = " or ".join(f'"{n}"' for n in TRAJECTORIES)
            self.fail("trajectory.type", f"expected {names}, got {kind!r}")
        cls = TRAJECTORIES[kind]
        spec = self.section(table, cls.schema(), "trajectory", what=f"a {kind}")
        timing = spec["timing"]
        if timing not in cls.TIMINGS:
            hint = close_matches(str(timing), cls.TIMINGS)
            sug = f"; did you mean {hint[0]!r}?" if hint else ""
            self.fail("trajectory.timing", f"expected one of {cls.TIMINGS} for a {kind}, got "
                      f"{timing!r}{sug}")
        self.timing = timing
        return self.guard("trajectory", lambda: cls.from_spec(spec, spec["duration"]))


def _shape_payload(mass: float, shape: dict) -> Payload:
    shape = check_shape(shape)
    if shape["type"] == "box":
        return Payload.box(mass, shape["size"])
    if shape["type"] == "cylinder":
        return Payload.cylinder(mass, shape["radius"], shape["length"])
    return Payload(mass, pin.Inertia.FromSphere(mass, shape["radius"]).inertia, shape)

"""Scenario files: TOML → a validated team, reference motion and run settings.

Everything is checked before anything runs. A bad file raises one
:class:`ScenarioError` naming the file, the key and the bad value. The keys,
their types, units and defaults are declared once in :data:`SCHEMA`, which the
README documents key by key.

Length: about 620 lines, over the house's 400: one builder whose checks
follow the schema section by section (arms, ring, payload, trajectory,
control, plant); split, each part would need the others' key naming.
"""

from __future__ import annotations

import math
import os
import re
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pinocchio as pin

try:
    import tomllib
except ModuleNotFoundError:  # Python 3.10
    import tomli as tomllib  # type: ignore[no-redef]

from ..control.allocator import allocator_class, allocator_names, check_options
from ..errors import (
    FrameNotFound,
    InvalidValue,
    MasterHelperError,
    ScenarioError,
    ShapeError,
    close_matches,
)
from ..model.arm import LIMIT_COORDINATES, Arm
from ..model.linkage import VirtualLinkage, check_squeeze
from ..model.payload import SHAPE_TYPES, Payload, check_shape
from ..model.team import Team, check_placement
from ..motion.trajectories import TRAJECTORIES, Trajectory
from ..sim.closed_chain import baumgarte_for
from ..sim.integrators import DEFAULT_INTEGRATOR, INTEGRATORS
from ..sim.plants import PLANTS, PlantParams
from .bundled import bundled_scenarios, scenarios_dir
from .schema import SCHEMA, Key

#: ``control.robust`` values.
ROBUST_VARIANTS = ("none", "sliding", "adaptive")


@dataclass
class Scenario:
    """A validated scenario.

    Attributes:
        path: The file.
        name: Scenario name.
        description: One line.
        team: The team (arms in cascade order).
        trajectory: The object's desired motion.
        allocator: Load-sharing method.
        kp, kd: Gains per arm (cascade order).
        control_dt: Control period [s].
        sim_dt: Simulation step [s].
        duration: Simulated time [s].
        baumgarte: Constraint stabilisation gains ("euler" integrator).
        integrator: ``simulation.integrator``, the closed chain's integrator.
        rk_steps: ``simulation.rk_steps``, Runge–Kutta steps per control period.
        max_residual: Tool-grasp gap that stops a run [m].
        output_dir: Output folder, or None for runs/<name>.
        plots, replay: What `run` writes.
        options: Allocator options by allocator name (``[control.options.<name>]``).
        plant: The simulated world where it differs from the model (``[plant]``).
        robust: ``control.robust``: "none", "sliding" or "adaptive".
        robust_options: That variant's settings (``[control.sliding]`` / ``[control.adaptive]``).
        order_auto: ``control.order = "auto"``: the team is in file order here; the
            runner reorders it (``capacity.resolve_order``) before it runs.
        squeeze_N: ``control.squeeze_N`` as one tension per linkage member [N], or None.
        raw: The parsed TOML.
    """

    path: Path
    name: str
    description: str
    team: Team
    trajectory: Trajectory
    allocator: str
    kp: list[float]
    kd: list[float]
    control_dt: float
    sim_dt: float
    duration: float
    baumgarte: tuple[float, float]
    max_residual: float
    output_dir: str | None
    plots: bool
    replay: bool
    options: dict = field(default_factory=dict)
    plant: PlantParams = field(default_factory=PlantParams)
    robust: str = "none"
    robust_options: dict = field(default_factory=dict)
    order_auto: bool = False
    squeeze_N: list[float] | None = None
    integrator: str = DEFAULT_INTEGRATOR
    rk_steps: int = 1
    raw: dict = field(repr=False, default_factory=dict)

    def allocator_options(self, allocator: str) -> dict:
        """The scenario's options for ``allocator`` (empty if it sets none)."""
        return dict(self.options.get(allocator, {}))

    def sample_times(self) -> np.ndarray:
        """Control instants from 0 to the duration, shape (N,) [s]."""
        n = int(math.floor(self.duration / self.control_dt + 1e-9))
        return np.arange(n + 1) * self.control_dt


# --------------------------------------------------------------- loading
def bundled() -> list[Path]:
    """The scenario files shipped with the package."""
    return bundled_scenarios()


def resolve(path: str | os.PathLike) -> Path:
    """A scenario path, or the name of a bundled scenario (``paper_planar``)."""
    p = Path(path)
    if p.is_file():
        return p
    bundled_dir = scenarios_dir()
    for cand in (bundled_dir / p, bundled_dir / f"{p}.toml", bundled_dir / p.name):
        if cand.is_file():
            return cand
    names = [b.stem for b in bundled()]
    hint = close_matches(p.stem, names)
    extra = f"; did you mean {hint[0]!r}?" if hint else (f"; bundled: {', '.join(names)}"
                                                         if names else "")
    raise ScenarioError(str(p), "", f"file not found{extra}")


def load(path: str | os.PathLike, overrides: dict[str, object] | None = None) -> Scenario:
    """Read and validate a scenario file.

    Args:
        path: TOML file (or a bundled scenario's name).
        overrides: Dotted keys to set before validation, e.g. ``{"ring.m": 4}``.

    Raises:
        ScenarioError: anything wrong, in one line naming file, key and value.
    """
    path = resolve(path)
    try:
        data = path.read_bytes()
    except OSError as exc:
        raise ScenarioError(str(path), "", f"cannot read: {exc.strerror}") from None
    try:
        raw = tomllib.loads(data.decode("utf-8"))
    except UnicodeDecodeError as exc:
        line = data.count(b"\n", 0, exc.start) + 1
        raise ScenarioError(str(path), "", f"not UTF-8 text: byte 0x{data[exc.start]:02x} "
                            f"at line {line}") from None
    except tomllib.TOMLDecodeError as exc:
        raise ScenarioError(str(path), "", f"TOML syntax error: {exc}"
                            f"{_quote_line(data, str(exc))}") from None
    for dotted, value in (overrides or {}).items():
        _set_dotted(raw, dotted, value, path)
    return _Builder(path, raw).build()


def _quote_line(data: bytes, message: str) -> str:
    """The offending line of a TOML syntax error, quoted (the message gives its number)."""
    found = re.search(r"at line (\d+)", message)
    lines = data.decode("utf-8").splitlines()
    if not found or not 0 < int(found.group(1)) <= len(lines):
        return ""
    return f": {lines[int(found.group(1)) - 1].strip()[:80]!r}"


def _set_dotted(raw: dict, dotted: str, value, path: Path) -> None:
    parts = dotted.split(".")
    node = raw
    for i, p in enumerate(parts[:-1]):
        node = node.setdefault(p, {})
        if not isinstance(node, dict):
            inside = ".".join(parts[:i + 1])
            raise ScenarioError(str(path), dotted, f"cannot override inside a non-table: "
                                f"{inside} = {_short(node)}")
    node[parts[-1]] = value


class _Builder:
    """Checks the parsed TOML against :data:`SCHEMA` and builds the objects."""

    def __init__(self, path: Path, raw: dict):
        self.path, self.raw = path, raw

    def fail(self, key: str, reason: str):
        raise ScenarioError(str(self.path), key, reason)

    # ---------------------------------------------------------- typed access
    def section(self, table: dict, schema: dict[str, Key], where: str) -> dict:
        """Known keys with defaults filled in; unknown or missing keys fail."""
        if not isinstance(table, dict):
            self.fail(where, f"expected a table, got {_tname(table)}")
        for key in table:
            if key not in schema:
                hint = close_matches(key, schema)
                sug = f"; did you mean {hint[0]!r}?" if hint else \
                    f"; known keys: {', '.join(schema)}"
                self.fail(_join(where, key), f"unknown key{sug}")
        out = {}
        for key, spec in schema.items():
            k = _join(where, key)
            if key not in table:
                if spec.required:
                    self.fail(k, "missing required key")
                out[key] = spec.default
                continue
            out[key] = self.value(table[key], spec, k)
        return out

    def value(self, value, spec: Key, key: str):
        kind = spec.kind
        if kind == "str":
            if not isinstance(value, str):
                self.fail(key, f"expected a string, got {value!r}")
            return value
        if kind == "bool":
            if not isinstance(value, bool):
                self.fail(key, f"expected true or false, got {value!r}")
            return value
        if kind == "int":
            if isinstance(value, bool) or not isinstance(value, int):
                self.fail(key, f"expected an integer, got {value!r}")
            if spec.positive and value <= 0:
                self.fail(key, f"must be > 0, got {value!r}")
            if spec.nonnegative and value < 0:
                self.fail(key, f"must be >= 0, got {value!r}")
            return value
        if kind == "float":
            x = self.number(value, key)
            if spec.positive and not x > 0:
                self.fail(key, f"must be > 0, got {value!r}")
            if spec.nonnegative and not x >= 0:
                self.fail(key, f"must be >= 0, got {value!r}")
            return x
        if kind in ("vec3", "floats"):
            arr = self.numbers(value, key)
            if kind == "vec3" and len(arr) != 3:
                self.fail(key, f"expected 3 numbers, got {len(arr)}: {value!r}")
            return arr
        if kind == "placement":
            return self.placement(value, key)
        if kind == "table":
            if not isinstance(value, (dict, list)):
                self.fail(key, f"expected a table, got {value!r}")
            return value
        return value

    def number(self, value, key: str) -> float:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            self.fail(key, f"expected a number, got {value!r}")
        x = float(value)
        if not math.isfinite(x):
            self.fail(key, f"must be finite, got {value!r}")
        return x

    def numbers(self, value, key: str) -> list[float]:
        if not isinstance(value, list):
            self.fail(key, f"expected a list of numbers, got {value!r}")
        return [self.number(x, f"{key}[{i}]") for i, x in enumerate(value)]

    def placement(self, value, key: str) -> pin.SE3:
        spec = {"xyz": Key("vec3", [0.0, 0.0, 0.0]), "rpy": Key("vec3", [0.0, 0.0, 0.0]),
                "rotation": Key("any", None)}
        table = self.section(value, spec, key)
        if table["rotation"] is not None:
            R = table["rotation"]
            if "rpy" in value:
                self.fail(key, f"give rpy or rotation, not both: rpy = {value['rpy']!r}, "
                          f"rotation = {R!r}")
            if not (isinstance(R, list) and len(R) == 3 and all(isinstance(r, list) for r in R)):
                self.fail(_join(key, "rotation"), f"expected a 3x3 list of lists, got {R!r}")
            R = np.array([self.numbers(r, f"{_join(key, 'rotation')}[{i}]")
                          for i, r in enumerate(R)])
            if R.shape != (3, 3):
                self.fail(_join(key, "rotation"), f"expected 3x3, got shape {R.shape}")
        else:
            R = pin.rpy.rpyToMatrix(*table["rpy"])
        H = np.eye(4)
        H[:3, :3], H[:3, 3] = R, table["xyz"]
        try:
            return check_placement(key, H)
        except MasterHelperError as exc:
            self.fail(key, str(exc))

    def guard(self, key: str, make: Callable):
        """Run a constructor, turning its named errors into a ScenarioError at ``key``."""
        try:
            return make()
        except ScenarioError:
            raise
        except MasterHelperError as exc:
            if isinstance(exc, InvalidValue) and exc.field.startswith(key + "."):
                key = exc.field  # e.g. payload.inertia, named by the constructor
            self.fail(key, str(exc))

    # ---------------------------------------------------------------- build
    def build(self) -> Scenario:
        top = self.section(self.raw, SCHEMA[""], "")
        world = self.section(top["world"], SCHEMA["world"], "world")
        control = self.section(top["control"], SCHEMA["control"], "control")
        sim = self.section(top["simulation"], SCHEMA["simulation"], "simulation")
        out = self.section(top["output"], SCHEMA["output"], "output")
        payload = self.payload(self.section(top["payload"], SCHEMA["payload"], "payload"))
        trajectory = self.trajectory(self.section(top["trajectory"], SCHEMA["trajectory"],
                                                  "trajectory"))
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
            self.fail(_arm_key("arms", exc, specs), str(exc))
        allocator = control["allocator"]
        names = allocator_names()
        if allocator not in names:
            hint = close_matches(allocator, names)
            sug = f"; did you mean {hint[0]!r}?" if hint else f"; expected one of {names}"
            self.fail("control.allocator", f"unknown allocator {allocator!r}{sug}")
        options = self.allocator_options(control["options"], team)
        robust, robust_options = self.robust(control, allocator)
        squeeze = self.squeeze(control["squeeze_N"], team)
        plant = self.plant(top["plant"])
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
        if sim["integrator"] not in INTEGRATORS:
            self.fail("simulation.integrator", f"unknown integrator {sim['integrator']!r}; "
                      f"expected one of {', '.join(INTEGRATORS)}")
        name = top["name"] if top["name"] is not None else self.path.stem
        if not name.strip() or name in (".", "..") or "/" in name or os.sep in name:
            self.fail("name", f"{name!r} cannot name the default output folder runs/<name>; "
                      "use a plain non-empty name")
        return Scenario(
            path=self.path, name=name, description=top["description"], team=team,
            trajectory=trajectory, allocator=allocator,
            kp=[kp[a.name] for a in team.arms], kd=[kd[a.name] for a in team.arms],
            control_dt=control_dt, sim_dt=sim_dt, duration=duration,
            baumgarte=(float(baumgarte[0]), float(baumgarte[1])),
            max_residual=sim["max_residual"], output_dir=out["dir"], plots=out["plots"],
            replay=out["replay"], options=options, plant=plant, robust=robust,
            robust_options=robust_options, order_auto=order_auto, squeeze_N=squeeze,
            integrator=sim["integrator"], rk_steps=sim["rk_steps"], raw=self.raw)

    def squeeze(self, value, team: Team) -> list[float] | None:
        """``control.squeeze_N``, one tension per member of the team's virtual linkage."""
        if value is None:
            return None
        link = self.guard("control.squeeze_N", lambda: VirtualLinkage.of(team))
        arr = self.guard("control.squeeze_N", lambda: check_squeeze(value, link.n_members))
        return [float(x) for x in arr]

    def robust(self, control: dict, allocator: str) -> tuple[str, dict]:
        """``control.robust`` and the settings of the variant it names."""
        variant = control["robust"]
        if variant not in ROBUST_VARIANTS:
            hint = close_matches(variant, ROBUST_VARIANTS)
            sug = f"; did you mean {hint[0]!r}?" if hint else ""
            self.fail("control.robust", f"expected one of {ROBUST_VARIANTS}, got {variant!r}{sug}")
        tables = {}
        for name in ("sliding", "adaptive"):
            tables[name] = self.section(control[name], SCHEMA[f"control.{name}"],
                                        f"control.{name}")
        if variant == "adaptive" and allocator not in ("master-helper", "master-only"):
            self.fail("control.robust", f"\"adaptive\" estimates the cascade master's payload; "
                      f"allocator {allocator!r} has no master model (use master-helper or "
                      "master-only, or robust = \"sliding\")")
        return variant, (tables[variant] if variant in tables else {})

    def plant(self, table) -> PlantParams:
        """The ``[plant]`` table (and ``[plant.mujoco]``) as :class:`PlantParams`."""
        spec = self.section(table, SCHEMA["plant"], "plant")
        engine = spec["engine"]
        if engine not in PLANTS:
            hint = close_matches(engine, PLANTS)
            sug = f"; did you mean {hint[0]!r}?" if hint else ""
            self.fail("plant.engine", f"expected one of {tuple(PLANTS)}, got {engine!r}{sug}")
        mj = self.section(spec.pop("mujoco"), SCHEMA["plant.mujoco"], "plant.mujoco")
        given = table.get("mujoco", {}) if isinstance(table, dict) else {}
        if given and engine != "mujoco":
            self.fail("plant.mujoco", f"MuJoCo settings need plant.engine = \"mujoco\" "
                      f"(it is {engine!r})")
        mujoco = {}
        if engine == "mujoco":
            from ..errors import MissingDependency
            from ..sim import mujoco_plant

            try:
                mujoco_plant.require_mujoco()
            except MissingDependency as exc:
                self.fail("plant.engine", str(exc))
            mujoco = {k: v for k, v in mj.items() if k in given}
            for key, check in (("solref", mujoco_plant.check_solref),
                               ("solimp", mujoco_plant.check_solimp),
                               ("integrator", mujoco_plant.check_integrator)):
                if key in mujoco:
                    try:
                        check(mujoco[key])
                    except ShapeError as exc:  # it names the shape: add the value
                        self.fail(f"plant.mujoco.{key}", f"{exc}: {mujoco[key]!r}")
                    except MasterHelperError as exc:
                        self.fail(f"plant.mujoco.{key}", str(exc))
            mujoco.setdefault("integrator", mj["integrator"])
        spec["payload_com_offset"] = tuple(float(x) for x in spec["payload_com_offset"])
        return PlantParams(**spec, mujoco=mujoco)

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
                self.fail(_join(key, str(exc.value)), exc.reason)
            cls = allocator_class(name)
            for opt, value in opts.items():
                self.guard(_join(key, opt), lambda c=cls, o=opt, v=value: c.create(team, **{o: v}))
            out[name] = dict(opts)
        return out

    def arm_specs(self, arms) -> list[tuple[str, dict]]:
        if not isinstance(arms, list) or not arms:
            self.fail("arms", "expected one or more [[arms]] tables")
        specs = []
        for i, table in enumerate(arms):
            key = f"arms[{i}]"
            spec = self.section(table, SCHEMA["arms"], key)
            if spec["base"] is None:
                spec["base"] = pin.SE3.Identity()
            specs.append((key, spec))
        names = [s["name"] for _, s in specs]
        for i, n in enumerate(names):
            if not n.strip():
                self.fail(f"arms[{i}].name", f"empty arm name {n!r}")
            if names.index(n) != i:
                self.fail(f"arms[{i}].name", f"duplicate arm name {n!r}")
        return specs

    def ring_specs(self, ring: dict, world: dict) -> list[tuple[str, dict]]:
        """m arms evenly on a circle about the world z axis through the object's
        start, each base facing the centre, each grasp on the object's rim."""
        m = ring["m"]
        specs = []
        for i in range(m):
            phi = 2 * math.pi * i / m
            radial = np.array([math.cos(phi), math.sin(phi), 0.0])
            base = pin.SE3(pin.utils.rotate("z", phi + math.pi + ring["base_yaw"]),
                           ring["radius"] * radial)
            # Tool z axis points at the object centre, tool x axis down.
            z = -radial
            x = np.array([0.0, 0.0, -1.0])
            R = np.column_stack([x, np.cross(z, x), z]) @ pin.rpy.rpyToMatrix(*ring["grasp_rpy"])
            grasp = pin.SE3(R, ring["grasp_radius"] * radial
                            + np.array([0.0, 0.0, ring["grasp_height"]]))
            limit = ring["torque_limit"]
            if ring["last_unlimited"] and i == m - 1:
                limit = "none"
            specs.append((f"ring (arm {i + 1})", {
                "name": f"arm{i + 1}", "robot": ring["robot"], "tool_frame": ring["tool_frame"],
                "base": base, "grasp": grasp, "torque_limit": limit,
                "limit_coordinates": "joint", "kp": ring["kp"], "kd": ring["kd"],
                "ik_seed": ring["ik_seed"], "locked_joints": ring["locked_joints"]}))
        return specs

    def arm(self, spec: dict, key: str, world: dict) -> Arm:
        robot = spec["robot"]
        looks_like_path = robot.endswith(".urdf") or "/" in robot or os.sep in robot
        source = str((self.path.parent / robot).resolve()) if looks_like_path else robot
        limit = spec["torque_limit"]
        if not (isinstance(limit, str) or isinstance(limit, list)):
            self.fail(_join(key, "torque_limit"),
                      f"expected a list of numbers, \"urdf\" or \"none\", got {limit!r}")
        if isinstance(limit, list):
            limit = self.numbers(limit, _join(key, "torque_limit"))
        elif limit not in ("urdf", "none"):
            self.fail(_join(key, "torque_limit"),
                      f"expected a list of numbers, \"urdf\" or \"none\", got {limit!r}")
        coords = spec["limit_coordinates"]
        if coords not in LIMIT_COORDINATES:
            self.fail(_join(key, "limit_coordinates"),
                      f"expected one of {LIMIT_COORDINATES}, got {coords!r}")
        locked = spec["locked_joints"] or ()
        names_ok = isinstance(locked, (list, tuple)) and all(isinstance(n, str) for n in locked)
        table_ok = isinstance(locked, dict) and all(
            isinstance(v, (int, float)) and not isinstance(v, bool) for v in locked.values())
        if not (names_ok or table_ok):
            self.fail(_join(key, "locked_joints"),
                      f"expected a list of joint names or a table name = value, got {locked!r}")
        kwargs = dict(name=spec["name"], tool_frame=spec["tool_frame"], base_placement=spec["base"],
                      torque_limit=limit, limit_coordinates=coords, planar=world["planar"],
                      gravity=world["gravity"], ik_seed=spec["ik_seed"], locked_joints=locked)
        for gain in ("kp", "kd"):
            if spec[gain] < 0:
                self.fail(_join(key, gain), f"gains must be >= 0, got {spec[gain]!r}")
        load = Arm.from_urdf if looks_like_path else Arm.from_robot_data
        try:
            return load(source, **kwargs)
        except MasterHelperError as exc:
            error = exc
        reason = str(error)
        k = _arm_key(key, error, [(key, spec)])
        name = k.rsplit(".", 1)[-1]
        if isinstance(error, ShapeError) and name in spec:
            reason += f": {spec[name]!r}"
        self.fail(k, reason)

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

    def trajectory(self, spec: dict) -> Trajectory:
        kind = spec["type"]
        if kind not in TRAJECTORIES:
            names = " or ".join(f'"{n}"' for n in TRAJECTORIES)
            self.fail("trajectory.type", f"expected {names}, got {kind!r}")
        cls = TRAJECTORIES[kind]
        for k, (_, default, _) in cls.KEYS.items():
            if default is None and spec[k] is None:
                self.fail(f"trajectory.{k}", f"missing required key for a {kind}")
        return self.guard("trajectory", lambda: cls.from_spec(spec, spec["duration"]))


def _shape_payload(mass: float, shape: dict) -> Payload:
    shape = check_shape(shape)
    if shape["type"] == "box":
        return Payload.box(mass, shape["size"])
    if shape["type"] == "cylinder":
        return Payload.cylinder(mass, shape["radius"], shape["length"])
    return Payload(mass, pin.Inertia.FromSphere(mass, shape["radius"]).inertia, shape)


def _arm_key(default: str, exc: MasterHelperError, specs: list[tuple[str, dict]]) -> str:
    """The scenario key of an arm's error: ``arms[i].<key>`` for a field the Arm or
    Team names (``"arm 'left'.torque_limit"``), else ``default``."""
    names = {spec["name"]: key for key, spec in specs}
    if isinstance(exc, FrameNotFound) and exc.arm in names:
        return _join(names[exc.arm], "tool_frame")
    if isinstance(exc, InvalidValue):
        found = re.fullmatch(r"arm '(.*)'\.(\w+)", exc.field)
        if found and found.group(1) in names and found.group(2) in SCHEMA["arms"]:
            return _join(names[found.group(1)], found.group(2))
    if len(specs) == 1 and default == specs[0][0]:
        return _join(default, "robot")
    return default


def _short(value) -> str:
    text = repr(value)
    return text if len(text) <= 60 else text[:57] + "..."


def _join(where: str, key: str) -> str:
    return f"{where}.{key}" if where else key


def _tname(value) -> str:
    return type(value).__name__

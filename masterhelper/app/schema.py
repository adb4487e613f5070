"""The scenario format: every key's type, default, unit and meaning, declared once.

The loader (:mod:`masterhelper.app.scenario`) checks files against
:func:`schema`; the README's tables are :func:`describe_schema`'s output
(``python -m masterhelper.app.schema``). The sections of the core format are
:data:`CORE`; each registry adds its entries' own: a trajectory type its
``[trajectory]`` keys, a robust variant its ``[control.<name>]``, a plant engine
its ``[plant.<name>]``, an allocator its ``[control.options.<name>]`` options.
"""

from __future__ import annotations

from ..control import REGISTRY as ALLOCATORS
from ..control.object_feedback import KEYS as OBJECT_FEEDBACK_KEYS
from ..control.robust import DEFAULT_VARIANT, ROBUST_VARIANTS
from ..control.squeeze_feedback import KEYS as SQUEEZE_FEEDBACK_KEYS
from ..control.time_scaling_params import KEYS as TIME_SCALING_KEYS
from ..keys import Key
from ..motion.trajectories import TRAJECTORIES
from ..sim import PLANTS, SENSORS
from ..sim.closed_chain import DEFAULT_SIM_DT
from ..sim.plants import DEFAULT_ENGINE
from ..sim.settle import KEYS as SETTLE_KEYS

__all__ = ["CORE", "SCHEMA", "Key", "describe_schema", "schema"]


_PLACEMENT_DOC = "{ xyz = [x, y, z] m, rpy = [roll, pitch, yaw] rad } (fixed axes, R = Rz Ry Rx)"

#: The core format, section by section (registries add theirs: :func:`schema`).
CORE: dict[str, dict[str, Key]] = {
    "": {
        "name": Key("str", None, "scenario name; the file's stem if absent"),
        "description": Key("str", "", "one line shown by `masterhelper scenarios`"),
        "world": Key("table", {}, "gravity and planarity"),
        "arms": Key("table", None, "array of arm tables, master first unless control.order says"),
        "ring": Key("table", None, "or: m identical arms on a circle (instead of [[arms]])"),
        "payload": Key("table", None, "the carried object", required=True),
        "trajectory": Key("table", None, "the object's desired motion", required=True),
        "control": Key("table", {}, "allocator, cascade order, control rate"),
        "simulation": Key("table", {}, "simulation step, duration, constraint stabilisation"),
        "plant": Key("table", {}, "the simulated world where it differs from the controller's "
                     "model (defaults: the model itself)"),
        "output": Key("table", {}, "what `run` writes and where"),
        "sensors": Key("table", {}, "sensors beyond the joints, one [sensors.<name>] table "
                       "each (absent: not there; README, \"Compliant grasps\")"),
        "limits": Key("table", {}, "what a run does when the plant crosses a joint velocity "
                      "or position limit"),
        "tracking": Key("table", {}, "when a run counts as followed (summary.json `followed`)"),
    },
    "world": {
        "gravity": Key("vec3", [0.0, 0.0, -9.81], "gravity acceleration in the world [m/s^2]"),
        "planar": Key("bool", False, "arms move in the world x-y plane (task rows vx, vy, wz)"),
    },
    "arms": {
        "name": Key("str", None, "unique arm name", required=True),
        "robot": Key("str", None, "URDF path (relative to the scenario file) or "
                     "example-robot-data name, e.g. \"ur5\"", required=True),
        "tool_frame": Key("str", None, "frame that grasps the payload", required=True),
        "base": Key("placement", None, "base placement in the world: " + _PLACEMENT_DOC),
        "grasp": Key("placement", None, "tool frame's placement in the object frame: "
                     + _PLACEMENT_DOC, required=True),
        "torque_limit": Key("any", "urdf", "per-joint |tau| limits [N m]: a list (one per "
                            "joint), \"urdf\" (the URDF's effort limits) or \"none\""),
        "limit_coordinates": Key("str", "joint", "\"joint\" or \"absolute\" (planar serial "
                                 "arms: limits on absolute link-angle generalized forces)"),
        "kp": Key("float", 100.0, "position gain [1/s^2]"),
        "kd": Key("float", 20.0, "velocity gain [1/s]"),
        "ik_seed": Key("floats", None, "configuration IK starts from (picks the branch) [rad]; "
                       "if absent the planner tries several starts and reports its choice"),
        "locked_joints": Key("any", None, "joints to lock, e.g. a gripper's fingers: a list of "
                             "names (locked at 0) or a table name = value"),
        "velocity_limit": Key("any", "urdf", "per-joint |q̇| limits [rad/s]: a list (one per "
                              "joint), \"urdf\" (the URDF's velocity limits) or \"none\""),
        "position_limit": Key("any", "urdf", "per-joint position limits [rad]: a list of "
                              "[lower, upper] pairs or numbers x (|q| <= x), one per joint, "
                              "\"urdf\" (the URDF's) or \"none\""),
        "ros2": Key("table", {}, "[arms.ros2]: the arm's ROS 2 topics (`masterhelper ros2`)"),
    },
    "arms.ros2": {
        "joint_states": Key("str", "/<arm>/joint_states", "sensor_msgs/JointState topic "
                            "(joint_state_broadcaster); joints matched by name"),
        "controller": Key("str", "effort_controller", "name of the arm's effort controller "
                          "(effort_controllers/JointGroupEffortController)"),
        "commands": Key("str", "/<arm>/<controller>/commands", "std_msgs/Float64MultiArray "
                        "effort command topic, values in `joints` order [N m]"),
        "joints": Key("any", None, "the arm's joint names on ROS, in the model's joint order "
                      "(default: the model's own names)"),
        "wrench": Key("str", "/<arm>/ft_sensor/wrench", "geometry_msgs/WrenchStamped topic "
                      "of a wrist F/T sensor (read only where a sensor asks for it)"),
    },
    "ring": {
        "m": Key("int", 6, "number of arms", positive=True),
        "robot": Key("str", None, "URDF path or example-robot-data name", required=True),
        "tool_frame": Key("str", None, "frame that grasps the payload", required=True),
        "radius": Key("float", 1.0, "radius of the circle of bases [m]", positive=True),
        "grasp_radius": Key("float", 0.3, "radius of the circle of grasps on the object [m]",
                            positive=True),
        "grasp_height": Key("float", 0.0, "grasp height above the object centre [m]"),
        "base_yaw": Key("float", 0.0, "each base's yaw relative to facing the centre [rad]"),
        "grasp_rpy": Key("vec3", [0.0, 0.0, 0.0], "extra rotation of each grasp frame, "
                         "after the default that points the tool's z axis at the centre [rad]"),
        "torque_limit": Key("any", "urdf", "as in [[arms]], for every arm"),
        "last_unlimited": Key("bool", False, "the last arm has no limits (Eq. 29)"),
        "kp": Key("float", 100.0, "position gain [1/s^2]"),
        "kd": Key("float", 20.0, "velocity gain [1/s]"),
        "ik_seed": Key("floats", None, "configuration IK starts from, for every arm [rad]"),
        "locked_joints": Key("any", None, "as in [[arms]], for every arm"),
        "velocity_limit": Key("any", "urdf", "as in [[arms]], for every arm"),
        "position_limit": Key("any", "urdf", "as in [[arms]], for every arm"),
    },
    "payload": {
        "mass": Key("float", None, "mass [kg]", required=True, positive=True),
        "inertia": Key("any", None, "rotational inertia about the centre of mass, 3x3 [kg m^2]"),
        "inertia_diag": Key("vec3", None, "or: principal moments [kg m^2]"),
        "shape": Key("table", None, "visual shape, { type = \"box\", size = [lx, ly, lz] } | "
                     "{ type = \"cylinder\", radius, length } | { type = \"sphere\", radius } "
                     "[m]; gives a uniform inertia when none is given"),
    },
    "control": {
        "allocator": Key("str", "master-helper", "load sharing: a registered allocator "
                         "(README, \"Allocators\")"),
        "order": Key("any", None, "arm names, master first (default: file order), or "
                     "\"auto\": the order with the largest master-helper capacity "
                     "(`masterhelper capacity`), chosen when the scenario runs"),
        "rate_hz": Key("float", 1000.0, "control rate [Hz]", positive=True),
        "options": Key("table", {}, "allocator options, a table per allocator, e.g. "
                       "[control.options.qp] accuracy = 1e-9 (README, \"Allocators\")"),
        "squeeze_N": Key("any", None, "commanded squeeze: the tension the object feels along "
                         "every virtual-linkage member [N], replacing the allocator's own; one "
                         "number or one per member (negative squeezes; README, \"Commanded "
                         "squeeze\")"),
        **SQUEEZE_FEEDBACK_KEYS,
        "object_feedback": Key("any", "none", "\"none\", \"pose\" (the measured object "
                               "pose corrects the arms' references; needs "
                               "[sensors.object_pose]) or a [control.object_feedback] table "
                               "(mode and gains)"),
        "time_scaling": Key("any", "none", "\"none\" (the scenario's timing as planned) or "
                            "\"online\" (the path parameter slows down where the team "
                            "cannot keep up, and stops where it cannot hold; README, "
                            "\"Online time scaling\"), or a [control.time_scaling] table "
                            "(mode and the scaler's settings)"),
    },
    "simulation": {
        "dt": Key("float", DEFAULT_SIM_DT, "simulation step [s] of MuJoCo and of the pinocchio "
                  "engine's \"euler\" integrator; divides the control period",
                  positive=True),
        "duration": Key("float", None, "simulated time [s]; the trajectory's duration if absent",
                        positive=True),
        "baumgarte": Key("floats", None, "constraint stabilisation [Kp 1/s^2, Kd 1/s]; "
                         "critically damped at 1/(50 dt) if absent (pinocchio engine, \"euler\")"),
        "max_residual": Key("float", 1e-2, "tool-grasp gap that stops the run [m]",
                            positive=True),
        **SETTLE_KEYS,
    },
    "plant": {
        "payload_mass_scale": Key("float", 1.0, "true payload mass / model mass (its "
                                  "rotational inertia scales with it)", positive=True),
        "payload_com_offset": Key("vec3", [0.0, 0.0, 0.0], "true centre of mass minus the "
                                  "model's, in the object frame [m]"),
        "payload_inertia_scale": Key("float", 1.0, "extra factor on the true rotational inertia",
                                     positive=True),
        "link_mass_scale": Key("float", 1.0, "every arm link's mass and inertia, true / model",
                               positive=True),
        "friction_viscous": Key("float", 0.0, "viscous friction b on every joint [N m s/rad]",
                                nonnegative=True),
        "friction_coulomb": Key("float", 0.0, "Coulomb friction c on every joint, smooth: "
                                "c tanh(v / friction_velocity) [N m]", nonnegative=True),
        "friction_velocity": Key("float", 0.01, "velocity scale of the smooth Coulomb term "
                                 "[rad/s]", positive=True),
        "noise_q": Key("float", 0.0, "standard deviation of the noise on measured joint "
                       "positions [rad]", nonnegative=True),
        "noise_v": Key("float", 0.0, "standard deviation of the noise on measured joint "
                       "velocities [rad/s]", nonnegative=True),
        "delay_steps": Key("int", 0, "control periods between a measurement and the torque "
                           "that answers it", nonnegative=True),
        "seed": Key("int", 0, "seed of the measurement noise", nonnegative=True),
    },
    "limits": {
        "on_violation": Key("str", "report", "when the plant crosses a joint velocity or "
                            "position limit: \"report\" (the run goes on; the verdict says "
                            "not followed) or \"stop\" (the run ends there, as a real drive "
                            "would fault, with a stop_reason naming arm, joint, time, value "
                            "and limit)"),
    },
    "tracking": {
        "tolerance_m": Key("float", 0.01, "object position error [m] beyond which a run is "
                           "not followed (default 1 cm: simulation.max_residual's default, the "
                           "gap at which a grasp counts as lost)", positive=True),
        "unmet_tolerance_Nm": Key("float", 1e-6, "unmet torque [N m] (limit coordinates, "
                                  "per joint) beyond which a run is not followed (capacity's "
                                  "criterion)", positive=True),
    },
    "output": {
        "dir": Key("str", None, "output folder (relative to the working directory); "
                   "runs/<name> if absent"),
        "plots": Key("bool", True, "write PNG plots"),
        "replay": Key("bool", True, "write replay.html (meshcat)"),
    },
}


def _choices(registry, what: str) -> str:
    return "; ".join(f"\"{name}\" ({cls.summary})" if cls.summary else f"\"{name}\""
                     for name, cls in registry.items()) or what


def schema() -> dict[str, dict[str, Key]]:
    """Every section's keys: :data:`CORE` with what the registries hold now.

    ``[trajectory]`` appears once per type (``"trajectory:<type>"``: the keys of a
    table of that type); engines and variants with keys get their own table
    (``plant.<engine>``, ``control.<variant>``) and a key naming it.
    """
    out = {section: dict(keys) for section, keys in CORE.items()}
    out["control"] = {"allocator": out["control"].pop("allocator"),
                      "robust": Key("str", DEFAULT_VARIANT, "robust variant: "
                                    + _choices(ROBUST_VARIANTS, DEFAULT_VARIANT)),
                      **out["control"]}
    for name, cls in ROBUST_VARIANTS.items():
        if cls.KEYS:
            out["control"][name] = Key("table", {}, f"[control.{name}] "
                                       + ", ".join(cls.KEYS))
    out["plant"] = {"engine": Key("str", DEFAULT_ENGINE, "the simulating engine: "
                                  + _choices(PLANTS, DEFAULT_ENGINE)), **out["plant"]}
    for name, cls in PLANTS.items():
        if cls.KEYS:
            out["plant"][name] = Key("table", {}, f"[plant.{name}]: that engine's settings "
                                     f"(engine = \"{name}\")")
    out["sensors"] = {name: Key("table", None, f"[sensors.{name}]: {cls.summary}")
                      for name, cls in SENSORS.items()}
    for name, cls in SENSORS.items():
        out[f"sensors.{name}"] = cls.keys()
    sections = {}
    for section, keys in out.items():
        sections[section] = keys
        if section == "payload":
            for name, cls in TRAJECTORIES.items():
                sections[f"trajectory:{name}"] = cls.schema()
        if section == "control":
            sections["control.object_feedback"] = dict(OBJECT_FEEDBACK_KEYS)
            sections["control.time_scaling"] = dict(TIME_SCALING_KEYS)
            for name, cls in ROBUST_VARIANTS.items():
                if cls.KEYS:
                    sections[f"control.{name}"] = dict(cls.KEYS)
            for name, cls in ALLOCATORS.items():
                if cls.OPTIONS:
                    sections[f"control.options.{name}"] = {
                        k: opt.as_key() for k, opt in cls.OPTIONS.items()}
        if section == "plant":
            for name, cls in PLANTS.items():
                if cls.KEYS:
                    sections[f"plant.{name}"] = dict(cls.KEYS)
    return sections


#: :func:`schema` with the built-in registrations (what the README documents).
SCHEMA = schema()


def _title(section: str) -> str:
    if not section:
        return "top level"
    if section == "arms":
        return "[[arms]]"
    if section.startswith("trajectory:"):
        return f"[trajectory] with type = \"{section.partition(':')[2]}\""
    return f"[{section}]"


def describe_schema() -> str:
    """The scenario format as Markdown tables, one per section (for the README)."""
    lines = []
    for section, keys in schema().items():
        lines += [f"#### {_title(section)}", "", "| key | type | default | meaning |",
                  "|---|---|---|---|"]
        for k, spec in keys.items():
            default = "required" if spec.required else ("—" if spec.default is None
                                                          else f"`{spec.default}`")
            lines.append(f"| `{k}` | {spec.kind} | {default} | {spec.doc} |")
        lines.append("")
    return "\n".join(lines)


if __name__ == "__main__":  # the README's scenario tables: python -m masterhelper.app.schema
    print(describe_schema())

"""The bad-input catalogue: every malformed scenario or command line ends with exit
code 2, one line on stderr naming the field and the bad value, no traceback, and
nothing written.

Each case is a bundled scenario with one textual edit (or a bad command line),
written to a temporary folder and run as ``masterhelper run FILE --out DIR``.
Every case runs in-process through :func:`main`, with file descriptors 1 and 2
captured (what C++ loaders print shows there too) and the warnings the command
emits recorded. A few cases also run through the real entry point in a
subprocess, for what only a fresh interpreter shows: its exit code, its
standard error as a user sees it (Python's default warning filters, C++
loaders writing to file descriptor 2) and no traceback.
"""

from __future__ import annotations

import subprocess
import sys
import warnings
from dataclasses import dataclass, field
from pathlib import Path

import pytest

from masterhelper.cli import main

ROOT = Path(__file__).resolve().parent.parent
SCENARIOS = ROOT / "scenarios"
PLANAR_URDF = ROOT / "robots" / "planar3.urdf"

RUN = ("run", "{scenario}", "--out", "{out}", "--quiet")

BROKEN_URDF = '<robot name="broken"><link name="base"></robot>\n'
NO_JOINT_URDF = '<robot name="rigid"><link name="base"/></robot>\n'

RING = """
[ring]
m = 2
robot = "ur5"
tool_frame = "tool0"
"""


@dataclass(frozen=True)
class Bad:
    """One bad input.

    Attributes:
        base: Bundled scenario the case edits.
        edits: ``(old, new)`` replacements, each applied to the first occurrence
            of ``old`` (which must be present).
        key: Text naming the field that must appear in the message.
        value: Text of the bad value that must appear in the message (None when
            the input is missing rather than wrong).
        also: More text the message must hold (a suggestion, a reason).
        argv: The command line; ``{scenario}``, ``{out}`` and ``{tmp}`` are filled in.
        files: Extra files written next to the scenario, name -> text (a name
            ending in "/" is a folder).
    """

    base: str = "paper_planar"
    edits: tuple[tuple[str, str], ...] = ()
    key: str = ""
    value: str | None = None
    also: tuple[str, ...] = ()
    argv: tuple[str, ...] = RUN
    files: dict = field(default_factory=dict)


P, U, R = "paper_planar", "ur5_pair_box", "ur5_ring"

CASES: dict[str, Bad] = {
    # ---------------------------------------------------------------- syntax, keys, types
    "toml-syntax-error": Bad(P, (("mass = 30.0", "mass = = 30.0"),), "mass",
                             "= = 30.0", ("TOML syntax error", "at line")),
    "not-utf8": Bad(P, (("# Gao", "# \udcff Gao"),), "line 1", "0xff", ("UTF-8",)),
    "unknown-top-level-key": Bad(P, (('name = "paper_planar"',
                                      'frobnicate = 1\nname = "paper_planar"'),),
                                 "frobnicate", "frobnicate", ("unknown key",)),
    "unknown-arm-key-suggests": Bad(P, (('tool_frame = "tool"', 'tool_frme = "tool"'),),
                                    "arms[0].tool_frme", "tool_frme", ("'tool_frame'",)),
    "unknown-placement-key": Bad(P, (("grasp = { xyz", "grasp = { xzy"),),
                                 "arms[0].grasp.xzy", "xzy", ("'xyz'",)),
    "unknown-shape-key": Bad(P, (("size = [1.0", "side = [1.0"),),
                             "payload.shape.side", "side", ("box",)),
    "missing-payload": Bad(P, (("[payload]\nmass = 30.0\n", ""),
                               ("inertia_diag = [2.5, 2.5, 2.5]", ""),
                               ('shape = { type = "box", size = [1.0, 0.12, 0.12] }', "")),
                           "payload", None, ("missing required key",)),
    "missing-tool-frame": Bad(P, (('tool_frame = "tool"\n', ""),), "arms[0].tool_frame",
                              None, ("missing required key",)),
    "missing-sinusoid-omega": Bad(P, (("omega = 1.5707963267948966\n", ""),),
                                  "trajectory.omega", None, ("sinusoid",)),
    "string-for-number": Bad(P, (("mass = 30.0", 'mass = "heavy"'),), "payload.mass",
                             "'heavy'", ("expected a number",)),
    "bool-for-number": Bad(P, (("kp = 100.0", "kp = true"),), "arms[0].kp", "True",
                           ("expected a number",)),
    "string-for-bool": Bad(P, (("planar = true", 'planar = "yes"'),), "world.planar",
                           "'yes'", ("true or false",)),
    "number-for-name": Bad(P, (('name = "master"', "name = 7"),), "arms[0].name", "7",
                           ("expected a string",)),
    "table-for-world": Bad(P, (("[world]\ngravity = [0.0, -9.81, 0.0]   # vertical x-y plane\n"
                                "planar = true", "world = 3"),), "world", "3", ("a table",)),
    "gravity-wrong-length": Bad(P, (("gravity = [0.0, -9.81, 0.0]", "gravity = [0.0, -9.81]"),),
                                "world.gravity", "[0.0, -9.81]", ("3 numbers",)),
    "rpy-wrong-length": Bad(P, (("rpy = [0.0, 0.0, 3.141592653589793] }  # faces",
                                 "rpy = [0.0, 3.14] }  # faces"),),
                            "arms[1].base.rpy", "[0.0, 3.14]", ("3 numbers",)),
    "torque-limit-wrong-length": Bad(P, (("[350.0, 300.0, 150.0]", "[350.0, 300.0]"),),
                                     "arms[0].torque_limit", "[350.0, 300.0]", ("(3,)",)),
    "ik-seed-wrong-length": Bad(P, (("ik_seed = [1.2, -1.8, 0.6]", "ik_seed = [1.2, -1.8]"),),
                                "arms[0].ik_seed", "[1.2, -1.8]", ("(3,)",)),
    # ------------------------------------------------------------------ numbers
    "nan-mass": Bad(P, (("mass = 30.0", "mass = nan"),), "payload.mass", "nan",
                    ("finite",)),
    "inf-gravity": Bad(P, (("gravity = [0.0, -9.81, 0.0]", "gravity = [0.0, -inf, 0.0]"),),
                       "world.gravity[1]", "-inf", ("finite",)),
    "inf-omega": Bad(P, (("omega = 1.5707963267948966", "omega = inf"),), "trajectory.omega",
                     "inf", ("finite",)),
    "nan-in-inertia": Bad(U, (("shape = {", "inertia = [[1, 0, 0], [0, nan, 0], [0, 0, 1]]\n"
                               "shape = {"),), "payload.inertia[1][1]", "nan", ("finite",)),
    "mass-zero": Bad(P, (("mass = 30.0", "mass = 0"),), "payload.mass", "0", ("> 0",)),
    "mass-negative": Bad(P, (("mass = 30.0", "mass = -3"),), "payload.mass", "-3", ("> 0",)),
    "mass-negative-check": Bad(P, (("mass = 30.0", "mass = -3"),), "payload.mass", "-3",
                               ("> 0",), argv=("check", "{scenario}")),
    "inertia-not-positive-definite": Bad(
        U, (("shape = {", "inertia = [[1.0, 0.0, 0.0], [0.0, -0.5, 0.0], [0.0, 0.0, 1.0]]\n"
             "shape = {"),), "payload.inertia", "-0.5", ("positive definite",)),
    "inertia-diag-zero": Bad(P, (("inertia_diag = [2.5, 2.5, 2.5]",
                                  "inertia_diag = [2.5, 0.0, 2.5]"),),
                             "payload.inertia", "0.0", ("positive definite",)),
    "inertia-asymmetric": Bad(
        U, (("shape = {", "inertia = [[1.0, 0.2, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]]\n"
             "shape = {"),), "payload.inertia", "0.2", ("symmetric",)),
    "inertia-not-3x3": Bad(U, (("shape = {", "inertia = [[1.0, 0.0], [0.0, 1.0], [0.0, 0.0]]\n"
                                "shape = {"),), "payload.inertia", "[[1.0, 0.0]", ("3x3",)),
    "inertia-and-diag": Bad(P, (("inertia_diag = [2.5, 2.5, 2.5]",
                                 "inertia_diag = [2.5, 2.5, 2.5]\n"
                                 "inertia = [[2.5, 0, 0], [0, 2.5, 0], [0, 0, 2.5]]"),),
                            "payload.inertia", "inertia_diag", ("not both",)),
    "box-size-negative": Bad(U, (("size = [0.4, 0.25, 0.2]", "size = [0.4, -0.25, 0.2]"),),
                             "payload.shape.size", "-0.25", ("> 0",)),
    "shape-type-unknown": Bad(U, (('type = "box"', 'type = "pyramid"'),), "payload.shape.type",
                              "'pyramid'", ("box",)),
    "sim-dt-zero": Bad(P, (("dt = 1e-4", "dt = 0.0"),), "simulation.dt", "0.0", ("> 0",)),
    "sim-dt-negative": Bad(P, (("dt = 1e-4", "dt = -1e-4"),), "simulation.dt", "-0.0001",
                           ("> 0",)),
    "sim-dt-longer-than-control": Bad(P, (("dt = 1e-4", "dt = 0.01"),), "simulation.dt", "0.01",
                                      ("longer than the control period",)),
    "sim-dt-not-dividing": Bad(P, (("dt = 1e-4", "dt = 3e-4"),), "simulation.dt", "0.0003",
                               ("does not divide",)),
    "rate-zero": Bad(P, (("rate_hz = 1000.0", "rate_hz = 0"),), "control.rate_hz", "0",
                     ("> 0",)),
    "sim-duration-negative": Bad(P, (("dt = 1e-4", "dt = 1e-4\nduration = -1.0"),),
                                 "simulation.duration", "-1.0", ("> 0",)),
    "sim-duration-below-one-period": Bad(P, (("dt = 1e-4", "dt = 1e-4\nduration = 1e-4"),),
                                         "simulation.duration", "0.0001", ("control period",)),
    "baumgarte-wrong-length": Bad(P, (("dt = 1e-4", "dt = 1e-4\nbaumgarte = [10.0]"),),
                                  "simulation.baumgarte", "[10.0]", ("[Kp, Kd]",)),
    "trajectory-duration-zero": Bad(P, (("duration = 2.0", "duration = 0.0"),),
                                    "trajectory.duration", "0.0", ("> 0",)),
    "trajectory-duration-negative": Bad(U, (("duration = 3.0", "duration = -3.0"),),
                                        "trajectory.duration", "-3.0", ("> 0",)),
    "negative-gain": Bad(P, (("kp = 100.0", "kp = -100.0"),), "arms[0].kp", "-100.0",
                         (">= 0",)),
    "torque-limit-negative": Bad(P, (("[350.0, 300.0, 150.0]", "[350.0, -300.0, 150.0]"),),
                                 "arms[0].torque_limit", "-300.0", ("> 0",)),
    "torque-limit-bad-string": Bad(P, (('torque_limit = "none"', 'torque_limit = "lots"'),),
                                   "arms[1].torque_limit", "'lots'", ('"urdf"',)),
    "torque-limit-nan": Bad(P, (("[350.0, 300.0, 150.0]", "[350.0, nan, 150.0]"),),
                            "arms[0].torque_limit[1]", "nan", ("finite",)),
    "ring-m-zero": Bad(R, (("m = 6", "m = 0"),), "ring.m", "0", ("> 0",)),
    "ring-m-float": Bad(R, (("m = 6", "m = 2.5"),), "ring.m", "2.5", ("integer",)),
    # ------------------------------------------------------------- names, choices
    "unknown-allocator-suggests": Bad(P, (('allocator = "master-helper"',
                                           'allocator = "master-halper"'),),
                                      "control.allocator", "'master-halper'",
                                      ("did you mean 'master-helper'",)),
    "unknown-trajectory-type": Bad(P, (('type = "sinusoid"', 'type = "spline"'),),
                                   "trajectory.type", "'spline'", ("min-jerk",)),
    "limit-coordinates-unknown": Bad(P, (('limit_coordinates = "absolute"',
                                          'limit_coordinates = "relative"'),),
                                     "arms[0].limit_coordinates", "'relative'", ("joint",)),
    "absolute-limits-not-planar": Bad(U, (('torque_limit = "urdf"',
                                           'torque_limit = "urdf"\nlimit_coordinates = '
                                           '"absolute"'),),
                                      "arms[0].limit_coordinates", "'absolute'", ("planar",)),
    "unknown-robot-name": Bad(U, (('robot = "ur5"', 'robot = "ur55"'),), "arms[0].robot",
                              "'ur55'", ("did you mean 'ur5'",)),
    "urdf-missing": Bad(P, (('robot = "{urdf}"', 'robot = "{tmp}/nope.urdf"'),),
                        "arms[0].robot", "nope.urdf", ("not found",)),
    "urdf-malformed": Bad(P, (('robot = "{urdf}"', 'robot = "{tmp}/broken.urdf"'),),
                          "arms[0].robot", "broken.urdf", ("valid URDF",),
                          files={"broken.urdf": BROKEN_URDF}),
    "urdf-without-joints": Bad(P, (('robot = "{urdf}"', 'robot = "{tmp}/rigid.urdf"'),),
                               "arms[0].robot", "rigid.urdf", ("no moving joint",),
                               files={"rigid.urdf": NO_JOINT_URDF}),
    "unknown-tool-frame-suggests": Bad(P, (('tool_frame = "tool"', 'tool_frame = "tool_0"'),),
                                       "arms[0].tool_frame", "'tool_0'",
                                       ("did you mean 'tool'",)),
    "locked-joint-unknown": Bad(U, (('tool_frame = "tool0"',
                                     'tool_frame = "tool0"\nlocked_joints = ["wrist_3"]'),),
                                "arms[0].locked_joints", "'wrist_3'",
                                ("did you mean 'wrist_3_joint'",)),
    "locked-joints-bad-type": Bad(U, (('tool_frame = "tool0"',
                                       'tool_frame = "tool0"\nlocked_joints = 3'),),
                                  "arms[0].locked_joints", "3", ("joint names",)),
    "duplicate-arm-names": Bad(P, (('name = "helper"', 'name = "master"'),), "arms[1].name",
                               "'master'", ("duplicate",)),
    "empty-arm-name": Bad(P, (('name = "helper"', 'name = ""'),), "arms[1].name", "''",
                          ("empty",)),
    "scenario-name-escapes-runs": Bad(P, (('name = "paper_planar"', 'name = "../../x"'),),
                                      "name", "'../../x'", ("folder",)),
    "order-names-wrong-arm": Bad(P, (("[control]", '[control]\norder = ["master", "helpr"]'),),
                                 "control.order", "'helpr'", ("'helper'",)),
    "order-not-a-list": Bad(P, (("[control]", '[control]\norder = "master"'),), "control.order",
                            "'master'", ("list of arm names",)),
    "both-arms-and-ring": Bad(U, (("[payload]", RING + "\n[payload]"),), "ring", None,
                              ("exactly one",)),
    # ----------------------------------------------------------------- placements
    "grasp-rotation-not-orthonormal": Bad(
        P, (("grasp = { xyz = [-0.5, 0.0, 0.0] }",
             "grasp = { xyz = [-0.5, 0.0, 0.0], rotation = [[1, 0, 0], [0, 2, 0], [0, 0, 1]] }"),),
        "arms[0].grasp", "2.0", ("orthonormal",)),
    "grasp-rotation-reflection": Bad(
        P, (("grasp = { xyz = [-0.5, 0.0, 0.0] }",
             "grasp = { xyz = [-0.5, 0.0, 0.0], rotation = [[1, 0, 0], [0, 1, 0], [0, 0, -1]] }"),),
        "arms[0].grasp", "-1.0", ("reflection", "det -1")),
    "grasp-rotation-not-3x3": Bad(
        P, (("grasp = { xyz = [-0.5, 0.0, 0.0] }",
             "grasp = { xyz = [-0.5, 0.0, 0.0], rotation = [[1, 0], [0, 1]] }"),),
        "arms[0].grasp.rotation", "[[1, 0], [0, 1]]", ("3x3",)),
    "grasp-rpy-and-rotation": Bad(
        P, (("grasp = { xyz = [-0.5, 0.0, 0.0] }",
             "grasp = { xyz = [-0.5, 0.0, 0.0], rpy = [0.0, 0.0, 0.3], "
             "rotation = [[1, 0, 0], [0, 1, 0], [0, 0, 1]] }"),),
        "arms[0].grasp", "rotation", ("not both",)),
    "planar-grasp-tilted": Bad(P, (("grasp = { xyz = [-0.5, 0.0, 0.0] }",
                                    "grasp = { xyz = [-0.5, 0.0, 0.0], rpy = [0.5, 0.0, 0.0] }"),),
                               "arms[0].grasp", "0.87758", ("only rotate about z",)),
    "trajectory-outside-workspace": Bad(P, (("amplitude = [0.5, 0.5, 0.0]",
                                             "amplitude = [5.0, 5.0, 0.0]"),),
                                        "trajectory", "xyz = [", ("IK failed", "workspace")),
    "trajectory-outside-workspace-default-out": Bad(
        P, (("amplitude = [0.5, 0.5, 0.0]", "amplitude = [5.0, 5.0, 0.0]"),), "trajectory",
        "xyz = [", ("IK failed",), argv=("run", "{scenario}", "--quiet")),
    "trajectory-outside-workspace-verify": Bad(
        U, (("goal = { xyz = [0.6, 0.15, 0.45]", "goal = { xyz = [3.0, 0.15, 0.45]"),),
        "trajectory", "xyz = [", ("IK failed",), argv=("verify", "{scenario}")),
    # ------------------------------------------------------------------- --set
    "set-unknown-key": Bad(P, argv=RUN + ("--set", "payload.mas=20"), key="payload.mas",
                           value="mas", also=("did you mean 'mass'",)),
    "set-bad-value": Bad(P, argv=RUN + ("--set", "payload.mass=-5"), key="payload.mass",
                         value="-5", also=("> 0",)),
    "set-without-equals": Bad(P, argv=RUN + ("--set", "payload.mass"), key="--set",
                              value="'payload.mass'", also=("KEY=VALUE",)),
    "set-inside-a-value": Bad(P, argv=RUN + ("--set", "payload.mass.x=1"),
                              key="payload.mass.x", value="30.0", also=("non-table",)),
    # ------------------------------------------------- [plant], control.robust, options
    **{f"plant-{name}": Bad(P, argv=RUN + tuple(a for kv in sets for a in ("--set", kv)),
                            key=key, value=value, also=also)
       for name, sets, key, value, also in [
           ("unknown-key", ["plant.payload_mass=1.2"], "plant.payload_mass", "payload_mass",
            ("did you mean 'payload_mass_scale'",)),
           ("mass-scale-zero", ["plant.payload_mass_scale=0"], "plant.payload_mass_scale",
            "0", ("> 0",)),
           ("mass-scale-string", ["plant.payload_mass_scale=heavy"],
            "plant.payload_mass_scale", "'heavy'", ("number",)),
           ("com-offset-two", ["plant.payload_com_offset=[0.1, 0.2]"],
            "plant.payload_com_offset", "[0.1, 0.2]", ("3 numbers",)),
           ("inertia-scale-negative", ["plant.payload_inertia_scale=-1.0"],
            "plant.payload_inertia_scale", "-1.0", ("> 0",)),
           ("link-scale-zero", ["plant.link_mass_scale=0.0"], "plant.link_mass_scale", "0.0",
            ("> 0",)),
           ("viscous-negative", ["plant.friction_viscous=-0.1"], "plant.friction_viscous",
            "-0.1", (">= 0",)),
           ("coulomb-nan", ["plant.friction_coulomb=nan"], "plant.friction_coulomb", "nan",
            ("finite",)),
           ("friction-velocity-zero", ["plant.friction_velocity=0"],
            "plant.friction_velocity", "0", ("> 0",)),
           ("noise-q-negative", ["plant.noise_q=-0.001"], "plant.noise_q", "-0.001",
            (">= 0",)),
           ("noise-v-string", ["plant.noise_v=loud"], "plant.noise_v", "'loud'", ("number",)),
           ("delay-fraction", ["plant.delay_steps=1.5"], "plant.delay_steps", "1.5",
            ("integer",)),
           ("delay-negative", ["plant.delay_steps=-1"], "plant.delay_steps", "-1", (">= 0",)),
           ("seed-bool", ["plant.seed=true"], "plant.seed", "True", ("integer",)),
           ("engine-unknown", ["plant.engine=bullet"], "plant.engine", "'bullet'",
            ("expected one of",)),
           ("engine-misspelt", ["plant.engine=mujuco"], "plant.engine", "'mujuco'",
            ("did you mean 'mujoco'",)),
           ("mujoco-without-engine", ["plant.mujoco.integrator=RK4"], "plant.mujoco",
            "'pinocchio'", ("plant.engine",)),
           ("mujoco-unknown-key", ["plant.engine=mujoco", "plant.mujoco.timestep=0.001"],
            "plant.mujoco.timestep", "timestep", ("unknown key",)),
           ("mujoco-solref-one", ["plant.engine=mujoco", "plant.mujoco.solref=[0.01]"],
            "plant.mujoco.solref", "0.01", ()),
           ("mujoco-solref-mixed", ["plant.engine=mujoco", "plant.mujoco.solref=[0.01, -1]"],
            "plant.mujoco.solref", "-1", ()),
           ("mujoco-solimp-above-one", ["plant.engine=mujoco",
                                        "plant.mujoco.solimp=[1.5, 0.95, 0.001]"],
            "plant.mujoco.solimp", "1.5", ()),
           ("mujoco-integrator", ["plant.engine=mujoco", "plant.mujoco.integrator=RK5"],
            "plant.mujoco.integrator", "'RK5'", ()),
           ("mujoco-contacts-string", ["plant.engine=mujoco", "plant.mujoco.contacts=yes"],
            "plant.mujoco.contacts", "'yes'", ("true or false",)),
       ]},
    **{f"control-{name}": Bad(P, argv=RUN + tuple(a for kv in sets for a in ("--set", kv)),
                              key=key, value=value, also=also)
       for name, sets, key, value, also in [
           ("robust-misspelt", ["control.robust=slidng"], "control.robust", "'slidng'",
            ("did you mean 'sliding'",)),
           ("robust-adaptive-qp", ["control.robust=adaptive", "control.allocator=qp"],
            "control.robust", "'qp'", ("master-helper",)),
           ("sliding-boundary-zero", ["control.sliding.boundary=0"], "control.sliding.boundary",
            "0", ("> 0",)),
           ("sliding-gain-negative", ["control.sliding.gain=-5"], "control.sliding.gain", "-5",
            (">= 0",)),
           ("sliding-unknown-key", ["control.sliding.k=5"], "control.sliding.k", "k",
            ("unknown key",)),
           ("adaptive-gain-zero", ["control.adaptive.gain=0"], "control.adaptive.gain", "0",
            ("> 0",)),
           ("adaptive-slope-string", ["control.adaptive.slope=steep"], "control.adaptive.slope",
            "'steep'", ("number",)),
           ("options-unknown-allocator", ["control.options.qpp.accuracy=1e-9"],
            "control.options.qpp", "qpp", ("did you mean 'qp'",)),
           ("options-unknown-option", ["control.options.qp.acuracy=1e-9"],
            "control.options.qp.acuracy", "acuracy", ("did you mean 'accuracy'",)),
           ("options-bad-value", ["control.options.qp.max_iter=0"], "control.options.qp.max_iter",
            "0", ("integer >= 1",)),
           ("options-alpha-sum", ["control.options.erhart-hirche.alpha=[0.6, 0.6]"],
            "control.options.erhart-hirche.alpha", "[0.6, 0.6]", ("sum to 1",)),
           ("squeeze-count", ["control.squeeze_N=[-20.0, -10.0]"], "control.squeeze_N",
            "[-20.0, -10.0]", ("expected shape (1,)", "per member")),
           ("squeeze-string", ["control.squeeze_N=hard"], "control.squeeze_N", "hard",
            ("expected a number",)),
           ("squeeze-nan", ["control.squeeze_N=nan"], "control.squeeze_N", "nan", ("finite",)),
           ("squeeze-bool", ["control.squeeze_N=true"], "control.squeeze_N", "True",
            ("expected a number",)),
           ("squeeze-list-of-strings", ["control.squeeze_N=['a']"], "control.squeeze_N", "'a'",
            ("expected a number",)),
           ("squeeze-feedback-without-ft",
            ["control.squeeze_N=-20", "control.squeeze_feedback=true"],
            "control.squeeze_feedback", "true", ("'wrist_ft'", "[sensors.wrist_ft]")),
           ("squeeze-feedback-without-set-point",
            ["control.squeeze_feedback=true", "sensors.wrist_ft={}"],
            "control.squeeze_feedback", "true", ("control.squeeze_N",)),
           ("squeeze-feedback-not-bool", ["control.squeeze_feedback=yes"],
            "control.squeeze_feedback", "'yes'", ("true or false",)),
           ("squeeze-feedback-number", ["control.squeeze_feedback=1"],
            "control.squeeze_feedback", "1", ("true or false",)),
           ("squeeze-ki-negative", ["control.squeeze_ki=-5"], "control.squeeze_ki", "-5",
            (">= 0",)),
           ("squeeze-kp-string", ["control.squeeze_kp=high"], "control.squeeze_kp", "'high'",
            ("number",)),
           ("squeeze-windup-zero", ["control.squeeze_windup_N=0"], "control.squeeze_windup_N",
            "0", ("> 0",)),
       ]},
    # ----------------------------------------------------------------- command line
    "scenario-file-missing": Bad(argv=("run", "{tmp}/nothere.toml", "--out", "{out}"),
                                 key="nothere.toml", value="nothere.toml",
                                 also=("not found",)),
    "bundled-name-misspelt": Bad(argv=("run", "paper_planr", "--out", "{out}"),
                                 key="paper_planr", value="paper_planr",
                                 also=("did you mean 'paper_planar'",)),
    "out-under-proc": Bad(P, argv=("run", "{scenario}", "--out", "/proc/masterhelper/x/run",
                                   "--quiet"),
                          key="output", value="/proc/masterhelper/x/run", also=("cannot",)),
    "out-parent-is-a-file": Bad(P, argv=("run", "{scenario}", "--out", "{tmp}/afile/run",
                                         "--quiet"),
                                key="output", value="afile/run", also=("not a folder",),
                                files={"afile": "not a folder\n"}),
    "out-is-a-file": Bad(P, argv=("run", "{scenario}", "--out", "{tmp}/afile", "--quiet"),
                         key="output", value="afile", also=("not a folder",),
                         files={"afile": "not a folder\n"}),
    "compare-out-under-proc": Bad(P, argv=("compare", "{scenario}", "--out",
                                           "/proc/masterhelper/cmp", "--quiet"),
                                  key="output", value="/proc/masterhelper/cmp",
                                  also=("cannot",)),
    "unknown-subcommand": Bad(argv=("frobnicate", "{scenario}"), key="COMMAND",
                              value="'frobnicate'", also=("invalid choice",)),
    "run-without-scenario": Bad(argv=("run",), key="SCENARIO", value=None,
                                also=("required",)),
    "unknown-option": Bad(P, argv=RUN + ("--fast",), key="--fast", value="--fast",
                          also=("unrecognized",)),
    "verify-states-zero": Bad(P, argv=("verify", "{scenario}", "--states", "0"),
                              key="--states", value="0", also=(">= 1",)),
    "verify-states-not-int": Bad(P, argv=("verify", "{scenario}", "--states", "many"),
                                 key="--states", value="'many'", also=("int",)),
    "unknown-allocator-option": Bad(P, argv=RUN + ("--allocator", "master-halper"),
                                    key="--allocator", value="'master-halper'",
                                    also=("did you mean 'master-helper'",)),
    "verify-unknown-allocator": Bad(P, argv=("verify", "{scenario}", "--allocator", "qpp"),
                                    key="--allocator", value="'qpp'",
                                    also=("did you mean 'qp'",)),
    "replay-without-log": Bad(argv=("replay", "{tmp}/emptyrun"), key="log.npz",
                              value="emptyrun", also=("no such log file",),
                              files={"emptyrun/": ""}),
    "replay-corrupt-log": Bad(argv=("replay", "{tmp}/badrun"), key="log.npz",
                              value="badrun", also=("not a run log",),
                              files={"badrun/log.npz": "this is not a zip file\n"}),
    "replay-html-unwritable": Bad(argv=("replay", "{tmp}/emptyrun", "--html",
                                        "/proc/masterhelper/replay.html"),
                                  key="output", value="/proc/masterhelper/replay.html",
                                  also=("cannot",), files={"emptyrun/": ""}),
}


def _scenario_text(name: str, tmp: Path) -> str:
    text = (SCENARIOS / f"{name}.toml").read_text()
    # Paths in a scenario are relative to it: point the copy at the repository's URDF.
    return text.replace('"../robots/planar3.urdf"', f'"{PLANAR_URDF.as_posix()}"')


def _prepare(case: Bad, tmp: Path) -> tuple[list[str], Path]:
    """Write the case's files under ``tmp``; the command line and the output folder."""
    for name, text in case.files.items():
        path = tmp / name
        if name.endswith("/"):
            path.mkdir(parents=True)
            continue
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(text)
    scenario = tmp / "case.toml"
    if case.base:
        text = _scenario_text(case.base, tmp)
        for old, new in case.edits:
            old, new = (_fill(t, tmp) for t in (old, new))
            assert old in text, f"edit {old!r} does not apply to {case.base}"
            text = text.replace(old, new, 1)
        if "\udcff" in text:  # the not-UTF-8 case: a lone byte 0xff
            scenario.write_bytes(text.encode("utf-8", "surrogateescape"))
        else:
            scenario.write_text(text)
    out = tmp / "runs" / "case"
    argv = [_fill(a, tmp).replace("{scenario}", str(scenario)).replace("{out}", str(out))
            for a in case.argv]
    return argv, out


def _fill(text: str, tmp: Path) -> str:
    return text.replace("{urdf}", PLANAR_URDF.as_posix()).replace("{tmp}", tmp.as_posix())


def _tree(root: Path) -> dict[str, bytes | None]:
    """Every path under root, with the content of files."""
    return {str(p.relative_to(root)): (p.read_bytes() if p.is_file() else None)
            for p in sorted(root.rglob("*"))}


def _check(case: Bad, code: int, out: str, err: str, before: dict, tmp: Path,
           out_dir: Path) -> None:
    assert code == 2, f"exit code {code}, stderr:\n{err}"
    assert "Traceback" not in err and "Traceback" not in out, err
    lines = err.splitlines()
    assert len(lines) == 1 and lines[0].strip(), f"expected one line on stderr, got:\n{err}"
    line = lines[0]
    assert line.startswith("masterhelper: error: "), line
    assert case.key in line, f"field {case.key!r} not named in: {line}"
    if case.value is not None:
        assert case.value in line, f"value {case.value!r} not named in: {line}"
    for word in case.also:
        assert word in line, f"{word!r} missing from: {line}"
    # Nothing written: no output folder, no staging folders, no parents created.
    assert not out_dir.exists()
    assert _tree(tmp) == before, "the run left files behind"


#: Cases also run by the real entry point in a subprocess, one of each kind (every
#: case runs in process above): the C++ URDF loader on a broken file, a file that is
#: not UTF-8, an argparse error, a run failing in planning with the default output
#: folder, and a corrupt log given to replay.
SUBPROCESS_CASES = ["urdf-malformed", "not-utf8", "unknown-subcommand",
                    "trajectory-outside-workspace-default-out", "replay-corrupt-log"]


def _main_in_process(argv: list[str]) -> int:
    """``main(argv)`` as the entry point runs it: argparse's exit is the exit code."""
    try:
        return main(argv)
    except SystemExit as exc:
        return exc.code if isinstance(exc.code, int) else 1


@pytest.mark.parametrize("case_id", list(CASES))
def test_bad_input_exits_2_with_one_line(case_id, tmp_path, monkeypatch, capfd):
    case = CASES[case_id]
    argv, out_dir = _prepare(case, tmp_path)
    before = _tree(tmp_path)
    monkeypatch.chdir(tmp_path)  # as the subprocess runs: default output folders land here
    with warnings.catch_warnings(record=True) as caught:  # the filters in effect stay
        code = _main_in_process(argv)
    out, err = capfd.readouterr()
    print(f"{case_id}: {err.strip()}")  # the catalogue, with -rA or -s
    # A warning the command emits would be a second line on the user's stderr
    # (deprecations are hidden from users by Python's default filters).
    shown = [f"{w.category.__name__}: {w.message}" for w in caught
             if not issubclass(w.category, (DeprecationWarning, PendingDeprecationWarning))]
    assert not shown, shown
    _check(case, code, out, err, before, tmp_path, out_dir)


@pytest.mark.parametrize("case_id", SUBPROCESS_CASES)
def test_bad_input_through_the_entry_point(case_id, tmp_path):
    case = CASES[case_id]
    argv, out_dir = _prepare(case, tmp_path)
    before = _tree(tmp_path)
    proc = subprocess.run([sys.executable, "-m", "masterhelper", *argv], cwd=tmp_path,
                          capture_output=True, text=True, timeout=120)
    _check(case, proc.returncode, proc.stdout, proc.stderr, before, tmp_path, out_dir)


SCENARIO_CASES = [k for k, c in CASES.items() if c.base and c.argv == RUN]


@pytest.mark.parametrize("case_id", SCENARIO_CASES)
def test_check_rejects_every_bad_scenario(case_id, tmp_path, capsys):
    """`masterhelper check` (in-process here) finds the same faults before any run."""
    case = CASES[case_id]
    _prepare(case, tmp_path)
    code = main(["check", str(tmp_path / "case.toml")])
    captured = capsys.readouterr()
    lines = captured.err.splitlines()
    assert code == 2 and len(lines) == 1, captured.err
    assert case.key in lines[0]
    if case.value is not None:
        assert case.value in lines[0]


def test_catalogue_is_large():
    assert len(CASES) >= 30 and set(SUBPROCESS_CASES) <= set(CASES)

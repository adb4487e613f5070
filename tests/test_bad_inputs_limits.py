"""The bad-input catalogue of motion limits, waypoints, the verdict's keys, output
folders: each case ends with exit code 2, one line on stderr naming the field and the
bad value, no traceback, and nothing written.

Each case is a bundled scenario with textual edits, run in-process as
``masterhelper run FILE --out DIR`` through :func:`masterhelper.cli.main`.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import pytest

from masterhelper.cli import main

ROOT = Path(__file__).resolve().parent.parent
SCENARIOS = ROOT / "scenarios"

U, P = "ur5_pair_box", "panda_pair"
MINJERK = """type = "min-jerk"
duration = 3.0
start = { xyz = [0.6, 0.0, 0.3] }
goal = { xyz = [0.6, 0.15, 0.45], rpy = [0.0, 0.0, 0.3] }"""


def waypoints(body: str, timing: str = "") -> tuple[str, str]:
    """An edit replacing ur5_pair_box's min-jerk move by a waypoint path."""
    extra = f"\ntiming = {timing}" if timing else ""
    return (MINJERK, f'type = "waypoints"\nduration = 3.0\nwaypoints = {body}{extra}')


TWO = "[{ xyz = [0.6, 0.0, 0.3] }, { xyz = [0.6, 0.15, 0.45] }]"
SEED = 'ik_seed = [0.0, -1.2, 1.8, -0.6, 1.57, 0.0]\n\n[[arms]]\nname = "right"'


@dataclass(frozen=True)
class Bad:
    """One bad input: a bundled scenario, ``(old, new)`` edits (first occurrence, which
    must be present), the field and value the message must name, more words it must hold."""

    base: str
    edits: tuple[tuple[str, str], ...]
    key: str
    value: str | None
    also: tuple[str, ...] = ()


CASES: dict[str, Bad] = {
    # ------------------------------------------------------------- waypoints
    "waypoints-one-pose": Bad(U, (waypoints("[{ xyz = [0.6, 0.0, 0.3] }]"),),
                              "trajectory.waypoints", "[{'xyz': [0.6, 0.0, 0.3]}]",
                              ("two or more poses",)),
    "waypoints-none": Bad(U, (waypoints("[]"),), "trajectory.waypoints", "[]",
                          ("two or more poses",)),
    "waypoints-not-a-list": Bad(U, (waypoints('"a b"'),), "trajectory.waypoints", "'a b'",
                                ("expected a list",)),
    "waypoints-times-not-increasing": Bad(
        U, (waypoints("[{ xyz = [0.6, 0.0, 0.3], t = 0.0 }, { xyz = [0.6, 0.1, 0.4], t = 2.0 }, "
                      "{ xyz = [0.6, 0.15, 0.45], t = 2.0 }]"),),
        "trajectory.waypoints[2].t", "2.0", ("must increase",)),
    "waypoints-times-decreasing": Bad(
        U, (waypoints("[{ xyz = [0.6, 0.0, 0.3], t = 0.0 }, { xyz = [0.6, 0.1, 0.4], t = 2.5 }, "
                      "{ xyz = [0.6, 0.15, 0.45], t = 1.0 }]"),),
        "trajectory.waypoints[2].t", "1.0", ("must increase",)),
    "waypoints-some-times": Bad(
        U, (waypoints("[{ xyz = [0.6, 0.0, 0.3], t = 0.0 }, { xyz = [0.6, 0.15, 0.45] }]"),),
        "trajectory.waypoints[1].t", "None", ("every waypoint or for none",)),
    "waypoints-last-time-not-duration": Bad(
        U, (waypoints("[{ xyz = [0.6, 0.0, 0.3], t = 0.0 }, { xyz = [0.6, 0.15, 0.45], "
                      "t = 2.0 }]"),),
        "trajectory.waypoints[1].t", "2.0", ("trajectory.duration",)),
    "waypoints-bad-xyz": Bad(U, (waypoints('[{ xyz = [0.6, "x", 0.3] }, '
                                           '{ xyz = [0.6, 0.1, 0.4] }]'),),
                             "trajectory.waypoints[0].xyz", "[0.6, 'x', 0.3]",
                             ("expected 3 number",)),
    "waypoints-unknown-key": Bad(U, (waypoints("[{ xyz = [0.6, 0.0, 0.3], rp = [0, 0, 1] }, "
                                               "{ xyz = [0.6, 0.1, 0.4] }]"),),
                                 "trajectory.waypoints[0].rp", "[0, 0, 1]", ("unknown key",)),
    "waypoints-repeated-pose": Bad(U, (waypoints("[{ xyz = [0.6, 0.0, 0.3] }, "
                                                 "{ xyz = [0.6, 0.0, 0.3] }]"),),
                                   "trajectory.waypoints[1]", "0.6", ("same placement",)),
    "waypoints-turn-beyond-pi": Bad(U, (waypoints("[{ xyz = [0.6, 0.0, 0.3] }, { xyz = [0.6, "
                                                  "0.0, 0.3], rpy = [0.0, 0.0, 3.1] }, { xyz = "
                                                  "[0.6, 0.1, 0.3], rpy = [0.0, 0.0, -2.0] }]"),),
                                    "trajectory.waypoints[", "rpy", ("within pi",)),
    "unknown-timing": Bad(U, (waypoints(TWO, '"fastest-ever"'),), "trajectory.timing",
                          "'fastest-ever'", ("expected one of",)),
    "timing-times-without-times": Bad(U, (waypoints(TWO, '"times"'),), "trajectory.timing",
                                      "'times'", ("needs a time",)),
    # ------------------------------------------------------------- limits
    "velocity-limit-negative": Bad(U, ((SEED, SEED.replace(
        "ik_seed", "velocity_limit = [3.0, 3.0, -1.0, 3.0, 3.0, 3.0]\nik_seed", 1)),),
        "arms[0].velocity_limit", "-1.0", ("must be > 0",)),
    "velocity-limit-zero": Bad(U, ((SEED, SEED.replace(
        "ik_seed", "velocity_limit = [3.0, 3.0, 0.0, 3.0, 3.0, 3.0]\nik_seed", 1)),),
        "arms[0].velocity_limit", "0.0", ("must be > 0",)),
    "velocity-limit-not-numeric": Bad(U, ((SEED, SEED.replace(
        "ik_seed", 'velocity_limit = [3.0, "fast", 3.0, 3.0, 3.0, 3.0]\nik_seed', 1)),),
        "arms[0].velocity_limit[1]", "'fast'", ("expected a number",)),
    "velocity-limit-word": Bad(U, ((SEED, SEED.replace(
        "ik_seed", 'velocity_limit = "urfd"\nik_seed', 1)),),
        "arms[0].velocity_limit", "'urfd'", ("did you mean 'urdf'",)),
    "velocity-limit-a-number": Bad(U, ((SEED, SEED.replace(
        "ik_seed", "velocity_limit = 3.0\nik_seed", 1)),),
        "arms[0].velocity_limit", "3.0", ("expected a list of numbers",)),
    "velocity-limit-wrong-length-names-joints": Bad(P, (("torque_limit = \"urdf\"",
                                                         "torque_limit = \"urdf\"\n"
                                                         "velocity_limit = [2.0, 2.0]"),),
                                                    "arms[0].velocity_limit", "[2.0, 2.0]",
                                                    ("panda_joint7", "locked, not counted: "
                                                     "panda_finger_joint1")),
    "position-limit-negative": Bad(U, ((SEED, SEED.replace(
        "ik_seed", "position_limit = [6.0, 6.0, -3.0, 6.0, 6.0, 6.0]\nik_seed", 1)),),
        "arms[0].position_limit[2]", "-3.0", ("must be > 0",)),
    "position-limit-not-numeric": Bad(U, ((SEED, SEED.replace(
        "ik_seed", 'position_limit = [6.0, 6.0, "wide", 6.0, 6.0, 6.0]\nik_seed', 1)),),
        "arms[0].position_limit[2]", "'wide'", ("expected a number",)),
    "position-limit-pair-reversed": Bad(U, ((SEED, SEED.replace(
        "ik_seed", "position_limit = [6.0, 6.0, [1.0, -1.0], 6.0, 6.0, 6.0]\nik_seed", 1)),),
        "arms[0].position_limit[2]", "[1.0, -1.0]", ("lower < upper",)),
    "position-limit-wrong-length": Bad(U, ((SEED, SEED.replace(
        "ik_seed", "position_limit = [6.0, 6.0]\nik_seed", 1)),),
        "arms[0].position_limit", "[6.0, 6.0]", ("shoulder_pan_joint", "wrist_3_joint")),
    "ik-seed-wrong-length-names-joints": Bad(P, (("ik_seed = [0.0, -0.785, 0.0, -2.356, 0.0, "
                                                  "1.571, 0.785]", "ik_seed = [0.0, 0.0]"),),
                                             "arms[0].ik_seed", "[0.0, 0.0]",
                                             ("panda_joint1", "locked, not counted")),
    "unknown-tool-frame-lists-chain-ends": Bad(P, (('tool_frame = "panda_hand_tcp"',
                                                    'tool_frame = "gripper"'),),
                                               "arms[0].tool_frame", "'gripper'",
                                               ("'panda_hand_tcp', 'panda_hand'",)),
    # ------------------------------------------------------- verdict and limit keys
    "on-violation-unknown": Bad(U, (("[control]", '[limits]\non_violation = "halt"\n\n[control]'),),
                                "limits.on_violation", "'halt'", ("expected one of",)),
    "on-violation-not-a-string": Bad(U, (("[control]", "[limits]\non_violation = 1\n\n[control]"),),
                                     "limits.on_violation", "1", ("expected a string",)),
    "limits-unknown-key": Bad(U, (("[control]", '[limits]\non_violaton = "stop"\n\n[control]'),),
                              "limits.on_violaton", "on_violaton", ("did you mean",)),
    "tolerance-negative": Bad(U, (("[control]", "[tracking]\ntolerance_m = -0.01\n\n[control]"),),
                              "tracking.tolerance_m", "-0.01", ("must be > 0",)),
    "tolerance-zero": Bad(U, (("[control]", "[tracking]\ntolerance_m = 0.0\n\n[control]"),),
                          "tracking.tolerance_m", "0.0", ("must be > 0",)),
    "tolerance-not-numeric": Bad(U, (("[control]",
                                      '[tracking]\ntolerance_m = "1 cm"\n\n[control]'),),
                                 "tracking.tolerance_m", "'1 cm'", ("expected a number",)),
    "unmet-tolerance-negative": Bad(U, (("[control]", "[tracking]\nunmet_tolerance_Nm = -1.0\n\n"
                                                      "[control]"),),
                                    "tracking.unmet_tolerance_Nm", "-1.0", ("must be > 0",)),
}


def _tree(root: Path) -> dict[str, bytes | None]:
    return {str(p.relative_to(root)): (p.read_bytes() if p.is_file() else None)
            for p in sorted(root.rglob("*"))}


@pytest.mark.parametrize("case_id", list(CASES))
def test_bad_input_exits_2_with_one_line(case_id, tmp_path, capsys):
    case = CASES[case_id]
    text = (SCENARIOS / f"{case.base}.toml").read_text()
    for old, new in case.edits:
        assert old in text, f"edit {old!r} does not apply to {case.base}"
        text = text.replace(old, new, 1)
    scenario = tmp_path / "case.toml"
    scenario.write_text(text)
    out = tmp_path / "runs" / "case"
    before = _tree(tmp_path)
    code = main(["run", str(scenario), "--out", str(out), "--quiet"])
    err = capsys.readouterr().err
    print(f"{case_id}: {err.strip()}")
    assert code == 2, err
    lines = err.splitlines()
    assert len(lines) == 1 and lines[0].startswith("masterhelper: error: "), err
    assert "Traceback" not in err
    assert case.key in lines[0], f"field {case.key!r} not named in: {lines[0]}"
    if case.value is not None:
        assert case.value in lines[0], f"value {case.value!r} not named in: {lines[0]}"
    for word in case.also:
        assert word in lines[0], f"{word!r} missing from: {lines[0]}"
    assert not out.exists() and _tree(tmp_path) == before


def test_a_folder_holding_results_is_refused(tmp_path, capsys):
    """A second command into a folder that holds results: one line, exit 2, the folder
    untouched (run here; compare and capacity share the check)."""
    out = tmp_path / "out"
    out.mkdir()
    (out / "summary.json").write_text("{}\n")
    before = _tree(tmp_path)
    for argv in (["run", str(SCENARIOS / "paper_planar.toml")],
                 ["compare", str(SCENARIOS / "paper_planar.toml")],
                 ["capacity", str(SCENARIOS / "paper_planar.toml"), "--allocator",
                  "master-only"]):
        code = main([*argv, "--out", str(out), "--set", "simulation.duration=0.01"])
        err = capsys.readouterr().err
        assert code == 2 and len(err.splitlines()) == 1, err
        assert str(out) in err and "already holds results" in err and "--overwrite" in err
        assert _tree(tmp_path) == before

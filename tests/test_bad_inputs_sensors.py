"""The bad-input catalogue of sensors, object feedback and the settle (#19): each case
is a bundled scenario with ``--set`` overrides, run in-process by the CLI's
``main([...])``; it must exit 2 with one line naming the field and the bad value,
and write nothing."""

from __future__ import annotations

import pytest

from masterhelper.cli import main

POSE = ("--set", "sensors.object_pose={}")

CASES = {
    # ------------------------------------------------------------- [sensors]
    "unknown sensor": (("--set", "sensors.camera={}"), "sensors.camera", "unknown key"),
    "negative pose sigma": (("--set", "sensors.object_pose.sigma_position=-1e-4"),
                            "sensors.object_pose.sigma_position", "-0.0001"),
    "ft sigma not a number": (("--set", "sensors.wrist_ft.sigma_force=loud"),
                              "sensors.wrist_ft.sigma_force", "loud"),
    "unknown sensor key": (("--set", "sensors.wrist_ft.sigma=0.5"),
                           "sensors.wrist_ft.sigma", "sigma_force"),
    "rate not dividing": (("--set", "sensors.object_pose.rate_hz=300"),
                          "sensors.object_pose.rate_hz", "300"),
    "rate above control": (("--set", "sensors.wrist_ft.rate_hz=2000"),
                           "sensors.wrist_ft.rate_hz", "2000"),
    "negative seed": (("--set", "sensors.object_pose.seed=-3"),
                      "sensors.object_pose.seed", "-3"),
    "sensor not a table": (("--set", "sensors.object_pose=yes"), "sensors.object_pose", "yes"),
    # ------------------------------------------------------ object feedback
    "feedback without sensor": (("--set", "control.object_feedback=pose"),
                                "control.object_feedback", "object_pose"),
    "feedback table without sensor": (("--set", "control.object_feedback.ki=5"),
                                      "control.object_feedback", "object_pose"),
    "unknown feedback mode": (("--set", "control.object_feedback=force", *POSE),
                              "control.object_feedback", "force"),
    "unknown feedback mode in table": (("--set", "control.object_feedback.mode=pos", *POSE),
                                       "control.object_feedback.mode", "pos"),
    "negative gain": (("--set", "control.object_feedback.kp=-1", *POSE),
                      "control.object_feedback.kp", "-1"),
    "unknown gain": (("--set", "control.object_feedback.kd=3", *POSE),
                     "control.object_feedback.kd", "unknown key"),
    "zero windup": (("--set", "control.object_feedback.windup=0", *POSE),
                    "control.object_feedback.windup", "0"),
    # ---------------------------------------------------------------- settle
    "settle word": (("--set", "simulation.settle=maybe"), "simulation.settle", "maybe"),
    "settle cap zero": (("--set", "simulation.settle_max_s=0"), "simulation.settle_max_s", "0"),
    "settle window too long": (("--set", "simulation.settle_window_s=5"),
                               "simulation.settle_window_s", "5"),
    "settle tolerance": (("--set", "simulation.settle_tolerance_m=-1"),
                         "simulation.settle_tolerance_m", "-1"),
}


@pytest.mark.parametrize("case_id", list(CASES))
def test_bad_sensing_input_exits_2_with_one_line(case_id, tmp_path, capsys):
    args, key, value = CASES[case_id]
    out = tmp_path / "runs" / "case"
    code = main(["run", "paper_planar", "--out", str(out), "--quiet", *args])
    err = capsys.readouterr().err
    lines = err.splitlines()
    print(f"{case_id}: {err.strip()}")  # the catalogue, with -s
    assert code == 2, err
    assert "Traceback" not in err
    assert len(lines) == 1 and lines[0].startswith("masterhelper: error: "), err
    assert key in lines[0], f"field {key!r} not named in: {lines[0]}"
    assert value in lines[0], f"value {value!r} not named in: {lines[0]}"
    assert not out.exists() and not any(tmp_path.iterdir()), "the run left files behind"

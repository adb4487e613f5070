"""``masterhelper retime`` and ``trajectory.timing = "fastest"`` on the command line.

Behaviour tier, in-process through :func:`masterhelper.cli.main`: the outputs and
their fields, the folder refusal, the one line for a load beyond the team's static
capacity, ``run`` and ``check`` on the fastest timing, and a reference beyond a
joint velocity limit that ``check`` reports and the fastest timing removes. The
affine allocators keep these runs to a second each.
"""

from __future__ import annotations

import json

import pytest

from masterhelper.app.retime import DEFAULT_MARGIN
from masterhelper.cli import main

GRID = ["--grid", "31"]


@pytest.fixture(scope="module")
def retimed(tmp_path_factory):
    out = tmp_path_factory.mktemp("retime") / "ur5"
    code = main(["retime", "ur5_pair_box", "--allocators", "pseudo-inverse", "master-only",
                 "--out", str(out), *GRID])
    return code, out


def test_outputs(retimed, capsys):
    code, out = retimed
    assert code == 1  # master-only has no timing (beyond static capacity)
    data = json.loads((out / "retime.json").read_text())
    assert data["file_duration_s"] == 3.0 and data["margin"] == DEFAULT_MARGIN
    pinv = data["allocators"]["pseudo-inverse"]
    assert pinv["proven"] and 0.1 < pinv["duration_s"] < 3.0
    assert set(pinv["limiting"]) >= {"arm", "joint", "s", "kind"}
    assert pinv["limiting"]["kind"] in ("torque", "velocity")
    assert len(pinv["s"]) == len(pinv["sd"]) == len(pinv["limit_sd"]) == 31
    assert pinv["sd"][0] == 0.0 and pinv["sd"][-1] == 0.0 and max(pinv["sd"]) > 0
    assert all(sd <= lim + 1e-9 for sd, lim in zip(pinv["sd"], pinv["limit_sd"]))
    only = data["allocators"]["master-only"]
    assert only["duration_s"] is None and only["beyond_static_capacity"]["joint"]
    assert (out / "retime.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert "provenance" in data


def test_static_capacity_is_one_line(tmp_path, capsys):
    code = main(["retime", "ur5_pair_box", "--allocators", "master-only",
                 "--out", str(tmp_path / "o"), *GRID])
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 1 and len(err) == 1
    assert "static capacity" in err[0] and "left, wrist_1_joint" in err[0] and "s = " in err[0]


def test_existing_folder_is_refused(retimed, capsys):
    _, out = retimed
    before = (out / "retime.json").read_bytes()
    code = main(["retime", "ur5_pair_box", "--allocators", "pseudo-inverse", "--out", str(out),
                 *GRID])
    err = capsys.readouterr().err
    assert code == 2 and "--overwrite" in err and len(err.strip().splitlines()) == 1
    assert (out / "retime.json").read_bytes() == before


def test_run_on_the_fastest_timing(tmp_path, capsys):
    """``trajectory.timing = "fastest"``: run retimes for its allocator, simulates the
    retimed motion (its duration), and the summary records the retime."""
    out = tmp_path / "run"
    code = main(["run", "ur5_pair_box", "--set", "trajectory.timing=fastest", "--allocator",
                 "erhart-hirche", "--out", str(out), "--quiet", "--no-plots", "--no-replay"])
    assert code == 0
    err = capsys.readouterr().err
    assert "fastest timing of the path" in err
    summary = json.loads((out / "summary.json").read_text())
    r = summary["retime"]
    assert r["allocator"] == "erhart-hirche" and r["proven"]
    assert summary["duration_s"] == pytest.approx(r["duration_s"], abs=1e-3)
    assert summary["followed"], summary["followed_reasons"]
    assert summary["provenance"]["scenario"]["trajectory"]["timing"] == "fastest"


def test_velocity_limit_reported_then_removed(capsys):
    """At 0.2 s the min-jerk move exceeds a UR5 joint velocity limit: check reports it
    (a line per crossing, exit 1); on the fastest timing the reference is within every
    limit (exit 0)."""
    fast = ["--set", "trajectory.duration=0.2", "--set", "control.allocator=pseudo-inverse"]
    assert main(["check", "ur5_pair_box", *fast]) == 1
    out = capsys.readouterr().out
    limits = [line for line in out.splitlines() if line.strip().startswith("limit:")]
    assert limits and all("velocity" in line for line in limits)
    assert main(["check", "ur5_pair_box", *fast, "--set", "trajectory.timing=fastest"]) == 0
    out = capsys.readouterr().out
    assert "within every joint velocity and position limit" in out


def test_capacity_names_the_velocity_limit_as_limiting(tmp_path, capsys):
    """At a timing whose reference crosses a velocity limit, capacity says that is what
    limits every allocator at any mass."""
    code = main(["capacity", "ur5_pair_box", "--set", "trajectory.duration=0.2",
                 "--allocator", "pseudo-inverse", "--out", str(tmp_path / "cap")])
    assert code == 0
    out = capsys.readouterr().out
    assert "limiting at this timing, for every allocator and mass: the joint velocity" in out
    data = json.loads((tmp_path / "cap" / "capacity.json").read_text())
    cause = data["allocators"]["pseudo-inverse"]["limiting_cause"]
    assert cause["kind"] == "velocity" and cause["at_any_mass"] and cause["joint"]

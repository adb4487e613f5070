"""End to end: `masterhelper run` and `verify` on the paper's scenario, and the
contract of summary.json."""

from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pytest

from masterhelper.app.runner import run
from masterhelper.cli import main

from conftest import ROOT

SUMMARY_KEYS = {"scenario", "allocator", "complete", "duration_s", "control_dt_s", "sim_dt_s",
                "wall_time_s", "arms", "tracking", "constraint", "internal_wrench",
                "load_share", "squeeze", "unmet_deficit", "sum_sq_torque", "plant", "robust",
                "followed", "followed_reasons", "limits", "payload_mass_kg", "provenance",
                "compiled", "prerun"}
ARM_KEYS = {"name", "role", "torque_limit", "peak_abs_torque", "peak_abs_required_torque",
            "saturated_time_s", "max_limit_violation", "max_velocity_ratio",
            "min_position_margin_rad", "velocity_limit", "position_limit"}


@pytest.fixture(scope="module")
def paper_runs(tmp_path_factory, paper):
    out = tmp_path_factory.mktemp("runs")
    mh = run(paper, out / "mh", replay=False)
    mo = run(paper, out / "mo", allocator="master-only", plots=False, replay=False)
    return mh, mo


def test_summary_has_exactly_the_documented_keys(paper_runs):
    mh, _ = paper_runs
    summary = json.loads((mh.out_dir / "summary.json").read_text())
    assert set(summary) == SUMMARY_KEYS
    assert set(summary["tracking"]) == {"max_position_error_m", "max_orientation_error_rad",
                                        "rms_position_error_m", "tolerance_m"}
    assert set(summary["constraint"]) == {"max_position_residual_m",
                                          "max_orientation_residual_rad"}
    assert set(summary["internal_wrench"]) == {"method", "members", "max_tension_N",
                                               "max_compression_N", "max_internal_moment_Nm"}
    assert summary["internal_wrench"]["method"] == "virtual-linkage"
    assert summary["internal_wrench"]["members"] == ["master-helper"]
    assert set(summary["load_share"]) == {"max_force_imbalance_N", "max_torque_imbalance_Nm"}
    assert summary["squeeze"] == {"set_N": None, "max_deviation_N": 0.0}
    assert set(summary["unmet_deficit"]) == {"max_norm", "tolerance_Nm"}
    for arm in summary["arms"]:
        assert set(arm) == ARM_KEYS
    assert [a["role"] for a in summary["arms"]] == ["master", "helper"]
    assert summary["arms"][1]["torque_limit"] is None
    np.testing.assert_allclose(summary["duration_s"], 2.0, atol=1e-12)


def test_paper_master_helper_tracks_within_limits(paper_runs):
    mh, _ = paper_runs
    s = mh.summary
    master = s["arms"][0]
    assert master["max_limit_violation"] <= 1e-9
    # The master is pinned at its limits for a substantial part of the motion ...
    assert max(master["saturated_time_s"]) >= 0.25 * s["duration_s"]
    # ... because it is asked for more than it can give.
    assert any(r > lim for r, lim in zip(master["peak_abs_required_torque"],
                                         master["torque_limit"]))
    assert s["tracking"]["max_position_error_m"] <= 1e-3
    assert s["constraint"]["max_position_residual_m"] <= 1e-6
    assert s["unmet_deficit"]["max_norm"] <= 1e-6
    assert s["complete"] is True


def test_master_only_tracks_ten_times_worse(paper_runs):
    mh, mo = paper_runs
    assert mo.summary["allocator"] == "master-only"
    assert mo.summary["arms"][0]["max_limit_violation"] <= 1e-9
    assert (mo.summary["tracking"]["max_position_error_m"]
            >= 10 * mh.summary["tracking"]["max_position_error_m"])
    assert mo.summary["unmet_deficit"]["max_norm"] > 1.0


def test_log_matches_summary(paper_runs):
    mh, _ = paper_runs
    from masterhelper.app.outputs import load_log

    meta, arrays = load_log(mh.out_dir / "log.npz")
    assert meta["arms"] == ["master", "helper"] and meta["complete"]
    np.testing.assert_allclose(np.abs(arrays["master/tau_limited"]).max(axis=0),
                               mh.summary["arms"][0]["peak_abs_torque"])
    assert arrays["object_poses"].shape == (len(arrays["t"]), 4, 4)
    # Each member's tension over time, the summary's extremes among them.
    assert meta["members"] == ["master-helper"]
    tension = arrays["tensions"]
    assert tension.shape == (len(arrays["t"]), 1)
    iw = mh.summary["internal_wrench"]
    np.testing.assert_allclose(tension.max(), iw["max_tension_N"], rtol=1e-12)
    np.testing.assert_allclose(-tension.min(), iw["max_compression_N"], rtol=1e-12)
    np.testing.assert_allclose(arrays["force_imbalance"].max(),
                               mh.summary["load_share"]["max_force_imbalance_N"], rtol=1e-12)


def test_run_writes_plots(paper_runs):
    mh, _ = paper_runs
    pngs = sorted(p.name for p in mh.out_dir.glob("*.png"))
    assert pngs, "run writes plots by default"
    assert not list(mh.out_dir.parent.glob(".*tmp")), "no temporary folders left behind"


def test_verify_cli_prints_one_json_line(capsys):
    code = main(["verify", str(ROOT / "scenarios" / "paper_planar.toml"), "--states", "50"])
    out = capsys.readouterr().out.strip().splitlines()
    assert code == 0 and len(out) == 1
    result = json.loads(out[0])
    assert set(result) == {"max_joint_acc_error", "max_object_acc_error", "states",
                           "saturated_states"}
    assert result["states"] == 50 and result["saturated_states"] > 0
    assert max(result["max_joint_acc_error"], result["max_object_acc_error"]) <= 1e-8


def test_verify_cli_fails_for_master_only(capsys):
    code = main(["verify", "paper_planar_master_only", "--states", "5"])
    assert code == 1
    assert json.loads(capsys.readouterr().out)["max_object_acc_error"] > 1e-8


def test_cli_entry_point_help_and_version():
    exe = [sys.executable, "-m", "masterhelper"]
    out = subprocess.run(exe + ["--help"], capture_output=True, text=True, check=True).stdout
    for cmd in ("run", "verify", "check", "scenarios", "replay", "compare"):
        assert cmd in out
    version = subprocess.run(exe + ["--version"], capture_output=True, text=True, check=True)
    assert version.stdout.startswith("masterhelper ")

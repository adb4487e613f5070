"""Interrupted and diverging runs keep what was computed; runs are deterministic."""

from __future__ import annotations

import json
import os
import re
import signal
import subprocess
import sys
import time

import numpy as np

from masterhelper.app.outputs import load_log
from masterhelper.cli import main


def _cli(*args, **kw):
    return subprocess.Popen([sys.executable, "-m", "masterhelper", *args],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, **kw)


def test_sigint_writes_the_partial_log_and_an_incomplete_summary(tmp_path):
    out = tmp_path / "run"
    # A fine simulation step of the Euler plant (100 sub-steps per control period)
    # makes the run long enough to interrupt mid-way (it runs in the compiled loop,
    # which polls for the interrupt between its chunks).
    proc = _cli("run", "paper_planar", "--set", "simulation.dt=1e-5", "--set",
                "plant.pinocchio.integrator=euler", "--out", str(out),
                "--no-replay", "--no-plots")
    # Progress lines (stderr is a pipe: one per 10 %) say the simulation has begun.
    line = proc.stderr.readline()
    deadline = time.monotonic() + 120
    while "%" not in line and time.monotonic() < deadline:
        line = proc.stderr.readline()
    assert "%" in line, "no progress line"
    proc.stderr.readline()  # let it pass 10 %
    proc.send_signal(signal.SIGINT)
    stdout, stderr = proc.communicate(timeout=120)
    assert proc.returncode == 1, stderr
    assert "Traceback" not in stderr + stdout
    assert "run stopped early: interrupted at t = " in stderr
    summary = json.loads((out / "summary.json").read_text())
    assert summary["complete"] is False
    assert summary["stop_reason"].startswith("interrupted at t = ")
    meta, arrays = load_log(out / "log.npz")
    rows = len(arrays["t"])
    assert meta["complete"] is False and 0 < rows < 2000
    np.testing.assert_allclose(summary["duration_s"], rows * summary["control_dt_s"])
    # What was computed is whole: finite and consistent with the summary.
    assert np.all(np.isfinite(arrays["master/tau"]))
    np.testing.assert_allclose(np.abs(arrays["master/tau_limited"]).max(axis=0),
                               summary["arms"][0]["peak_abs_torque"])
    assert sorted(p.name for p in out.iterdir()) == ["log.npz", "summary.json"]
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".")], "temp folders left"


def test_divergence_stops_with_one_line_and_keeps_the_log(tmp_path, capsys):
    out = tmp_path / "div"
    # Baumgarte gains far beyond the "euler" integrator's stability at this step: the
    # chain breaks.
    code = main(["run", "paper_planar", "--set", "simulation.dt=1e-3", "--set",
                 "simulation.baumgarte=[1e7, 1e4]", "--set", "plant.pinocchio.integrator=\"euler\"",
                 "--out", str(out), "--no-replay",
                 "--no-plots", "--quiet"])
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 1
    assert len(err) == 1 and re.match(
        r"masterhelper: run stopped early: t = [0-9.]+ s: constraint residual .* m exceeds "
        r"0.01 m", err[0])
    summary = json.loads((out / "summary.json").read_text())
    assert summary["complete"] is False and "constraint residual" in summary["stop_reason"]
    assert summary["constraint"]["max_position_residual_m"] > 0.01
    _, arrays = load_log(out / "log.npz")
    assert 0 < len(arrays["t"]) < 100


def test_same_scenario_gives_byte_identical_summaries(tmp_path):
    texts = []
    for k in range(2):
        out = tmp_path / f"r{k}"
        assert main(["run", "ur5_pair_box", "--out", str(out), "--no-replay", "--no-plots",
                     "--quiet"]) == 0
        text = (out / "summary.json").read_text()
        text = re.sub(r'"wall_time_s": [0-9.e+-]+', '"wall_time_s": X', text)
        # The recorded command line names its own --out (provenance).
        texts.append(text.replace(str(out), "OUT"))
    assert texts[0] == texts[1]
    assert '"wall_time_s": X' in texts[0]


def test_rerun_replaces_the_folder_whole(tmp_path):
    out = tmp_path / "run"
    out.mkdir()
    (out / "stale.txt").write_text("from an older run")
    # A folder that holds results is refused unless --overwrite ...
    argv = ["run", "paper_planar", "--out", str(out), "--no-replay", "--no-plots",
            "--quiet", "--set", "simulation.duration=0.05"]
    assert main(argv) == 2 and os.listdir(out) == ["stale.txt"]
    # ... which replaces it whole.
    assert main([*argv, "--overwrite"]) == 0
    assert sorted(p.name for p in out.iterdir()) == ["log.npz", "summary.json"]
    assert os.listdir(tmp_path) == ["run"]

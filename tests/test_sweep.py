"""Sweeps on Dask: rows equal direct runs on a LocalCluster; killed workers lose no
points; resume recomputes nothing; bad grids exit 2; SIGTERM keeps what was computed
in `run` (in `sweep`, on a cluster started with Dask's own CLI:
``test_sweep_cli_cluster.py``)."""

from __future__ import annotations

import json
import os
import signal
import time

import numpy as np
import pytest
from sweep_helpers import SKIP
from sweep_helpers import cli as _cli
from sweep_helpers import same_as_direct as _same_as_direct

from masterhelper.app import sweep as sw
from masterhelper.app.outputs import OutputError, load_log

distributed = pytest.importorskip("distributed")

#: Tiny runs: 20 control steps of the paper's planar pair (its master saturates).
TINY = {"simulation.duration": 0.02}


# --------------------------------------------------------------- grids
def test_grid_lists_ranges_and_toml_values():
    assert sw.parse_grid("payload.mass=8,10,12.5").values == (8, 10, 12.5)
    assert sw.parse_grid("payload.mass=0.5:1.5:3").values == (0.5, 1.0, 1.5)
    g = sw.parse_grid("ring.m=2:6:5")  # whole steps between integers stay integers
    assert g.values == (2, 3, 4, 5, 6) and all(type(v) is int for v in g.values)
    assert sw.parse_grid("a=1:2:3").values == (1.0, 1.5, 2.0)
    assert sw.parse_grid("simulation.baumgarte=[1e7, 1e4],[4.0, 4.0]").values == \
        ([1e7, 1e4], [4.0, 4.0])
    assert sw.parse_grid("control.allocator=qp,master-only").values == ("qp", "master-only")
    assert sw.parse_grid("a=3:3:1").values == (3,)


@pytest.mark.parametrize("text, reason", [
    ("payload.mass", "expected KEY=V1,V2"),
    ("=1,2", "expected KEY=V1,V2"),
    ("payload.mass=", "empty value"),
    ("payload.mass=1,,2", "empty value"),
    ("payload.mass=1:2:0", "the range is empty"),
    ("payload.mass=1:2:-3", "the range is empty"),
    ("payload.mass=1:x:3", "needs numbers"),
    ("payload.mass=1:2:2.5", "needs numbers"),
    ("payload.mass=1,2,1", "value 1 appears twice"),
])
def test_bad_grid_is_one_named_error(text, reason):
    with pytest.raises(sw.GridError, match=reason) as info:
        sw.parse_grid(text)
    assert "\n" not in str(info.value) and repr(text) in str(info.value)


@pytest.mark.parametrize("grid, expect", [
    ("payload.mas=1,2", "[payload.mas]: unknown key; did you mean 'mass'?"),
    ("payload.mass=1:2:0", "N = 0: the range is empty"),
    ("payload.mass=-1,2", "[payload.mass]"),
    ("simulation.dt=1e-4,3e-4", "does not divide the control period"),
])
def test_bad_grids_exit_2_with_one_line_before_anything_runs(tmp_path, grid, expect):
    out = tmp_path / "sw"
    proc = _cli("sweep", "paper_planar", "--grid", grid, "--out", str(out), "--workers", "1")
    stdout, stderr = proc.communicate(timeout=120)
    assert proc.returncode == 2, stderr
    lines = stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("masterhelper: error: "), stderr
    assert expect in lines[0]
    assert stdout == "" and not out.exists() and not list(tmp_path.iterdir())


def test_plan_validates_every_point_and_rejects_clashes():
    plan = sw.plan_sweep("paper_planar", ["payload.mass=4,8", "simulation.dt=1e-4,2e-4"],
                         sets=TINY, allocators=["master-helper", "qp"])
    assert len(plan.points) == 8 and plan.allocators == ["master-helper", "qp"]
    assert plan.points[1].overrides(plan.sets) == {**TINY, "payload.mass": 4,
                                                   "simulation.dt": 1e-4}
    assert plan.points[1].allocator == "qp"
    with pytest.raises(sw.GridError, match="swept twice"):
        sw.plan_sweep("paper_planar", ["payload.mass=4", "payload.mass=8"])
    with pytest.raises(sw.GridError, match="also given by --set"):
        sw.plan_sweep("paper_planar", ["simulation.duration=0.1"], sets=TINY)
    with pytest.raises(sw.GridError, match="did you mean 'qp'"):
        sw.plan_sweep("paper_planar", ["payload.mass=4"], allocators=["qpp"])
    # --seeds N runs every point with plant.seed = 0 .. N-1.
    seeded = sw.plan_sweep("paper_planar", ["payload.mass=4"], sets=TINY, seeds=2)
    assert sw.SEED_KEY == "plant.seed"
    assert [p.overrides({})[sw.SEED_KEY] for p in seeded.points] == [0, 1]
    assert [p.seed for p in seeded.points] == [0, 1]


def test_flatten_names_every_number():
    flat = sw.flatten({"tracking": {"max_position_error_m": 1.5}, "sum_sq_torque": 2.0,
                       "arms": [{"name": "left", "role": "master", "torque_limit": None,
                                 "peak_abs_torque": [1.0, 2.0], "max_limit_violation": 0.0}]})
    assert flat == {"tracking.max_position_error_m": 1.5, "sum_sq_torque": 2.0,
                    "arms.left.peak_abs_torque.0": 1.0, "arms.left.peak_abs_torque.1": 2.0,
                    "arms.left.max_limit_violation": 0.0}


# ------------------------------------------------------- on a LocalCluster
@pytest.fixture(scope="module")
def client():
    with sw.local_cluster(2) as cluster, distributed.Client(cluster) as c:
        yield c


def test_local_cluster_rows_equal_direct_runs(client, tmp_path):
    out = tmp_path / "sw"
    grids = ["payload.mass=4.0,9.0", "simulation.dt=1e-4,2e-4"]
    sets = {**TINY, "plant.pinocchio.integrator": "euler"}  # the integrator that steps at dt
    plan = sw.plan_sweep("paper_planar", grids, sets=sets,
                         allocators=["master-helper", "master-only"])
    result = sw.sweep("paper_planar", grids, plan=plan, client=client, out_dir=out)
    assert result.computed == 8 and result.reused == 0 and not result.interrupted
    rows = sw.read_results(out / "results.csv")
    assert rows == result.rows and len(rows) == 8
    workers = set(client.scheduler_info()["workers"])
    for row, point in zip(rows, plan.points):
        assert row["complete"] == "true" and row["stop_reason"] == ""
        assert row["worker"] in workers
        _same_as_direct(row, point.overrides(sets), point.allocator)
    # Each row is its own point's: masses and steps give other numbers (the two
    # allocators agree wherever the master does not saturate).
    for allocator in ("master-helper", "master-only"):
        assert len({r["sum_sq_torque"] for r in rows if r["allocator"] == allocator}) == 4
    # The columns: swept keys first, then the point's columns, then the summary's numbers.
    head = list(rows[0])
    n = 2 + len(sw.POINT_COLUMNS)
    assert head[:n] == ["payload.mass", "simulation.dt", *sw.POINT_COLUMNS]
    assert "tracking.max_position_error_m" in head and "arms.master.peak_abs_torque.2" in head
    info = json.loads((out / "sweep.json").read_text())
    assert info["grids"] == {"payload.mass": [4.0, 9.0], "simulation.dt": [1e-4, 2e-4]}
    assert info["status"] == "complete" and info["points"] == 8
    assert info["versions"]["distributed"] == distributed.__version__
    assert sorted(p.name for p in out.iterdir()) == ["results.csv", "sweep.json", "sweep.png"]


def test_failed_points_are_rows_with_their_reason(client, tmp_path):
    # Baumgarte gains far beyond the "euler" integrator's stability at this step diverge;
    # a huge sinusoid leaves the workspace (IK fails before the run).
    result = sw.sweep("paper_planar", ["simulation.baumgarte=[1e7, 1e4],[0.0, 0.0]",
                                       "trajectory.amplitude=[0.05, 0.0, 0.0],[5.0, 0.0, 0.0]"],
                      sets={**TINY, "simulation.dt": 1e-3,
                            "plant.pinocchio.integrator": "euler"}, client=client,
                      out_dir=tmp_path / "sw")
    by_point = {(r["simulation.baumgarte"], r["trajectory.amplitude"]): r for r in result.rows}
    assert len(by_point) == 4
    diverged = by_point[("[10000000.0, 10000.0]", "[0.05, 0.0, 0.0]")]
    assert diverged["complete"] == "false" and "constraint residual" in diverged["stop_reason"]
    assert float(diverged["constraint.max_position_residual_m"]) > 0.01
    ik = by_point[("[0.0, 0.0]", "[5.0, 0.0, 0.0]")]
    assert ik["complete"] == "false" and ik["stop_reason"].startswith("IKError: IK failed")
    assert by_point[("[0.0, 0.0]", "[0.05, 0.0, 0.0]")]["complete"] == "true"
    assert result.incomplete == 3


def _boom(*args):
    raise RuntimeError("a worker-side failure\nover two lines")


def test_an_exception_on_the_worker_is_a_row(client):
    point = sw.Point((("payload.mass", 4.0),), None, "qp")
    fut = client.submit(_boom, pure=False)
    distributed.wait([fut])
    row = sw.row_of(fut, point, ["payload.mass"])
    assert row["complete"] == "false" and row["allocator"] == "qp"
    assert row["stop_reason"] == "RuntimeError: a worker-side failure over two lines"
    assert row["payload.mass"] == "4.0"


def test_seeds_set_the_plant_seed(client, tmp_path):
    # The seed draws the measurement noise: with noise on, two seeds give two runs.
    noisy = {**TINY, "plant.noise_q": 1e-4, "plant.noise_v": 1e-3}
    result = sw.sweep("paper_planar", ["payload.mass=4.0"], sets=noisy, seeds=2,
                      client=client, out_dir=tmp_path / "sw")
    assert [r["seed"] for r in result.rows] == ["0", "1"]
    for r in result.rows:
        _same_as_direct(r, {**noisy, "payload.mass": 4.0, "plant.seed": int(r["seed"])},
                        "master-helper")
    assert result.rows[0]["sum_sq_torque"] != result.rows[1]["sum_sq_torque"]
    assert result.info["seed_key"] == "plant.seed"


def test_resume_recomputes_nothing(client, tmp_path):
    out = tmp_path / "sw"
    args = ("paper_planar", ["payload.mass=4.0,6.0,9.0"])
    kw = dict(sets=TINY, allocators=["master-helper", "qp"], client=client, out_dir=out)
    first = sw.sweep(*args, **kw)
    text = (out / "results.csv").read_text()
    again = sw.sweep(*args, **kw)
    assert (again.computed, again.reused) == (0, 6)
    assert (out / "results.csv").read_text() == text  # times and workers too: not rerun
    # A sweep killed before its last points: only those are computed.
    lines = text.splitlines()
    lost = lines[3].split(",")
    lost[sw.POINT_COLUMNS.index("stop_reason") + 1] = sw.LOST + "KilledWorker: ..."
    (out / "results.csv").write_text("\n".join(lines[:2] + [",".join(lost)] + lines[4:]) + "\n")
    resumed = sw.sweep(*args, **kw)
    assert (resumed.computed, resumed.reused) == (2, 4)
    assert resumed.rows[0] == first.rows[0] and resumed.rows[3:] == first.rows[3:]
    for k in (1, 2):
        assert {c: v for c, v in resumed.rows[k].items() if c not in SKIP} == \
            {c: v for c, v in first.rows[k].items() if c not in SKIP}
    # Another sweep's folder is not mixed up with this one.
    with pytest.raises(OutputError, match="holds results of another sweep"):
        sw.sweep("paper_planar", ["simulation.dt=1e-4"], sets=TINY, client=client,
                 out_dir=out)


def test_a_killed_worker_loses_no_points(client, tmp_path):
    pids = client.run(os.getpid)
    killed = []

    def kill_one(done, total):
        if killed:
            return
        busy = [w for w, keys in client.processing().items() if keys and w in pids]
        assert busy, "no worker had a point to lose"
        killed.append(busy[0])
        os.kill(pids[busy[0]], signal.SIGKILL)

    # Points of ~0.3 s each, so that the other worker is mid-point when the first finishes.
    result = sw.sweep("paper_planar", ["payload.mass=3.0:9.0:6"],
                      sets={"simulation.duration": 0.2}, client=client,
                      out_dir=tmp_path / "sw", progress=kill_one)
    assert killed
    assert len(result.rows) == 6 and result.incomplete == 0, \
        [r["stop_reason"] for r in result.rows]
    assert all(r["stop_reason"] == "" for r in result.rows)
    _same_as_direct(result.rows[-1], {"simulation.duration": 0.2, "payload.mass": 9.0},
                    "master-helper")
    client.wait_for_workers(2, timeout=60)  # the nanny restarts it for the next tests


def test_sigterm_mid_run_keeps_the_partial_results(tmp_path):
    out = tmp_path / "run"
    # The "euler" integrator at a 10 µs step: long enough to be interrupted mid-run.
    proc = _cli("run", "paper_planar", "--set", "simulation.dt=1e-5", "--set",
                "plant.pinocchio.integrator=euler", "--out", str(out),
                "--no-replay", "--no-plots")
    line, deadline = proc.stderr.readline(), time.monotonic() + 120
    while "%" not in line and time.monotonic() < deadline:
        line = proc.stderr.readline()
    assert "%" in line, "no progress line"
    proc.stderr.readline()  # let it pass 10 %
    proc.send_signal(signal.SIGTERM)
    stdout, stderr = proc.communicate(timeout=120)
    assert proc.returncode == 1, stderr  # as Ctrl-C, not 143 with nothing written
    assert "run stopped early: interrupted at t = " in stderr and "Traceback" not in stderr
    summary = json.loads((out / "summary.json").read_text())
    assert summary["complete"] is False
    meta, arrays = load_log(out / "log.npz")
    assert meta["complete"] is False and 0 < len(arrays["t"]) < 2000
    np.testing.assert_allclose(summary["duration_s"], len(arrays["t"]) * summary["control_dt_s"],
                               rtol=1e-12)

"""A sweep on a cluster started with Dask's own CLI (``dask scheduler``, ``dask
worker``): SIGTERM keeps the rows computed, and the same command resumes.

Apart from ``test_sweep.py`` so that the parallel suite (a file per worker) can
run the two side by side."""

from __future__ import annotations

import json
import os
import signal
import socket
import subprocess
import time

import pytest
from sweep_helpers import DASK
from sweep_helpers import cli as _cli
from sweep_helpers import same_as_direct as _same_as_direct

from masterhelper.app import sweep as sw

distributed = pytest.importorskip("distributed")


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _stop(proc: subprocess.Popen) -> None:
    if proc.poll() is None:
        proc.terminate()
        try:
            proc.wait(timeout=30)
        except subprocess.TimeoutExpired:
            os.killpg(proc.pid, signal.SIGKILL)  # its own session: the worker's nannies too
            proc.wait(timeout=30)


@pytest.fixture(scope="module")
def dask_cli_cluster(tmp_path_factory):
    """``dask scheduler`` and ``dask worker --nworkers 2`` on 127.0.0.1; stopped after."""
    port = _free_port()
    address = f"tcp://127.0.0.1:{port}"
    logs = tmp_path_factory.mktemp("dask-cli")
    procs, files = [], []
    try:
        files.append((logs / "scheduler.log").open("w"))
        procs.append(subprocess.Popen(
            [*DASK, "scheduler", "--host", "127.0.0.1", "--port", str(port), "--no-dashboard",
             "--dashboard-address", "127.0.0.1:0"],  # its HTTP health routes: loopback too
            stdout=subprocess.DEVNULL, stderr=files[-1], start_new_session=True))
        files.append((logs / "worker.log").open("w"))
        procs.append(subprocess.Popen(
            [*DASK, "worker", address, "--nworkers", "2", "--nthreads", "1", "--host",
             "127.0.0.1", "--no-dashboard", "--dashboard-address", "127.0.0.1:0",
             "--death-timeout", "60"],
            stdout=subprocess.DEVNULL, stderr=files[-1], start_new_session=True))
        with distributed.Client(address, timeout="60s") as c:
            c.wait_for_workers(2, timeout=120)
            yield address, c
    finally:
        for proc in reversed(procs):  # workers first, then the scheduler
            _stop(proc)
        for fh in files:
            fh.close()


def test_sweep_on_a_dask_cli_cluster_stops_on_sigterm_keeping_rows_and_resumes(
        dask_cli_cluster, tmp_path):
    address, c = dask_cli_cluster
    out = tmp_path / "sw"
    cmd = ("sweep", "paper_planar", "--grid", "payload.mass=2.0:12.0:6", "--set",
           "simulation.duration=0.3", "--allocator", "qp", "--scheduler", address,
           "--out", str(out))
    proc = _cli(*cmd)
    deadline = time.monotonic() + 120
    while not sw.read_results(out / "results.csv") and time.monotonic() < deadline:
        time.sleep(0.1)  # stderr is a pipe: no progress lines; the first row is the sign
    proc.send_signal(signal.SIGTERM)
    stdout, stderr = proc.communicate(timeout=120)
    assert proc.returncode == 1, stderr
    assert "sweep stopped early: interrupted" in stderr and "Traceback" not in stderr
    kept = sw.read_results(out / "results.csv")
    assert 1 <= len(kept) < 6 and all(r["complete"] == "true" for r in kept)
    assert json.loads((out / "sweep.json").read_text())["status"] == "interrupted"
    # The same command again computes only the missing points.
    proc = _cli(*cmd)
    stdout, stderr = proc.communicate(timeout=300)
    assert proc.returncode == 0, stderr
    assert f"6 of 6 points in {out}/ ({6 - len(kept)} computed now, {len(kept)} reused)" \
        in stdout
    assert "points (" not in stderr  # not a terminal: no line per point
    rows = sw.read_results(out / "results.csv")
    assert len(rows) == 6 and all(r["complete"] == "true" for r in rows)
    assert [r for r in rows if r in kept] == kept  # the kept rows as they were
    assert {r["worker"] for r in rows} <= set(c.scheduler_info()["workers"])
    _same_as_direct(rows[-1], {"simulation.duration": 0.3, "payload.mass": 12.0}, "qp")
    info = json.loads((out / "sweep.json").read_text())
    assert info["cluster"] == {"scheduler": address, "workers": 2}
    assert info["status"] == "complete" and info["command"].startswith(
        "masterhelper sweep paper_planar --grid payload.mass=2.0:12.0:6 --set ")
    assert (out / "sweep.png").is_file()



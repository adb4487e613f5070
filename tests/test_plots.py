"""masterhelper.app.plots: the figures of a run are written, atomically, and show data.

A short run of the paper's planar two-arm task (Gao & Cheng 1991, Section 6)
gives a real log; a synthetic six-arm log exercises the one-row-per-helper
layout of the helper figure.
"""

from pathlib import Path

import numpy as np
import pinocchio as pin
import pytest
from matplotlib.figure import Figure
from matplotlib.image import imread

from masterhelper.app.plots import write_plots
from masterhelper.control.cascade import MasterHelperController
from masterhelper.errors import ShapeError
from masterhelper.model.arm import Arm
from masterhelper.model.payload import Payload
from masterhelper.model.team import Team
from masterhelper.motion import Sinusoid, plan
from masterhelper.sim import ClosedChain, Log, Simulator

URDF_PATH = Path(__file__).resolve().parents[1] / "robots" / "planar3.urdf"
GRAVITY = (0.0, -9.81, 0.0)  # [m/s^2], the paper's vertical plane
CONTROL_DT = 1e-3  # [s]
DURATION = 0.5  # [s], of the paper's 2 s: the master's joint 3 is at its limit from t = 0

FILES = ["master_torques.png", "helper_torques.png", "tracking.png", "loads.png"]
PNG_MAGIC = b"\x89PNG\r\n\x1a\n"
MIN_BYTES = 10_000
MIN_INK = 0.03  # fraction of pixels that are not white
MIN_STD = 0.05  # pixel standard deviation, intensities in [0, 1]
C0 = np.array([0x1F, 0x77, 0xB4]) / 255  # matplotlib's first colour: the applied torque


def paper_team(m: int = 2) -> Team:
    """The paper's planar team; with m > 2, extra unlimited helpers around the object."""
    master = Arm.from_urdf(URDF_PATH, tool_frame="tool", name="master", planar=True,
                           gravity=GRAVITY, torque_limit=[350, 300, 150],
                           limit_coordinates="absolute", ik_seed=[1.2, -1.8, 0.6])
    helper = Arm.from_urdf(URDF_PATH, tool_frame="tool", name="helper", planar=True,
                           gravity=GRAVITY, torque_limit=None,
                           base_placement=pin.SE3(pin.utils.rotate("z", np.pi),
                                                  np.array([3.4, 0.0, 0.0])),
                           ik_seed=[-1.2, 1.8, -0.6])
    arms = [master, helper]
    grasps = [pin.SE3(np.eye(3), np.array([-0.5, 0.0, 0.0])),
              pin.SE3(pin.utils.rotate("z", np.pi), np.array([0.5, 0.0, 0.0]))]
    for i in range(2, m):
        arms.append(Arm.from_urdf(URDF_PATH, tool_frame="tool", name=f"helper{i}", planar=True,
                                  gravity=GRAVITY, torque_limit=[350, 300, 150] if i % 2 else None,
                                  base_placement=pin.SE3(np.eye(3), np.array([1.7, -2.0, 0.0]))))
        grasps.append(pin.SE3(pin.utils.rotate("z", -np.pi / 2), np.array([0.0, 0.0, 0.0])))
    box = Payload(30.0, np.diag([1.0, 1.0, 2.5]), {"type": "box", "size": [1.0, 0.1, 0.1]})
    return Team(arms, box, grasps)


@pytest.fixture(scope="module")
def paper_run() -> tuple[Log, Team]:
    team = paper_team()
    motion = Sinusoid(pin.SE3(np.eye(3), np.array([1.7, 0.5, 0.0])), [0.5, 0.5, 0.0],
                      np.pi / 2, 1.0, 2.0)
    ref = plan(team, motion, np.arange(0.0, DURATION, CONTROL_DT))
    controller = MasterHelperController(team, 100.0, 20.0, allocator="master-helper")
    log = Simulator(ClosedChain(team), controller, CONTROL_DT, CONTROL_DT).run(ref)
    assert log.complete, log.stop_reason
    return log, team


def synthetic_log(team: Team, n_steps: int = 300, seed: int = 0) -> Log:
    """A log with smooth made-up torques; helpers get some help, limits bite."""
    rng = np.random.default_rng(seed)
    t = np.arange(n_steps) * CONTROL_DT

    def waves(n):
        amp, freq, phase = rng.uniform([50.0, 0.5, 0.0], [300.0, 3.0, 6.0], (n, 3)).T
        return amp * np.sin(2 * np.pi * freq * t[:, None] + phase)

    required = [waves(a.nv) for a in team.arms]
    zero_payload = [r - 0.3 * waves(a.nv) for r, a in zip(required, team.arms)]
    limits = [np.inf if a.torque_limit is None else a.torque_limit for a in team.arms]
    tau = [np.clip(r, -lim, lim) for r, lim in zip(required, limits)]
    zeros = [np.zeros((n_steps, a.nv)) for a in team.arms]
    error = 1e-5 * (1.0 + np.sin(5.0 * t) ** 2)
    error[0] = 0.0  # a log axis must survive exact zeros
    return Log(t=t, q=zeros, v=zeros, q_d=zeros, tau=tau, required=required,
               zero_payload=zero_payload, deficit=[r - x for r, x in zip(required, tau)],
               tau_limited=tau, required_limited=required,
               saturated=[r != x for r, x in zip(required, tau)], position_error=error,
               orientation_error=2 * error, residual_position=np.full(n_steps, 1e-7),
               residual_orientation=np.zeros(n_steps), wrenches=np.zeros((n_steps, team.m, 3)),
               force_imbalance=100 + t, torque_imbalance=10 + t, unmet=np.zeros(n_steps),
               object_poses=np.tile(np.eye(4), (n_steps, 1, 1)))


def check_figures(paths: list[Path], folder: Path, names: list[str]) -> dict[str, np.ndarray]:
    """Every file exists, is a PNG with content; nothing else is left in the folder."""
    assert [p.name for p in paths] == names
    assert sorted(p.name for p in folder.iterdir()) == sorted(names)  # no temporary files
    images = {}
    for path in paths:
        assert path.parent == folder
        data = path.read_bytes()
        assert data[:8] == PNG_MAGIC, path.name
        assert len(data) > MIN_BYTES, (path.name, len(data))
        rgb = imread(path)[..., :3]
        ink = np.mean(rgb.min(axis=-1) < 0.95)
        assert ink > MIN_INK, (path.name, ink)
        assert rgb.std() > MIN_STD, (path.name, rgb.std())
        images[path.name] = rgb
    return images


def colour_pixels(rgb: np.ndarray, colour: np.ndarray, tol: float = 0.06) -> int:
    return int(np.sum(np.abs(rgb - colour).max(axis=-1) < tol))


def test_paper_run_figures(paper_run, tmp_path):
    log, team = paper_run
    folder = tmp_path / "not" / "yet"
    write_plots(log, team, folder, title="a first run")
    paths = write_plots(log, team, folder, title="paper — master-helper")  # replaces them
    images = check_figures(paths, folder, FILES)
    # The data lines are drawn, not only the axes: the applied torque's colour.
    for name in ("master_torques.png", "helper_torques.png", "tracking.png"):
        assert colour_pixels(images[name], C0) > 500, name


def test_six_arm_team_rows_layout(tmp_path):
    team = paper_team(6)
    log = synthetic_log(team)
    paths = write_plots(log, team, tmp_path, title="six arms")
    images = check_figures(paths, tmp_path, FILES)
    height, width, _ = images["helper_torques.png"].shape
    assert height > 5 * 150, height  # one readable row per helper (5 helpers)


def test_single_arm_has_no_helper_figure(tmp_path):
    team = paper_team()
    one = Team([team.arms[0]], team.payload, [team.grasps[0]])
    full = synthetic_log(team)
    log = synthetic_log(one)
    log.wrenches = full.wrenches[:, :1]
    paths = write_plots(log, one, tmp_path)
    check_figures(paths, tmp_path, ["master_torques.png", "tracking.png", "loads.png"])


def test_log_of_another_team_is_refused(tmp_path):
    log = synthetic_log(paper_team(2))
    with pytest.raises(ShapeError):
        write_plots(log, paper_team(3), tmp_path)


def test_failed_write_leaves_no_file(paper_run, tmp_path, monkeypatch):
    log, team = paper_run

    def broken(self, fh, **kwargs):
        fh.write(b"partial")
        raise OSError("disk full")

    monkeypatch.setattr(Figure, "savefig", broken)
    with pytest.raises(OSError, match="disk full"):
        write_plots(log, team, tmp_path)
    assert list(tmp_path.iterdir()) == []

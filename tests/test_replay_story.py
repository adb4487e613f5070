"""Tests of the replay's story (issue #21) on ur5_pair_box.

One short run is shared by the module (``payload.mass = 11`` kg: the master's
wrist_1 joint is clipped from the start until about 1.7 s, then nothing is
clipped; the bundled 12 kg clips it throughout). The instants are read from
the log, not fixed: A, a drawn frame where the log marks the master's wrist
clipped and a wrench handed on; B, one where nothing is clipped and nothing
handed on.

What is checked:

* the page's data equals the log: clipped intervals are exactly the steps the
  log marks saturated, the hand-on intervals exactly its non-zero handed-on
  rows; the page is self-contained and within 5 MB;
* in headless Chromium (skipped without it): at A the clipped colour covers
  pixels of the master's wrist link and the hand-on arrow is there, pointing
  (on screen) within 10 degrees of the logged force projected by the page's
  camera; at B neither colour is anywhere; ``page.html#t=A`` and
  ``masterhelper replay DIR --at A --png`` give the same pixels, A and B differ;
* bad ``--at`` and a folder without a log: one line, exit 2;
* ``compare --replay`` writes a side-by-side page of two runs on one timeline,
  and a MuJoCo run's page carries its tool-grasp gaps.
"""

from __future__ import annotations

import base64
import json
import re
import threading
from pathlib import Path

import numpy as np
import pinocchio as pin
import pytest

from masterhelper.app.replay_scene import CAMERA_FOV_DEG, project
from masterhelper.app.replay_story import CLIPPED_COLOR, HANDON_FORCE_COLOR
from masterhelper.app.scenario import load
from masterhelper.cli import main

import browser

ROOT = Path(__file__).resolve().parents[1]
SCENARIO = ROOT / "scenarios" / "ur5_pair_box.toml"
SETTINGS = ["--set", "payload.mass=11.0"]
MAX_BYTES = 5 * 1024 * 1024
WRIST = 3  # the master's wrist_1 joint (v index), the one that clips


# --------------------------------------------------------------------------- fixtures
@pytest.fixture(scope="module")
def box_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("ur5_box") / "run"
    assert main(["run", str(SCENARIO), *SETTINGS, "--out", str(out), "--no-plots",
                 "--quiet"]) == 0
    with np.load(out / "log.npz") as data:
        log = {k: data[k] for k in data.files}
    return out, log


def page_data(page: Path) -> dict:
    text = page.read_text(encoding="utf-8")
    match = re.search(r'<script type="application/json" id="masterhelper-replay">(.*?)</script>',
                      text, flags=re.DOTALL)
    assert match, "no story data in the page"
    return json.loads(match.group(1).replace("<\\/", "</"))


def page_commands(page: Path) -> list[dict]:
    import umsgpack

    blobs = re.findall(r'fetch\("data:application/octet-binary;base64,([A-Za-z0-9+/=]+)"\)',
                       page.read_text(encoding="utf-8"))
    return [umsgpack.unpackb(base64.b64decode(b)) for b in blobs]


@pytest.fixture(scope="module")
def instants(box_run):
    """(A, B): animation times [s] half a control step after two drawn frames."""
    out, log = box_run
    data = page_data(out / "replay.html")
    t, dt = log["t"], float(log["t"][1] - log["t"][0])
    frames = np.array(data["frames"])
    rows = np.searchsorted(t - t[0], frames - 1e-9)  # the log row each frame shows
    sat = log["left/saturated"]
    any_sat = sat.any(axis=1) | log["right/saturated"].any(axis=1)
    handed = np.linalg.norm(log["left/handed_on"], axis=1) > 0
    clipped = [k for k in rows[1:-1] if sat[k, WRIST] and handed[k]]
    free = [k for k in rows[1:-1] if not any_sat[k] and not handed[k]]
    assert clipped and free, "the run needs a clipped and an unclipped instant"
    a, b = clipped[len(clipped) // 2], free[len(free) // 2]
    return {"A": (float(t[a] - t[0] + dt / 2), int(a)), "B": (float(t[b] - t[0] + dt / 2), int(b))}


def _camera(page: Path) -> dict:
    """The camera the page sets: eye and target in the world (meshcat's commands)."""
    shift = offset = None
    for c in page_commands(page):
        if c["type"] == "set_transform" and c["path"] == "/meshcat/replay":
            shift = np.array(c["matrix"]).reshape(4, 4).T[:3, 3]
        if c["type"] == "set_property" and c["path"] == "/Cameras/default/rotated/<object>":
            dx, dz, mdy = c["value"]
            offset = np.array([dx, -mdy, dz])
    center = -shift
    return {"eye": center + offset, "target": center, "up": [0, 0, 1.0],
            "fov_deg": CAMERA_FOV_DEG}


@pytest.fixture(scope="module")
def shots(box_run, instants, tmp_path_factory):
    """Screenshots of replay.html#t=A and #t=B, and the CLI's --png still at A, in parallel."""
    if browser.chromium() is None:
        pytest.skip("chromium is not installed (apt-get install chromium fonts-dejavu-core)")
    out, _ = box_run
    folder = tmp_path_factory.mktemp("shots")
    still = folder / "still_A.png"
    codes = []
    worker = threading.Thread(target=lambda: codes.append(main(
        ["replay", str(out), "--at", f"{instants['A'][0]:.6g}", "--png", str(still)])))
    worker.start()
    pngs = browser.screenshots(out / "replay.html", [instants["A"][0], instants["B"][0]],
                               folder, inject=False)
    worker.join()
    assert codes == [0]
    return {"A": browser.read_rgb(pngs[0]), "B": browser.read_rgb(pngs[1]),
            "still": browser.read_rgb(still)}


# --------------------------------------------------------------------------- the data
def test_page_data_follows_the_log_exactly(box_run):
    out, log = box_run
    page = out / "replay.html"
    assert page.stat().st_size <= MAX_BYTES
    text = page.read_text(encoding="utf-8")
    assert not re.search(r"<script[^>]*\bsrc\s*=", text, flags=re.IGNORECASE)
    data = page_data(page)
    (run,) = data["runs"]
    assert (run["allocator"], run["plant"]) == ("master-helper", "pinocchio")
    t = log["t"] - log["t"][0]
    step = np.arange(t.size)

    def steps_of(intervals):  # the log rows an interval list covers
        inside = np.zeros(t.size, bool)
        for a, b in intervals:
            inside |= (t >= a - 1e-9) & (t < b - 1e-9)
        return step[inside]

    for i, name in enumerate(("left", "right")):
        sat = log[f"{name}/saturated"]
        for j in range(sat.shape[1]):
            np.testing.assert_array_equal(steps_of(run["arms"][i]["sat"][j]),
                                          step[sat[:, j]])
    (handon,) = run["handon"]
    np.testing.assert_array_equal(steps_of(handon["on"]),
                                  step[np.linalg.norm(log["left/handed_on"], axis=1) > 0])
    assert run["arms"][0]["sat"][WRIST] and any(
        not s for s in run["arms"][0]["sat"])  # clipped for a while, other joints never


def test_bad_at_and_missing_log_are_one_line_exit_2(box_run, tmp_path, capsys):
    out, log = box_run
    duration = float(log["t"][-1] - log["t"][0])
    for at in ("-0.5", f"{duration + 1:g}", "abc", "nan"):
        assert main(["replay", str(out), "--at", at, "--png", str(tmp_path / "x.png")]) == 2
        err = capsys.readouterr().err
        assert err.count("\n") == 1 and "--at" in err, err
    empty = tmp_path / "empty"
    empty.mkdir()
    assert main(["replay", str(empty), "--at", "0.1"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "log.npz" in err, err
    assert not (tmp_path / "x.png").exists()


# --------------------------------------------------------------------------- in a browser
def _mask(rgb: np.ndarray, color, tol: float = 0.04) -> np.ndarray:
    pixels = rgb.astype(float)
    target = np.array([round(255 * c) for c in color], dtype=float)
    lit = pixels.sum(axis=2) > 60
    chroma = pixels / np.maximum(pixels.sum(axis=2, keepdims=True), 1.0)
    return lit & (np.abs(chroma - target / target.sum()).max(axis=2) < tol)


def test_clipped_link_has_the_clipped_colour_only_while_clipped(box_run, instants, shots):
    out, log = box_run
    sc = load(SCENARIO, {"payload.mass": 11.0})
    master = sc.team.arms[0]
    k = instants["A"][1]
    data = master.model.createData()
    pin.forwardKinematics(master.model, data, log["left/q"][k])
    joint = next(j for j in range(1, master.model.njoints)
                 if master.model.joints[j].idx_v == WRIST)
    # the wrist link's frame, and its child's (the link lies between them)
    ends = np.array([data.oMi[joint].translation, data.oMi[joint + 1].translation])
    view = _camera(out / "replay.html")
    px = project(ends, view, (1024, 768))
    red = _mask(shots["A"], CLIPPED_COLOR)
    rows, cols = np.nonzero(red)
    near = np.min(np.linalg.norm(np.stack([cols, rows], 1)[:, None] - px[None], axis=2), 1)
    overlay = (rows < 300) & (cols < 360) | (rows > 640)  # the legend, bars and timeline
    on_link = (near < 45) & ~overlay
    assert on_link.sum() > 150, f"{on_link.sum()} clipped-colour pixels at the wrist {px}"
    red_b = _mask(shots["B"], CLIPPED_COLOR)
    rb, cb = np.nonzero(red_b)
    assert not np.any(~((rb < 300) & (cb < 360) | (rb > 640))), "clipped colour at B"


def test_hand_on_arrow_is_there_exactly_when_handed_on_and_points_along_it(
        box_run, instants, shots):
    out, log = box_run
    sc = load(SCENARIO, {"payload.mass": 11.0})
    helper = sc.team.arms[1]
    k = instants["A"][1]
    tool = helper.tool_placement(log["right/q"][k])
    force = tool.rotation @ log["left/handed_on"][k][:3]  # at the helper's tool, world
    assert np.linalg.norm(force) > 0
    view = _camera(out / "replay.html")
    tail, tip = project(np.array([tool.translation,
                                  tool.translation + 0.2 * force / np.linalg.norm(force)]),
                        view, (1024, 768))
    expected = (tip - tail) / np.linalg.norm(tip - tail)
    orange = _mask(shots["A"], HANDON_FORCE_COLOR)
    orange[:300, :360] = False  # the legend's swatch
    rows, cols = np.nonzero(orange)
    assert rows.size > 150, f"{rows.size} arrow pixels"
    seen = np.array([cols.mean(), rows.mean()]) - tail
    angle = np.degrees(np.arccos(np.clip(seen @ expected / np.linalg.norm(seen), -1, 1)))
    assert angle < 10.0, f"arrow on screen {angle:.1f} deg off the logged force"
    orange_b = _mask(shots["B"], HANDON_FORCE_COLOR)
    orange_b[:300, :360] = False
    assert orange_b.sum() == 0, "a hand-on arrow where nothing is handed on"


def test_link_and_png_give_the_same_pixels(shots):
    assert np.array_equal(shots["A"], shots["still"])
    changed = np.abs(shots["A"].astype(int) - shots["B"].astype(int)).max(axis=2) > 24
    assert changed.mean() > 0.005


# --------------------------------------------------------------------------- every plant
def test_compare_writes_two_runs_on_one_timeline(tmp_path):
    out = tmp_path / "cmp"
    assert main(["compare", str(SCENARIO), "--set", "trajectory.duration=0.2", "--out",
                 str(out), "--quiet", "--replay", "master-helper,master-only"]) == 0
    data = page_data(out / "compare_replay.html")
    assert [r["allocator"] for r in data["runs"]] == ["master-helper", "master-only"]
    assert data["runs"][0]["handon"][0]["any"] and not data["runs"][1]["handon"][0]["any"]
    groups = {c["path"] for c in page_commands(out / "compare_replay.html")
              if c["type"] == "set_transform"}
    assert {"/meshcat/replay/run0", "/meshcat/replay/run1"} <= groups


def test_mujoco_run_page_shows_its_weld_gap(tmp_path):
    pytest.importorskip("mujoco")
    out = tmp_path / "mj"
    assert main(["run", str(SCENARIO), "--set", "plant.engine=mujoco", "--set",
                 "trajectory.duration=0.2", "--out", str(out), "--no-plots", "--quiet"]) in (0, 1)
    (run,) = page_data(out / "replay.html")["runs"]
    assert run["plant"] == "mujoco"
    gaps = np.linalg.norm(np.array(run["gaps"], dtype=float), axis=2)
    with np.load(out / "log.npz") as log:
        residual = log["residual_position"]
    assert gaps.max() > 0 and residual.max() > 0
    assert gaps.max() == pytest.approx(residual.max(), rel=0.5)

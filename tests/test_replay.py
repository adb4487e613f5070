"""Tests of masterhelper.replay: the replay page and the live server.

The scenes are (a) two UR5s facing each other 1.2 m apart, moving along a
short sinusoidal joint motion sampled at 1 kHz, with a box between their
tools, and (b) if ``robots/planar3.urdf`` exists, two of the paper's planar
arms (boxes, cylinders and spheres in URDF) with bases 3.4 m apart.

What is checked:

* the page is written atomically (no temporary file left), is
  self-contained (no ``<script src=...>``, no ``http(s)://`` outside the
  inline scripts), stays under 10 MB for a 10 s run and grows linearly with
  the duration;
* its meshcat commands, decoded from the page, hold one object per geometry,
  one animation clip per moving one, keys at real time thinned to ~30 fps,
  and the payload's track equals the given placements;
* bad inputs raise ShapeError / InvalidValue with one-line messages;
* in headless Chromium (skipped if ``chromium`` is not installed), the page
  paused at two times shows the arms in their colours and the payload in its
  colour, and the two pictures differ where the payload moved (see
  ``tests/browser.py``); the screenshots land in the test's tmp folder;
* :func:`play_live` serves the scene on 127.0.0.1 only and
  :func:`stop_live` frees the ports.
"""

from __future__ import annotations

import base64
import re
import urllib.request
from pathlib import Path

import numpy as np
import pinocchio as pin
import pytest

from masterhelper.app import replay
from masterhelper.app.replay import (
    ARM_COLORS,
    DEFAULT_FPS,
    PAYLOAD_COLOR,
    REPETITIONS,
    play_live,
    stop_live,
    write_replay_html,
)
from masterhelper.errors import InvalidValue, ShapeError
from masterhelper.model.arm import Arm

import browser

PLANAR_URDF = Path(__file__).resolve().parents[1] / "robots" / "planar3.urdf"
BOX = {"type": "box", "size": [0.34, 0.12, 0.12]}  # spans the gap between the tools
MAX_BYTES = 10 * 1024 * 1024


# --------------------------------------------------------------------------- scenes
def _between_tools(arms, configurations):
    """Object placements, shape (N, 4, 4): midway between the first two tools."""
    n = configurations[0].shape[0]
    out = np.empty((n, 4, 4))
    for k in range(n):
        a = arms[0].tool_placement(configurations[0][k]).translation
        b = arms[1].tool_placement(configurations[1][k]).translation
        rotation = pin.Quaternion.FromTwoVectors(np.array([1.0, 0, 0]), b - a).toRotationMatrix()
        out[k] = pin.SE3(rotation, 0.5 * (a + b)).homogeneous
    return out


def _follow(arm, tool_targets, q):
    """Joint configurations (N, nq) that put the tool on each target (damped Gauss-Newton)."""
    out = np.empty((len(tool_targets), arm.nq))
    for k, target in enumerate(tool_targets):
        for _ in range(10):
            error = pin.log6(arm.tool_placement(q).actInv(target)).vector  # LOCAL
            if np.linalg.norm(error) < 1e-9:
                break
            J = arm.tool_jacobian(q)
            q = pin.integrate(arm.model, q, J.T @ np.linalg.solve(J @ J.T + 1e-9 * np.eye(6),
                                                                   error))
        out[k] = q
    return out


@pytest.fixture(scope="module")
def ur5_arms():
    left = Arm.from_robot_data("ur5", tool_frame="tool0", name="left",
                               base_placement=pin.SE3(np.eye(3), np.array([-0.6, 0.0, 0.0])))
    right = Arm.from_robot_data("ur5", tool_frame="tool0", name="right",
                                base_placement=pin.SE3(pin.rpy.rpyToMatrix(0, 0, np.pi),
                                                       np.array([0.6, 0.0, 0.0])))
    return [left, right]


def ur5_run(arms, duration, rate=1000.0):
    """The two UR5s carry the box along a sway: times (N,), [(N, 6)] * 2, (N, 4, 4).

    The object sways sideways, bobs and yaws; each tool keeps its grasp (the
    tools' placements at ``q0``, 0.42 m ahead of each base and 0.35 m up,
    facing each other).
    """
    times = np.arange(0.0, duration, 1.0 / rate)
    q0 = np.array([-0.329, -1.73, 1.894, -0.164, 1.242, 0.0])
    start = pin.SE3(np.eye(3), np.array([0.0, 0.0, 0.35]))
    grasps = [start.actInv(arm.tool_placement(q0)) for arm in arms]
    phase = np.pi * times  # a 2 s period
    objects = [pin.SE3(pin.rpy.rpyToMatrix(0.0, 0.0, 0.25 * np.sin(p)),
                       np.array([0.0, 0.12 * np.sin(p), 0.35 + 0.08 * np.sin(2 * p)]))
               for p in phase]
    configurations = [_follow(arm, [M * grasp for M in objects], q0.copy())
                      for arm, grasp in zip(arms, grasps, strict=True)]
    return times, configurations, np.array([M.homogeneous for M in objects])


@pytest.fixture(scope="module")
def ur5_page(ur5_arms, tmp_path_factory):
    run = ur5_run(ur5_arms, 2.5)
    path = tmp_path_factory.mktemp("ur5") / "replay.html"
    return write_replay_html(path, ur5_arms, BOX, *run, title="two UR5s"), run


@pytest.fixture(scope="module")
def planar_page(tmp_path_factory):
    """The paper's Section 6 set-up: bases 3.4 m apart, a 1 m object held at its ends."""
    if not PLANAR_URDF.is_file():
        pytest.skip(f"{PLANAR_URDF} not there (yet)")
    gravity = (0.0, -9.81, 0.0)
    master = Arm.from_urdf(PLANAR_URDF, tool_frame="tool", planar=True, name="master",
                           gravity=gravity)
    helper = Arm.from_urdf(PLANAR_URDF, tool_frame="tool", planar=True, name="helper",
                           gravity=gravity,
                           base_placement=pin.SE3(np.eye(3), np.array([3.4, 0.0, 0.0])))
    times = np.linspace(0.0, 2.0, 401)
    wave = 0.2 * np.sin(np.pi * (times - 1.0) / 2.0)
    objects = [pin.SE3(np.eye(3), np.array([1.7 + w, 0.3 + w, 0.0])) for w in wave]
    grasps = [pin.SE3(np.eye(3), np.array([-0.5, 0.0, 0.0])),  # link 3 along +x
              pin.SE3(pin.rpy.rpyToMatrix(0.0, 0.0, np.pi), np.array([0.5, 0.0, 0.0]))]
    seeds = [np.array([0.9, -1.4, 0.5]), np.array([np.pi - 0.9, 1.4, -0.5])]  # elbows up
    configurations = [_follow(arm, [M * grasp for M in objects], seed)
                      for arm, grasp, seed in zip([master, helper], grasps, seeds, strict=True)]
    placements = np.array([M.homogeneous for M in objects])
    path = tmp_path_factory.mktemp("planar") / "replay.html"
    shape = {"type": "box", "size": [1.0, 0.15, 0.1]}
    return write_replay_html(path, [master, helper], shape, times, configurations, placements)


def page_commands(page: Path) -> list[dict]:
    """The meshcat commands inlined in a static page, decoded from msgpack."""
    import umsgpack

    text = page.read_text(encoding="utf-8")
    blobs = re.findall(r'fetch\("data:application/octet-binary;base64,([A-Za-z0-9+/=]+)"\)',
                       text)
    return [umsgpack.unpackb(base64.b64decode(blob)) for blob in blobs]


# --------------------------------------------------------------------------- the page
def test_page_is_written_atomically_and_self_contained(ur5_page):
    page, _ = ur5_page
    assert page.is_file()
    assert [p.name for p in page.parent.iterdir()] == ["replay.html"]  # no temporary left
    text = page.read_text(encoding="utf-8")
    assert "<title>two UR5s</title>" in text
    assert not re.search(r"<script[^>]*\bsrc\s*=", text, flags=re.IGNORECASE)
    outside_scripts = re.sub(r"<script\b[^>]*>.*?</script>", "", text,
                             flags=re.DOTALL | re.IGNORECASE)
    assert not re.search(r"https?://", outside_scripts)
    assert not re.search(r"""(src|href)\s*=\s*["']?https?:""", text, flags=re.IGNORECASE)


def test_page_holds_every_geometry_and_a_real_time_animation(ur5_page, ur5_arms):
    page, (times, _, placements) = ur5_page
    commands = page_commands(page)
    objects = {c["path"] for c in commands if c["type"] == "set_object"}
    for arm in ur5_arms:
        for geom in arm.visual_model.geometryObjects:
            assert f"/meshcat/replay/{arm.name}/{geom.name}" in objects
    assert "/meshcat/replay/payload" in objects
    assert "/Grid" in objects

    (animation,) = [c for c in commands if c["type"] == "set_animation"]
    assert animation["options"] == {"play": True, "repetitions": REPETITIONS}
    clips = {a["path"]: a["clip"] for a in animation["animations"]}
    moving = sum(g.parentJoint != 0 for arm in ur5_arms for g in arm.visual_model.geometryObjects)
    assert len(clips) == moving + 1  # fixed bases are placed once, not animated

    clip = clips["/meshcat/replay/payload"]
    tracks = {t["name"]: t["keys"] for t in clip["tracks"]}
    key_times = np.array([k["time"] for k in tracks[".position"]]) / clip["fps"]
    assert clip["fps"] == DEFAULT_FPS
    assert key_times[0] == 0.0
    np.testing.assert_allclose(key_times[-1], times[-1] - times[0], atol=1e-9)
    assert np.all(np.diff(key_times) <= 1.0 / DEFAULT_FPS + 1e-3)  # real time, ~30 fps
    assert len(key_times) == pytest.approx((times[-1] - times[0]) * DEFAULT_FPS, abs=2)
    samples = np.searchsorted(times, key_times + times[0] - 1e-9)
    np.testing.assert_allclose(key_times, times[samples] - times[0], atol=1e-9)
    positions = np.array([k["value"] for k in tracks[".position"]])
    np.testing.assert_allclose(positions, placements[samples, :3, 3], atol=1e-12)
    quaternions = np.array([k["value"] for k in tracks[".quaternion"]])  # x, y, z, w
    rotations = [pin.Quaternion(q[3], *q[:3]).toRotationMatrix() for q in quaternions]
    np.testing.assert_allclose(rotations, placements[samples, :3, :3], atol=1e-9)


def test_size_is_small_and_grows_linearly(ur5_arms, tmp_path):
    sizes = {}
    for duration in (1.0, 2.0, 3.0, 10.0):
        path = write_replay_html(tmp_path / f"{duration:g}s.html", ur5_arms, BOX,
                                 *ur5_run(ur5_arms, duration, rate=100.0))
        sizes[duration] = path.stat().st_size
    assert sizes[10.0] <= MAX_BYTES
    per_second = [sizes[2.0] - sizes[1.0], sizes[3.0] - sizes[2.0]]
    assert per_second[0] > 0
    np.testing.assert_allclose(per_second[1], per_second[0], rtol=0.1)
    np.testing.assert_allclose(sizes[10.0], sizes[3.0] + 7 * np.mean(per_second), rtol=0.02)


@pytest.mark.parametrize("shape, geometry", [
    ({"type": "cylinder", "radius": 0.05, "length": 0.4}, "CylinderGeometry"),
    ({"type": "sphere", "radius": 0.1, "color": [0.2, 0.8, 0.2]}, "SphereGeometry"),
])
def test_other_payload_shapes(ur5_arms, tmp_path, shape, geometry):
    times, configurations, placements = ur5_run(ur5_arms, 0.2, rate=100.0)
    page = write_replay_html(tmp_path / "replay.html", ur5_arms, shape, times, configurations,
                             placements)
    (payload,) = [c for c in page_commands(page)
                  if c["type"] == "set_object" and c["path"] == "/meshcat/replay/payload"]
    assert payload["object"]["geometries"][0]["type"] == geometry
    if "color" in shape:
        r, g, b = (round(255 * c) for c in shape["color"])
        assert payload["object"]["materials"][0]["color"] == (r << 16) + (g << 8) + b


def test_arm_without_visuals_is_drawn_as_a_skeleton(tmp_path):
    arm = Arm.from_robot_data("ur5", tool_frame="tool0", name="bare", with_visuals=False)
    q = pin.neutral(arm.model)[None, :]
    page = write_replay_html(tmp_path / "replay.html", [arm], {"type": "sphere", "radius": 0.05},
                             np.zeros(1), [q], arm.tool_placement(q[0]).homogeneous[None])
    paths = [c["path"] for c in page_commands(page) if c["type"] == "set_object"]
    assert sum(p.startswith("/meshcat/replay/bare/skeleton_") for p in paths) >= arm.model.njoints


# --------------------------------------------------------------------------- bad input
def _bad_inputs(arms):
    times, configurations, placements = ur5_run(arms, 0.1, rate=100.0)
    bent = placements.copy()
    bent[3, :3, :3] *= 2.0
    return {
        "short times": (ShapeError, {"times": times[:-1]}),
        "times not increasing": (InvalidValue, {"times": times[::-1].copy()}),
        "one arm missing": (ShapeError, {"arm_configurations": configurations[:1]}),
        "wrong nq": (ShapeError,
                     {"arm_configurations": [configurations[0][:, :5], configurations[1]]}),
        "placements shape": (ShapeError, {"payload_placements": placements[:, :3]}),
        "not rigid": (InvalidValue, {"payload_placements": bent}),
        "unknown shape": (InvalidValue, {"payload_shape": {"type": "cone", "radius": 1}}),
        "missing size": (InvalidValue, {"payload_shape": {"type": "box"}}),
        "size of 2": (ShapeError, {"payload_shape": {"type": "box", "size": [1, 2]}}),
        "negative radius": (InvalidValue, {"payload_shape": {"type": "sphere", "radius": -1}}),
        "fps 0": (InvalidValue, {"fps": 0}),
    }, {"times": times, "arm_configurations": configurations,
        "payload_placements": placements, "payload_shape": BOX}


BAD_CASES = ["short times", "times not increasing", "one arm missing", "wrong nq",
             "placements shape", "not rigid", "unknown shape", "missing size", "size of 2",
             "negative radius", "fps 0"]


@pytest.mark.parametrize("case", BAD_CASES)
def test_bad_input_is_a_named_one_line_error(ur5_arms, tmp_path, case):
    cases, good = _bad_inputs(ur5_arms)
    error, change = cases[case]
    arguments = {**good, **change}
    fps = arguments.pop("fps", None)
    with pytest.raises(error) as info:
        write_replay_html(tmp_path / "replay.html", ur5_arms, fps=fps, **arguments)
    assert "\n" not in str(info.value)
    assert not (tmp_path / "replay.html").exists()


# --------------------------------------------------------------------------- in a browser
def _needs_chromium():
    if browser.chromium() is None:
        pytest.skip("chromium is not installed (apt-get install chromium fonts-dejavu-core)")


def _rgb255(rgba):
    return np.array([round(255 * c) for c in rgba[:3]])


def _hue_mask(rgb: np.ndarray, color) -> np.ndarray:
    """Pixels whose chromaticity (colour / brightness) is near ``color``'s, shape (H, W)."""
    pixels = rgb.astype(float)
    target = _rgb255(color).astype(float)
    lit = pixels.sum(axis=2) > 60  # too dark to tell a hue
    chroma = pixels / np.maximum(pixels.sum(axis=2, keepdims=True), 1.0)
    return lit & (np.abs(chroma - target / target.sum()).max(axis=2) < 0.04)


def _background_fraction(rgb: np.ndarray) -> float:
    """Fraction of pixels that differ from the most common colour (the background)."""
    flat = rgb.reshape(-1, 3)
    values, counts = np.unique(flat, axis=0, return_counts=True)
    background = values[np.argmax(counts)].astype(int)
    return float(np.mean(np.abs(flat.astype(int) - background).max(axis=1) > 24))


def _shots(page: Path, times, out_dir: Path) -> list[np.ndarray]:
    pictures = []
    for png in browser.screenshots(page, times, out_dir):
        rgb = browser.read_rgb(png)
        assert rgb.shape == (768, 1024, 3)
        assert browser.seeked(rgb), f"{png}: the seek script did not run"
        pictures.append(browser.without_mark(rgb))
    return pictures


def _centroid(mask: np.ndarray) -> np.ndarray:
    rows, cols = np.nonzero(mask)
    return np.array([rows.mean(), cols.mean()])


def test_ur5_replay_in_chromium(ur5_page, tmp_path):
    _needs_chromium()
    page, _ = ur5_page
    first, second = _shots(page, [0.3, 1.5], tmp_path)
    for rgb in (first, second):
        assert _background_fraction(rgb) > 0.05  # the scene covers a good part of the window
        assert _hue_mask(rgb, PAYLOAD_COLOR).sum() > 1500  # the payload
        assert _hue_mask(rgb, ARM_COLORS[0]).sum() > 4000  # arm "left", lit (not black)
        assert _hue_mask(rgb, ARM_COLORS[1]).sum() > 4000  # arm "right"
    moved = np.linalg.norm(_centroid(_hue_mask(first, PAYLOAD_COLOR))
                           - _centroid(_hue_mask(second, PAYLOAD_COLOR)))
    assert moved > 10.0  # [px]
    assert np.mean(np.abs(first.astype(int) - second.astype(int)).max(axis=2) > 24) > 0.01


def test_planar_replay_in_chromium(planar_page, tmp_path):
    _needs_chromium()
    first, second = _shots(planar_page, [0.0, 1.0], tmp_path)
    for rgb in (first, second):
        assert _background_fraction(rgb) > 0.05
        assert _hue_mask(rgb, PAYLOAD_COLOR).sum() > 1500
    moved = np.linalg.norm(_centroid(_hue_mask(first, PAYLOAD_COLOR))
                           - _centroid(_hue_mask(second, PAYLOAD_COLOR)))
    assert moved > 10.0


# --------------------------------------------------------------------------- live
def _listening_addresses(port: int) -> list[str]:
    """Local IPv4/IPv6 addresses (hex, as in /proc/net/tcp*) listening on ``port``."""
    found = []
    for table in ("/proc/net/tcp", "/proc/net/tcp6"):
        try:
            lines = Path(table).read_text().splitlines()[1:]
        except OSError:
            continue
        for line in lines:
            local, state = line.split()[1], line.split()[3]
            address, hex_port = local.split(":")
            if state == "0A" and int(hex_port, 16) == port:
                found.append(address)
    return found


def test_play_live_serves_on_loopback_only(ur5_arms):
    if not Path("/proc/net/tcp").is_file():
        pytest.skip("needs Linux's /proc/net/tcp to list listening sockets")
    times, configurations, placements = ur5_run(ur5_arms, 0.2, rate=100.0)
    try:
        url = play_live(ur5_arms, BOX, times, configurations, placements)
        match = re.fullmatch(r"http://127\.0\.0\.1:(\d+)/replay/", url)
        assert match, url
        http_port = int(match.group(1))
        zmq_port = int(replay._LIVE[-1].zmq_url.rsplit(":", 1)[1])
        with urllib.request.urlopen(url, timeout=10) as response:  # the overlay's page
            assert response.status == 200
            body = response.read()
            assert b'id="masterhelper-replay"' in body and b"/static/main.min.js" in body
        with urllib.request.urlopen(f"http://127.0.0.1:{http_port}/static/",
                                    timeout=10) as response:  # meshcat's own viewer
            assert b"MeshCat" in response.read()
        for port in (http_port, zmq_port):
            assert _listening_addresses(port) == ["0100007F"]  # 127.0.0.1, nothing else
    finally:
        stop_live()
    assert _listening_addresses(http_port) == []
    assert _listening_addresses(zmq_port) == []

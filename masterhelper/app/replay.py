"""Replay a run in the browser: the arms and the payload as a meshcat animation.

:func:`write_run_replay` writes a run's page (one run, or several side by side
on one timeline): meshcat's self-contained static page (its viewer, three.js
and the whole scene inline; it loads nothing from the network) with the
story overlay of :mod:`~masterhelper.app.replay_story` (links coloured by
torque use, red while clipped; hand-on arrows; members; the reference ghost;
torque bars; a timeline; ``#t=`` links). :func:`play_run_live` serves the same
from meshcat's server on the loopback interface. :func:`write_replay_html` and
:func:`play_live` do it for a bare motion (no log): geometry, time and timeline.

How the scene is made:

* Every arm is drawn from its ``visual_model`` (a ``pin.GeometryModel``):
  each geometry's world placement comes from ``pin.updateGeometryPlacements``
  at every drawn sample, as ``pin.visualize.MeshcatVisualizer.display`` does.
  Mesh files are re-exported with trimesh to binary STL with fresh facet
  normals, thinned by vertex clustering to at most :data:`MESH_FACE_BUDGET`
  triangles and scaled by the geometry's ``meshScale`` (so each animated
  transform is rigid); the conversion is cached per file in the process.
  Coal boxes, cylinders and spheres become meshcat primitives. An arm
  without a visual model is drawn as a skeleton (joints and links).
* The payload is a box, cylinder or sphere in :data:`PAYLOAD_COLOR`.
* The scene is shifted so that its centre sits at the viewer's origin (the
  point meshcat's camera orbits), with the ground grid and the world axes
  shifted alike, and the camera is placed to see the whole motion.
* Animation time is simulated time minus ``times[0]``; samples denser than
  ``fps`` are thinned to about ``fps`` frames per second.

The scene (:mod:`~masterhelper.app.replay_scene`) goes to meshcat's own
server, run in a daemon thread of this process and bound to 127.0.0.1 only:
for the static page a short-lived one whose ``static_html()`` is the file;
for :func:`play_live` one that keeps serving until :func:`stop_live` (also
run at exit).
"""

from __future__ import annotations

import atexit
import contextlib
import io
import logging
import os
import threading
import warnings
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..errors import InvalidValue
from .outputs import write_bytes
from .replay_marks import send_marks
from .replay_page import live_page, page_data, with_overlay
from .replay_scene import (  # noqa: F401  (the page's constants, re-exported)
    ARM_COLORS,
    DEFAULT_FPS,
    PAYLOAD_COLOR,
    REPETITIONS,
    build_scene,
    send_scene,
    side_by_side,
)
from .replay_story import RunArrays, build_story, drawn_samples


# --------------------------------------------------------------------------- public API
@dataclass
class RunView:
    """One run as the replay shows it.

    Attributes:
        team: The run's team (arms in cascade order, payload, grasps).
        run: What the run recorded (:func:`masterhelper.app.replay_story.run_arrays`).
        name: The run's name (the scenario's).
        allocator: The allocator's name.
        plant: The plant's engine ("rigid", "mujoco", ...).
        control_dt: Control period [s]; the log's time step if None.
    """

    team: object
    run: RunArrays
    name: str
    allocator: str
    plant: str
    control_dt: float | None = None


def write_run_replay(path: str | os.PathLike, views: Sequence[RunView], *,
                     fps: float | None = None, title: str | None = None) -> Path:
    """Write the replay page of one run, or of several side by side on one timeline.

    The page is meshcat's static page (self-contained, offline) with the story
    overlay (:mod:`masterhelper.app.replay_story`): links coloured by torque use,
    the hand-on arrows, members, the reference ghost, per-arm torque bars and a
    timeline; ``path#t=1.25`` opens paused at 1.25 s.

    Args:
        path: The HTML file (written atomically; its folder is created if missing).
        views: The runs; two or more are drawn side by side and must share their
            control instants (e.g. two allocators on one scenario).
        fps: Frames per second drawn (default :data:`DEFAULT_FPS`).
        title: The page's title; the runs' names if None.

    Returns:
        The path written.
    """
    scene, stories = _compose(views, fps)
    title = title or " vs ".join(dict.fromkeys(v.name for v in views))
    data = page_data(scene.key_times, stories, scene.span, title)
    server, vis = _serve(scene, stories, [v.team.payload.shape for v in views])
    try:
        page = vis.static_html()
    finally:
        server.stop()
    path = Path(path)
    _write_atomic(path, with_overlay(page, data, title))
    return path


def play_run_live(views: Sequence[RunView], *, fps: float | None = None,
                  open_browser: bool = False, title: str | None = None) -> str:
    """Serve the page of :func:`write_run_replay` from a meshcat server on 127.0.0.1.

    The scene goes to meshcat's server (its own ``/static/`` viewer shows the
    geometry); the returned URL, ``http://127.0.0.1:<port>/replay/``, is meshcat's
    live viewer with the same overlay. Serves until :func:`stop_live`.
    """
    scene, stories = _compose(views, fps)
    title = title or " vs ".join(dict.fromkeys(v.name for v in views))
    page = live_page(page_data(scene.key_times, stories, scene.span, title), title)
    server, _ = _serve(scene, stories, [v.team.payload.shape for v in views],
                       pages={"/replay/": page})
    return _live_url(server, open_browser)


def _live_url(server, open_browser: bool) -> str:
    """Keep a live server until :func:`stop_live`; its overlay page's URL (opened if asked)."""
    with _LIVE_LOCK:
        _LIVE.append(server)
    url = server.web_url.rstrip("/").rsplit("/static", 1)[0] + "/replay/"
    if open_browser:
        import webbrowser

        webbrowser.open(url)
    return url


def write_replay_html(
    path: str | os.PathLike,
    arms: Sequence,
    payload_shape: Mapping,
    times: np.ndarray,
    arm_configurations: Sequence[np.ndarray],
    payload_placements: np.ndarray,
    *,
    fps: float | None = None,
    title: str | None = None,
) -> Path:
    """Write a self-contained HTML page that replays a motion at real time, looping.

    Geometry only (no log): the overlay shows the time and the timeline; a run's
    page with its story is :func:`write_run_replay`.

    Args:
        path: The HTML file to write (atomically: a temporary file in the same
            folder, then ``os.replace``); its folder is created if missing.
        arms: Objects with ``.name`` (str), ``.model`` (``pin.Model`` whose
            universe frame is the world) and ``.visual_model``
            (``pin.GeometryModel`` or None), e.g. :class:`masterhelper.model.arm.Arm`.
        payload_shape: The payload's shape in its own frame:
            ``{"type": "box", "size": [lx, ly, lz]}``,
            ``{"type": "cylinder", "radius": r, "length": l}`` (axis along z) or
            ``{"type": "sphere", "radius": r}``, lengths in [m], centred on the
            object frame; an optional ``"color": [r, g, b(, a)]`` in [0, 1]
            overrides :data:`PAYLOAD_COLOR`.
        times: Sample times, shape (N,) [s], strictly increasing.
        arm_configurations: One array per arm, shape (N, nq_i), the arm's joint
            configuration at each sample (Pinocchio's q) [rad or m].
        payload_placements: World placements of the object frame at each sample,
            homogeneous transforms, shape (N, 4, 4) [m].
        fps: Frames per second drawn when samples are denser than that
            (default :data:`DEFAULT_FPS`); sparser samples are all drawn and
            interpolated by the viewer.
        title: The page's title; "masterhelper replay" if None.

    Returns:
        The path written.

    Raises:
        ShapeError: An array's shape does not match ``times`` or an arm's nq.
        InvalidValue: Bad times, placements, fps or payload shape.
    """
    scene = build_scene(arms, payload_shape, times, arm_configurations, payload_placements, fps)
    title = title or "masterhelper replay"
    server, vis = _serve(scene, [], [])
    try:
        page = vis.static_html()
    finally:
        server.stop()
    path = Path(path)
    _write_atomic(path, with_overlay(page, page_data(scene.key_times, [], scene.span, title),
                                     title))
    return path


def play_live(
    arms: Sequence,
    payload_shape: Mapping,
    times: np.ndarray,
    arm_configurations: Sequence[np.ndarray],
    payload_placements: np.ndarray,
    *,
    fps: float | None = None,
    open_browser: bool = False,
) -> str:
    """Serve a motion's replay from a meshcat server on 127.0.0.1; return its URL.

    The server runs in a daemon thread of this process and keeps serving
    (any number of browser tabs) until :func:`stop_live` or the end of the
    process; the caller waits, e.g. for Ctrl-C. Arguments are those of
    :func:`write_replay_html`.

    Returns:
        The viewer's URL with the overlay, ``http://127.0.0.1:<port>/replay/``
        (meshcat's plain viewer is at ``/static/``).
    """
    scene = build_scene(arms, payload_shape, times, arm_configurations, payload_placements, fps)
    title = "masterhelper replay"
    page = live_page(page_data(scene.key_times, [], scene.span, title), title)
    server, _ = _serve(scene, [], [], pages={"/replay/": page})
    return _live_url(server, open_browser)


def _compose(views: Sequence[RunView], fps) -> tuple:
    """The scene (side by side for several runs) and each run's story."""
    views = list(views)
    if not views:
        raise InvalidValue("views", [], "expected at least one run")
    prefixes = [""] if len(views) == 1 else [f"run{k}/" for k in range(len(views))]
    scenes, samples = [], []
    for view, prefix in zip(views, prefixes, strict=True):
        times, q, poses, rows = drawn_samples(view.run)
        scene = build_scene(view.team.arms, view.team.payload.shape, times, q, poses, fps,
                            time_origin=float(view.run.t[0]), prefix=prefix)
        scenes.append(scene)
        samples.append(rows[scene.frame_samples])
    scene = scenes[0] if len(scenes) == 1 else side_by_side(scenes, prefixes)
    stories = []
    for k, (view, prefix) in enumerate(zip(views, prefixes, strict=True)):
        links = [scenes[k].links(i, prefix) for i in range(view.team.m)]
        stories.append(build_story(view.team, view.run, samples[k], span=scene.span,
                                   name=view.name, allocator=view.allocator, plant=view.plant,
                                   control_dt=view.control_dt, node_paths=links,
                                   prefix=prefix))
    return scene, stories


def _serve(scene, stories, shapes, pages: Mapping[str, str] | None = None) -> tuple:
    """A loopback meshcat server and a visualizer connected to it, holding ``scene``
    and the stories' marks; ``pages`` (URL path -> HTML) are served too."""
    _zmqserver()
    import meshcat

    server = _LoopbackServer(pages=pages)
    try:
        with contextlib.redirect_stdout(io.StringIO()):  # meshcat prints the URL itself
            vis = meshcat.Visualizer(zmq_url=server.zmq_url)
        server.visualizer = vis
        send_scene(vis, scene)
        if stories:
            send_marks(vis, stories, shapes, scene.span)
    except BaseException:
        server.stop()
        raise
    return server, vis


def stop_live() -> None:
    """Stop every server that :func:`play_live` started in this process."""
    with _LIVE_LOCK:
        servers = list(_LIVE)
        _LIVE.clear()
    for server in servers:
        server.stop()


def _zmqserver():
    """meshcat's server module, imported quietly.

    ``import meshcat`` imports it, and it warns that pyzmq's old ioloop is deprecated.
    """
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", DeprecationWarning)
        import meshcat  # noqa: F401
        from meshcat.servers import zmqserver
    return zmqserver


class _LoopbackApp:
    """meshcat's tornado application, listening on 127.0.0.1 only.

    The bridge calls ``app.listen(port)``, which in tornado binds every
    interface; this wrapper passes tornado's own ``address`` argument and keeps
    the HTTP servers so they can be stopped. Everything else is the app's.
    """

    def __init__(self, app, servers: list):
        self._app, self._servers = app, servers

    def listen(self, port: int, **kwargs):
        server = self._app.listen(port, address="127.0.0.1", **kwargs)
        self._servers.append(server)
        return server

    def __getattr__(self, name: str):
        return getattr(self._app, name)


class _LoopbackServer:
    """meshcat's server (zmq + http + websocket) in a daemon thread, on 127.0.0.1 only."""

    def __init__(self, timeout: float = 10.0, pages: Mapping[str, str] | None = None):
        self.visualizer = None
        self._pages = dict(pages or {})
        self._bridge = None
        self._http = []
        self._error: BaseException | None = None
        self._ready = threading.Event()
        self._thread = threading.Thread(target=self._run, name="meshcat-replay", daemon=True)
        self._thread.start()
        if not self._ready.wait(timeout):
            raise RuntimeError("the meshcat server did not start")
        if self._error is not None:
            raise RuntimeError(f"the meshcat server did not start: {self._error}")
        self.zmq_url = self._bridge.zmq_url
        self.web_url = self._bridge.web_url

    def _run(self) -> None:
        import asyncio

        import tornado.web

        zmqserver = _zmqserver()
        http = self._http
        pages = self._pages

        class Page(tornado.web.RequestHandler):
            def initialize(self, text: str):
                self.text = text

            def get(self):
                self.set_header("Content-Type", "text/html; charset=utf-8")
                self.set_header("Cache-Control", "no-store")
                self.write(self.text)

        class Bridge(zmqserver.ZMQWebSocketBridge):
            def make_app(self):
                app = super().make_app()
                if pages:
                    app.add_handlers(r".*", [(path, Page, {"text": text})
                                             for path, text in pages.items()])
                return _LoopbackApp(app, http)

        # tornado logs every 404 (the browser asks for /favicon.ico) as a warning.
        logging.getLogger("tornado.access").setLevel(logging.ERROR)
        loop = asyncio.new_event_loop()
        asyncio.set_event_loop(loop)
        try:
            with contextlib.redirect_stderr(io.StringIO()):  # "Port in use, trying another..."
                self._bridge = Bridge(host="127.0.0.1")
        except BaseException as exc:  # noqa: BLE001 - reported by __init__
            self._error = exc
            self._ready.set()
            loop.close()
            return
        self._ready.set()
        try:
            self._bridge.run()
        finally:
            for server in http:
                server.stop()
            self._bridge.zmq_stream.close()
            self._bridge.zmq_socket.close(linger=0)
            loop.close()

    def stop(self) -> None:
        """Stop serving and free the ports; the client socket is closed too."""
        if self.visualizer is not None:
            self.visualizer.window.zmq_socket.close(linger=0)
            self.visualizer = None
        if self._bridge is not None and self._thread.is_alive():
            ioloop = self._bridge.ioloop
            ioloop.add_callback(ioloop.stop)
            self._thread.join(5.0)


_LIVE: list[_LoopbackServer] = []
_LIVE_LOCK = threading.Lock()
atexit.register(stop_live)


def _write_atomic(path: Path, text: str) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    write_bytes(path, text.encode("utf-8"))

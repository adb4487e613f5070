"""Replay a run in the browser: the arms and the payload as a meshcat animation.

:func:`write_replay_html` writes one self-contained HTML page (meshcat's viewer,
its three.js code and the whole scene inline; it loads nothing from the
network) that plays the run at real time, looping, with meshcat's own
play / pause / time controls under *Open Controls* -> *Animations*.
:func:`play_live` sends the same animation to a meshcat server on this
machine's loopback interface and returns its URL.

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
import html
import io
import logging
import os
import threading
import warnings
from collections.abc import Mapping, Sequence
from pathlib import Path

import numpy as np

from .outputs import write_bytes
from .replay_scene import (  # noqa: F401  (the page's constants, re-exported)
    ARM_COLORS,
    DEFAULT_FPS,
    PAYLOAD_COLOR,
    REPETITIONS,
    build_scene,
    send_scene,
)


# --------------------------------------------------------------------------- public API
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
    """Write a self-contained HTML page that replays a run at real time, looping.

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
    # meshcat's own server assembles the page: a short-lived one on 127.0.0.1.
    server, vis = _serve(scene)
    try:
        page = vis.static_html()
    finally:
        server.stop()
    page = page.replace("<title>MeshCat</title>",
                        f"<title>{html.escape(title or 'masterhelper replay')}</title>", 1)
    path = Path(path)
    _write_atomic(path, page)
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
    """Serve the replay from a meshcat server on 127.0.0.1; print and return its URL.

    The server runs in a daemon thread of this process and keeps serving
    (any number of browser tabs) until :func:`stop_live` or the end of the
    process; the caller waits, e.g. for Ctrl-C. Arguments are those of
    :func:`write_replay_html`.

    Args:
        arms: As in :func:`write_replay_html`.
        payload_shape: As in :func:`write_replay_html`.
        times: Sample times, shape (N,) [s].
        arm_configurations: One array per arm, shape (N, nq_i).
        payload_placements: World placements of the object frame, shape (N, 4, 4).
        fps: As in :func:`write_replay_html`.
        open_browser: Also open the URL in the default web browser.

    Returns:
        The viewer's URL, ``http://127.0.0.1:<port>/static/``.
    """
    scene = build_scene(arms, payload_shape, times, arm_configurations, payload_placements, fps)
    server, vis = _serve(scene)
    with _LIVE_LOCK:
        _LIVE.append(server)
    url = vis.url()
    if open_browser:
        vis.open()
    return url


def _serve(scene) -> tuple:
    """A loopback meshcat server and a visualizer connected to it, holding ``scene``."""
    _zmqserver()
    import meshcat

    server = _LoopbackServer()
    try:
        with contextlib.redirect_stdout(io.StringIO()):  # meshcat prints the URL itself
            vis = meshcat.Visualizer(zmq_url=server.zmq_url)
        server.visualizer = vis
        send_scene(vis, scene)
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

    def __init__(self, timeout: float = 10.0):
        self.visualizer = None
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

        zmqserver = _zmqserver()
        http = self._http

        class Bridge(zmqserver.ZMQWebSocketBridge):
            def make_app(self):
                return _LoopbackApp(super().make_app(), http)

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

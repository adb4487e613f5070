"""The replay's scene: arms, payload, grid and camera as meshcat geometry, frame by frame.

Built from the run's arrays (validated here), sent to a meshcat visualizer by
:func:`send_scene`; :mod:`masterhelper.app.replay` writes the page or serves it.

Geometry conversion (meshes, primitives, the payload's shape) is
:mod:`masterhelper.app.replay_meshes`; the story's marks are
:mod:`masterhelper.app.replay_marks`.
"""

from __future__ import annotations

import math
import warnings
from collections.abc import Mapping
from dataclasses import dataclass, field

import numpy as np
import pinocchio as pin

from ..errors import InvalidValue, ShapeError
from .replay_meshes import (  # noqa: F401  (re-exported: the page's constants)
    MESH_FACE_BUDGET,
    PAYLOAD_COLOR,
    PAYLOAD_SHAPES,
    box_bounds,
    check_positive,
    convert_geometry,
    payload_geometry,
    z_cylinder,
)

#: Frames per second drawn when the samples are denser than that.
DEFAULT_FPS = 30.0
#: Loops of the animation in the page: "forever" for a viewer.
REPETITIONS = 1_000_000
#: RGBA per arm (cycled) for geometries that carry Pinocchio's default colour.
ARM_COLORS = (
    (0.30, 0.50, 0.80, 1.0),  # steel blue
    (0.30, 0.66, 0.46, 1.0),  # green
    (0.58, 0.44, 0.78, 1.0),  # violet
    (0.55, 0.55, 0.60, 1.0),  # grey
)
#: RGB of the (uniform) background.
BACKGROUND_COLOR = (0.96, 0.96, 0.96)
#: RGB of the ground grid's lines.
GRID_COLOR = (0.62, 0.62, 0.66)
#: Vertical field of view of meshcat's default camera [deg].
CAMERA_FOV_DEG = 75.0


_PIN_DEFAULT_COLOR = np.array([0.9, 0.9, 0.9, 1.0])
_ROOT = "replay"  # meshcat path /meshcat/replay


# --------------------------------------------------------------------------- the scene
@dataclass
class _Node:
    """One drawn object: a meshcat geometry moving rigidly in the world."""

    path: str  # below /meshcat/replay
    geometry: object  # meshcat.geometry.Geometry
    color: tuple  # RGBA in [0, 1]
    bounds: np.ndarray  # axis-aligned box in the node's frame, rows lo, hi, shape (2, 3) [m]
    transforms: np.ndarray  # world placements per drawn frame, (K, 4, 4), or (1, 4, 4) if fixed
    arm: int = -1  # index of the arm it belongs to (-1: the payload or another part)
    joint: int = 0  # the arm's joint it moves with (0: fixed to the base)
    material: dict | None = None  # extra material settings (e.g. wireframe)


@dataclass
class _Scene:
    nodes: list
    key_times: np.ndarray  # animation time of each drawn frame, shape (K,) [s]
    fps: float
    center: np.ndarray  # centre of the scene's bounding box in the world, shape (3,) [m]
    camera_offset: np.ndarray  # camera position relative to ``center``, world axes, shape (3,) [m]
    grid: np.ndarray  # ground grid line end points in the world, shape (2 L, 3) [m]
    frame_samples: np.ndarray | None = None  # index into ``times`` of each drawn frame, (K,)
    span: float = 1.0  # size of the scene's bounding box (largest side) [m]
    groups: dict = field(default_factory=dict)  # path prefix -> world offset (3,) [m]

    def links(self, arm: int, prefix: str = "") -> list[tuple[str, int]]:
        """``(meshcat path, joint id)`` of every drawn geometry of arm ``arm``."""
        return [(f"/meshcat/{_ROOT}/{n.path}", n.joint) for n in self.nodes
                if n.arm == arm and n.path.startswith(prefix)]


def build_scene(arms, payload_shape, times, arm_configurations, payload_placements,
                fps, *, time_origin: float | None = None, prefix: str = "") -> _Scene:
    """The scene of one team's motion (arguments as :func:`write_replay_html`'s).

    Args:
        time_origin: The time [s] at animation time 0; ``times[0]`` if None.
        prefix: Path prefix of every node (a side-by-side page's column).
    """
    times = _check_times(times)
    n = times.size
    fps = _check_fps(fps)
    arms = list(arms)
    configurations = _check_configurations(arms, arm_configurations, n)
    placements = _check_placements(payload_placements, n)
    payload_mesh, payload_bounds, payload_color = payload_geometry(payload_shape)

    idx = _frame_indices(times, fps)
    origin = float(times[0]) if time_origin is None else float(time_origin)
    key_times = times[idx] - origin
    if key_times.size == 1:  # a single sample: hold it for one frame
        idx, key_times = np.repeat(idx, 2), np.array([key_times[0], key_times[0] + 1.0 / fps])

    budget = _face_budget(arms)
    nodes: list[_Node] = []
    used: set[str] = set()
    for i, (arm, q) in enumerate(zip(arms, configurations, strict=True)):
        name = _node_name(str(getattr(arm, "name", f"arm{i}")), used)
        for node in _arm_nodes(arm, q[idx], prefix + name, ARM_COLORS[i % len(ARM_COLORS)],
                               budget):
            node.arm = i
            nodes.append(node)
    nodes.append(_Node(prefix + "payload", payload_mesh, payload_color, payload_bounds,
                       placements[idx]))
    lo, hi = _scene_bounds(nodes)
    center, offset = _camera(lo, hi)
    return _Scene(nodes, key_times, fps, center, offset, _grid_lines(lo, hi),
                  frame_samples=idx, span=float(np.max(hi - lo)))


def side_by_side(scenes: list[_Scene], prefixes: list[str]) -> _Scene:
    """One scene holding ``scenes`` next to each other (their nodes' paths start with
    ``prefixes``), on one timeline: the key times of the first.

    Each scene's nodes go in a group ``/meshcat/replay/<prefix>`` shifted sideways
    (across the camera's view) by the width of the scenes before it and a margin.
    """
    first = scenes[0]
    for other in scenes[1:]:
        if other.key_times.shape != first.key_times.shape or \
                np.abs(other.key_times - first.key_times).max() > 1e-9:
            raise InvalidValue("side_by_side", "key times", "the runs must share a timeline")
    bounds = [_scene_bounds(sc.nodes) for sc in scenes]
    extent = np.max([hi - lo for lo, hi in bounds], axis=0)
    axis = 0 if extent[0] >= extent[1] or extent[2] < 0.25 * max(extent[:2]) else 1
    nodes, groups, shift = [], {}, 0.0
    lo_all, hi_all = np.full(3, np.inf), np.full(3, -np.inf)
    for sc, prefix, (lo, hi) in zip(scenes, prefixes, bounds, strict=True):
        offset = np.zeros(3)
        offset[axis] = shift - lo[axis]
        groups[prefix.rstrip("/")] = offset
        nodes += sc.nodes
        lo_all, hi_all = np.minimum(lo_all, lo + offset), np.maximum(hi_all, hi + offset)
        shift += (hi[axis] - lo[axis]) + 0.25 * extent[axis]
    center, camera_offset = _camera(lo_all, hi_all)
    return _Scene(nodes, first.key_times, first.fps, center, camera_offset,
                  _grid_lines(lo_all, hi_all), frame_samples=first.frame_samples,
                  span=float(np.max(hi_all - lo_all)), groups=groups)


def camera_view(scene: _Scene) -> dict:
    """The page's default camera: ``eye`` and ``target`` in the world [m], ``up``, and the
    vertical field of view [deg] (the world as meshcat's viewer shows it)."""
    return {"eye": (scene.center + scene.camera_offset).tolist(),
            "target": scene.center.tolist(), "up": [0.0, 0.0, 1.0],
            "fov_deg": CAMERA_FOV_DEG}


def project(points: np.ndarray, view: Mapping, size: tuple[int, int]) -> np.ndarray:
    """Window pixel coordinates (column, row) of world points seen by the camera ``view``.

    Args:
        points: World points, shape (..., 3) [m].
        view: :func:`camera_view`'s dict.
        size: Window width and height [px].

    Returns:
        Shape (..., 2) [px], row 0 at the top.
    """
    eye, target = np.asarray(view["eye"], float), np.asarray(view["target"], float)
    forward = target - eye
    forward /= np.linalg.norm(forward)
    right = np.cross(forward, np.asarray(view["up"], float))
    right /= np.linalg.norm(right)
    up = np.cross(right, forward)
    rel = np.asarray(points, float) - eye
    x, y, z = rel @ right, rel @ up, rel @ forward
    f = 1.0 / math.tan(math.radians(0.5 * float(view["fov_deg"])))
    width, height = size
    ndc_x, ndc_y = f * x / (z * width / height), f * y / z
    return np.stack([(ndc_x + 1.0) * 0.5 * width, (1.0 - ndc_y) * 0.5 * height], axis=-1)


#: Triangles of all the meshes of a scene together (each mesh gets its share,
#: at most :data:`MESH_FACE_BUDGET`, at least :data:`MIN_MESH_FACES`).
SCENE_FACE_BUDGET = 36000
MIN_MESH_FACES = 400


def _face_budget(arms) -> int:
    """Triangles per mesh: the scene's budget shared by every mesh geometry of the arms."""
    import coal

    meshes = 0
    for arm in arms:
        geom_model = getattr(arm, "visual_model", None)
        if geom_model is None:
            continue
        meshes += sum(1 for g in geom_model.geometryObjects
                      if not isinstance(g.geometry, (coal.Box, coal.Sphere, coal.Cylinder)))
    if meshes == 0:
        return MESH_FACE_BUDGET
    return int(min(MESH_FACE_BUDGET, max(MIN_MESH_FACES, SCENE_FACE_BUDGET // meshes)))


def _arm_nodes(arm, q_frames: np.ndarray, name: str, default_color: tuple,
               budget: int = MESH_FACE_BUDGET) -> list[_Node]:
    """The arm's geometries with their world placements at each drawn frame."""
    model = arm.model
    data = model.createData()
    geom_model = getattr(arm, "visual_model", None)
    if geom_model is None or geom_model.ngeoms == 0:
        return _skeleton_nodes(model, data, q_frames, name, default_color)

    geom_data = pin.GeometryData(geom_model)
    drawn = []  # (geometry id, meshcat geometry, bounds, colour, node name)
    used: set[str] = set()
    for gid, geom in enumerate(geom_model.geometryObjects):
        converted = convert_geometry(geom, budget)
        if converted is None:
            warnings.warn(f"replay: arm {arm.name!r}: geometry {geom.name!r} "
                          f"({type(geom.geometry).__name__}) is not drawn", stacklevel=3)
            continue
        color = np.asarray(geom.meshColor, dtype=float)
        if np.allclose(color, _PIN_DEFAULT_COLOR):
            color = np.asarray(default_color)
        drawn.append((gid, *converted, tuple(float(c) for c in color),
                      _node_name(geom.name, used)))

    if not drawn:
        return _skeleton_nodes(model, data, q_frames, name, default_color)
    frames = np.empty((len(drawn), len(q_frames), 4, 4))
    for k, q in enumerate(q_frames):
        pin.forwardKinematics(model, data, q)
        pin.updateGeometryPlacements(model, data, geom_model, geom_data)
        for j, (gid, *_rest) in enumerate(drawn):
            frames[j, k] = geom_data.oMg[gid].homogeneous
    nodes = []
    for j, (gid, geometry, bounds, color, geom_name) in enumerate(drawn):
        fixed = geom_model.geometryObjects[gid].parentJoint == 0
        nodes.append(_Node(f"{name}/{geom_name}", geometry, color, bounds,
                           frames[j, :1] if fixed else frames[j],
                           joint=int(geom_model.geometryObjects[gid].parentJoint)))
    return nodes


def _skeleton_nodes(model, data, q_frames, name, color) -> list[_Node]:
    """Spheres at the joints and cylinders along the links, for an arm without visuals."""
    import meshcat.geometry as mg

    lengths = [np.linalg.norm(model.jointPlacements[j].translation)
               for j in range(1, model.njoints) if model.parents[j] > 0]
    lengths = [x for x in lengths if x > 1e-6]
    radius = max(0.01, 0.08 * float(np.median(lengths))) if lengths else 0.03
    parts = []  # (parent joint, placement in the joint frame, geometry, bounds)
    for j in range(1, model.njoints):
        parts.append((j, pin.SE3.Identity(), mg.Sphere(1.4 * radius), box_bounds(1.4 * radius)))
        parent = model.parents[j]
        if parent > 0:
            parts.append(_link_part(parent, model.jointPlacements[j].translation, radius))
    for frame in model.frames:
        if frame.type in (pin.FrameType.OP_FRAME, pin.FrameType.FIXED_JOINT) \
                and frame.parentJoint > 0:
            parts.append(_link_part(frame.parentJoint, frame.placement.translation, 0.6 * radius))
    parts = [p for p in parts if p is not None]

    frames = np.empty((len(parts), len(q_frames), 4, 4))
    for k, q in enumerate(q_frames):
        pin.forwardKinematics(model, data, q)
        for i, (joint, placement, _g, _r) in enumerate(parts):
            frames[i, k] = (data.oMi[joint] * placement).homogeneous
    return [_Node(f"{name}/skeleton_{i}", g, color, b, frames[i], joint=int(j))
            for i, (j, _p, g, b) in enumerate(parts)]


def _link_part(joint: int, end: np.ndarray, radius: float):
    """A cylinder from the joint's origin to ``end`` (in the joint's frame), or None."""
    length = float(np.linalg.norm(end))
    if length < 1e-6:
        return None
    rotation = pin.Quaternion.FromTwoVectors(np.array([0.0, 0.0, 1.0]), end / length)
    placement = pin.SE3(rotation.toRotationMatrix(), 0.5 * np.asarray(end, dtype=float))
    return joint, placement, z_cylinder(length, radius), box_bounds(radius, radius, 0.5 * length)


# --------------------------------------------------------------------------- camera
def _scene_bounds(nodes: list[_Node]) -> tuple[np.ndarray, np.ndarray]:
    """World axis-aligned box (lo, hi) around every node at every drawn frame [m]."""
    lo, hi = np.full(3, np.inf), np.full(3, -np.inf)
    corners_of = np.array([[i, j, k] for i in (0, 1) for j in (0, 1) for k in (0, 1)])
    for node in nodes:
        corners = node.bounds[corners_of, [0, 1, 2]]  # (8, 3) in the node's frame
        world = np.einsum("kab,cb->kca", node.transforms[:, :3, :3], corners)
        world += node.transforms[:, None, :3, 3]
        lo = np.minimum(lo, world.min(axis=(0, 1)))
        hi = np.maximum(hi, world.max(axis=(0, 1)))
    return lo, hi


def _camera(lo: np.ndarray, hi: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Scene centre and camera offset from it (world axes) that frame the box lo, hi.

    A flat scene (a planar team in the x-y plane) is seen from above with +y
    up on the screen; any other from 20 degrees above the ground, across the
    scene's longer horizontal side.
    """
    center = 0.5 * (lo + hi)
    extent = np.maximum(hi - lo, 0.2)
    flat = extent[2] < 0.25 * max(extent[0], extent[1])
    if flat:
        elevation, side = math.radians(75.0), np.array([0.0, -1.0, 0.0])
    elif extent[0] >= extent[1]:
        elevation, side = math.radians(20.0), np.array([0.3, -1.0, 0.0])
    else:
        elevation, side = math.radians(20.0), np.array([1.0, 0.3, 0.0])
    side /= np.linalg.norm(side)
    direction = math.cos(elevation) * side + np.array([0.0, 0.0, math.sin(elevation)])
    # Fit the box's corners in the view (vertical fov, and a 4:3 window at least).
    view = -direction
    right = np.cross(view, [0.0, 0.0, 1.0])
    right /= np.linalg.norm(right)
    up = np.cross(right, view)
    corners = np.array([[x, y, z] for x in (lo[0], hi[0]) for y in (lo[1], hi[1])
                        for z in (lo[2], hi[2])]) - center
    tan_v = math.tan(math.radians(0.5 * CAMERA_FOV_DEG))
    half_w, half_h = np.abs(corners @ right).max(), np.abs(corners @ up).max()
    depth = np.abs(corners @ view).max()
    # 1.3: room at the window's edges for the overlay's panels.
    distance = 1.3 * max(half_w / (tan_v * 4.0 / 3.0), half_h / tan_v) + 0.5 * depth
    return center, distance * direction


def _grid_lines(lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
    """End points (2 L, 3) of a square ground grid under the scene, lines on round values.

    The grid lies at z = 0, or just under a flat scene that reaches below 0.
    A grid no larger than the scene keeps the camera off it: Chromium's
    software renderer drops lines that pass behind the camera.
    """
    span = float(max(hi[0] - lo[0], hi[1] - lo[1]))
    steps = (0.05, 0.1, 0.25, 0.5, 1.0, 2.0, 5.0, 10.0)
    step = next((s for s in steps if span / s <= 16), steps[-1])
    x0, x1 = step * math.floor(lo[0] / step), step * math.ceil(hi[0] / step)
    y0, y1 = step * math.floor(lo[1] / step), step * math.ceil(hi[1] / step)
    z = min(0.0, float(lo[2]) - 1e-3) if hi[2] - lo[2] < 0.25 * span else 0.0
    xs = np.arange(x0, x1 + 0.5 * step, step)
    ys = np.arange(y0, y1 + 0.5 * step, step)
    lines = [((x, y0, z), (x, y1, z)) for x in xs] + [((x0, y, z), (x1, y, z)) for y in ys]
    return np.array(lines, dtype=float).reshape(-1, 3)


# --------------------------------------------------------------------------- meshcat
def send_scene(vis, scene: _Scene) -> None:
    """Draw the scene and its animation into a meshcat visualizer."""
    import meshcat.geometry as mg
    from meshcat.animation import Animation, AnimationClip, AnimationTrack

    vis["/Background"].set_property("top_color", list(BACKGROUND_COLOR))
    vis["/Background"].set_property("bottom_color", list(BACKGROUND_COLOR))
    vis["/Grid"].set_object(mg.LineSegments(  # replaces meshcat's 20 m grid
        mg.PointsGeometry(scene.grid.T.astype(np.float32)),
        mg.LineBasicMaterial(color=_hex(GRID_COLOR))))
    shift = np.eye(4)
    shift[:3, 3] = -scene.center
    for fixed in ("/Grid", "/Axes", _ROOT):  # the scene centre becomes the orbit centre
        vis[fixed].set_transform(shift)
    vis["/Axes"].set_property("visible", False)  # red/green/blue lines would read as marks
    for prefix, offset in scene.groups.items():  # side by side: each run's column
        placement = np.eye(4)
        placement[:3, 3] = offset
        vis[_ROOT][prefix].set_transform(placement)
    dx, dy, dz = scene.camera_offset.tolist()
    # The camera sits in /Cameras/default/rotated, a frame turned +90 deg about x
    # (three.js is y-up): world (x, y, z) is (x, z, -y) there.
    vis["/Cameras/default/rotated/<object>"].set_property("position", [dx, dz, -dy])

    animation = Animation(default_framerate=scene.fps)
    frames = (scene.key_times * scene.fps).tolist()
    for node in scene.nodes:
        handle = vis[_ROOT][node.path]
        alpha = float(node.color[3])
        material = mg.MeshPhongMaterial(color=_hex(node.color), opacity=alpha,
                                        transparent=alpha < 1.0, shininess=30.0,
                                        specular=0x333333, **(node.material or {}))
        handle.set_object(node.geometry, material)
        if node.transforms.shape[0] == 1:
            handle.set_transform(node.transforms[0])
        else:  # the animation places it (a set_transform could land after a seek)
            positions = node.transforms[:, :3, 3].tolist()
            quaternions = [pin.Quaternion(np.ascontiguousarray(T[:3, :3])).coeffs().tolist()
                           for T in node.transforms]  # x, y, z, w: three.js's order
            animation.clips[handle.path] = AnimationClip(tracks={
                "position": AnimationTrack("position", "vector3", list(frames), positions),
                "quaternion": AnimationTrack("quaternion", "quaternion", list(frames),
                                             quaternions),
            }, fps=scene.fps)
    vis.set_animation(animation, play=True, repetitions=REPETITIONS)


def _hex(rgb) -> int:
    """0xRRGGBB from r, g, b in [0, 1]."""
    r, g, b = (min(255, max(0, round(255 * float(c)))) for c in rgb[:3])
    return (r << 16) + (g << 8) + b


def hex_color(rgb) -> int:
    """0xRRGGBB from r, g, b in [0, 1] (meshcat's colour)."""
    return _hex(rgb)


# --------------------------------------------------------------------------- checks
def _check_times(times) -> np.ndarray:
    arr = np.asarray(times, dtype=float)
    if arr.ndim != 1 or arr.size == 0:
        raise ShapeError("times", "(N,) with N >= 1", arr.shape)
    if not np.all(np.isfinite(arr)):
        raise InvalidValue("times", arr.tolist(), "times must be finite")
    if np.any(np.diff(arr) <= 0):
        k = int(np.argmax(np.diff(arr) <= 0))
        raise InvalidValue("times", arr.tolist(),
                           f"times must increase strictly (times[{k + 1}] <= times[{k}])")
    return arr


def _check_fps(fps) -> float:
    value = DEFAULT_FPS if fps is None else fps
    try:
        value = float(value)
    except (TypeError, ValueError):
        raise InvalidValue("fps", fps, "expected a number of frames per second") from None
    if not (math.isfinite(value) and value > 0):
        raise InvalidValue("fps", fps, "expected a number > 0, e.g. 30")
    return value


def _check_configurations(arms, configurations, n: int) -> list[np.ndarray]:
    configurations = list(configurations)
    if len(configurations) != len(arms):
        raise ShapeError("arm_configurations", f"one array per arm ({len(arms)})",
                         f"{len(configurations)} arrays")
    checked = []
    for i, (arm, q) in enumerate(zip(arms, configurations, strict=True)):
        field = f"arm_configurations[{i}] (arm {getattr(arm, 'name', i)!r})"
        arr = np.asarray(q, dtype=float)
        if arr.shape != (n, arm.model.nq):
            raise ShapeError(field, (n, arm.model.nq), arr.shape)
        if not np.all(np.isfinite(arr)):
            raise InvalidValue(field, "non-finite values", "configurations must be finite")
        checked.append(arr)
    return checked


def _check_placements(placements, n: int) -> np.ndarray:
    arr = np.asarray(placements, dtype=float)
    if arr.shape != (n, 4, 4):
        raise ShapeError("payload_placements", (n, 4, 4), arr.shape)
    if not np.all(np.isfinite(arr)):
        raise InvalidValue("payload_placements", "non-finite values", "placements must be finite")
    rotations = arr[:, :3, :3]
    error = np.abs(np.swapaxes(rotations, 1, 2) @ rotations - np.eye(3)).max(axis=(1, 2))
    bad_row = np.abs(arr[:, 3] - np.array([0.0, 0.0, 0.0, 1.0])).max(axis=1) > 1e-9
    if np.any(error > 1e-6) or np.any(bad_row):
        k = int(np.argmax((error > 1e-6) | bad_row))
        raise InvalidValue(f"payload_placements[{k}]", arr[k].round(6).tolist(),
                           "expected a rigid transform (orthonormal rotation, last row 0 0 0 1)")
    return arr


def _frame_indices(times: np.ndarray, fps: float) -> np.ndarray:
    """Indices of the samples drawn: all of them, or the nearest to a grid at ``fps``."""
    n = times.size
    duration = float(times[-1] - times[0])
    n_frames = math.floor(duration * fps + 1e-9) + 1
    if n <= n_frames:
        return np.arange(n)
    grid = times[0] + np.arange(n_frames) / fps
    right = np.clip(np.searchsorted(times, grid), 1, n - 1)
    left = right - 1
    idx = np.where(grid - times[left] <= times[right] - grid, left, right)
    return np.unique(np.append(idx, n - 1))


def _node_name(name: str, used: set[str]) -> str:
    """A meshcat path element from ``name``: no slash, unique among ``used``."""
    base = name.replace("/", "_").strip() or "unnamed"
    candidate, k = base, 1
    while candidate in used:
        k += 1
        candidate = f"{base}_{k}"
    used.add(candidate)
    return candidate

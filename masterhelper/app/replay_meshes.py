"""Pinocchio geometry as meshcat geometry: primitives, meshes (re-exported, thinned) and
the payload's shape, each with its bounds in its own frame.

Mesh files are re-exported with trimesh to binary STL with fresh facet normals,
thinned by vertex clustering to a face budget, and scaled by the geometry's
``meshScale``; conversions are cached per file and budget in the process.
"""

from __future__ import annotations

import functools
import io
import math
import os
import warnings
from collections.abc import Mapping

import numpy as np
import pinocchio as pin

from ..errors import InvalidValue, ShapeError

#: Triangles kept per mesh file (vertex clustering above that).
MESH_FACE_BUDGET = 3000
#: RGBA of the payload, unless its shape dict gives a "color": magenta, a colour
#: no robot model here uses (the paper's planar arm has an orange link).
PAYLOAD_COLOR = (0.90, 0.20, 0.62, 1.0)
PAYLOAD_SHAPES = {"box": ("size",), "cylinder": ("radius", "length"), "sphere": ("radius",)}


def box_bounds(hx: float, hy: float | None = None, hz: float | None = None) -> np.ndarray:
    """Bounds (2, 3) of a box centred on the origin with half sides hx, hy, hz (cube if one)."""
    half = np.array([hx, hx if hy is None else hy, hx if hz is None else hz], dtype=float)
    return np.stack([-half, half])


def z_cylinder(length: float, radius: float):
    """A meshcat cylinder with its axis along z (coal's convention; meshcat's is y)."""
    return _z_cylinder_class()(float(length), float(radius))


@functools.cache
def _z_cylinder_class():
    import meshcat.geometry as mg

    class ZCylinder(mg.Cylinder):
        def intrinsic_transform(self):
            # Rotation taking y to z. meshcat flattens it row-major and three.js
            # reads column-major, hence the transpose.
            return np.array([[1.0, 0, 0, 0], [0, 0, -1, 0], [0, 1, 0, 0], [0, 0, 0, 1]]).T

    return ZCylinder


def convert_geometry(geom: pin.GeometryObject, budget: int = MESH_FACE_BUDGET):
    """Meshcat geometry and its bounds (2, 3) in its frame for a geometry object.

    The geometry's ``meshScale`` is applied to the geometry itself, so that
    its placement alone moves it. None if the geometry cannot be drawn.
    """
    import coal
    import meshcat.geometry as mg

    shape = geom.geometry
    scale = np.asarray(geom.meshScale, dtype=float).reshape(3)
    if isinstance(shape, coal.Box):
        size = 2.0 * np.asarray(shape.halfSide) * scale
        return mg.Box(size.tolist()), box_bounds(*(0.5 * size))
    if isinstance(shape, coal.Sphere):
        r = float(shape.radius * scale.max())
        return mg.Sphere(r), box_bounds(r)
    if isinstance(shape, coal.Cylinder):
        r, length = float(shape.radius * scale[:2].max()), float(2.0 * shape.halfLength * scale[2])
        return z_cylinder(length, r), box_bounds(r, r, 0.5 * length)
    if isinstance(shape, (coal.Capsule, coal.Cone, coal.Ellipsoid)):
        import trimesh

        if isinstance(shape, coal.Capsule):
            mesh = trimesh.creation.capsule(height=2.0 * shape.halfLength, radius=shape.radius)
        elif isinstance(shape, coal.Cone):
            mesh = trimesh.creation.cone(radius=shape.radius, height=2.0 * shape.halfLength)
            mesh.apply_translation([0.0, 0.0, -shape.halfLength])  # coal's cone is centred
        else:
            mesh = trimesh.creation.icosphere(subdivisions=3)
            mesh.apply_scale(np.asarray(shape.radii))
        mesh.apply_scale(scale)
        return stl_geometry(*mesh_to_stl(mesh.vertices, mesh.faces, budget))
    mesh_path = geom.meshPath
    if mesh_path and os.path.isfile(mesh_path):
        try:
            converted = _mesh_file_to_stl(os.path.realpath(mesh_path), tuple(scale.tolist()),
                                          budget)
        except Exception as exc:  # noqa: BLE001 - any loader failure: fall back to coal's copy
            warnings.warn(f"replay: cannot read mesh {mesh_path!r} ({exc}); "
                          "drawing the collision copy", stacklevel=4)
        else:
            return stl_geometry(*converted)
    if isinstance(shape, coal.BVHModelBase) and shape.num_tris > 0:
        # Pinocchio's loader has already scaled these vertices.
        vertices = np.asarray(shape.vertices(), dtype=float)
        faces = np.array([[t[0], t[1], t[2]] for t in
                          (shape.tri_indices(i) for i in range(shape.num_tris))])
        return stl_geometry(*mesh_to_stl(vertices, faces, budget))
    return None


def stl_geometry(stl: bytes, bounds: tuple):
    import meshcat.geometry as mg

    return mg.StlMeshGeometry.from_stream(io.BytesIO(stl)), np.array(bounds)


@functools.lru_cache(maxsize=512)
def _mesh_file_to_stl(path: str, scale: tuple, budget: int = MESH_FACE_BUDGET
                      ) -> tuple[bytes, tuple]:
    """Binary STL of a mesh file (any format trimesh reads), scaled and thinned. Cached."""
    import trimesh

    mesh = trimesh.load(path, force="mesh", process=False)
    vertices = np.asarray(mesh.vertices, dtype=float) * np.asarray(scale)
    return mesh_to_stl(vertices, np.asarray(mesh.faces), budget)


def mesh_to_stl(vertices: np.ndarray, faces: np.ndarray,
                 budget: int = MESH_FACE_BUDGET) -> tuple[bytes, tuple]:
    """Binary STL (facet normals from the winding) and the mesh's bounds (lo, hi)."""
    import trimesh

    vertices, faces = _decimate(np.asarray(vertices, dtype=float),
                                np.asarray(faces, dtype=np.int64), budget)
    mesh = trimesh.Trimesh(vertices, faces, process=False)
    mesh.update_faces(mesh.area_faces > 1e-14)
    mesh.remove_unreferenced_vertices()
    if len(mesh.faces) == 0:
        raise ValueError("the mesh has no triangle")
    return mesh.export(file_type="stl"), tuple(map(tuple, mesh.bounds.tolist()))


def _decimate(vertices: np.ndarray, faces: np.ndarray, budget: int):
    """Vertex clustering: merge vertices on a grid until at most ``budget`` faces remain."""
    if len(faces) <= budget:
        return vertices, faces
    tri = vertices[faces]
    area = 0.5 * np.linalg.norm(np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]), axis=1)
    cell = max(math.sqrt(2.0 * float(area.sum()) / budget) * 0.5, 1e-6)
    for _ in range(40):
        keys = np.floor(vertices / cell).astype(np.int64)
        _, cluster, counts = np.unique(keys, axis=0, return_inverse=True, return_counts=True)
        cluster = cluster.reshape(-1)
        merged = np.zeros((counts.size, 3))
        np.add.at(merged, cluster, vertices)
        merged /= counts[:, None]
        new_faces = cluster[faces]
        keep = ((new_faces[:, 0] != new_faces[:, 1]) & (new_faces[:, 1] != new_faces[:, 2])
                & (new_faces[:, 2] != new_faces[:, 0]))
        new_faces = new_faces[keep]
        _, first = np.unique(np.sort(new_faces, axis=1), axis=0, return_index=True)
        new_faces = new_faces[np.sort(first)]
        if len(new_faces) <= budget:
            break
        cell *= 1.15
    return merged, new_faces


def payload_geometry(shape: Mapping):
    """Meshcat geometry, bounds (2, 3) [m] and RGBA colour of the payload shape dict."""
    import meshcat.geometry as mg

    if not isinstance(shape, Mapping) or "type" not in shape:
        raise InvalidValue("payload_shape", shape, "expected a dict with a 'type' key, "
                           "e.g. {'type': 'box', 'size': [0.3, 0.2, 0.1]}")
    kind = shape["type"]
    if kind not in PAYLOAD_SHAPES:
        raise InvalidValue("payload_shape.type", kind,
                           f"expected one of {', '.join(map(repr, PAYLOAD_SHAPES))}")
    for key in PAYLOAD_SHAPES[kind]:
        if key not in shape:
            raise InvalidValue(f"payload_shape.{key}", None,
                               f"missing: a {kind} needs {', '.join(PAYLOAD_SHAPES[kind])}")
    color = _payload_color(shape.get("color", PAYLOAD_COLOR))
    if kind == "box":
        size = _numbers("payload_shape.size", shape["size"])
        if size.size != 3:
            raise ShapeError("payload_shape.size", (3,), (size.size,))
        check_positive("payload_shape.size", size)
        return mg.Box(size.tolist()), box_bounds(*(0.5 * size)), color
    radius = _numbers("payload_shape.radius", shape["radius"], 1)[0]
    if kind == "sphere":
        return mg.Sphere(radius), box_bounds(radius), color
    length = _numbers("payload_shape.length", shape["length"], 1)[0]
    return z_cylinder(length, radius), box_bounds(radius, radius, 0.5 * length), color


def _numbers(field: str, value, size: int | None = None) -> np.ndarray:
    try:
        arr = np.asarray(value, dtype=float).reshape(-1)
    except (TypeError, ValueError):
        raise InvalidValue(field, value, "expected numbers") from None
    if size is not None and arr.size != size:
        raise ShapeError(field, (size,) if size > 1 else "a number", (arr.size,))
    if size == 1:
        check_positive(field, arr)
    return arr


def _payload_color(value) -> tuple:
    arr = _numbers("payload_shape.color", value)
    if arr.size not in (3, 4) or not np.all((arr >= 0) & (arr <= 1)):
        raise InvalidValue("payload_shape.color", value, "expected [r, g, b] or [r, g, b, a] "
                           "in [0, 1]")
    return tuple(float(c) for c in arr) + ((1.0,) if arr.size == 3 else ())


def check_positive(field: str, values: np.ndarray) -> None:
    if not np.all(np.isfinite(values) & (values > 0)):
        raise InvalidValue(field, values.tolist(), "lengths must be finite and > 0 [m]")

"""The replay's marks as meshcat objects: hand-on arrows, measured wrenches, members,
the ghost of the reference object and the tool-grasp gap lines.

Each mark is drawn once, unit-sized, below ``/meshcat/replay/<prefix>story/``; the
page's script (``replay_overlay.js``) places, stretches, colours and hides them
at every instant from the story's data (:mod:`masterhelper.app.replay_story`).

An arrow is a group holding a ``shaft`` (a unit cylinder along z) and a ``head``
(a cone, base at z = 0); a moment marker has a second head (``head2``): the
double-headed arrow of the right-hand rule. Marks use unlit materials, so
their colour on screen is exactly the stated one.
"""

from __future__ import annotations

import io
from collections.abc import Mapping, Sequence

from .replay_scene import hex_color, payload_geometry, z_cylinder
from .replay_story import (
    GHOST_COLOR,
    HANDON_FORCE_COLOR,
    HANDON_MOMENT_COLOR,
    MEASURED_COLOR,
    TENSION_COLOR,
)

#: Arrow proportions, as fractions of the scene's size.
SHAFT_RADIUS = 0.0045
HEAD_RADIUS = 0.013
HEAD_LENGTH = 0.035
MEMBER_RADIUS = 0.003
GAP_RADIUS = 0.0015


def send_marks(vis, stories: Sequence[Mapping], payload_shapes: Sequence[Mapping],
               span: float) -> None:
    """Draw every story's marks (hidden until the page's script shows them)."""
    import meshcat.geometry as mg

    head = _cone(HEAD_RADIUS * span, HEAD_LENGTH * span)
    shaft = z_cylinder(1.0, SHAFT_RADIUS * span)
    root = vis["replay"]

    def basic(color, **extra):
        return mg.MeshBasicMaterial(color=hex_color(color), **extra)

    def arrow(path: str, color, double: bool = False) -> None:
        node = root[path]
        node["shaft"].set_object(shaft, basic(color))
        node["head"].set_object(head, basic(color))
        if double:
            node["head2"].set_object(head, basic(color))
        node.set_property("visible", False)

    for story in stories:
        for h in story["handon"]:
            arrow(h["path"] + "/force", HANDON_FORCE_COLOR)
            arrow(h["path"] + "/moment", HANDON_MOMENT_COLOR, double=True)
        for w in story["measured"]:
            arrow(w["path"] + "/force", MEASURED_COLOR)
            arrow(w["path"] + "/moment", MEASURED_COLOR, double=True)
        for member in story["members"]:
            node = root[member["path"]]
            node.set_object(z_cylinder(1.0, MEMBER_RADIUS * span), basic(TENSION_COLOR))
            node.set_property("visible", False)
        for i in range(len(story["arms"])):
            node = root[f"{story['gap_path']}_{i}"]
            node.set_object(z_cylinder(1.0, GAP_RADIUS * span), basic(GHOST_COLOR))
            node.set_property("visible", False)
    for story, shape in zip(stories, payload_shapes, strict=True):
        if story["ghost"] is not None:
            geometry = payload_geometry(shape)[0]
            node = root[story["ghost"]["path"]]
            node.set_object(geometry, basic(GHOST_COLOR, wireframe=True, transparent=True,
                                            opacity=0.55))
            node.set_property("visible", False)


def _cone(radius: float, height: float):
    """A cone along z, base (radius) at z = 0, apex at z = height, as a meshcat mesh."""
    import meshcat.geometry as mg
    import trimesh

    mesh = trimesh.creation.cone(radius=radius, height=height, sections=24)
    return mg.StlMeshGeometry.from_stream(io.BytesIO(mesh.export(file_type="stl")))

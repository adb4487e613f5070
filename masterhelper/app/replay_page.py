"""The replay page: meshcat's own static page plus the story overlay.

:func:`with_overlay` adds to a page that meshcat's ``static_html()`` made (its
viewer, three.js and the scene inline) two scripts before ``</body>``: the
story as JSON (``<script type="application/json" id="masterhelper-replay">``)
and ``replay_overlay.js``, which draws it on meshcat's viewer. :func:`live_page`
is the same for the live server: meshcat's ``/static/index.html`` (connected to
the server's websocket) with the same two scripts.
"""

from __future__ import annotations

import html
import json
from importlib import resources

from .replay_marks import HEAD_LENGTH
from .replay_story import page_style

#: Shortest arrow drawn (a fraction of the scene's size), so a small wrench stays visible.
MIN_ARROW = 0.06


def page_data(key_times, stories: list, span: float, title: str) -> dict:
    """The JSON the overlay reads: page style, frame times, the runs' stories."""
    key_times = [float(f"{x:.9g}") for x in key_times]
    t0 = stories[0]["t0"] if stories else 0.0
    return {"title": title, "style": page_style(), "frames": key_times,
            "duration": key_times[-1] if key_times else 0.0, "t0": t0, "runs": stories,
            "marks": {"head_length": HEAD_LENGTH * span, "min_arrow": MIN_ARROW * span}}


def overlay_scripts(data: dict) -> str:
    """The two ``<script>`` elements (data, then code) to put before ``</body>``."""
    text = json.dumps(data, separators=(",", ":"), allow_nan=False)
    text = text.replace("</", "<\\/")  # never closes the script element early
    code = resources.files(__package__).joinpath("replay_overlay.js").read_text("utf-8")
    return (f'<script type="application/json" id="masterhelper-replay">{text}</script>\n'
            f"<script>\n{code}</script>\n")


def with_overlay(page: str, data: dict, title: str) -> str:
    """meshcat's static page with the story overlay and ``title``."""
    page = page.replace("<title>MeshCat</title>", f"<title>{html.escape(title)}</title>", 1)
    head, sep, tail = page.rpartition("</body>")
    if not sep:
        raise RuntimeError("meshcat's static page has no </body>")
    return head + overlay_scripts(data) + sep + tail


def live_page(data: dict, title: str) -> str:
    """meshcat's live page (its viewer from ``/static/``, the scene over the websocket)
    with the story overlay."""
    index = resources.files("meshcat").joinpath("viewer/dist/index.html").read_text("utf-8")
    index = index.replace('src="main.min.js"', 'src="/static/main.min.js"', 1)
    return with_overlay(index, data, title)

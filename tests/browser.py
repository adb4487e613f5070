"""Screenshots of a meshcat replay page in headless Chromium, for tests.

Chromium's ``--screenshot`` mode cannot run a script after the page loads, so
:func:`seekable_copy` writes a copy of the page with one more ``<script>``: on
load it waits for the animation, pauses it and seeks to the time given in
the URL's hash (``page.html#t=1.5``), then puts a 6 px green square in the
top-left corner (:data:`MARK_COLOR`, see :func:`seeked`). :func:`screenshots` then takes one
picture per time, in parallel, with the flags that work on a headless
machine (software WebGL through SwiftShader, no network use).
"""

from __future__ import annotations

import subprocess
import tempfile
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from masterhelper.app.replay_still import chromium_command, find_chromium

SEEK_SCRIPT = """
<script>
window.addEventListener("load", function () {
  var t = parseFloat(new URLSearchParams(location.hash.slice(1)).get("t") || "0");
  function seek() {
    if (typeof viewer === "undefined" || viewer.animator.actions.length === 0) {
      setTimeout(seek, 20);
      return;
    }
    viewer.animator.pause();
    viewer.animator.seek(t);
    var mark = document.createElement("div");  // proof in the picture that the seek ran
    mark.style.cssText = "position:fixed;left:0;top:0;width:6px;height:6px;z-index:9;"
                       + "background:rgb(0,255,0)";
    document.body.appendChild(mark);
  }
  seek();
});
</script>
"""

MARK_COLOR = (0, 255, 0)
MARK_SIZE = 6

def chromium() -> str | None:
    """Path of the Chromium executable, or None if it is not installed."""
    return find_chromium()


def seekable_copy(page: Path, out: Path | None = None) -> Path:
    """Copy ``page`` with :data:`SEEK_SCRIPT` added before ``</body>``."""
    page = Path(page)
    out = Path(out) if out is not None else page.with_name(page.stem + ".seek.html")
    text = page.read_text(encoding="utf-8")
    head, sep, tail = text.rpartition("</body>")
    if not sep:
        raise ValueError(f"{page}: no </body> to add the seek script before")
    out.write_text(head + SEEK_SCRIPT + sep + tail, encoding="utf-8")
    return out


def screenshots(page: Path, times: Sequence[float], out_dir: Path, *,
                size: tuple[int, int] = (1024, 768), budget_ms: int = 5000,
                timeout: float = 90.0, inject: bool = True) -> list[Path]:
    """PNG screenshots of a replay page with its animation paused at each time.

    Args:
        page: The replay HTML file (not modified).
        times: Animation times to show [s].
        out_dir: Folder for the PNGs, ``shot_<i>.png``.
        size: Window width and height [px].
        budget_ms: Chromium's virtual-time budget for loading and rendering.
        timeout: Wall-clock limit per screenshot [s].
        inject: Add :data:`SEEK_SCRIPT` (and its mark); False opens the page itself
            at ``#t=`` (a replay page pauses there by itself).

    Returns:
        The PNG paths, in the order of ``times``.
    """
    exe = chromium()
    if exe is None:
        raise RuntimeError("chromium is not installed")
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    seekable = seekable_copy(page, out_dir / "page.seek.html") if inject else Path(page)
    jobs = []
    with tempfile.TemporaryDirectory() as profiles:
        for i, t in enumerate(times):
            png = out_dir / f"shot_{i}.png"
            png.unlink(missing_ok=True)
            profile = Path(profiles) / str(i)
            args = chromium_command(exe, f"{seekable.resolve().as_uri()}#t={t:.6g}", png,
                                    profile, size=size, budget_ms=budget_ms)
            jobs.append((png, subprocess.Popen(args, stdout=subprocess.PIPE,
                                               stderr=subprocess.STDOUT)))
        for png, proc in jobs:
            try:
                log, _ = proc.communicate(timeout=timeout)
            except subprocess.TimeoutExpired:
                proc.kill()
                log, _ = proc.communicate()
            if not png.is_file():
                tail = log.decode("utf-8", "replace")[-2000:]
                raise RuntimeError(f"chromium wrote no screenshot {png.name} "
                                   f"(exit {proc.returncode}):\n{tail}")
    return [png for png, _ in jobs]


def read_rgb(png: Path) -> np.ndarray:
    """The PNG's pixels, shape (H, W, 3), uint8."""
    from PIL import Image

    with Image.open(png) as image:
        return np.asarray(image.convert("RGB"))


def seeked(rgb: np.ndarray) -> bool:
    """Whether the seek script's mark is in the picture (the page was paused and seeked)."""
    corner = rgb[:MARK_SIZE - 1, :MARK_SIZE - 1].reshape(-1, 3).astype(int)
    return bool(np.all(np.abs(corner - MARK_COLOR) <= 8))


def without_mark(rgb: np.ndarray) -> np.ndarray:
    """A copy of the picture with the mark's corner painted like its neighbour."""
    out = rgb.copy()
    out[:MARK_SIZE + 1, :MARK_SIZE + 1] = rgb[MARK_SIZE + 2, MARK_SIZE + 2]
    return out

"""Stills of a replay page: headless Chromium, paused at one instant.

:func:`render_still` opens ``page.html#t=<at>`` (the page pauses there by
itself) in headless Chromium with software WebGL and no network use, and
writes its screenshot. Chromium is the Debian package ``chromium`` (plus
``fonts-dejavu-core`` for the overlay's text); without it, :class:`ChromiumMissing`.
"""

from __future__ import annotations

import contextlib
import math
import os
import shutil
import subprocess
import tempfile
from pathlib import Path

from ..errors import InvalidValue, MasterHelperError

#: The Debian package that provides the browser.
CHROMIUM_PACKAGE = "chromium"
#: Window size of a still [px].
STILL_SIZE = (1024, 768)
#: Flags that render on a headless machine (software WebGL, nothing from the network).
FLAGS = (
    "--headless", "--no-sandbox", "--disable-gpu", "--enable-unsafe-swiftshader",
    "--disable-quic", "--no-first-run", "--disable-background-networking",
    "--disable-component-update", "--disable-sync", "--hide-scrollbars",
)


class ChromiumMissing(MasterHelperError):
    """No Chromium to render a still with."""

    def __init__(self):
        super().__init__(f"--png needs headless Chromium: install the Debian package "
                         f"{CHROMIUM_PACKAGE!r} (apt-get install {CHROMIUM_PACKAGE} "
                         "fonts-dejavu-core)")


class StillFailed(MasterHelperError):
    """Chromium ran but wrote no picture."""


def find_chromium() -> str | None:
    """Path of the Chromium executable, or None if it is not installed."""
    return shutil.which("chromium") or shutil.which("chromium-browser")


def chromium_command(exe: str, url: str, png: Path, profile: Path, *,
                     size: tuple[int, int] = STILL_SIZE, budget_ms: int = 5000) -> list[str]:
    """The command line that writes ``url``'s screenshot to ``png``."""
    return [exe, *FLAGS, f"--user-data-dir={profile}", f"--window-size={size[0]},{size[1]}",
            f"--virtual-time-budget={budget_ms}", f"--screenshot={png}", url]


def instant_url(page: str | os.PathLike, at: float | None) -> str:
    """``file://.../page.html#t=<at>`` (no fragment if ``at`` is None)."""
    url = Path(page).resolve().as_uri()
    return url if at is None else f"{url}#t={at:.6g}"


def parse_instant(text, duration: float, field: str = "--at") -> float:
    """A time in the run [s] from the command line: a number in [0, ``duration``].

    Raises:
        InvalidValue: not a number, not finite, negative or beyond the run.
    """
    try:
        value = float(text)
    except (TypeError, ValueError):
        raise InvalidValue(field, text, "expected a time in seconds, e.g. 1.25") from None
    if not math.isfinite(value):
        raise InvalidValue(field, text, "expected a finite time in seconds")
    if value < 0:
        raise InvalidValue(field, text, "a time in the run cannot be negative")
    if value > duration + 1e-9:
        raise InvalidValue(field, text, f"beyond the run, which lasts {duration:g} s")
    return value


def render_still(page: str | os.PathLike, at: float, png: str | os.PathLike, *,
                 size: tuple[int, int] = STILL_SIZE, budget_ms: int = 5000,
                 timeout: float = 120.0) -> Path:
    """Screenshot of ``page`` paused at ``at`` [s], written atomically to ``png``.

    Raises:
        ChromiumMissing: Chromium is not installed.
        StillFailed: Chromium wrote no picture (its last output line is said).
    """
    exe = find_chromium()
    if exe is None:
        raise ChromiumMissing()
    png = Path(png)
    png.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{png.name}.", suffix=".png", dir=png.parent)
    os.close(fd)
    os.unlink(tmp)
    try:
        with tempfile.TemporaryDirectory(prefix="masterhelper-chromium-") as profile:
            command = chromium_command(exe, instant_url(page, at), Path(tmp), Path(profile),
                                       size=size, budget_ms=budget_ms)
            try:
                done = subprocess.run(command, stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                                      timeout=timeout, check=False)
                output = done.stdout.decode("utf-8", "replace").strip().splitlines()
            except subprocess.TimeoutExpired:
                output = [f"no picture after {timeout:g} s"]
        if not Path(tmp).is_file():
            raise StillFailed(f"chromium wrote no still of {page}: "
                              f"{output[-1] if output else 'no output'}")
        os.replace(tmp, png)
    finally:
        with contextlib.suppress(OSError):
            os.unlink(tmp)
    return png

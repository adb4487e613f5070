"""Scenario overrides as the command line gives them: ``KEY=VALUE`` pairs, each VALUE
read as a TOML value (bare words are strings)."""

from __future__ import annotations

try:
    import tomllib
except ModuleNotFoundError:  # Python 3.10
    import tomli as tomllib  # type: ignore[no-redef]

from ..errors import MasterHelperError


def toml_value(text: str):
    """``text`` as a TOML value (``4``, ``[1, 2]``, ``true``), else the bare string."""
    try:
        return tomllib.loads(f"v = {text}")["v"]
    except tomllib.TOMLDecodeError:
        return text


def parse_set(items: list[str]) -> dict:
    """``KEY=VALUE`` pairs (``--set``) as ``{KEY: value}``.

    Raises:
        MasterHelperError: an item without ``=`` or without a key.
    """
    out = {}
    for item in items:
        key, sep, text = item.partition("=")
        if not sep or not key:
            raise MasterHelperError(f"--set {item!r}: expected KEY=VALUE, e.g. ring.m=4")
        out[key] = toml_value(text)
    return out

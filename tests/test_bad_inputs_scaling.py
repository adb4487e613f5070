"""The bad-input catalogue of ``control.time_scaling``: each case ends with
exit code 2, one line on stderr naming the field and the bad value, no traceback, and
nothing written (as tests/test_bad_inputs_limits.py, in-process through ``main``)."""

from __future__ import annotations

from pathlib import Path

import pytest

from masterhelper.cli import main

SCENARIOS = Path(__file__).resolve().parent.parent / "scenarios"
ANCHOR = 'allocator = "master-helper"'

#: case -> (the [control] lines added, the field named, the value named, more words)
CASES: dict[str, tuple[str, str, str, tuple[str, ...]]] = {
    "unknown-mode": ('time_scaling = "onlin"', "control.time_scaling", "'onlin'",
                     ("did you mean 'online'",)),
    "mode-a-number": ("time_scaling = 3", "control.time_scaling", "3", ("expected",)),
    "mode-a-bool": ("time_scaling = true", "control.time_scaling", "True", ("expected",)),
    "mode-a-list": ('time_scaling = ["online"]', "control.time_scaling", "['online']",
                    ("expected",)),
    "table-unknown-mode": ('time_scaling = { mode = "offline" }', "control.time_scaling.mode",
                           "'offline'", ("expected one of",)),
    "table-mode-a-number": ("time_scaling = { mode = 1 }", "control.time_scaling.mode", "1",
                            ("expected a string",)),
    "table-unknown-key": ("time_scaling = { mode = \"online\", marign = 0.1 }",
                          "control.time_scaling.marign", "marign", ("did you mean 'margin'",)),
    "margin-one": ("time_scaling = { margin = 1.0 }", "control.time_scaling.margin", "1.0",
                   ("below 1",)),
    "margin-negative": ("time_scaling = { margin = -0.1 }", "control.time_scaling.margin",
                        "-0.1", ("must be >= 0",)),
    "margin-text": ('time_scaling = { margin = "5 %" }', "control.time_scaling.margin",
                    "'5 %'", ("expected a number",)),
    "kp-negative": ("time_scaling = { kp = -1.0 }", "control.time_scaling.kp", "-1.0",
                    ("must be >= 0",)),
    "kd-text": ('time_scaling = { kd = "fast" }', "control.time_scaling.kd", "'fast'",
                ("expected a number",)),
    "max-delay-zero": ("time_scaling = { max_delay_s = 0.0 }",
                       "control.time_scaling.max_delay_s", "0.0", ("must be > 0",)),
}


def _tree(root: Path) -> dict[str, bytes | None]:
    return {str(p.relative_to(root)): (p.read_bytes() if p.is_file() else None)
            for p in sorted(root.rglob("*"))}


@pytest.mark.parametrize("case_id", list(CASES))
def test_bad_time_scaling_exits_2_with_one_line(case_id, tmp_path, capsys):
    lines_added, key, value, also = CASES[case_id]
    text = (SCENARIOS / "ur5_pair_box.toml").read_text()
    assert ANCHOR in text
    scenario = tmp_path / "case.toml"
    scenario.write_text(text.replace(ANCHOR, f"{ANCHOR}\n{lines_added}", 1))
    out = tmp_path / "runs" / "case"
    before = _tree(tmp_path)
    code = main(["run", str(scenario), "--out", str(out), "--quiet"])
    err = capsys.readouterr().err
    lines = err.splitlines()
    assert code == 2, err
    assert len(lines) == 1 and lines[0].startswith("masterhelper: error: "), err
    assert "Traceback" not in err
    assert f"[{key}]" in lines[0], f"field {key!r} not named in: {lines[0]}"
    assert value in lines[0], f"value {value!r} not named in: {lines[0]}"
    for word in also:
        assert word in lines[0], f"{word!r} missing from: {lines[0]}"
    assert not out.exists() and _tree(tmp_path) == before

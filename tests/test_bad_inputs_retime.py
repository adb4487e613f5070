"""Bad input to ``retime`` and ``trajectory.timing``: exit code 2, one line
on stderr naming the field and the bad value, no traceback, nothing written.

Each case runs in-process through :func:`masterhelper.cli.main` on a bundled scenario
(edited in a temporary copy where the case is in the file).
"""

from __future__ import annotations

from pathlib import Path

import pytest

from masterhelper.cli import main

SCENARIOS = Path(__file__).resolve().parent.parent / "scenarios"
MINJERK = 'type = "min-jerk"\nduration = 3.0'

CASES = {
    # (scenario edit or None, argv after the scenario, text the line must hold)
    "unknown-timing": ((MINJERK, MINJERK + '\ntiming = "fastst"'), ["run"],
                       ("trajectory.timing", "'fastst'", "did you mean 'fastest'")),
    "timing-not-a-string": ((MINJERK, MINJERK + "\ntiming = 1"), ["run"],
                            ("trajectory.timing", "1")),
    "grid-too-small": (None, ["retime", "--grid", "2"], ("--grid", "2", "points")),
    "grid-not-a-number": (None, ["retime", "--grid", "many"], ("--grid", "'many'")),
    "margin-too-large": (None, ["retime", "--margin", "0.7"], ("--margin", "0.7")),
    "margin-negative": (None, ["retime", "--margin", "-0.1"], ("--margin", "-0.1")),
    "margin-nan": (None, ["retime", "--margin", "nan"], ("--margin", "nan")),
    "unknown-allocator": (None, ["retime", "--allocators", "qpp"],
                          ("--allocators", "'qpp'", "did you mean 'qp'")),
    "fastest-beyond-static-capacity": (None, ["run", "--allocator", "master-only", "--set",
                                              "trajectory.timing=fastest"],
                                       ("trajectory.timing", "static capacity",
                                        "wrist_1_joint", "s = ")),
}


def _tree(root: Path) -> set:
    return {p.relative_to(root) for p in root.rglob("*")}


@pytest.mark.parametrize("case_id", list(CASES))
def test_bad_retime_input(case_id, tmp_path, capfd, monkeypatch):
    edit, argv, expected = CASES[case_id]
    scenario = "ur5_pair_box"
    if edit is not None:
        text = (SCENARIOS / "ur5_pair_box.toml").read_text()
        assert edit[0] in text
        path = tmp_path / "case.toml"
        path.write_text(text.replace(edit[0], edit[1], 1))
        scenario = str(path)
    out = tmp_path / "out"
    command, rest = argv[0], argv[1:]
    full = [command, scenario, "--out", str(out), *rest]
    if command == "run":
        full += ["--quiet", "--no-plots", "--no-replay"]
    monkeypatch.chdir(tmp_path)
    before = _tree(tmp_path)
    try:
        code = main(full)
    except SystemExit as exc:  # argparse
        code = exc.code
    captured = capfd.readouterr()
    lines = [line for line in captured.err.splitlines() if line.strip()]
    assert code == 2, captured.err
    assert len(lines) == 1, lines
    assert "Traceback" not in captured.err
    for text in expected:
        assert text in lines[0], (text, lines[0])
    assert _tree(tmp_path) == before and not out.exists()

"""The README's promises: its Python example runs, its scenario docs cover every key."""

from __future__ import annotations

import re
import subprocess
import sys

from masterhelper.app.schema import SCHEMA, describe_schema

from conftest import ROOT

README = (ROOT / "README.md").read_text()


def test_readme_starts_with_the_two_commands():
    first_block = re.search(r"```sh\n(.*?)```", README, re.S).group(1)
    assert first_block.splitlines()[0].startswith("make demo")
    assert first_block.splitlines()[1].startswith("make test")


def test_python_example_runs_a_whole_team_from_plan_to_results():
    code = re.search(r"## Python\n\n.*?```python\n(.*?)```", README, re.S).group(1)
    for step in ("mh.Team(", "mh.MinimumJerk(", "mh.plan(", "mh.make_controller(",
                 "mh.Simulator(", "sim.run("):
        assert step in code, step
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         timeout=300, cwd=ROOT)
    assert out.returncode == 0, out.stderr
    lines = out.stdout.strip().splitlines()
    assert lines[0] == "grasp map (6, 12)"
    done = re.fullmatch(r"complete: True, max position error ([0-9.]+) mm", lines[1])
    assert done and float(done.group(1)) < 1.0, lines[1]
    clipped = {m.group(1): float(m.group(2)) for m in (
        re.fullmatch(r"(\w+): peak \|tau\| [0-9.]+ N m, saturated ([0-9.]+) s", line)
        for line in lines[2:]) if m}
    assert clipped["left"] > 0.0 and clipped["right"] == 0.0, lines  # the master is clipped


def test_every_scenario_key_is_documented():
    for section, keys in SCHEMA.items():
        for key in keys:
            assert f"| `{key}` |" in README, f"README does not document {section}.{key}"
    # The tables are the schema's own (types, defaults, meanings), not a stale copy.
    assert describe_schema().strip() in README

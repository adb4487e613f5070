"""The package as a user gets it: a wheel installed (not editable) into a fresh venv.

Builds the wheel, installs it into a new virtual environment, and runs the CLI
from an empty folder: the bundled scenarios and robots must come from inside
the package. The wheel is installed without its dependencies; the heavy ones
(Pinocchio, MuJoCo, meshcat, ...) are made visible to the new venv as plain
path entries to this test's own site-packages (no ``.pth`` of theirs runs, so
an editable install of masterhelper there stays invisible), and ``pip check``
proves that the wheel's declared requirements are met by them.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import venv
import zipfile
from pathlib import Path

import pytest

from conftest import ROOT


def _site_dirs() -> list[str]:
    """This interpreter's site-packages folders (a venv's, the cmeel prefix's), in order
    (``make``'s .venv lies inside the checkout: site-packages folders are never the
    source tree, and the new venv's own site-packages comes first on its path)."""
    return [p for p in sys.path if Path(p).name in ("site-packages", "dist-packages")
            and Path(p).is_dir()]


@pytest.fixture(scope="module")
def installed(tmp_path_factory):
    """The ``masterhelper`` console script of a fresh venv holding the built wheel."""
    tmp = tmp_path_factory.mktemp("wheel")
    dist = tmp / "dist"
    # No build isolation: the build requirements are in this venv (make setup puts
    # them there) and the compiled part's build folder is reused, not rebuilt.
    subprocess.run([sys.executable, "-m", "pip", "wheel", "--no-deps", "--no-build-isolation",
                    "-q", "-w", str(dist), str(ROOT)], check=True, timeout=900)
    wheel = next(dist.glob("masterhelper-*.whl"))
    env_dir = tmp / "venv"
    venv.EnvBuilder(with_pip=False).create(env_dir)
    py = env_dir / "bin" / "python"
    site = Path(subprocess.run([str(py), "-c", "import sysconfig; print(sysconfig.get_path("
                                "'purelib'))"], capture_output=True, text=True,
                               check=True).stdout.strip())
    (site / "test-dependencies.pth").write_text("\n".join(_site_dirs()) + "\n")
    # This environment's pip installs into the new venv (--python), a real wheel install.
    subprocess.run([sys.executable, "-m", "pip", "--python", str(py), "install", "-q",
                    "--no-deps", "--no-index", "--disable-pip-version-check", str(wheel)],
                   check=True, timeout=900)
    return env_dir / "bin" / "masterhelper"


def _run(exe: Path, args: list[str], cwd: Path, timeout: float = 600):
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "VIRTUAL_ENV")}
    return subprocess.run([str(exe), *args], cwd=cwd, capture_output=True, text=True,
                          timeout=timeout, env=env)


def test_wheel_holds_the_compiled_part_and_the_bundled_files(installed):
    wheel = next(installed.parents[2].glob("dist/masterhelper-*.whl"))
    names = zipfile.ZipFile(wheel).namelist()
    assert any(n.startswith("masterhelper/_cascade") and n.endswith(".so") for n in names)
    assert "masterhelper/scenarios/paper_planar.toml" in names
    assert "masterhelper/robots/planar3.urdf" in names and "masterhelper/py.typed" in names


def test_installed_wheel_is_not_the_source_tree(installed, tmp_path):
    py = installed.parent / "python"
    out = subprocess.run([str(py), "-c", "import masterhelper; print(masterhelper.__file__)"],
                         cwd=tmp_path, capture_output=True, text=True, check=True)
    path = Path(out.stdout.strip()).resolve()
    venv_root = installed.parents[1].resolve()
    assert "site-packages" in path.parts and venv_root in path.parents
    assert ROOT not in path.parents


def test_installed_wheel_declares_what_it_needs(installed, tmp_path):
    """``pip check`` in the new venv: every requirement the wheel declares is met."""
    py = installed.parent / "python"
    out = subprocess.run([sys.executable, "-m", "pip", "--python", str(py), "check"],
                         cwd=tmp_path, capture_output=True, text=True)
    assert out.returncode == 0, out.stdout + out.stderr
    meta = subprocess.run([str(py), "-c", "import importlib.metadata as m; "
                           "print(m.distribution('masterhelper').requires)"],
                          cwd=tmp_path, capture_output=True, text=True, check=True)
    assert "pin==4.1.0" in meta.stdout and "mujoco" in meta.stdout


def test_scenarios_lists_the_bundled_ones_from_an_empty_folder(installed, tmp_path):
    out = _run(installed, ["scenarios"], tmp_path)
    assert out.returncode == 0, out.stderr
    names = [line.split()[0] for line in out.stdout.splitlines() if line.strip()]
    assert {"paper_planar", "ur5_pair_box", "panda_pair", "ur5_ring"} <= set(names)


def test_demo_runs_from_an_empty_folder(installed, tmp_path):
    out = _run(installed, ["demo", "--out", "runs"], tmp_path)
    assert out.returncode == 0, out.stderr
    summary = json.loads((tmp_path / "runs" / "paper_planar" / "summary.json").read_text())
    assert summary["complete"] and summary["tracking"]["max_position_error_m"] < 1e-3
    assert (tmp_path / "runs" / "paper_planar" / "replay.html").stat().st_size > 10_000


def test_a_six_dof_run_from_an_empty_folder(installed, tmp_path):
    out = _run(installed, ["run", "ur5_pair_box", "--quiet", "--no-replay", "--out", "r",
                           "--set", "simulation.duration=0.3"], tmp_path)
    assert out.returncode == 0, out.stderr
    summary = json.loads((tmp_path / "r" / "summary.json").read_text())
    assert summary["complete"] and all(a["max_limit_violation"] <= 1e-9
                                       for a in summary["arms"])

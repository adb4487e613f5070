"""The allocator registry: one decorated class is all a new allocator needs.

An allocator defined here, in a test file, runs through ``run``, ``compare``
and ``verify`` (and the CLI's ``--allocator``) with no other change.
"""

from __future__ import annotations

import json

import numpy as np
import pytest

from masterhelper.app.compare import compare
from masterhelper.app.runner import VERIFY_TOLERANCE, run, verify
from masterhelper.app.scenario import load
from masterhelper.cli import main
from masterhelper.control import (
    REGISTRY,
    BaselineController,
    Option,
    allocator_names,
    make_controller,
    register_allocator,
)
from masterhelper.errors import InvalidValue, ScenarioError

NAME = "test-least-squares"


class LeastSquares(BaselineController):
    """The object wrench split by least squares on the grasp map (a test allocator)."""

    name = NAME
    summary = "least-squares split (defined in a test)"
    OPTIONS = {"rcond": Option(None, "cut-off ratio of small singular values")}

    def __init__(self, team, kp=100.0, kd=20.0, rcond=None, *, feedback=None):
        super().__init__(team, kp, kd, feedback=feedback)
        if rcond is not None and not (isinstance(rcond, float) and rcond >= 0):
            raise InvalidValue("rcond", rcond, "expected a number >= 0")
        self.rcond = rcond

    def split(self, w_O, tau0, J):
        F = np.linalg.lstsq(self.G, w_O, rcond=self.rcond)[0]
        return F.reshape(self.team.m, self.team.dim)


@pytest.fixture
def registered():
    register_allocator(LeastSquares)
    yield NAME
    REGISTRY.pop(NAME)


def test_registered_allocator_is_listed_and_built(registered, ur5_pair):
    assert registered in allocator_names()
    ctrl = make_controller(ur5_pair.team, registered, rcond=1e-12)
    assert isinstance(ctrl, LeastSquares) and ctrl.rcond == 1e-12
    with pytest.raises(InvalidValue, match="did you mean 'rcond'"):
        make_controller(ur5_pair.team, registered, rcnd=1.0)


def test_registered_allocator_runs_through_verify_run_and_compare(registered, tmp_path):
    sc = load("ur5_pair_box", {"simulation.duration": 0.05, "control.allocator": registered})
    result = verify(sc, states=5)
    assert max(result["max_joint_acc_error"], result["max_object_acc_error"]) <= VERIFY_TOLERANCE
    out = run(sc, tmp_path / "run", plots=False, replay=False)
    assert out.summary["allocator"] == registered and out.log.complete
    assert out.summary["tracking"]["max_position_error_m"] < 1e-4
    rows, _ = compare(sc, tmp_path / "cmp", allocators=[registered, "master-helper"],
                      progress=False)
    assert [r["allocator"] for r in rows] == [registered, "master-helper"]
    assert rows[0]["status"] == "complete"


def test_registered_allocator_from_the_cli_and_its_options_from_a_scenario(registered,
                                                                           tmp_path, capsys):
    code = main(["run", "ur5_pair_box", "--allocator", registered, "--no-plots", "--no-replay",
                 "--quiet", "--out", str(tmp_path / "cli"), "--set", "simulation.duration=0.02",
                 "--set", f"control.options.{registered}.rcond=1e-10"])
    assert code == 0
    summary = json.loads((tmp_path / "cli" / "summary.json").read_text())
    assert summary["allocator"] == registered
    with pytest.raises(ScenarioError, match=rf"control\.options\.{registered}\.rcond"):
        load("ur5_pair_box", {f"control.options.{registered}.rcond": "big"})
    assert registered in capsys.readouterr().out


def test_options_of_a_builtin_allocator_come_from_the_scenario():
    sc = load("ur5_pair_box", {"control.options.erhart-hirche.alpha": [0.25, 0.75]})
    from masterhelper.app.runner import controller_for

    np.testing.assert_array_equal(controller_for(sc, "erhart-hirche").alpha, [0.25, 0.75])
    with pytest.raises(ScenarioError, match=r"control\.options\.erhart-hirche\.alpha.*sum to 1"):
        load("ur5_pair_box", {"control.options.erhart-hirche.alpha": [0.5, 0.75]})
    with pytest.raises(ScenarioError, match=r"control\.options\.qpp\]: unknown allocator; "
                                            "did you mean 'qp'"):
        load("ur5_pair_box", {"control.options.qpp.accuracy": 1e-9})

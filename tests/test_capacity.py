"""``masterhelper capacity``: the largest payload each allocator carries, and --order auto.

Behaviour tier: the bisection against simulation (a run just below capacity has
nothing unmet and no arm over its limits, just above something is unmet), the
ordering of the allocators' capacities, the order search, the JSON and bad input.
Scenarios are shortened with ``simulation.duration`` overrides (the capacity is
then that of the shortened reference, and the runs cover the same instants), and
the ordering test uses a 1 % tolerance, to keep this file to tens of seconds.
"""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from masterhelper.app import capacity as cap
from masterhelper.app.runner import reference_for, run
from masterhelper.app.scenario import load
from masterhelper.cli import main
from masterhelper.control.state import ReferenceSample, TeamState

#: Unmet torque [N m] a run may show and still count as "nothing unmet" (round-off).
RUN_UNMET_TOL = 1e-6
#: ... and the least it must show at 1.05x capacity.
RUN_UNMET_MIN = 1e-3

SHORT = {"simulation.duration": 0.5}


@pytest.fixture(scope="module")
def ur5_short():
    sc = load("ur5_pair_box", SHORT)
    return sc, reference_for(sc)


@pytest.fixture(scope="module")
def ur5_mh(ur5_short):
    sc, ref = ur5_short
    return cap.capacity(sc, ref, "master-helper")


def _run_at(mass: float, allocator: str, tmp_path, tag: str) -> dict:
    sc = load("ur5_pair_box", {**SHORT, "payload.mass": mass})
    return run(sc, tmp_path / tag, allocator, plots=False, replay=False).summary


def test_bisection_against_simulation(ur5_mh, tmp_path):
    """0.97x capacity: the simulated run meets every torque within every limit;
    1.05x: some torque is unmet (master-helper, ur5_pair_box, first 0.5 s)."""
    m = ur5_mh.max_payload_kg
    assert m is not None and m > 0
    below = _run_at(0.97 * m, "master-helper", tmp_path, "below")
    assert below["complete"]
    assert below["unmet_deficit"]["max_norm"] <= RUN_UNMET_TOL
    assert max(a["max_limit_violation"] for a in below["arms"]) <= cap.LIMIT_TOL
    above = _run_at(1.05 * m, "master-helper", tmp_path, "above")
    assert above["unmet_deficit"]["max_norm"] >= RUN_UNMET_MIN


def test_capacity_is_bracketed_to_tolerance(ur5_short, ur5_mh):
    """The capacity holds on every instant and 0.1 % more fails at the reported time."""
    sc, ref = ur5_short
    ev = cap.Evaluator(sc, ref, "master-helper")
    n = len(ref.times)
    m = ur5_mh.max_payload_kg
    assert ev.check(m, range(n)) is None
    bad = ev.check(m * (1 + cap.TOLERANCE), range(n))
    assert bad is not None
    lim = ur5_mh.limiting
    assert lim is not None and lim.arm in ("left", "right") and lim.joint
    assert 0.0 <= lim.t <= 0.5


@pytest.mark.parametrize("name, sets", [
    ("ur5_pair_box", SHORT),
    ("panda_pair", SHORT),
    ("ur5_ring", {**SHORT, "ring.m": 3}),
    ("paper_planar", SHORT),
])
def test_qp_above_master_helper_above_master_only(name, sets):
    """capacity(qp) >= capacity(master-helper) >= capacity(master-only): a split the
    cascade finds within the limits is one the QP can find, and master-only carries
    only what the master alone can, which the cascade carries too. Unbounded (None)
    counts as infinite (paper_planar's helper has no limits)."""
    tol = 1e-2
    sc = load(name, sets)
    ref = reference_for(sc)
    got = {a: cap.capacity(sc, ref, a, tolerance=tol, margins=False).value
           for a in ("qp", "master-helper", "master-only")}
    assert got["master-only"] < math.inf
    assert got["qp"] >= got["master-helper"] * (1 - tol)
    assert got["master-helper"] >= got["master-only"] * (1 - tol)


@pytest.mark.parametrize("order", [None, ["right", "left"]])
def test_order_auto_never_below_file_order(order):
    sets = dict(SHORT)
    if order is not None:
        sets["control.order"] = order
    sc = load("ur5_pair_box", sets)
    ref = reference_for(sc)
    search = cap.best_order(sc, ref)
    assert search.file.order == [a.name for a in sc.team.arms]
    assert search.best.value >= search.file.value
    assert search.orders_evaluated == 2  # m = 2: both orders (exhaustive)
    assert sorted(search.best.order) == ["left", "right"]


def test_order_auto_local_search_beyond_five_arms():
    """m = 6: a local search from the file order; never below it."""
    sc = load("ur5_ring", {"simulation.duration": 0.1})
    ref = reference_for(sc)
    search = cap.best_order(sc, ref, tolerance=1e-2)
    assert search.method.startswith("local search")
    assert search.best.value >= search.file.value
    assert search.orders_evaluated >= 1 + 15  # at least one round of pairwise swaps


def test_run_resolves_control_order_auto(tmp_path):
    sc = load("ur5_pair_box", {"simulation.duration": 0.05, "control.order": "auto"})
    assert sc.order_auto
    summary = run(sc, tmp_path / "auto", plots=False, replay=False).summary
    chosen = summary["order"]["chosen"]
    assert [a["name"] for a in summary["arms"]] == chosen
    assert summary["order"]["max_payload_kg"] >= summary["order"]["file_max_payload_kg"]


def test_cli_json_format(tmp_path, capsys):
    out, js = tmp_path / "out", tmp_path / "cap.json"
    code = main(["capacity", "paper_planar", "--set", "simulation.duration=0.4",
                 "--allocator", "master-helper", "master-only", "--json", str(js),
                 "--out", str(out)])
    assert code == 0
    data = json.loads(js.read_text())
    assert set(data) == {"scenario", "tolerance", "allocators", "order", "scenario_mass_kg",
                         "reference_limits", "provenance"}
    assert data["scenario"] == "paper_planar" and data["tolerance"] == cap.TOLERANCE
    assert data["order"] == ["master", "helper"]
    assert list(data["allocators"]) == ["master-helper", "master-only"]
    for entry in data["allocators"].values():
        assert set(entry) == {"max_payload_kg", "limiting", "reason", "followed",
                              "followed_reasons", "limiting_cause"}
        assert isinstance(entry["reason"], str) and entry["reason"]
    mh, mo = data["allocators"]["master-helper"], data["allocators"]["master-only"]
    assert mh["max_payload_kg"] is None and mh["limiting"] is None  # helper unlimited
    assert "unbounded" in mh["reason"] and "'helper'" in mh["reason"]
    assert isinstance(mo["max_payload_kg"], float) and mo["max_payload_kg"] > 0
    assert set(mo["limiting"]) == {"arm", "joint", "t"}
    assert mo["limiting"]["arm"] == "master"
    assert json.loads((out / "capacity.json").read_text()) == data
    assert (out / "capacity_margin.png").stat().st_size > 0
    printed = capsys.readouterr().out
    assert "unbounded" in printed and "master-only" in printed


def test_cli_no_plots_writes_the_json_alone_with_the_same_results(tmp_path, capsys):
    args = ["capacity", "paper_planar", "--set", "simulation.duration=0.4",
            "--allocator", "master-only"]
    assert main([*args, "--out", str(tmp_path / "plots")]) == 0
    assert main([*args, "--no-plots", "--out", str(tmp_path / "lean")]) == 0
    assert sorted(p.name for p in (tmp_path / "lean").iterdir()) == ["capacity.json"]
    with_plot, lean = (json.loads((tmp_path / d / "capacity.json").read_text())
                       for d in ("plots", "lean"))
    assert lean["allocators"] == with_plot["allocators"]
    assert "capacity_margin.png" not in capsys.readouterr().out.splitlines()[-1]


def test_cli_help_shows_the_tolerance_as_a_percentage(capsys):
    with pytest.raises(SystemExit):
        main(["capacity", "--help"])
    text = " ".join(capsys.readouterr().out.split())
    assert "bisected to 0.1 %)" in text and "%%" not in text


@pytest.mark.parametrize("argv, needle", [
    (["--allocator", "master-helpr"], "'master-helper'"),
    (["--order", "best"], "'best'"),
    (["--set", "control.order=\"bogus\""], "control.order"),
])
def test_bad_input_exits_2_with_one_line(argv, needle, tmp_path, capsys):
    out = tmp_path / "out"
    code = main(["capacity", "paper_planar", "--out", str(out), *argv])
    assert code == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and needle in err
    assert not out.exists()


def test_capacity_is_the_interval_from_the_lightest_mass():
    """The cascade's carried masses need not be an interval: in this ring order 40 kg
    is carried and 20 kg is not; the capacity is the top of the lightest interval,
    also when the search starts in the heavier one (payload.mass = 40)."""
    sc = load("ur5_ring", {"simulation.duration": 0.1, "payload.mass": 40.0})
    ref = reference_for(sc)
    order = ["arm1", "arm4", "arm3", "arm2", "arm5", "arm6"]
    ev = cap.Evaluator(sc, ref, "master-helper", order)
    n = len(ref.times)
    assert ev.check(40.0, range(n)) is None
    assert ev.check(20.0, range(n)) is not None
    got = cap.capacity(sc, ref, "master-helper", order, margins=False)
    assert got.max_payload_kg < 20.0
    assert "not an interval" in got.reason
    assert ev.check(got.max_payload_kg, range(n)) is None
    for m in np.geomspace(got.max_payload_kg / 100, got.max_payload_kg, 12):
        assert ev.check(float(m), range(n)) is None


class _SharedEvaluator(cap.Evaluator):
    """The evaluator with shared kinematics and flat steps, every step made."""

    AFFINE = False


class _PlainEvaluator(cap.Evaluator):
    """The evaluator as it was before sharing: a new TeamState per step, per-arm lists
    for every allocator, torques read from the per-arm steps, every step made."""

    steps = 0
    AFFINE = False

    def step(self, ctrl, k):
        _PlainEvaluator.steps += 1
        ref = self.ref
        q = [ref.q[p][k] for p in self.perm]
        v = [ref.v[p][k] for p in self.perm]
        a = [ref.a[p][k] for p in self.perm]
        self.evaluations += 1
        ctrl.reset()
        step = ctrl.allocate(TeamState(ctrl.team, q, v), ReferenceSample(q, v, a))
        for i, s in enumerate(step.arms):  # the per-arm objects agree with the flat torques
            assert (s.tau == step.torques[i]).all()
        return step


@pytest.mark.parametrize("allocator", ["master-helper", "pseudo-inverse"])
def test_shared_kinematics_and_flat_steps_give_the_same_capacity(ur5_short, allocator,
                                                                 monkeypatch):
    sc, ref = ur5_short
    sample = cap.subsample(len(ref.times), 40)  # a lean search: the same for both
    # Every step made on both sides (the affine table is test_capacity_affine.py's).
    monkeypatch.setattr("masterhelper.app.capacity_search.Evaluator", _SharedEvaluator)
    fast = cap.capacity(sc, ref, allocator, tolerance=1e-2, sample=list(sample))
    monkeypatch.setattr("masterhelper.app.capacity_search.Evaluator", _PlainEvaluator)
    plain = cap.capacity(sc, ref, allocator, tolerance=1e-2, sample=list(sample))
    assert _PlainEvaluator.steps >= plain.evaluations > 0
    assert fast.max_payload_kg == plain.max_payload_kg and fast.evaluations == plain.evaluations
    assert fast.limiting == plain.limiting
    np.testing.assert_array_equal(fast.margins, plain.margins)


@pytest.mark.parametrize("reference", [True, False])
def test_a_qp_step_after_reset_does_not_depend_on_the_steps_before(reference):
    """Capacity's steps are history-free: after ``reset`` the QP allocator's step equals
    a fresh controller's, the Python reference's and the compiled one's alike. This
    sequence, from a capacity search near the QP's capacity on ur5_pair_box, changed
    instant 136's torques by 80 N m (and made it fail) while ``reset`` re-initialised
    the old PROX-QP object, which kept its previous result and proximal parameters."""
    from masterhelper.app.capacity_eval import Evaluator

    sc = load("ur5_pair_box", {"control.options.qp.reference": reference})
    ev = Evaluator(sc, reference_for(sc), "qp")
    mass = 80.12720860462008
    fresh = ev.step(ev.controller(mass), 136)
    ctrl = ev.controller(mass)
    assert (type(ctrl).__name__ == "QPController") == reference
    for k in (75, 60, 24, 45, 1899, 1854, 1613, 1312, 0, 15, 30, 45):
        try:
            ev.step(ctrl, k)
        except Exception:  # an infeasible step is history too
            pass
    after = ev.step(ctrl, 136)
    for a, b in zip(after.torques, fresh.torques):
        np.testing.assert_array_equal(a, b)

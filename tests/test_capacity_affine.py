"""Capacity without the steps a mass surely carries (``app/capacity_affine.py``), and
a baseline's payload-free step terms shared across masses.

Unit tier: a baseline step (the QP's included) given another mass's
``StepTerms`` is the step made from scratch, bit for bit; every instant the
affine table calls surely carried is carried by the step itself, at masses on
both sides of the capacity, and the table calls some instants uncertain there
(so the check is not vacuous). Behaviour tier: the capacity command gives the
same ``capacity.json`` (the command line aside) with the table as with every
step made, and the same capacities, failures and margins (to round-off) as the
plain evaluator.
"""

from __future__ import annotations

import json

import numpy as np
import pytest

from masterhelper.app import capacity as cap
from masterhelper.app.runner import reference_for
from masterhelper.app.scenario import load
from masterhelper.cli import main
from masterhelper.control.state import ReferenceSample, TeamState
from masterhelper.errors import InfeasibleAllocation

SHORT = {"simulation.duration": 0.3}
LINEAR = ["pseudo-inverse", "erhart-hirche"]


class _EveryStep(cap.Evaluator):
    """The evaluator making every step (the table off)."""

    AFFINE = False


@pytest.fixture(scope="module")
def ur5_short():
    sc = load("ur5_pair_box", SHORT)
    return sc, reference_for(sc)


@pytest.mark.parametrize("allocator", LINEAR)
def test_surely_carried_steps_are_carried(ur5_short, allocator):
    sc, ref = ur5_short
    ev = cap.Evaluator(sc, ref, allocator)
    top = cap.capacity(sc, ref, allocator, margins=False).max_payload_kg
    n = len(ref.times)
    uncertain = 0
    for mass in top * np.array([0.5, 0.999, 1.0, 1.001, 1.01, 2.0]):
        ctrl = ev.controller(float(mass))
        sure = ev.surely_carried(ctrl, float(mass), range(n))
        assert sure is not None
        for k in np.flatnonzero(sure):
            assert ev.violation(ev.step(ctrl, int(k)), int(k)) is None, (mass, k)
        uncertain += int((~sure).sum())
        if mass < top:
            assert sure.any()
    assert uncertain > 0


@pytest.mark.parametrize("allocator", LINEAR)
def test_same_capacity_failures_and_margins_as_every_step(ur5_short, allocator, monkeypatch):
    sc, ref = ur5_short
    fast = cap.capacity(sc, ref, allocator)
    monkeypatch.setattr("masterhelper.app.capacity_search.Evaluator", _EveryStep)
    plain = cap.capacity(sc, ref, allocator)
    assert fast.max_payload_kg == plain.max_payload_kg and fast.reason == plain.reason
    assert fast.limiting == plain.limiting
    np.testing.assert_array_equal(np.isnan(fast.margins), np.isnan(plain.margins))
    np.testing.assert_allclose(fast.margins, plain.margins, rtol=0, atol=1e-12)
    assert fast.evaluations < plain.evaluations


def test_capacity_json_is_the_same_with_every_step(tmp_path, monkeypatch):
    argv = ["capacity", "ur5_pair_box", "--set", "simulation.duration=0.3",
            "--allocator", *LINEAR]
    assert main([*argv, "--out", str(tmp_path / "fast")]) == 0
    monkeypatch.setattr("masterhelper.app.capacity_search.Evaluator", _EveryStep)
    assert main([*argv, "--out", str(tmp_path / "plain")]) == 0
    fast, plain = (json.loads((tmp_path / d / "capacity.json").read_text())
                   for d in ("fast", "plain"))
    for d in (fast, plain):
        d["provenance"].pop("command")  # names the --out folder
    assert fast == plain


@pytest.mark.parametrize("allocator", ["qp", "pseudo-inverse"])
def test_step_terms_of_another_mass_give_the_same_step(ur5_short, allocator):
    sc, ref = ur5_short
    ev = cap.Evaluator(sc, ref, allocator)
    light, heavy = ev.controller(5.0), ev.controller(70.0)
    compared = 0
    for k in range(0, len(ref.times), 25):
        q, v, a = ([x[k] for x in arrays] for arrays in (ref.q, ref.v, ref.a))
        state, sample = TeamState(light.team, q, v), ReferenceSample(q, v, a)
        terms = light.step_terms(state, sample)
        try:
            heavy.reset()
            plain = heavy.allocate(state, sample)
            heavy.reset()
            shared = heavy.allocate(state, sample, terms)
        except InfeasibleAllocation:
            continue
        for x, y in zip(plain.torques + plain.unmet, shared.torques + shared.unmet):
            np.testing.assert_array_equal(x, y)
        compared += 1
    assert compared >= 5

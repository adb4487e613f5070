"""The whole-run compiled loop (:mod:`masterhelper.sim.compiled_run`) against the
simulator's Python loop, its specification: the same log and summary on every
bundled scenario and the variants the loop takes (squeeze, friction, Euler), the
Python loop kept wherever something needs Python per step, and an interruption
keeping the rows computed."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from masterhelper.app import scenario
from masterhelper.app.assemble import reference_for, simulator_for
from masterhelper.app.outputs import summarize
from masterhelper.sim import compiled_run

from conftest import ROOT

BUNDLED = sorted(p.stem for p in (ROOT / "scenarios").glob("*.toml"))
SHORT = {"simulation.duration": 0.25}
VARIANTS = {
    "squeeze": ("paper_planar", {"control.squeeze_N": -20.0}),
    "friction": ("ur5_pair_box", {"plant.friction_viscous": 0.5,
                                  "plant.friction_coulomb": 0.2}),
    "euler": ("paper_planar", {"plant.pinocchio.integrator": "euler"}),
    "rk4x2": ("ur5_pair_box", {"plant.pinocchio.integrator": "rk4",
                               "plant.pinocchio.rk_steps": 2}),
}


def _both(name: str, overrides: dict):
    """The scenario's run by the compiled loop and by the Python loop, and summaries."""
    sc = scenario.load(name, {**SHORT, **overrides})
    ref = reference_for(sc)
    out = []
    for compiled in (True, False):
        sim = simulator_for(sc)
        sim.compiled_loop = compiled
        assert compiled_run.applies(sim) == compiled
        log = sim.run(ref)
        out.append((log, summarize(scenario=sc.name, allocator=sc.allocator, team=sc.team,
                                   log=log, control_dt=sc.control_dt, sim_dt=sc.sim_dt,
                                   wall_time_s=0.0, squeeze_N=sc.squeeze_N)))
    return out


def _numbers(x, path=""):
    """Every number of a summary, by path."""
    if isinstance(x, dict):
        for k, v in x.items():
            yield from _numbers(v, f"{path}.{k}")
    elif isinstance(x, (list, tuple)):
        for i, v in enumerate(x):
            yield from _numbers(v, f"{path}[{i}]")
    elif isinstance(x, (bool, str)) or x is None:
        yield path, x
    else:
        yield path, float(x)


def _assert_same(pair):
    (fast, s_fast), (slow, s_slow) = pair
    assert len(fast.t) == len(slow.t) > 0
    assert fast.complete and slow.complete
    assert fast.compiled == slow.compiled
    for f in dataclasses.fields(fast):
        a, b = getattr(fast, f.name), getattr(slow, f.name)
        if f.name in ("controller_seconds", "compiled", "sensors", "members"):
            continue
        pairs = zip(a, b) if isinstance(a, list) else [(a, b)]
        for x, y in pairs:
            if isinstance(x, np.ndarray):
                if x.dtype == bool:
                    np.testing.assert_array_equal(x, y, err_msg=f.name)
                else:  # round-off: the same C++ code, norms summed in another order
                    np.testing.assert_allclose(x, y, rtol=1e-12, atol=1e-12 * (
                        1.0 + float(np.abs(y).max(initial=0.0))), err_msg=f.name)
            else:
                assert x == y, f.name
    fast_numbers, slow_numbers = dict(_numbers(s_fast)), dict(_numbers(s_slow))
    assert fast_numbers.keys() == slow_numbers.keys()
    for key, y in slow_numbers.items():
        x = fast_numbers[key]
        if isinstance(y, float):
            assert x == pytest.approx(y, rel=1e-9, abs=1e-12), key
        else:
            assert x == y, key


@pytest.mark.parametrize("name", BUNDLED)
def test_compiled_loop_equals_the_python_loop_on_every_bundled_scenario(name):
    _assert_same(_both(name, {}))


@pytest.mark.parametrize("variant", sorted(VARIANTS))
def test_compiled_loop_equals_the_python_loop_on_its_variants(variant):
    name, overrides = VARIANTS[variant]
    pair = _both(name, overrides)
    _assert_same(pair)
    if variant == "squeeze":
        assert np.abs(pair[0][0].squeeze).max() > 1.0, "the squeeze must be logged"


def test_python_loop_where_a_step_needs_python():
    sc = scenario.load("paper_planar", {**SHORT, "plant.noise_q": 1e-4})
    assert not compiled_run.applies(simulator_for(sc))
    plain = simulator_for(scenario.load("paper_planar", SHORT))
    assert compiled_run.applies(plain)
    plain.plant.compiled = False
    assert not compiled_run.applies(plain)


def test_interrupted_compiled_run_keeps_its_rows(monkeypatch):
    monkeypatch.setattr(compiled_run, "CHUNK_SECONDS", 0.005)  # a 0.6 s run in several chunks
    sc = scenario.load("ur5_pair_box", {"simulation.duration": 0.6})
    ref = reference_for(sc)
    sim = simulator_for(sc)
    calls = []
    seen = []
    log = sim.run(ref, progress=lambda k, n: seen.append((k, n)),
                  should_stop=lambda: calls.append(1) or True)
    assert calls, "should_stop polled between chunks"
    assert not log.complete and log.stop_reason.startswith("interrupted at t = ")
    n = len(log.t)
    assert 0 < n < len(ref.times) - 1 and seen[-1] == (n, len(ref.times) - 1)
    np.testing.assert_array_equal(log.t, ref.times[:n])
    assert np.isfinite(log.tau[0]).all() and log.compiled["steps"] == n
    # Those rows are the Python loop's first n rows.
    slow = simulator_for(sc)
    slow.compiled_loop = False
    full = slow.run(ref)
    np.testing.assert_allclose(log.object_poses, full.object_poses[:n], rtol=0, atol=1e-12)

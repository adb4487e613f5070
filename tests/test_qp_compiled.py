"""The compiled "qp" allocator (CompiledQP, src/qp_allocator.cpp) equals the
Python reference (QPController) to 1e-10 on every output: torques, the split's
wrenches (shares), unmet torque, and the InfeasibleAllocation with its deficit.

Both are driven on the same steps: the planned reference states of ur5_pair_box
(spatial, 6-DOF limits) and paper_planar (planar, absolute-angle limits), on the
reference and off it (feedback nonzero), cold-started each step as capacity
does and warm-started as a simulation does, at masses from light to far beyond
capacity. A routed step is the reference's own, so the test counts them and requires the compiled
kernel to have split every step whose main QP succeeds. Near infeasibility off
the reference PROX-QP's answer is not reproducible even between two instances
of the reference (its iterates' round-off depends on the memory layout: a
second instance of the reference gives a deficit 2-9 % apart, a split tens of
newtons apart): a second reference instance probes every step, and the
comparisons are made where it finds none such (on the reference states, as
capacity evaluates them, at every mass; off them, clear of infeasibility).
Saturation flags are compared away from the limits: a QP puts torques on a
limit, where round-off decides the clip's exact comparison.
"""

from __future__ import annotations

import numpy as np
import pytest

from masterhelper.app import capacity as cap
from masterhelper.app.capacity_eval import Evaluator
from masterhelper.app.runner import reference_for
from masterhelper.app.scenario import load
from masterhelper.control.allocator import make_controller
from masterhelper.control.qp import QPController
from masterhelper.control.qp_compiled import CompiledQP
from masterhelper.control.state import ReferenceSample, TeamState
from masterhelper.errors import InfeasibleAllocation

TOL = 1e-10
SHORT = {"simulation.duration": 0.3}
#: Every STRIDE-th instant of the reference is stepped (lean; warm starts still chain).
STRIDE = 3


def _controllers(ev: Evaluator, mass: float):
    """Two reference instances and the compiled variant, at ``mass``."""
    team = ev.team(mass)
    refs = [make_controller(team, "qp", ev.kp, ev.kd, reference=True, **ev.options)
            for _ in range(2)]
    fast = make_controller(team, "qp", ev.kp, ev.kd, **ev.options)
    assert all(type(r) is QPController for r in refs) and isinstance(fast, CompiledQP)
    return refs, fast


def _step(ctrl, ev: Evaluator, k: int, offset: float, rng_seed: int):
    ref = ev.ref
    q = [ref.q[p][k] for p in ev.perm]
    v = [ref.v[p][k] for p in ev.perm]
    a = [ref.a[p][k] for p in ev.perm]
    rng = np.random.default_rng(rng_seed)  # the same perturbation for each
    qs = [x + offset * rng.standard_normal(x.shape) for x in q]
    vs = [x + offset * rng.standard_normal(x.shape) for x in v]
    try:
        return ctrl.allocate(TeamState(ctrl.team, qs, vs), ReferenceSample(q, v, a)), None
    except InfeasibleAllocation as exc:
        return None, exc


def _same(ctrl_a, a, ctrl_b, b) -> bool:
    """Whether two (step, exception) outcomes agree to TOL (a reproducibility probe)."""
    e_a, e_b = a[1], b[1]
    if (e_a is None) != (e_b is None):
        return False
    if e_a is not None:
        return abs(e_a.deficit - e_b.deficit) <= TOL * max(1.0, e_a.deficit)
    w_scale = max(1.0, float(np.abs(ctrl_a.last_wrenches).max()))
    return float(np.abs(ctrl_a.last_wrenches - ctrl_b.last_wrenches).max()) <= TOL * w_scale


def _compare(ev: Evaluator, masses, offset: float, cold: bool):
    """Drive the allocators over every instant at each mass and compare the compiled
    variant with the reference on every step the reference reproduces itself on (a
    second reference instance agrees with it to TOL: near infeasibility off the
    reference, PROX-QP's answer can change with nothing but the memory layout).
    Returns (compiled steps, routed by reason, the reference's failed main QPs
    (relaxed or infeasible), steps the reference did not reproduce)."""
    compiled, routed, failed, irreproducible = 0, {"unpolished": 0, "failed": 0}, 0, 0
    for mass in masses:
        (ref, ref2), fast = _controllers(ev, mass)
        for k in range(0, len(ev.times), STRIDE):
            if cold:
                for c in (ref, ref2, fast):
                    c.reset()
            out_ref = _step(ref, ev, k, offset, k)
            out_ref2 = _step(ref2, ev, k, offset, k)
            s_ref, e_ref = out_ref
            s_fast, e_fast = _step(fast, ev, k, offset, k)
            failed += e_ref is not None or ref.last_relaxed
            if not _same(ref, out_ref, ref2, out_ref2):
                irreproducible += 1
                continue
            assert (e_ref is None) == (e_fast is None), (mass, k, e_ref, e_fast)
            if e_ref is not None:
                assert abs(e_ref.deficit - e_fast.deficit) <= TOL * max(1.0, e_ref.deficit)
                continue
            t_scale = max(1.0, max(float(np.abs(s.required).max()) for s in s_ref.arms))
            w_scale = max(1.0, float(np.abs(ref.last_wrenches).max()))
            for i in range(len(s_ref.arms)):
                for field in ("tau", "required", "help", "deficit"):
                    np.testing.assert_allclose(getattr(s_fast.arms[i], field),
                                               getattr(s_ref.arms[i], field),
                                               rtol=0, atol=TOL * t_scale)
                np.testing.assert_allclose(s_fast.unmet[i], s_ref.unmet[i], rtol=0,
                                           atol=TOL * t_scale)
                # Saturation flags agree except at a limit itself, where the QP puts a
                # torque and round-off decides the flag (the clip compares exactly).
                arm = ref.team.arms[i]
                if arm.torque_limit is not None:
                    gap = np.abs(np.abs(arm.limit_map @ s_ref.arms[i].required)
                                 - arm.torque_limit)
                    clear = gap > TOL * t_scale
                    assert (s_fast.arms[i].saturated[clear]
                            == s_ref.arms[i].saturated[clear]).all()
            np.testing.assert_allclose(fast.last_wrenches, ref.last_wrenches, rtol=0,
                                       atol=TOL * w_scale)
            assert fast.last_relaxed == ref.last_relaxed
        compiled += fast.compiled_steps
        for why, n in fast.routed.items():
            routed[why] += n
    return compiled, routed, failed, irreproducible


@pytest.fixture(scope="module")
def ur5():
    sc = load("ur5_pair_box", SHORT)
    ref = reference_for(sc)
    return Evaluator(sc, ref, "qp")


@pytest.fixture(scope="module")
def planar():
    sc = load("paper_planar", SHORT)
    return Evaluator(sc, reference_for(sc), "qp")


@pytest.mark.parametrize("cold", [True, False])
def test_ur5_on_the_reference_from_light_to_infeasible(ur5, cold):
    # 1 kg to far beyond the qp's capacity (~80 kg at the scenario's duration), on the
    # reference states as capacity evaluates them: every step reproducible.
    compiled, routed, failed, irreproducible = _compare(ur5, [1.0, 40.0, 150.0, 400.0],
                                                        0.0, cold)
    assert irreproducible == 0 and failed > 0 and compiled > 0
    assert routed == {"unpolished": 0, "failed": failed}  # the relaxed QP is the reference's


def test_ur5_off_the_reference_warm(ur5):
    # As a simulation steps it: off the reference (feedback nonzero), warm-started, at
    # masses whose every QP is clear of infeasibility.
    compiled, routed, failed, irreproducible = _compare(ur5, [1.0, 10.0], 0.05, cold=False)
    assert compiled > 0 and irreproducible == 0
    assert routed == {"unpolished": 0, "failed": failed}


def test_planar_absolute_angle_limits(planar):
    compiled, routed, failed, irreproducible = _compare(planar, [0.5, 5.0], 0.02,
                                                        cold=False)
    assert compiled > 0 and irreproducible == 0
    assert routed == {"unpolished": 0, "failed": failed}


def test_qp_capacity_is_the_reference_capacity(ur5):
    ref = ur5.ref
    sc = load("ur5_pair_box", SHORT)
    sample = list(cap.subsample(len(ref.times), 40))
    fast = cap.capacity(sc, ref, "qp", tolerance=1e-2, sample=sample)
    slow_sc = load("ur5_pair_box", {**SHORT, "control.options.qp.reference": True})
    slow = cap.capacity(slow_sc, ref, "qp", tolerance=1e-2, sample=sample)
    assert fast.max_payload_kg == slow.max_payload_kg
    assert fast.evaluations == slow.evaluations and fast.limiting == slow.limiting
    np.testing.assert_allclose(fast.margins, slow.margins, rtol=0, atol=1e-10)

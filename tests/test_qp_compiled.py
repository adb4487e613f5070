"""The compiled "qp" allocator (CompiledQP, src/qp_allocator.cpp) equals the
Python reference (QPController) to 1e-10 on every output: torques, the split's
wrenches (shares), unmet torque, the relaxed QP's use, and the
InfeasibleAllocation with its deficit.

Both are driven on the same steps: the planned reference states of ur5_pair_box
(spatial, 6-DOF limits) and paper_planar (planar, absolute-angle limits), on the
reference and off it (feedback nonzero), cold-started each step as capacity
does and warm-started as a simulation does, at masses from light through the
QP's capacity to far beyond it. Every step is compared, near infeasibility
included: a reset makes both sides solve on a new PROX-QP object, so neither
depends on the steps before it. A routed step is the reference's own; the test
counts them: every failed main QP is routed (the relaxed QP is the
reference's), and a step whose polish the kernel does not keep ("unpolished":
near infeasibility, where the reference's polish is mostly kept: likely the
kernel's guard on LU's reciprocal condition, 1e-8, which numpy's solve lacks)
is the reference's and is compared too.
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
STRIDE = 5


def _controllers(ev: Evaluator, mass: float):
    """The reference and the compiled variant, at ``mass``."""
    team = ev.team(mass)
    ref = make_controller(team, "qp", ev.kp, ev.kd, reference=True, **ev.options)
    fast = make_controller(team, "qp", ev.kp, ev.kd, **ev.options)
    assert type(ref) is QPController and isinstance(fast, CompiledQP)
    return ref, fast


def _step(ctrl, ev: Evaluator, k: int, offset: float, rng_seed: int, terms: bool):
    ref = ev.ref
    q = [ref.q[p][k] for p in ev.perm]
    v = [ref.v[p][k] for p in ev.perm]
    a = [ref.a[p][k] for p in ev.perm]
    rng = np.random.default_rng(rng_seed)  # the same perturbation for each
    qs = [x + offset * rng.standard_normal(x.shape) for x in q]
    vs = [x + offset * rng.standard_normal(x.shape) for x in v]
    state, sample = TeamState(ctrl.team, qs, vs), ReferenceSample(q, v, a)
    try:
        if terms:  # as capacity steps it: with the payload-free terms
            step_terms = ctrl.step_terms(state, sample)
            return ctrl.allocate(state, sample, step_terms), None
        return ctrl.allocate(state, sample), None
    except InfeasibleAllocation as exc:
        return None, exc


def _compare(ev: Evaluator, masses, offset: float, cold: bool, terms: bool = False):
    """Drive both allocators over every STRIDE-th instant at each mass and compare
    every step. Returns (compiled steps, routed by reason, the reference's failed
    main QPs (relaxed or infeasible))."""
    compiled, routed, failed = 0, {"unpolished": 0, "failed": 0}, 0
    for mass in masses:
        ref, fast = _controllers(ev, mass)
        for k in range(0, len(ev.times), STRIDE):
            if cold:
                ref.reset()
                fast.reset()
            s_ref, e_ref = _step(ref, ev, k, offset, k, terms)
            s_fast, e_fast = _step(fast, ev, k, offset, k, terms)
            failed += e_ref is not None or ref.last_relaxed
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
    return compiled, routed, failed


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
    # 1 kg to far beyond the qp's capacity, on the reference states as capacity
    # evaluates them (with its shared payload-free terms when cold).
    compiled, routed, failed = _compare(ur5, [1.0, 80.0, 90.0, 400.0], 0.0, cold,
                                        terms=cold)
    assert failed > 0 and compiled > 0
    assert routed["failed"] == failed  # the relaxed QP is the reference's


@pytest.mark.parametrize("cold", [True, False])
def test_ur5_off_the_reference_near_infeasibility(ur5, cold):
    # As a simulation steps it (off the reference: feedback nonzero), at masses around
    # the qp's capacity, where some main QPs fail and others barely succeed.
    compiled, routed, failed = _compare(ur5, [1.0, 75.0, 85.0, 95.0], 0.05, cold)
    assert compiled > 0 and failed > 0
    assert routed["failed"] == failed


def test_planar_absolute_angle_limits(planar):
    compiled, routed, failed = _compare(planar, [0.5, 5.0], 0.02, cold=False)
    assert compiled > 0
    assert routed == {"unpolished": 0, "failed": failed}


def test_qp_capacity_json_is_the_reference_one(ur5):
    # capacity.json's content (not its provenance) from the compiled and the Python qp.
    sc = load("ur5_pair_box", SHORT)
    fast = cap.evaluate(sc, ["qp"], ref=ur5.ref)
    slow_sc = load("ur5_pair_box", {**SHORT, "control.options.qp.reference": True})
    slow = cap.evaluate(slow_sc, ["qp"], ref=ur5.ref)
    assert fast.results["qp"].evaluations == slow.results["qp"].evaluations
    assert fast.results["qp"].max_payload_kg is not None
    fj, sj = fast.as_json(), slow.as_json()
    # At the QP's capacity several limits bind at once (margins zero to round-off), so
    # which one is "closest" is round-off's choice: everything else must be equal, and
    # the limit each names must bind (margin ~0 by the Python QP's own step).
    f, s = fj["allocators"].pop("qp"), sj["allocators"].pop("qp")
    assert fj == sj
    named = []
    for d in (f, s):
        lim = d.pop("limiting")
        named.append((lim.pop("arm"), lim.pop("joint")))
        d["limiting"] = lim
        cause = d.get("limiting_cause") or {}
        assert (cause.pop("arm", None), cause.pop("joint", None)) in ((None, None), named[-1])
        d["reason"] = d["reason"].rsplit("closest limit at the capacity:", 1)[0]
    assert f == s
    ev = Evaluator(slow_sc, ur5.ref, "qp")
    k = int(np.argmin(np.abs(ev.times - f["limiting"]["t"])))
    step = ev.step(ev.controller(fast.results["qp"].max_payload_kg), k)
    for arm, joint in named:
        i = ev.order.index(arm)
        a, j = ev.arms[i], ev.joints[i].index(joint)
        margin = (a.torque_limit - np.abs(a.limit_map @ step.torques[i]))[j] / a.torque_limit[j]
        assert margin <= 1e-6, (arm, joint, margin)

"""The commanded squeeze (``control.squeeze_N``): measured in the closed chain.

A squeeze is a grasp-map null-space wrench added by the Allocator interface to
what every allocator commands (:meth:`Allocator.apply_squeeze`). Measured here
from the closed chain's constraint forces (the log's wrenches, decomposed by the
virtual linkage), against the same run without it.
"""

from __future__ import annotations

import numpy as np
import pytest

from masterhelper.app import scenario
from masterhelper.app.internal import internal_summary
from masterhelper.app.runner import reference_for, simulator_for, verify
from masterhelper.control.allocator import make_controller
from masterhelper.control.state import ReferenceSample, TeamState
from masterhelper.model.linkage import VirtualLinkage

from conftest import ROOT

SET_N = -20.0
#: The squeeze the closed chain must show, from its constraint forces [N].
SQUEEZE_TOL_N = 1.0
#: verify's acceleration errors may move by this much with the squeeze [rad/s^2, m/s^2].
VERIFY_TOL = 1e-8
#: The tracking error may grow by this fraction with the squeeze.
TRACKING_RTOL = 0.10
ALLOCATORS = ("master-helper", "pseudo-inverse", "erhart-hirche", "qp")

# 1 s of ur5_pair_box at its own rates (1 kHz control, 10 plant steps per period):
# the squeeze's torques are held over the period while the arms move, so they use
# each tool Jacobian predicted to the period's middle (Allocator.squeeze_hold).
OVERRIDES = {"simulation.duration": 1.0}


def _load(squeeze=None, **more):
    over = {**OVERRIDES, **more}
    if squeeze is not None:
        over["control.squeeze_N"] = squeeze
    return scenario.load(ROOT / "scenarios" / "ur5_pair_box.toml", over)


@pytest.fixture(scope="module")
def runs():
    plain, squeezed = _load(), _load(SET_N)
    ref = reference_for(plain)
    out = {}
    for name in ALLOCATORS:
        out[name] = (simulator_for(plain, name).run(ref), simulator_for(squeezed, name).run(ref),
                     squeezed)
    return out


@pytest.mark.parametrize("name", ALLOCATORS)
def test_squeeze_is_measured_in_the_closed_chain(runs, name):
    log0, log1, sc = runs[name]
    assert log0.complete and log1.complete
    link = VirtualLinkage.of(sc.team)
    assert link.n_members == 1
    measured = link.decompose(log1.wrenches).tensions - link.decompose(log0.wrenches).tensions
    saturated = np.any([s.any(axis=1) for s in log1.saturated], axis=0)
    if name == "master-helper":
        # The master's wrist (joint 4) is at its limit throughout: the squeeze is
        # rerouted around it through the internal moments, so even there the
        # closed chain holds the set-point.
        assert saturated.all()
    np.testing.assert_allclose(measured, SET_N, atol=SQUEEZE_TOL_N)
    # The controller's own account agrees: nothing of the squeeze was clipped.
    np.testing.assert_allclose(log1.squeeze, SET_N, atol=1e-6)
    s = internal_summary(sc.team, log1, sc.squeeze_N)
    assert s["squeeze"]["set_N"] == [SET_N]
    assert s["squeeze"]["max_deviation_N"] < 1e-6
    # The object's motion is that without the squeeze.
    e0, e1 = log0.position_error.max(), log1.position_error.max()
    assert e1 <= (1 + TRACKING_RTOL) * e0, (e0, e1)
    assert abs(log1.unmet.max() - log0.unmet.max()) < 1e-9


@pytest.mark.parametrize("name", ALLOCATORS)
def test_verify_is_unchanged_by_the_squeeze(name):
    plain = verify(_load(), name, states=12)
    squeezed = verify(_load(SET_N), name, states=12)
    for key in ("max_joint_acc_error", "max_object_acc_error"):
        assert squeezed[key] <= VERIFY_TOL
        assert abs(squeezed[key] - plain[key]) <= VERIFY_TOL


def test_squeeze_beyond_the_limits_is_reported():
    """-550 N on ur5_pair_box asks more of the helper's shoulder (joint 1) than its
    150 N m for a moment: then no internal moments keep the squeeze clear of the
    limits, the clips take part of it (the helper's clip is unmet) and the tension
    gives way. The summary's deviation says how far; only steps where the helper
    is at a limit deviate (the master's wrist is at its limit throughout, and
    is kept clear of)."""
    sc = _load(-550.0, **{"simulation.duration": 3.0, "control.rate_hz": 1000.0})
    log = simulator_for(sc).run(reference_for(sc))
    s = internal_summary(sc.team, log, sc.squeeze_N)
    deviation = np.abs(log.squeeze[:, 0] - (-550.0))
    assert s["squeeze"]["max_deviation_N"] == pytest.approx(deviation.max(), rel=1e-12)
    assert deviation.max() > 10.0
    assert log.unmet.max() > 1.0
    helper_at_limit = log.saturated[1].any(axis=1)
    assert np.all(helper_at_limit[deviation > 1e-6])
    assert log.saturated[0][:, 3].all()


def _mid_state(sc):
    ref = reference_for(sc)
    k = len(ref.times) // 2
    team = sc.team
    return (TeamState(team, [ref.q[i][k] for i in range(team.m)],
                      [ref.v[i][k] for i in range(team.m)]), ReferenceSample.of(ref, k))


def test_squeeze_wrenches_keep_clear_of_the_limits(ur5_pair):
    """Told which coordinates a plain step clipped, the squeeze has the set-point's
    tensions, no resultant, no torque on those coordinates, and keeps the others
    within their limits."""
    team = ur5_pair.team
    state, sample = _mid_state(ur5_pair)
    J = [state.task_jacobian(i) for i in range(team.m)]
    plain = make_controller(team, "pseudo-inverse").allocate(state, sample)
    plain.arms[0].saturated = np.array([False, False, False, True, False, True])
    plain.arms[1].saturated = np.array([True, False, False, False, False, False])
    ctrl = make_controller(team, "pseudo-inverse", squeeze_N=[-30.0])
    S = ctrl.squeeze_wrenches(J, plain)
    link = ctrl.linkage
    lf = link.decompose(S)
    np.testing.assert_allclose(lf.tensions, [-30.0], atol=1e-9)
    np.testing.assert_allclose(lf.resultant, 0.0, atol=1e-9)
    assert np.abs(lf.moments).max() > 1.0  # the internal moments paid for it
    for i, arm in enumerate(team.arms):
        extra = arm.limit_map @ J[i].T @ S[i]
        sat = plain.arms[i].saturated
        np.testing.assert_allclose(extra[sat], 0.0, atol=1e-7)
        after = arm.limit_map @ plain.arms[i].required + extra
        assert np.all(np.abs(after[~sat]) <= arm.torque_limit[~sat])
    # Nothing clipped and room everywhere: the pure member forces.
    fresh = make_controller(team, "pseudo-inverse").allocate(state, sample)
    assert not fresh.saturated
    np.testing.assert_allclose(ctrl.squeeze_wrenches(J, fresh), link.squeeze([-30.0]),
                               atol=1e-12)


def test_zero_squeeze_is_no_squeeze(ur5_pair):
    team = ur5_pair.team
    state, sample = _mid_state(ur5_pair)
    for name in ALLOCATORS:
        a = make_controller(team, name).allocate(state, sample)
        b = make_controller(team, name, squeeze_N=0.0).allocate(state, sample)
        assert b.squeeze is None
        for x, y in zip(a.torques, b.torques):
            np.testing.assert_array_equal(x, y)


def test_compiled_cascade_takes_the_squeeze_as_the_reference():
    """The default cascade is the compiled one; with a squeeze its steps are the
    reference's (the kernel computes the squeeze as the reference does). At this state of ur5_ring
    five of the six arms are at a limit and no internal moments keep the squeeze
    clear of them: the step reports the tensions it realized instead."""
    sc = scenario.load(ROOT / "scenarios" / "ur5_ring.toml",
                       {"control.squeeze_N": -15.0, "simulation.duration": 0.05})
    team = sc.team
    fast = make_controller(team, "master-helper", squeeze_N=sc.squeeze_N)
    slow = make_controller(team, "master-helper", squeeze_N=sc.squeeze_N, reference=True)
    assert type(fast).__name__ == "CompiledCascade"
    ref = reference_for(sc)
    state = TeamState(team, [ref.q[i][3] for i in range(team.m)],
                      [ref.v[i][3] for i in range(team.m)])
    a = fast.allocate(state, ReferenceSample.of(ref, 3))
    b = slow.allocate(state, ReferenceSample.of(ref, 3))
    for x, y in zip(a.torques, b.torques):
        np.testing.assert_allclose(x, y, rtol=0, atol=1e-9)
    np.testing.assert_allclose(a.squeeze, b.squeeze, rtol=0, atol=1e-9)
    assert np.abs(a.squeeze - (-15.0)).max() > 1.0
    # Without the squeeze the compiled kernel's own step differs from it.
    plain = make_controller(team, "master-helper").allocate(state, ReferenceSample.of(ref, 3))
    assert max(np.abs(x - y).max() for x, y in zip(plain.torques, a.torques)) > 1e-3

"""Object-level feedback and the settle from rest (#19).

Tier 1: the correction is the derivation's (control/object_feedback.py): the
corrected joint references put every tool at ``X_d exp6(-u) g_i`` to first order.
Tier 2: on MuJoCo's soft welds, the settle finds the hold's rest and the feedback's
integral removes the static sag that the plain cascade keeps; the run's outputs
keep the settle apart.
"""

from __future__ import annotations

import json

import numpy as np
import pinocchio as pin
import pytest

from masterhelper.app.runner import reference_for, run, simulator_for
from masterhelper.app.scenario import load
from masterhelper.control.object_feedback import ObjectFeedbackParams, ObjectPoseFeedback
from masterhelper.control.state import ReferenceSample, TeamState
from masterhelper.sim.settle import settle


@pytest.mark.parametrize("name", ["ur5_pair_box", "panda_pair", "paper_planar"])
def test_correction_moves_every_tool_with_the_object(name):
    """First order: the tool's miss of X_d exp6(-u) g_i is small against |u| and
    shrinks four-fold when u halves."""
    sc = load(name, {"simulation.duration": 0.2})
    team, ref = sc.team, reference_for(sc)
    k = len(ref.times) // 2
    sample = ReferenceSample.of(ref, k)
    X_d = ref.object_poses[k]
    state = TeamState(team, sample.q, sample.v)
    misses = []
    for scale in (1.0, 0.5):
        fb = ObjectPoseFeedback(team, ObjectFeedbackParams("pose", kp=1.0, ki=0.0),
                                sc.control_dt)
        e = np.zeros(6)
        e[team.rows] = scale * np.array([1e-3, -2e-3, 1.5e-3, 2e-3, -1e-3, 1e-3])[team.rows]
        corrected = fb.correct(state, sample, X_d, X_d * pin.exp6(e))
        X_c = X_d * pin.exp6(-e)  # u = K_P e with K_P = 1
        row = []
        for i, arm in enumerate(team.arms):
            got = arm.tool_placement(corrected.q[i])
            moved = pin.log6(arm.tool_placement(sample.q[i]).actInv(got)).vector
            assert np.linalg.norm(moved) > 0.5 * scale * 1e-3  # the tool did move
            miss = pin.log6((X_c * team.grasps[i]).actInv(got)).vector[team.rows]
            row.append(np.linalg.norm(miss))
            assert row[-1] < 0.02 * np.linalg.norm(e)
        misses.append(row)
        np.testing.assert_array_equal(corrected.a[0], sample.a[0])
    big, small = np.array(misses)
    assert np.all(small < 0.3 * big)  # quadratic: 0.25


SOFT = {"plant.engine": "mujoco", "simulation.duration": 0.2, "simulation.settle": True,
        "simulation.settle_max_s": 0.8, "output.plots": False, "output.replay": False}


@pytest.fixture(scope="module")
def with_feedback(tmp_path_factory):
    # gains of a faster loop than the defaults, so that 0.8 s of settle shows the effect
    gains = {"mode": "pose", "kp": 1.0, "ki": 10.0}
    sc = load("ur5_pair_box", {**SOFT, "control.object_feedback": gains,
                               "sensors.object_pose": {}})
    return run(sc, tmp_path_factory.mktemp("fb") / "run")


@pytest.fixture(scope="module")
def without_feedback():
    sc = load("ur5_pair_box", SOFT)
    sim = simulator_for(sc)
    ref = reference_for(sc)
    settled = settle(sim, ref, sc.settle)
    return settled, sim.run(ref, reset=False)


def test_feedback_removes_the_static_sag(with_feedback, without_feedback):
    plain_settle, plain = without_feedback
    s = with_feedback.summary
    sag = plain_settle.log.position_error
    # without feedback the object rests where the welds let it sag, millimetres off
    assert sag[-1] > 1e-3 and sag[-1] > 0.8 * sag.max()
    # with it, the integral brings it back during the settle
    assert s["settle"]["final_position_error_m"] < 0.05 * sag[-1]
    assert s["tracking"]["max_position_error_m"] < 0.1 * float(plain.position_error.max())
    assert s["unmet_deficit"]["max_norm"] <= max(1e-9, 2 * float(plain.unmet.max()))


def test_run_keeps_the_settle_apart(with_feedback):
    out = with_feedback.out_dir
    summary = json.loads((out / "summary.json").read_text())
    st = summary["settle"]
    assert st["ran"] and 0 < st["duration_s"] <= 0.8 + 1e-9
    assert st["mode"] is True and "object pose change" in st["criterion"]
    with np.load(out / "settle.npz") as z:
        assert len(z["t"]) == st["steps"]
        assert float(z["position_error"].max()) == pytest.approx(st["max_position_error_m"])
    with np.load(out / "log.npz") as z:
        assert len(z["t"]) == round(0.2 / 1e-3)  # the motion's steps only
        assert z["object_feedback/correction"].shape == (len(z["t"]), 6)
        assert z["sensor/object_pose/reading"].shape == (len(z["t"]), 4, 4)
        # the motion goes on from the settle: its first row is not the undeflected start
        assert z["position_error"][0] < 1e-4
    assert summary["object_feedback"]["requires"] == ["object_pose"]
    assert summary["sensors"]["object_pose"]["rate_hz"] == pytest.approx(1000.0)


def test_auto_settles_only_with_feedback_on_a_compliant_plant():
    sc = load("ur5_pair_box", {"plant.engine": "mujoco"})
    assert sc.settle.mode == "auto"
    assert not sc.settle.wanted(compliant=True, feedback=False)
    assert sc.settle.wanted(compliant=True, feedback=True)
    assert not sc.settle.wanted(compliant=False, feedback=True)

"""Joint velocity and position limits: parsed like torque_limit, checked on motions, and
reported by `check` on the planned reference."""

from __future__ import annotations

import numpy as np
import pytest

from masterhelper.cli import main
from masterhelper.errors import InvalidValue, JointCountError
from masterhelper.model.arm import Arm
from masterhelper.model.limits import first_crossing, motion_limits

from conftest import ROOT

LOCKED = ["panda_finger_joint1", "panda_finger_joint2"]


@pytest.fixture(scope="module")
def panda():
    return Arm.from_robot_data("panda", tool_frame="panda_hand_tcp", with_visuals=False,
                               locked_joints=LOCKED)


def test_urdf_limits_are_the_models(panda):
    np.testing.assert_array_equal(panda.velocity_limit, panda.model.velocityLimit)
    lower, upper = panda.position_limit
    np.testing.assert_array_equal(lower, panda.model.lowerPositionLimit)
    np.testing.assert_array_equal(upper, panda.model.upperPositionLimit)
    assert panda.velocity_limit[3] == 2.175 and upper[3] == pytest.approx(-0.0698)


def test_numbers_none_and_pairs(panda):
    m = panda.model
    arm = Arm(m, name="a", tool_frame="panda_hand_tcp", velocity_limit=[1, 2, 3, 4, 5, 6, np.inf],
              position_limit=[2.0, [-1.0, 0.5], 2, 2, 2, 2, [-np.inf, np.inf]])
    np.testing.assert_array_equal(arm.velocity_limit, [1, 2, 3, 4, 5, 6, np.inf])
    np.testing.assert_array_equal(arm.position_limit[0], [-2, -1, -2, -2, -2, -2, -np.inf])
    np.testing.assert_array_equal(arm.position_limit[1], [2, 0.5, 2, 2, 2, 2, np.inf])
    free = Arm(m, name="b", tool_frame="panda_hand_tcp", velocity_limit="none",
               position_limit=None)
    assert free.velocity_limit is None and free.position_limit is None


@pytest.mark.parametrize("kwargs, words", [
    ({"velocity_limit": [1.0] * 6 + [-1.0]}, "velocity limits must be > 0"),
    ({"velocity_limit": [1.0] * 6 + [float("nan")]}, "must be > 0"),
    ({"velocity_limit": ["1"] * 7}, "expected numbers"),
    ({"velocity_limit": "model"}, "'urdf' or 'none'"),
    ({"position_limit": [1.0] * 6 + [-0.5]}, "|q| <= x and must be > 0"),
    ({"position_limit": [1.0] * 6 + [[0.5, 0.5]]}, "lower < upper"),
    ({"position_limit": [1.0] * 6 + [[0.1, 0.2, 0.3]]}, "expected [lower, upper]"),
])
def test_bad_limits_name_field_and_value(panda, kwargs, words):
    with pytest.raises(InvalidValue) as exc:
        Arm(panda.model, name="a", tool_frame="panda_hand_tcp", **kwargs)
    field = next(iter(kwargs))
    assert str(exc.value).startswith(f"arm 'a'.{field}") and words in str(exc.value)
    assert "\n" not in str(exc.value)


def test_wrong_length_names_the_joints_and_the_locked_ones(panda):
    full = Arm.from_robot_data("panda", tool_frame="panda_hand_tcp", with_visuals=False,
                               locked_joints=LOCKED)
    with pytest.raises(JointCountError) as exc:
        Arm.from_robot_data("panda", tool_frame="panda_hand_tcp", with_visuals=False,
                            locked_joints=LOCKED, velocity_limit=[2.0] * 9)
    assert exc.value.joints == full.joint_names and exc.value.locked == LOCKED
    assert "expected shape (7,), got (9,): one value per joint (panda_joint1, " in str(exc.value)
    assert "locked, not counted: panda_finger_joint1, panda_finger_joint2" in str(exc.value)


def test_motion_limits_find_the_worst_instant_and_the_first(panda):
    times = np.arange(11) / 10
    q = np.tile(np.array([0.0, 0.0, 0.0, -1.0, 0.0, 1.0, 0.0]), (11, 1))
    v = np.zeros((11, 7))
    v[4:8, 3] = [2.0, 2.5, 3.0, 2.2]  # joint 4 beyond 2.175 rad/s from t = 0.5 s, worst at 0.6
    q[9, 5] = 3.9  # joint 6 beyond its upper bound 3.7525 at t = 0.9
    margins, crossed = motion_limits(panda, times, q, v)
    assert margins["max_velocity_ratio"] == pytest.approx(3.0 / 2.175)
    assert margins["min_position_margin_rad"] == pytest.approx(3.7525 - 3.9)
    (vel,) = [c for c in crossed if c.kind == "velocity"]
    (pos,) = [c for c in crossed if c.kind == "position"]
    assert (vel.joint, vel.t, vel.value, vel.limit, vel.first_t) == \
        ("panda_joint4", 0.6, 3.0, 2.175, 0.5)
    assert (pos.joint, pos.t, pos.value, pos.limit) == ("panda_joint6", 0.9, 3.9, 3.7525)
    line = vel.describe()
    assert line == ("arm 'panda' joint panda_joint4: velocity 3 rad/s at t = 0.6 s, beyond its "
                    "limit 2.175 rad/s (beyond it from t = 0.5 s)")
    # Within the limits: ratios below one, positive margins, nothing crossed.
    margins, crossed = motion_limits(panda, times, q[:9], np.clip(v, -2, 2)[:9])
    assert crossed == [] and margins["max_velocity_ratio"] < 1
    assert first_crossing([panda], 0.6, [q[6]], [v[6]]).joint == "panda_joint4"
    assert first_crossing([panda], 0.0, [q[0]], [v[0]]) is None


def test_check_reports_a_velocity_violation_in_one_line(capsys):
    """Acceptance: a scenario whose reference exceeds a joint's velocity limit is reported
    by `check`, one line per crossing naming arm, joint, time, value and limit; exit 1."""
    code = main(["check", str(ROOT / "scenarios" / "panda_pair.toml"), "--set",
                 "trajectory.duration=0.2"])
    out = capsys.readouterr().out
    assert code == 1
    lines = [ln.strip() for ln in out.splitlines() if ln.strip().startswith("limit: ")]
    joint4 = [ln for ln in lines if "arm 'right' joint panda_joint4: velocity " in ln]
    assert len(joint4) == 1 and "beyond its limit 2.175 rad/s" in joint4[0]
    assert " at t = 0.1" in joint4[0]
    # The bundled timing is within every limit (its first 0.3 s checked).
    assert main(["check", str(ROOT / "scenarios" / "panda_pair.toml"), "--set",
                 "simulation.duration=0.3"]) == 0
    assert "within every joint velocity and position limit" in capsys.readouterr().out

"""The virtual linkage: identities against Pinocchio, finite differences, behaviour."""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest

from masterhelper.app.internal import internal_force_summary
from masterhelper.control import ErhartHircheController
from masterhelper.errors import CoincidentGrasps, DegenerateLinkage, InvalidValue
from masterhelper.model.linkage import (
    PLANAR_ROWS,
    VirtualLinkage,
    check_squeeze,
)

from conftest import random_placement, random_team

TOL = 1e-10


def planar_placement(rng: np.random.Generator, scale: float = 0.6) -> pin.SE3:
    """A seeded random placement in the x-y plane, rotating about z only."""
    return pin.SE3(pin.utils.rotate("z", rng.uniform(-np.pi, np.pi)),
                   np.append(rng.uniform(-scale, scale, 2), 0.0))


def random_linkage(rng: np.random.Generator, m: int, planar: bool) -> VirtualLinkage:
    make = planar_placement if planar else random_placement
    return VirtualLinkage([make(rng) for _ in range(m)], planar)


def to_tool(g: pin.SE3, force_in_object_axes: np.ndarray, planar: bool) -> np.ndarray:
    """A pure force at grasp g's point, given in O's axes, as a wrench in T_i (task rows)."""
    f = np.zeros(3)
    f[:len(force_in_object_axes)] = force_in_object_axes
    w = pin.SE3(g.rotation, np.zeros(3)).actInv(pin.Force(f, np.zeros(3))).vector
    return w[PLANAR_ROWS] if planar else w


def ring(m: int, radius: float = 0.4) -> list[pin.SE3]:
    """Grasps on a disc's rim, tool z toward the centre (as the ur5_ring scenario)."""
    out = []
    for k in range(m):
        phi = 2 * np.pi * k / m
        R = pin.utils.rotate("z", phi) @ pin.utils.rotate("y", -np.pi / 2)
        out.append(pin.SE3(R, radius * np.array([np.cos(phi), np.sin(phi), 0.0])))
    return out


CASES = [(False, m) for m in range(1, 7)] + [(True, m) for m in range(1, 5)]


# --------------------------------------------------- tier 1: Pinocchio identities
@pytest.mark.parametrize("planar,m", CASES)
def test_resultant_is_the_wrenches_moved_to_the_object(planar, m):
    rng = np.random.default_rng(10 + m + 100 * planar)
    link = random_linkage(rng, m, planar)
    F = rng.normal(scale=20.0, size=(m, link.dim))
    total = pin.Force.Zero()
    for g, f in zip(link.grasps, F):
        full = np.zeros(6)
        full[link.rows] = f
        total += g.act(pin.Force(full))
    np.testing.assert_allclose(link.decompose(F).resultant, total.vector[link.rows],
                               rtol=0, atol=TOL)
    G = np.hstack([g.toDualActionMatrix()[np.ix_(link.rows, link.rows)] for g in link.grasps])
    np.testing.assert_allclose(link.grasp_map, G, rtol=0, atol=1e-14)


@pytest.mark.parametrize("planar,m", [c for c in CASES if c[1] >= 2])
def test_squeeze_lies_in_the_grasp_map_null_space(planar, m):
    rng = np.random.default_rng(20 + m + 100 * planar)
    link = random_linkage(rng, m, planar)
    t = rng.normal(scale=30.0, size=link.n_members)
    F = link.squeeze_wrenches(t)
    total = pin.Force.Zero()
    for g, f in zip(link.grasps, F):
        full = np.zeros(6)
        full[link.rows] = f
        total += g.act(pin.Force(full))
    np.testing.assert_allclose(total.vector, 0.0, rtol=0, atol=TOL)
    np.testing.assert_allclose(link.grasp_map @ F.ravel(), 0.0, rtol=0, atol=TOL)
    back = link.decompose(F)
    np.testing.assert_allclose(back.tensions, t, rtol=0, atol=TOL)
    np.testing.assert_allclose(back.moments, 0.0, rtol=0, atol=TOL)
    np.testing.assert_allclose(back.resultant, 0.0, rtol=0, atol=TOL)
    np.testing.assert_allclose(back.normal, 0.0, rtol=0, atol=TOL)


def test_moving_the_object_frame_keeps_tensions_and_rotates_moments():
    rng = np.random.default_rng(3)
    grasps = [random_placement(rng) for _ in range(4)]
    H = random_placement(rng)  # a new object frame O': grasps H * oMg_i
    a = VirtualLinkage(grasps, planar=False)
    b = VirtualLinkage([H * g for g in grasps], planar=False)
    assert a.members == b.members
    F = rng.normal(scale=10.0, size=(4, 6))
    la, lb = a.decompose(F), b.decompose(F)
    np.testing.assert_allclose(lb.tensions, la.tensions, rtol=0, atol=TOL)
    np.testing.assert_allclose(lb.resultant, H.act(pin.Force(la.resultant)).vector,
                               rtol=0, atol=TOL)
    np.testing.assert_allclose(b.grasp_moments(lb.moments),
                               a.grasp_moments(la.moments) @ H.rotation.T, rtol=0, atol=TOL)


# --------------------------------------------------- tier 2: finite differences
@pytest.mark.parametrize("planar,m", [(False, 2), (False, 3), (False, 5), (True, 2), (True, 4)])
def test_tension_is_the_force_that_works_on_member_stretch(planar, m):
    """Moving grasp i by exp6(eps nu_i) (LOCAL), the squeeze does the work
    sum_k t_k d(length_k): tensions are physical newtons along the members."""
    rng = np.random.default_rng(40 + m + 100 * planar)
    link = random_linkage(rng, m, planar)
    t = rng.normal(scale=25.0, size=link.n_members)
    F = link.squeeze_wrenches(t)
    nu = rng.normal(size=(m, 6))
    if planar:
        nu[:, [2, 3, 4]] = 0.0
    eps = 1e-6

    def lengths(s):
        moved = [g * pin.exp6(pin.Motion(s * n)) for g, n in zip(link.grasps, nu)]
        return np.array([np.linalg.norm(moved[j].translation - moved[i].translation)
                         for i, j in link.members])

    stretch_rate = (lengths(eps) - lengths(-eps)) / (2 * eps)
    power = sum(f @ n[link.rows] for f, n in zip(F, nu))
    np.testing.assert_allclose(t @ stretch_rate, power, rtol=1e-7, atol=1e-7)


# --------------------------------------------------- tier 3: behaviour
@pytest.mark.parametrize("planar,m", CASES)
def test_decompose_compose_round_trip(planar, m):
    rng = np.random.default_rng(m + 100 * planar)
    link = random_linkage(rng, m, planar)
    assert link.matrix.shape == (link.dim * m,) * 2
    assert link.dim + link.n_members + link.n_moments + link.n_normal == link.dim * m
    expected_members = {1: 0, 2: 1}.get(m, (2 * m - 3) if planar else (3 * m - 6))
    assert link.n_members == expected_members
    expected_moments = 0 if m == 1 else (m if planar else (5 if m == 2 else 3 * m))
    assert link.n_moments == expected_moments
    F = rng.normal(scale=50.0, size=(7, m, link.dim))  # a short "log"
    lf = link.decompose(F)
    np.testing.assert_allclose(link.compose(lf.resultant, lf.tensions, lf.moments, lf.normal),
                               F, rtol=0, atol=TOL)
    x = rng.normal(scale=50.0, size=link.dim * m)
    np.testing.assert_allclose(link.decompose((link.inverse @ x).reshape(m, link.dim)).vector(),
                               x, rtol=0, atol=TOL)
    np.testing.assert_allclose(link.matrix @ link.inverse, np.eye(link.dim * m),
                               rtol=0, atol=TOL)


@pytest.mark.parametrize("planar,m", [(False, 2), (False, 3), (False, 4), (False, 6),
                                      (True, 2), (True, 3), (True, 4)])
def test_equal_and_opposite_forces_along_a_member_are_its_tension(planar, m):
    rng = np.random.default_rng(50 + m + 100 * planar)
    link = random_linkage(rng, m, planar)
    k = link._k
    for index, (i, j) in enumerate(link.members):
        s = rng.uniform(-40.0, 40.0)
        e = link.grasps[j].translation[:k] - link.grasps[i].translation[:k]
        e /= np.linalg.norm(e)
        F = np.zeros((m, link.dim))
        F[i] = to_tool(link.grasps[i], -s * e, planar)
        F[j] = to_tool(link.grasps[j], s * e, planar)
        lf = link.decompose(F)
        expected = np.zeros(link.n_members)
        expected[index] = s
        np.testing.assert_allclose(lf.tensions, expected, rtol=0, atol=TOL)
        np.testing.assert_allclose(lf.resultant, 0.0, rtol=0, atol=TOL)
        np.testing.assert_allclose(lf.moments, 0.0, rtol=0, atol=TOL)


@pytest.mark.parametrize("planar", [False, True])
def test_two_grasps_sharing_a_load_side_by_side_have_no_tension(planar):
    rng = np.random.default_rng(7)
    grasps = [pin.SE3(pin.utils.rotate("z", rng.uniform(-3, 3)), np.array([x, 0.1, 0.0]))
              for x in (-0.3, 0.3)]
    link = VirtualLinkage(grasps, planar)
    weight = np.array([0.0, -49.05]) if planar else np.array([0.0, 0.0, -49.05])
    F = np.array([to_tool(g, weight / 2, planar) for g in grasps])
    lf = link.decompose(F)
    np.testing.assert_allclose(lf.tensions, [0.0], rtol=0, atol=TOL)
    np.testing.assert_allclose(lf.moments, 0.0, rtol=0, atol=TOL)
    np.testing.assert_allclose(lf.resultant[:len(weight)], weight, rtol=0, atol=TOL)
    # Pulling them apart on top of the shared load shows exactly that pull.
    e = np.zeros(len(weight))
    e[0] = 1.0
    F[0] += to_tool(grasps[0], -12.0 * e, planar)
    F[1] += to_tool(grasps[1], 12.0 * e, planar)
    np.testing.assert_allclose(link.decompose(F).tensions, [12.0], rtol=0, atol=TOL)


@pytest.mark.parametrize("m", [2, 3, 4, 5])
def test_equal_forces_at_every_grasp_have_no_tension(m):
    rng = np.random.default_rng(60 + m)
    link = random_linkage(rng, m, planar=False)
    f = rng.normal(scale=30.0, size=3)
    F = np.array([to_tool(g, f, False) for g in link.grasps])
    np.testing.assert_allclose(link.decompose(F).tensions, 0.0, rtol=0, atol=TOL)


def _erhart_hirche_tensions(team, rng):
    ctrl = ErhartHircheController(team)
    link = VirtualLinkage.of(team)
    w_O = rng.normal(scale=40.0, size=(20, team.dim))
    F = (w_O @ ctrl.G_sharp.T).reshape(20, team.m, team.dim)
    lf = link.decompose(F)
    np.testing.assert_allclose(lf.resultant, w_O, rtol=0, atol=TOL)
    return link, lf


@pytest.mark.parametrize("name", ["paper", "ur5_pair"])
def test_erhart_hirche_equal_shares_have_no_tension(request, name):
    team = request.getfixturevalue(name).team
    _, lf = _erhart_hirche_tensions(team, np.random.default_rng(8))
    np.testing.assert_allclose(lf.tensions, 0.0, rtol=0, atol=TOL)


def test_erhart_hirche_equal_shares_have_no_tension_four_arms():
    rng = np.random.default_rng(9)
    team = random_team(rng, 4)
    link, lf = _erhart_hirche_tensions(team, rng)
    assert link.n_members == 6
    np.testing.assert_allclose(lf.tensions, 0.0, rtol=0, atol=TOL)


def test_erhart_hirche_carrying_a_bar_applies_opposite_grasp_moments(paper):
    """Its lines of action pass through O, so grasps at -/+0.5 m holding the
    weight add -/+ m g (0.5) / 2 moments: internal moments, not tension."""
    team = paper.team
    ctrl = ErhartHircheController(team)
    mg = team.payload.mass * 9.81
    F = (ctrl.G_sharp @ np.array([0.0, mg, 0.0])).reshape(2, 3)
    link = VirtualLinkage.of(team)
    lf = link.decompose(F)
    np.testing.assert_allclose(lf.tensions, [0.0], atol=TOL)
    np.testing.assert_allclose(np.abs(lf.moments), [mg * 0.5 / 2] * 2, rtol=1e-12)
    assert lf.moments[0] == pytest.approx(-lf.moments[1], rel=1e-12)


def test_members_are_deterministic_and_ring_gets_normal_forces():
    link = VirtualLinkage(ring(6), planar=False)
    assert link.coplanar and link.n_normal == 3
    # Base triangle (0, 2, 4); every other grasp joined to its two neighbours.
    assert link.members == [(0, 1), (0, 2), (0, 4), (0, 5), (1, 2), (2, 3), (2, 4),
                            (3, 4), (4, 5)]
    assert VirtualLinkage(ring(6), planar=False).members == link.members
    rng = np.random.default_rng(11)
    F = rng.normal(scale=20.0, size=(6, 6))
    lf = link.decompose(F)
    np.testing.assert_allclose(link.compose(lf.resultant, lf.tensions, lf.moments, lf.normal),
                               F, rtol=0, atol=TOL)
    # Equal lifting forces (sharing the disc's weight) have no internal force at all.
    up = np.array([to_tool(g, np.array([0.0, 0.0, 39.0]), False) for g in ring(6)])
    lf = link.decompose(up)
    np.testing.assert_allclose(lf.tensions, 0.0, atol=TOL)
    np.testing.assert_allclose(lf.normal, 0.0, atol=TOL)
    np.testing.assert_allclose(lf.resultant[2], 6 * 39.0, rtol=1e-12)


def test_two_grasps_twist_is_internal_their_common_moment_is_not():
    grasps = [pin.SE3(np.eye(3), np.array([x, 0.0, 0.0])) for x in (-0.2, 0.2)]
    link = VirtualLinkage(grasps, planar=False)
    twist = np.zeros((2, 6))
    twist[0, 3], twist[1, 3] = -5.0, 5.0  # opposite moments about the member (x)
    lf = link.decompose(twist)
    np.testing.assert_allclose(lf.resultant, 0.0, atol=TOL)
    np.testing.assert_allclose(lf.moments, [0, 0, 0, 0, 5.0], atol=TOL)
    common = np.zeros((2, 6))
    common[:, 3] = 5.0  # both twist the same way: the object is turned, not twisted
    lf = link.decompose(common)
    np.testing.assert_allclose(lf.resultant, [0, 0, 0, 10.0, 0, 0], atol=TOL)
    np.testing.assert_allclose(lf.moments, 0.0, atol=TOL)
    np.testing.assert_allclose(link.grasp_moments(link.decompose(twist).moments),
                               [[-5.0, 0, 0], [5.0, 0, 0]], atol=TOL)


def test_summary_reports_tension_and_compression_as_positive_numbers():
    link = VirtualLinkage([pin.SE3(np.eye(3), np.array([x, 0.0, 0.0])) for x in (-0.2, 0.2)],
                          planar=False)
    F = np.stack([link.squeeze_wrenches([s]) for s in (-20.0, 5.0, 12.0)])
    out = internal_force_summary(link, F)
    assert out["method"] == "virtual-linkage"
    assert out["max_tension_N"] == pytest.approx(12.0, abs=1e-10)
    assert out["max_compression_N"] == pytest.approx(20.0, abs=1e-10)
    assert out["max_internal_moment_Nm"] == pytest.approx(0.0, abs=1e-10)


# --------------------------------------------------- errors
def test_coincident_grasps_raise_a_named_error():
    g = pin.SE3(np.eye(3), np.array([0.1, 0.2, 0.3]))
    other = pin.SE3(pin.utils.rotate("x", 1.0), g.translation.copy())
    with pytest.raises(CoincidentGrasps, match=r"grasps 0 and 2 are 0 m apart") as info:
        VirtualLinkage([g, pin.SE3(np.eye(3), np.zeros(3)), other], planar=False)
    assert (info.value.i, info.value.j, info.value.field) == (0, 2, "team.grasps")


@pytest.mark.parametrize("planar", [False, True])
def test_collinear_grasps_raise_degenerate_linkage(planar):
    grasps = [pin.SE3(np.eye(3), np.array([x, 0.0, 0.0])) for x in (-0.5, 0.1, 0.4)]
    with pytest.raises(DegenerateLinkage, match="lie on one line"):
        VirtualLinkage(grasps, planar)


def test_squeeze_set_point_validation():
    link = VirtualLinkage(ring(4), planar=False)
    n = link.n_members
    np.testing.assert_allclose(check_squeeze(-20.0, n), np.full(n, -20.0))
    per_member = np.arange(n, dtype=float) - 2.0
    np.testing.assert_allclose(link.decompose(link.squeeze(per_member)).tensions, per_member,
                               atol=TOL)
    for bad, words in [([1.0, 2.0], "expected shape"), (float("nan"), "finite"),
                       ([np.inf] * n, "finite"), ("lots", "expected a number"),
                       (True, "expected a number"), ([[1.0] * n], "expected shape")]:
        with pytest.raises(InvalidValue, match=words) as info:
            link.squeeze(bad)
        assert info.value.field == "control.squeeze_N"
    single = VirtualLinkage([pin.SE3.Identity()], planar=False)
    assert single.squeeze(0.0).shape == (1, 6)
    with pytest.raises(InvalidValue, match="no member"):
        single.squeeze(-5.0)

"""Maneuvers: smoothstep, segments, targets of eq. (ti)/(ti1), shapes of eq. (vcon)/(sha)."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from cplx_marl.errors import FormationError
from cplx_marl.formation import Formation
from cplx_marl.formation3d import Formation3D
from cplx_marl.maneuver import (
    SEGMENT_KINDS,
    Maneuver,
    Maneuver3D,
    ManeuverState,
    Segment,
    smoothstep,
)
from cplx_marl.paper import PAPER_EPS as EPS
from cplx_marl.paper import PAPER_GRAPH as GRAPH
from cplx_marl.paper import PAPER_R as R  # eq. (sj1)

# eq. (s6), with the typo of the second entry fixed (docs/paper-notes.md#typos).
S6 = np.array(
    [
        5 + 35j / 2,
        13 / 2 + 37j / 2,
        8 + 17j,
        55 / 8 + 127j / 8,
        92 / 13 + 517j / 26,
        127 / 32 + 577j / 32,
    ]
)


@pytest.fixture(scope="module")
def paper_formation() -> Formation:
    return Formation(R, GRAPH, 3)


@pytest.fixture(scope="module")
def paper_formation3d() -> Formation3D:
    return Formation3D(np.c_[R.real, R.imag, EPS], GRAPH, 3)


def paper_segments() -> list[Segment]:
    return [
        Segment("translation", 0, 6, 20 + 0j),
        Segment("rotation", 2, 6, np.pi / 3),
        Segment("scale", 4, 5, 0.5),
        Segment("shape", 5, 6, S6[:3]),
    ]


# ---------------------------------------------------------------- smoothstep
def test_smoothstep_values_and_endpoints():
    s, ds = smoothstep(np.array([-1.0, 0.0, 0.5, 1.0, 2.0]))
    np.testing.assert_allclose(s, [0, 0, 0.5, 1, 1], atol=1e-15)
    np.testing.assert_allclose(ds, [0, 0, 1.875, 0, 0], atol=1e-15)


def test_smoothstep_derivative_matches_finite_difference():
    u = np.linspace(0.01, 0.99, 97)
    h = 1e-6
    fd = (smoothstep(u + h)[0] - smoothstep(u - h)[0]) / (2 * h)
    np.testing.assert_allclose(smoothstep(u)[1], fd, atol=1e-8)


def test_smoothstep_is_flat_at_both_ends():
    # First and second derivatives vanish: S'(u) = O(u^2) near 0 and O((1-u)^2) near 1.
    for u0 in (1e-4, 1 - 1e-4):
        d = smoothstep(u0)[1]
        assert d < 1e-6
    s, ds = smoothstep(np.linspace(0, 1, 1001))
    assert np.all(np.diff(s) >= 0) and np.all(ds >= 0)


# ---------------------------------------------------------------- segments
@pytest.mark.parametrize(
    ("args", "match"),
    [
        (("spin", 0, 1, 1.0), "unknown segment kind 'spin'"),
        (("scale", 1, 1, 2.0), "must end after it starts"),
        (("scale", 2, 1, 2.0), "must end after it starts"),
        (("scale", -1, 1, 2.0), "starts at t = -1"),
        (("scale", 0, 1, 0.0), "positive scale"),
        (("scale", 0, 1, -2.0), "positive scale"),
        (("rotation", 0, 1, float("nan")), "finite"),
        (("rotation", 0, float("inf"), 1.0), "finite"),
        (("translation", 0, 1, [1.0, 2.0]), "complex number"),
        (("shape", 0, 1, [1 + 1j, np.nan]), "non-finite"),
        (("rotation", 0, 1, "fast"), "real number"),
    ],
)
def test_segment_validation(args, match):
    with pytest.raises(FormationError, match=match):
        Segment(*args)


def test_same_kind_overlap_is_rejected_and_names_both(paper_formation):
    segs = [
        Segment("scale", 0, 2, 2.0),
        Segment("rotation", 0, 3, 1.0),
        Segment("scale", 1.5, 3, 1.0),
    ]
    with pytest.raises(FormationError) as err:
        Maneuver(paper_formation, segs)
    msg = str(err.value)
    assert "segment 0 (scale, 0..2 s)" in msg and "segment 2 (scale, 1.5..3 s)" in msg
    assert "overlap" in msg


def test_touching_and_cross_kind_overlap_are_fine(paper_formation):
    m = Maneuver(
        paper_formation,
        [
            Segment("scale", 0, 1, 2.0),
            Segment("scale", 1, 2, 3.0),
            Segment("rotation", 0.5, 1.5, 1.0),
        ],
    )
    st_ = m.parameters(np.array([1.0, 2.0]))
    np.testing.assert_allclose(st_.h, [2.0, 3.0])
    assert m.end_time == 2.0


def test_shape_of_wrong_length_is_rejected(paper_formation):
    with pytest.raises(FormationError, match=r"segment 0 \(shape.*3 \(leaders\) or 6"):
        Maneuver(paper_formation, [Segment("shape", 0, 1, [1j, 2j, 3j, 4j])])


def test_3d_translation_in_a_2d_maneuver_is_rejected(paper_formation):
    with pytest.raises(FormationError, match="2-D translation must be a complex"):
        Maneuver(paper_formation, [Segment("translation", 0, 1, (1.0, 2.0, 3.0))])


def test_2d_translation_in_a_3d_maneuver_is_rejected(paper_formation3d):
    with pytest.raises(FormationError, match=r"3-D translation must be a real \[x, y, z\]"):
        Maneuver3D(paper_formation3d, [Segment("translation", 0, 1, 1 + 2j)])


def test_segment_is_immutable_and_comparable():
    a = Segment("shape", 0, 1, np.array([1 + 1j, 2, 3j]))
    b = Segment("shape", 0.0, 1.0, [1 + 1j, 2 + 0j, 3j])
    assert a == b and hash(a) == hash(b)
    with pytest.raises(AttributeError):
        a.start = 3.0  # type: ignore[misc]


# ---------------------------------------------------------------- 2-D targets
def test_default_start_is_the_nominal_formation(paper_formation):
    p, dp = Maneuver(paper_formation, paper_segments()).targets(0.0)
    np.testing.assert_allclose(p, R, atol=1e-13)
    np.testing.assert_allclose(dp, 0, atol=1e-13)


def test_parameters_reach_their_targets(paper_formation):
    m = Maneuver(paper_formation, paper_segments())
    s = m.parameters(np.array([0.0, 3.0, 4.5, 6.0, 7.0]))
    assert isinstance(s, ManeuverState)
    np.testing.assert_allclose(
        s.beta, [0, 20 * smoothstep(0.5)[0], 20 * smoothstep(0.75)[0], 20, 20]
    )
    np.testing.assert_allclose(s.h, [1, 1, 0.75, 0.5, 0.5])
    np.testing.assert_allclose(s.theta[[0, 3, 4]], [0, np.pi / 3, np.pi / 3])
    np.testing.assert_allclose(s.s_L[-1], S6[:3], atol=1e-14)
    np.testing.assert_allclose(s.dbeta[[0, 3, 4]], 0, atol=1e-14)


def test_time_axis_broadcasts_first(paper_formation):
    m = Maneuver(paper_formation, paper_segments())
    assert m.leader_targets(1.0)[0].shape == (3,)
    assert m.targets(np.linspace(0, 1, 5))[1].shape == (5, 6)
    assert m.shape(np.zeros((2, 4))).shape == (2, 4, 6)
    assert m.parameters(np.linspace(0, 1, 5)).s_L.shape == (5, 3)


def test_nonfinite_time_is_rejected(paper_formation):
    with pytest.raises(FormationError, match="finite"):
        Maneuver(paper_formation, []).targets(np.array([0.0, np.nan]))


def test_shape_is_admissible_at_every_time(paper_formation):
    m = Maneuver(paper_formation, paper_segments())
    t = np.linspace(0, 8, 801)
    s = m.shape(t)
    assert np.max(np.abs(s @ paper_formation.W_f.T)) < 1e-12  # W_f s(t) = 0, eq. (vcon)
    p, dp = m.targets(t)
    assert np.max(np.abs(p @ paper_formation.W_f.T)) < 1e-11  # eq. (ty1)
    assert np.max(np.abs(dp @ paper_formation.W_f.T)) < 1e-10


def test_s6_followers_from_leaders_match_the_paper(paper_formation):
    # eq. (s6): s_F(6) computed by eq. (sha) from s_L(6) equals the printed followers.
    m = Maneuver(paper_formation, [Segment("shape", 5, 6, S6[:3])])
    s = m.shape(6.0)
    printed = np.array([55 / 8 + 127j / 8, 92 / 13 + 517j / 26, 127 / 32 + 577j / 32])
    np.testing.assert_allclose(s[3:], printed, rtol=0, atol=1e-12)
    np.testing.assert_allclose(s[:3], S6[:3], rtol=0, atol=0)


def test_full_shape_s6_is_accepted_and_equals_leader_only(paper_formation):
    a = Maneuver(paper_formation, [Segment("shape", 5, 6, S6)])
    b = Maneuver(paper_formation, [Segment("shape", 5, 6, S6[:3])])
    t = np.linspace(4, 7, 31)
    np.testing.assert_allclose(a.targets(t)[0], b.targets(t)[0], atol=1e-13)


def test_full_shape_with_wrong_followers_names_them(paper_formation):
    bad = S6.copy()
    bad[4] += 0.25  # follower 4; the printed typo 13i/2 would break leader 1 instead
    with pytest.raises(FormationError) as err:
        Maneuver(paper_formation, [Segment("shape", 5, 6, bad)])
    msg = str(err.value)
    assert "follower 4 by 0.25" in msg and "follower 3" not in msg and "eq. sha" in msg


def test_tiny_full_shape_is_checked_relative_to_its_size(paper_formation):
    """A 1e-12-sized shape whose followers are 10 % off is not admissible (the absolute
    floor 1e-9 let it through)."""
    tiny = S6 * 1e-12
    Maneuver(paper_formation, [Segment("shape", 5, 6, tiny)])  # the exact one is accepted
    bad = tiny.copy()
    bad[4] *= 1.1
    with pytest.raises(FormationError, match="follower 4"):
        Maneuver(paper_formation, [Segment("shape", 5, 6, bad)])


def test_typo_of_s6_gives_a_non_admissible_shape(paper_formation):
    typo = S6.copy()
    typo[1] = 13j / 2 + 37j / 2  # as printed in the paper
    with pytest.raises(FormationError, match="not admissible"):
        Maneuver(paper_formation, [Segment("shape", 5, 6, typo)])


def test_rotation_and_scale_act_about_the_shape_origin(paper_formation):
    m = Maneuver(
        paper_formation,
        [Segment("rotation", 0, 1, np.pi / 2), Segment("scale", 0, 1, 2.0)],
        beta0=1 - 1j,
    )
    p, _ = m.targets(1.0)
    np.testing.assert_allclose(p, 1 - 1j + 2j * R, atol=1e-13)


def test_max_leader_speed_of_a_translation(paper_formation):
    # A pure translation by D over T peaks at S'(1/2) D / T = 15/8 D / T.
    m = Maneuver(paper_formation, [Segment("translation", 1, 5, 8 + 6j)])
    assert m.max_leader_speed() == pytest.approx(15 / 8 * 10 / 4, rel=1e-9)
    with pytest.raises(FormationError, match="dt must be positive"):
        m.max_leader_speed(dt=0)


# ---------------------------------------------------------------- finite differences
def _value(kind: str, dim: int, m: int, draw) -> object:
    f = st.floats(-5, 5, allow_nan=False)
    if kind == "translation":
        return complex(draw(f), draw(f)) if dim == 2 else tuple(draw(f) for _ in range(3))
    if kind == "scale":
        return draw(st.floats(0.2, 3))
    if kind == "rotation":
        return draw(st.floats(-4, 4))
    if dim == 2:
        return np.array([complex(draw(f), draw(f)) for _ in range(m)])
    return np.array([[draw(f) for _ in range(3)] for _ in range(m)])


@st.composite
def segment_sets(draw, dim: int) -> list[Segment]:
    segs = []
    for kind in SEGMENT_KINDS:
        t = draw(st.floats(0, 1))
        for _ in range(draw(st.integers(0, 2))):
            start = t + draw(st.floats(0, 0.5))
            end = start + draw(st.floats(0.2, 2))
            segs.append(Segment(kind, start, end, _value(kind, dim, 3, draw)))
            t = end
    return draw(st.permutations(segs))


def _fd(fun, t: np.ndarray, h: float = 1e-6) -> np.ndarray:
    return (fun(t + h) - fun(t - h)) / (2 * h)


@settings(max_examples=60, deadline=None)
@given(segs=segment_sets(2), t=st.lists(st.floats(0, 6), min_size=1, max_size=5))
def test_2d_derivatives_match_finite_differences(paper_formation, segs, t):
    m = Maneuver(paper_formation, segs, beta0=1 + 2j, h0=1.5, theta0=0.3)
    t = np.asarray(t)
    p, dp = m.targets(t)
    fd = _fd(lambda x: m.targets(x)[0], t)
    np.testing.assert_allclose(dp, fd, atol=1e-5 * (1 + np.max(np.abs(p))))
    st_ = m.parameters(t)
    np.testing.assert_allclose(st_.dh, _fd(lambda x: m.parameters(x).h, t), atol=1e-6)
    np.testing.assert_allclose(st_.ds_L, _fd(lambda x: m.parameters(x).s_L, t), atol=1e-5)


@settings(max_examples=60, deadline=None)
@given(segs=segment_sets(3), t=st.lists(st.floats(0, 6), min_size=1, max_size=5))
def test_3d_derivatives_match_finite_differences(paper_formation3d, segs, t):
    m = Maneuver3D(paper_formation3d, segs, beta0=(1, 2, 3), h0=0.7, theta0=-0.2)
    t = np.asarray(t)
    x, dx = m.targets(t)
    fd = _fd(lambda s: m.targets(s)[0], t)
    np.testing.assert_allclose(dx, fd, atol=1e-5 * (1 + np.max(np.abs(x))))
    s = m.shape(t)
    p, tau = paper_formation3d.split(s)
    assert np.max(np.abs(p @ paper_formation3d.xy.W_f.T)) < 1e-9
    assert np.max(np.abs(tau @ paper_formation3d.M_f.T)) < 1e-9


# ---------------------------------------------------------------- 3-D
def paper_segments_3d() -> list[Segment]:
    shape = np.array([[2.0, 1.0, 3.0], [-2.0, 3.0, 2.0], [-2.0, -1.0, 0.5]])
    return [
        Segment("translation", 0, 6, (20.0, 2.0, 3.0)),
        Segment("rotation", 2, 6, 1.0),
        Segment("scale", 4, 5, 0.5),
        Segment("shape", 5, 6, shape),
    ]


def test_3d_start_is_nominal_and_shapes_are_admissible(paper_formation3d):
    F = paper_formation3d
    m = Maneuver3D(F, paper_segments_3d())
    np.testing.assert_allclose(m.targets(0.0)[0], F.q, atol=1e-13)
    t = np.linspace(0, 8, 401)
    p, tau = F.split(m.shape(t))
    assert np.max(np.abs(p @ F.xy.W_f.T)) < 1e-12
    assert np.max(np.abs(tau @ F.M_f.T)) < 1e-12  # M_f s_tau = 0, eq. (vcon1)
    (pp, _), (tt, _) = m.targets_split(t)
    assert np.max(np.abs(pp @ F.xy.W_f.T)) < 1e-11
    assert np.max(np.abs(tt @ F.M_f.T)) < 1e-11


def test_3d_split_and_world_targets_agree(paper_formation3d):
    F = paper_formation3d
    m = Maneuver3D(F, paper_segments_3d())
    t = np.linspace(0, 7, 15)
    (p, dp), (tau, dtau) = m.leader_targets_split(t)
    x, dx = m.leader_targets(t)
    assert x.shape == (15, 3, 3)
    np.testing.assert_allclose(F.join(p, tau), x)
    np.testing.assert_allclose(F.join(dp, dtau), dx)
    full, _ = m.targets(t)
    np.testing.assert_allclose(full[:, 3:], F.follower_targets(x), atol=1e-12)


def test_3d_yaw_rotates_xy_and_keeps_heights(paper_formation3d):
    F = paper_formation3d
    m = Maneuver3D(F, [Segment("rotation", 0, 1, np.pi / 2)])
    x, _ = m.targets(1.0)
    np.testing.assert_allclose(x[:, 0], -F.q[:, 1], atol=1e-13)
    np.testing.assert_allclose(x[:, 1], F.q[:, 0], atol=1e-13)
    np.testing.assert_allclose(x[:, 2], F.q[:, 2], atol=1e-13)


def test_3d_translation_is_in_world_coordinates_in_any_plane():
    rng = np.random.default_rng(3)
    q = rng.normal(size=(6, 3)) * 3
    F = Formation3D(q, GRAPH, 3, plane="b")
    m = Maneuver3D(F, [Segment("translation", 0, 1, (1.0, 2.0, 3.0))])
    x, _ = m.targets(2.0)
    np.testing.assert_allclose(x, q + [1.0, 2.0, 3.0], atol=1e-12)
    st_ = m.parameters(2.0)
    assert st_.beta_p == pytest.approx(1 + 3j) and st_.beta_tau == pytest.approx(2.0)


def test_3d_full_shape_checks_both_channels(paper_formation3d):
    F = paper_formation3d
    full = Maneuver3D(F, paper_segments_3d()).shape(6.0)
    Maneuver3D(F, [Segment("shape", 0, 1, full)])  # admissible: accepted
    bad = full.copy()
    bad[5, 2] += 1.0
    with pytest.raises(FormationError, match=r"height axis \(M_f\).*follower 5 by 1"):
        Maneuver3D(F, [Segment("shape", 0, 1, bad)])
    with pytest.raises(FormationError, match=r"\(3, 3\) \(leaders\) or \(6, 3\)"):
        Maneuver3D(F, [Segment("shape", 0, 1, full[:4])])


def test_3d_max_leader_speed_bounds_both_channels(paper_formation3d):
    m = Maneuver3D(paper_formation3d, [Segment("translation", 0, 2, (0.0, 0.0, 4.0))])
    assert m.max_leader_speed() == pytest.approx(15 / 8 * 2, rel=1e-9)

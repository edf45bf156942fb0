"""Barycentric-coordinate followers (Han et al. 2017): weights, targets, laws, validation."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from cplx_marl import Formation, FormationError
from cplx_marl.affine import (
    AffineFollowerController,
    BarycentricFormation,
    StressFormation,
    barycentric_formation,
    barycentric_graph,
    barycentric_weights,
    complex_graph,
    stress_graph,
)
from cplx_marl.dynamics import leader_exact_step
from cplx_marl.paper import PAPER_EPS, PAPER_R

PAPER = np.c_[PAPER_R.real, PAPER_R.imag]  # eq. (sj1) as real (6, 2)
PAPER_BARY = {3: (0, 1, 2), 4: (0, 1, 3), 5: (3, 4, 1)}  # has follower-follower edges

coord = st.floats(-10, 10, allow_nan=False, allow_infinity=False)


def _simplex(draw, d):
    pts = np.array(
        draw(st.lists(st.lists(coord, min_size=d, max_size=d), min_size=d + 1, max_size=d + 1))
    )
    edge = np.max(np.linalg.norm(pts[:, None] - pts[None], axis=-1))
    vol = np.linalg.det(np.c_[np.ones(d + 1), pts])
    return pts, edge, vol


@settings(max_examples=60, deadline=None)
@given(data=st.data(), d=st.sampled_from([2, 3]))
def test_weights_reproduce_r_and_are_affine_invariant(data, d):
    pts, edge, vol = _simplex(data.draw, d)
    if edge < 1e-2 or abs(vol) < 1e-2 * edge**d:
        return
    r_i = np.array(data.draw(st.lists(coord, min_size=d, max_size=d)))
    a = barycentric_weights(r_i, pts)
    assert abs(a.sum() - 1) < 1e-9
    np.testing.assert_allclose(
        a @ pts, r_i, atol=1e-8 * max(1.0, np.abs(r_i).max(), np.abs(a).max() * edge)
    )
    A = np.array(
        data.draw(st.lists(st.lists(coord, min_size=d, max_size=d), min_size=d, max_size=d))
    )
    if abs(np.linalg.det(A)) < 1e-2:
        return
    b = np.array(data.draw(st.lists(coord, min_size=d, max_size=d)))
    a2 = barycentric_weights(A @ r_i + b, pts @ A.T + b)
    np.testing.assert_allclose(a2, a, rtol=1e-6, atol=1e-6 * max(1.0, np.abs(a).max()))


def test_exact_weights_on_paper_formation():
    B = BarycentricFormation(PAPER, PAPER_BARY, 3)
    np.testing.assert_allclose(B.weights[0], [-1.0, 0.5, 1.5], atol=1e-14)
    assert np.max(np.abs(B.residual(PAPER))) < 1e-13
    np.testing.assert_allclose(B.weights.sum(axis=1), 1.0, atol=1e-14)


def test_targets_commute_with_affine_maps():
    B = BarycentricFormation(PAPER, PAPER_BARY, 3)
    A = np.array([[2.0, 1.0], [0.3, -1.0]])
    b = np.array([3.0, -4.0])
    batch = np.stack([PAPER[:3] @ A.T + b, PAPER[:3]])
    got = B.follower_targets(batch)
    np.testing.assert_allclose(got[0], PAPER[3:] @ A.T + b, atol=1e-12)
    np.testing.assert_allclose(got[1], PAPER[3:], atol=1e-12)


def _run(ctrl, p0, targets, dt, steps):
    p = p0.copy()
    m = ctrl.formation.m
    for s in range(steps):
        p_L = leader_exact_step(p[:m], targets(s * dt)[0][:m], targets((s + 1) * dt)[0][:m], dt)
        p = np.concatenate([p_L, ctrl.step(p, p_L, dt)])
    return p


def _moving(r):
    def targets(t):
        c, s = np.cos(0.3 * t), np.sin(0.3 * t)
        R = np.array([[c, -s], [s, c]]) * (1 + 0.2 * np.sin(t))
        return r @ R.T + np.array([2 * t, np.sin(t)]), None

    return targets


@pytest.mark.parametrize("integrator", ["exact", "euler"])
def test_feedforward_converges_static_and_moving(integrator):
    B = BarycentricFormation(PAPER, PAPER_BARY, 3)
    rng = np.random.default_rng(0)
    p0 = PAPER + rng.normal(size=PAPER.shape)
    p0[:3] = PAPER[:3]
    ctrl = AffineFollowerController(B, "feedforward", 2.0, integrator)
    p = _run(ctrl, p0, lambda t: (PAPER, None), 0.01, 800)
    assert np.abs(p - PAPER).max() < 1e-5
    tg = _moving(PAPER)
    p = _run(ctrl, tg(0)[0], tg, 0.01, 500)
    # leaders start on target; exact step keeps the residual at zero -> exact tracking
    tol = 1e-10 if integrator == "exact" else 1e-2
    assert np.abs(p - tg(5.0)[0]).max() < tol


def test_feedforward_exact_residual_decays_as_exp():
    B = BarycentricFormation(PAPER, PAPER_BARY, 3)
    rng = np.random.default_rng(1)
    p = PAPER + rng.normal(size=PAPER.shape)
    ctrl = AffineFollowerController(B, "feedforward", 1.5)
    e0 = B.residual(p)
    tg = _moving(PAPER)
    for s in range(100):
        p_L = tg((s + 1) * 0.01)[0][:3] + 0.1
        p = np.concatenate([p_L, ctrl.step(p, p_L, 0.01)])
    np.testing.assert_allclose(B.residual(p), np.exp(-1.5) * e0, atol=1e-12)


def test_feedforward_matrix_form_equals_per_agent_law():
    B = BarycentricFormation(PAPER, PAPER_BARY, 3)
    rng = np.random.default_rng(2)
    p = rng.normal(size=PAPER.shape)
    v_L = rng.normal(size=(3, 2))
    v_F = AffineFollowerController(B, "feedforward", 2.0).velocity(p, v_L)
    v = np.concatenate([v_L, v_F])
    for g, i in enumerate(range(3, 6)):
        nb = B.neighbors[g]
        a = B.weights[g]
        want = a @ v[nb] - 2.0 * (p[i] - a @ p[nb])
        np.testing.assert_allclose(v[i], want, atol=1e-12)


def test_relative_law_static_converges_moving_bounded():
    B = BarycentricFormation(PAPER, PAPER_BARY, 3)
    rng = np.random.default_rng(3)
    p0 = PAPER + rng.normal(size=PAPER.shape)
    p0[:3] = PAPER[:3]
    ctrl = AffineFollowerController(B, "relative", 3.0)
    p = _run(ctrl, p0, lambda t: (PAPER, None), 0.01, 1500)
    assert np.abs(p - PAPER).max() < 1e-6
    # constant leader velocity: error settles at -(k L_ff)^{-1} X v_L (not zero)
    v = np.array([1.0, 0.5])
    p = _run(ctrl, PAPER.copy(), lambda t: (PAPER + v * t, None), 0.01, 1500)
    e = B.follower_error(p)
    want = -B.solve_ff(B.follower_map @ np.tile(v, (3, 1))) / 3.0
    np.testing.assert_allclose(e, want, atol=1e-6)
    assert np.abs(e).max() > 0.1


def test_relative_exact_matches_fine_euler():
    B = BarycentricFormation(PAPER, PAPER_BARY, 3)
    p0 = PAPER + 0.5
    tg = _moving(PAPER)
    ex = _run(AffineFollowerController(B, "relative", 2.0, "exact"), p0, tg, 0.05, 40)
    eu = _run(AffineFollowerController(B, "relative", 2.0, "euler"), p0, tg, 0.0005, 4000)
    assert np.abs(ex - eu).max() < 5e-2


def test_3d_barycentric_and_batch():
    rng = np.random.default_rng(4)
    q = rng.uniform(-3, 3, size=(9, 3))
    B = barycentric_formation(q, 4)
    assert B.neighbors.shape == (5, 4)
    A = rng.normal(size=(3, 3))
    b = rng.normal(size=3)
    np.testing.assert_allclose(B.follower_targets(q[:4] @ A.T + b), q[4:] @ A.T + b, atol=1e-9)
    ctrl = AffineFollowerController(B, "feedforward", 1.0)
    batch = np.stack([q + 0.1, q - 0.2])
    out = ctrl.step(batch, batch[:, :4], 0.1)
    assert out.shape == (2, 5, 3)


# ---------------------------------------------------------------- validation
def test_collinear_neighbours_rejected_with_names():
    r = np.vstack([PAPER[:4], [[-0.5, 2.0]], [[-3.5, 2.0]]])  # agent 4 on segment 0-1
    bad = {3: (0, 1, 2), 4: (0, 1, 3), 5: (0, 1, 4)}  # 0, 1, 4 collinear -> follower 5 fails
    with pytest.raises(
        FormationError,
        match=r"follower 5: its neighbours \[0, 1, 4\] are "
        r"collinear",
    ):
        BarycentricFormation(r, bad, 3)


def test_coplanar_neighbours_rejected_3d():
    q = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1], [1, 1, 0.0], [0.3, 0.3, 0.3]])
    with pytest.raises(FormationError, match=r"follower 5: .* coplanar"):
        BarycentricFormation(q, {4: (0, 1, 2, 3), 5: (0, 1, 2, 4)}, 4)


def test_leaders_that_do_not_span_rejected():
    coll = np.array([[0, 0], [2, 0], [4, 0], [1, 1.5], [3, 1.5]], float)
    with pytest.raises(
        FormationError,
        match=r"leaders 0..2 are collinear.*Followers \[3, 4\] "
        r"lie off the leaders' line",
    ):
        BarycentricFormation(coll, {3: (0, 1, 2), 4: (0, 1, 3)}, 3)
    q = np.c_[PAPER, PAPER_EPS]
    with pytest.raises(FormationError, match=r"3 leaders span at most a plane in R\^3"):
        barycentric_graph(q, 3)


@pytest.mark.parametrize(
    "nb, msg",
    [
        ({3: (0, 1), 4: (0, 1, 3), 5: (3, 4, 1)}, r"follower 3 lists 2 neighbours"),
        ({3: (0, 1, 3), 4: (0, 1, 3), 5: (3, 4, 1)}, r"follower 3 lists itself"),
        ({3: (0, 1, 1), 4: (0, 1, 3), 5: (3, 4, 1)}, r"lists a neighbour twice"),
        ({3: (0, 1, 9), 4: (0, 1, 3), 5: (3, 4, 1)}, r"neighbour 9 is not an agent"),
        ({4: (0, 1, 2), 5: (3, 4, 1)}, r"follower 3 has no neighbours"),
        ({1: (0, 2, 3), 3: (0, 1, 2), 4: (0, 1, 3), 5: (3, 4, 1)}, r"agent 1, which is a leader"),
    ],
)
def test_bad_neighbour_maps(nb, msg):
    with pytest.raises(FormationError, match=msg):
        BarycentricFormation(PAPER, nb, 3)


def test_singular_I_minus_A_ff_rejected():
    # followers 3 and 4 on the diagonal through leader 0, reading each other: their targets
    # slide along that diagonal, I - A_ff is singular
    r = np.array([[0, 0], [4, 0], [0, 4], [1, 1], [2, 2]], float)
    with pytest.raises(
        FormationError,
        match=r"I - A_ff is singular or ill-conditioned .* "
        r"followers \[3, 4\] are not determined",
    ):
        BarycentricFormation(r, {3: (0, 1, 4), 4: (0, 2, 3)}, 3)


def test_bad_inputs():
    with pytest.raises(FormationError, match=r"shape \(n, 2\) or \(n, 3\)"):
        BarycentricFormation(np.zeros((5, 4)), {}, 3)
    with pytest.raises(FormationError, match=r"not finite"):
        BarycentricFormation(np.array([[0, 0], [1, 0], [0, np.nan], [1, 1]]), {3: (0, 1, 2)}, 3)
    B = BarycentricFormation(PAPER, PAPER_BARY, 3)
    with pytest.raises(FormationError, match=r"unknown follower law"):
        AffineFollowerController(B, "ff9", 1.0)
    with pytest.raises(FormationError, match=r"need a finite k > 0"):
        AffineFollowerController(B, "relative", 0.0)
    with pytest.raises(FormationError, match=r"must be real with shape"):
        B.check_positions(np.zeros((6, 3)))


def test_unstable_relative_law_rejected():
    # a cyclic graph with signed weights whose I - A_ff has an eigenvalue with Re <= 0
    rng = np.random.default_rng(11)
    for _ in range(400):
        r = rng.uniform(-3, 3, size=(6, 2))
        nb = {3: (0, 4, 5), 4: (1, 3, 5), 5: (2, 3, 4)}
        try:
            B = BarycentricFormation(r, nb, 3)
        except FormationError:
            continue
        if not B.relative_law_stable:
            with pytest.raises(FormationError, match=r"relative-position law .* diverges"):
                AffineFollowerController(B, "relative", 1.0)
            AffineFollowerController(B, "feedforward", 1.0)  # still fine
            return
    pytest.skip("no unstable example drawn")


# ---------------------------------------------------------------- shapes (paper, Section dis)
def test_complex_reaches_shape_affine_methods_provably_cannot():
    """Leaders on a line: complex followers leave it; barycentric and stress cannot."""
    z = PAPER[:, 0] + 1j * PAPER[:, 1]
    F = Formation(z, complex_graph(PAPER, 3), 3)
    B = BarycentricFormation(PAPER, barycentric_graph(PAPER, 3), 3)
    S = StressFormation(PAPER, stress_graph(PAPER, 3), 3)
    line = np.array([[0.0, 0.0], [3.0, 0.0], [6.0, 0.0]])
    zc = F.follower_targets(line[:, 0] + 0j)
    assert np.max(np.abs(zc.imag)) > 0.5  # complex: followers off the leaders' line
    for G in (B, S):
        assert np.max(np.abs(G.follower_targets(line)[:, 1])) < 1e-12  # affine: on the line
    # and a nominal with collinear leaders and followers off the line is accepted by the
    # complex Laplacian only
    coll = np.array([[0, 0], [2, 0], [4, 0], [1, 1.5], [3, 1.5], [2, 3]], float)
    Formation(coll[:, 0] + 1j * coll[:, 1], complex_graph(coll, 3), 3)
    for build in (barycentric_graph, stress_graph):
        with pytest.raises(FormationError, match=r"lie off the leaders' line"):
            build(coll, 3)

"""Stress-matrix followers (Zhao 2018): stresses, affine localizability, laws, validation."""

from __future__ import annotations

import itertools

import numpy as np
import pytest

from cplx_marl import FormationError
from cplx_marl.affine import (
    AffineFollowerController,
    StressFormation,
    stress_basis,
    stress_formation,
    stress_graph,
    stress_matrix,
)
from cplx_marl.affine.stress import equilibrium_matrix, max_min_eigenvalue
from cplx_marl.dynamics import leader_exact_step
from cplx_marl.paper import PAPER_R

# Zhao's 7-agent example (hexagon-like, 3 leaders); one-dimensional stress space
HEX = np.array([[2, 0], [1, 1], [1, -1], [0, 1], [0, -1], [-1, 1], [-1, -1]], float)
HEX_EDGES = [
    (0, 1),
    (0, 2),
    (1, 2),
    (1, 3),
    (2, 4),
    (3, 4),
    (3, 5),
    (4, 6),
    (5, 6),
    (3, 6),
    (4, 5),
    (0, 3),
]
PAPER = np.c_[PAPER_R.real, PAPER_R.imag]  # eq. (sj1) as real (6, 2)


def _hex_edges():
    D = np.array(
        [
            [1, -1, 0, 0, 0, 0, 0, 0, 0, -1, 0, 1],
            [-1, 0, 0, 0, 0, 0, 1, -1, 0, 0, 0, 0],
            [0, 1, -1, 0, 0, 0, 0, 0, 1, 0, 0, 0],
            [0, 0, 0, 0, 0, 1, -1, 0, 0, 1, -1, 0],
            [0, 0, 1, -1, 0, 0, 0, 0, 0, 0, 1, -1],
            [0, 0, 0, 0, 1, -1, 0, 0, -1, 0, 0, 0],
            [0, 0, 0, 1, -1, 0, 0, 1, 0, 0, 0, 0],
        ]
    )
    return [tuple(int(x) for x in np.flatnonzero(D[:, e])) for e in range(D.shape[1])]


def _check_stress(S):
    n, d = S.n, S.d
    P = np.c_[S.r, np.ones(n)]
    assert np.abs(S.Omega @ P).max() < 1e-10  # Omega [r 1] = 0
    w = np.linalg.eigvalsh(S.Omega)
    assert w[0] > -1e-10  # PSD
    assert np.sum(w > 1e-9 * w[-1]) == n - d - 1  # rank n - d - 1
    np.testing.assert_allclose(S.Omega, S.Omega.T)
    assert np.linalg.eigvalsh(S.Omega_ff)[0] > 0


def test_zhao_example_one_dimensional_stress():
    S = StressFormation(HEX, _hex_edges(), 3)
    assert S.stress_dimension == 1
    _check_stress(S)
    assert abs(np.max(np.diag(S.Omega_ff)) - 1) < 1e-12  # normalisation gamma_max = 1


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_designed_stress_on_multi_dimensional_space(seed):
    rng = np.random.default_rng(seed)
    q = rng.uniform(-2, 2, size=(8, 2))
    S = StressFormation(q, list(itertools.combinations(range(8), 2)), 3)
    assert S.stress_dimension > 1
    _check_stress(S)
    assert S.lambda_d2 > 0
    q3 = rng.uniform(-2, 2, size=(8, 3))
    _check_stress(StressFormation(q3, list(itertools.combinations(range(8), 2)), 4))


def test_equilibrium_matrix_and_basis():
    edges = np.array(list(itertools.combinations(range(6), 2)))
    B = stress_basis(PAPER, edges)
    E = equilibrium_matrix(PAPER, edges)
    assert np.abs(E @ B).max() < 1e-10
    Om = stress_matrix(B[:, 0], edges, 6)
    assert np.abs(Om @ PAPER).max() < 1e-10 and np.abs(Om.sum(axis=1)).max() < 1e-12


def test_max_min_eigenvalue_matches_brute_force():
    rng = np.random.default_rng(0)
    Ms = rng.normal(size=(2, 4, 4))
    Ms = Ms + Ms.transpose(0, 2, 1)
    x, val = max_min_eigenvalue(Ms)
    th = np.linspace(0, 2 * np.pi, 20001)
    brute = max(np.linalg.eigvalsh(np.cos(t) * Ms[0] + np.sin(t) * Ms[1])[0] for t in th[::20])
    assert val >= brute - 1e-3
    assert abs(np.linalg.norm(x) - 1) < 1e-12


def test_affine_localizability_targets_are_affine_images():
    S = stress_formation(PAPER, 3)
    A = np.array([[0.5, 1.2], [-0.7, 0.4]])
    b = np.array([1.0, 2.0])
    np.testing.assert_allclose(
        S.follower_targets(PAPER[:3] @ A.T + b), PAPER[3:] @ A.T + b, atol=1e-10
    )


def _run(ctrl, p0, targets, dt, steps):
    p = p0.copy()
    m = ctrl.formation.m
    for s in range(steps):
        p_L = leader_exact_step(p[:m], targets(s * dt)[:m], targets((s + 1) * dt)[:m], dt)
        p = np.concatenate([p_L, ctrl.step(p, p_L, dt)])
    return p


def _moving(r):
    def targets(t):
        c, s = np.cos(0.4 * t), np.sin(0.4 * t)
        A = np.array([[c, -s], [s, c]]) @ np.diag([1 + 0.3 * np.sin(t), 1.0])  # not a similarity
        return r @ A.T + np.array([t, 0.5 * t])

    return targets


def test_feedforward_law_tracks_moving_leaders_exactly():
    S = StressFormation(HEX, _hex_edges(), 3)
    tg = _moving(HEX)
    rng = np.random.default_rng(0)
    p0 = tg(0) + rng.normal(size=HEX.shape)
    p0[:3] = tg(0)[:3]
    ctrl = AffineFollowerController(S, "feedforward", 2.0)
    eps0 = S.residual(p0)
    p = _run(ctrl, p0, tg, 0.01, 600)
    np.testing.assert_allclose(S.residual(p), np.exp(-12.0) * eps0, atol=1e-10)
    assert np.abs(p - tg(6.0)).max() < 1e-4


def test_feedforward_per_agent_is_zhao_law():
    S = StressFormation(HEX, _hex_edges(), 3)
    rng = np.random.default_rng(1)
    p = rng.normal(size=HEX.shape)
    v_L = rng.normal(size=(3, 2))
    k = 1.7
    v = np.concatenate([v_L, AffineFollowerController(S, "feedforward", k).velocity(p, v_L)])
    W = -S.Omega + np.diag(np.diag(S.Omega))  # omega_ij off the diagonal
    for i in range(3, 7):
        gamma = S.Omega[i, i]
        want = -(1 / gamma) * sum(W[i, j] * (k * (p[i] - p[j]) - v[j]) for j in range(7))
        np.testing.assert_allclose(v[i], want, atol=1e-12)


def test_relative_law_static_converges_at_lambda_min_rate():
    S = StressFormation(HEX, _hex_edges(), 3)
    rng = np.random.default_rng(2)
    p0 = HEX + rng.normal(size=HEX.shape)
    p0[:3] = HEX[:3]
    k = 3.0
    ctrl = AffineFollowerController(S, "relative", k)
    e0 = np.linalg.norm(S.follower_error(p0))
    T = 7.0 / (k * S.lambda_min_ff)
    steps = int(np.ceil(T / 0.05))
    p = _run(ctrl, p0, lambda t: HEX, 0.05, steps)
    e = np.linalg.norm(S.follower_error(p))
    # Omega_ff symmetric: |e(t)| <= exp(-k lambda_min t) |e(0)|, no transient growth
    assert e <= np.exp(-k * S.lambda_min_ff * steps * 0.05) * e0 * (1 + 1e-9)
    assert e < 1e-3 * e0


def test_relative_law_moving_leaders_bounded_not_zero():
    S = StressFormation(HEX, _hex_edges(), 3)
    tg = _moving(HEX)
    ctrl = AffineFollowerController(S, "relative", 3.0)
    p = tg(0).copy()
    errs = []
    for s in range(800):
        p_L = tg((s + 1) * 0.01)[:3]
        p = np.concatenate([p_L, ctrl.step(p, p_L, 0.01)])
        errs.append(np.abs(S.follower_error(p)).max())
    errs = np.array(errs)
    # bounded (no growth from the second half of the run to its end), and it does not vanish
    assert errs[600:].max() <= 1.5 * errs[200:600].max() and errs[-1] > 1e-2


def test_euler_matches_exact_for_small_dt():
    S = StressFormation(HEX, _hex_edges(), 3)
    tg = _moving(HEX)
    p0 = tg(0) + 0.3
    for law in ("feedforward", "relative"):
        ex = _run(AffineFollowerController(S, law, 2.0, "exact"), p0, tg, 0.01, 200)
        eu = _run(AffineFollowerController(S, law, 2.0, "euler"), p0, tg, 0.001, 2000)
        assert np.abs(ex - eu).max() < 2e-2


# ---------------------------------------------------------------- validation
def test_leaders_not_spanning_rejected():
    coll = np.array([[0, 0], [2, 0], [4, 0], [1, 1.5], [3, 1.5], [2, 3]], float)
    with pytest.raises(
        FormationError,
        match=r"leaders 0..2 are collinear.*Followers "
        r"\[3, 4, 5\] lie off the leaders' line",
    ):
        StressFormation(coll, list(itertools.combinations(range(6), 2)), 3)
    with pytest.raises(FormationError, match=r"2 leaders span at most a line"):
        StressFormation(HEX, _hex_edges(), 2)


def test_all_collinear_configuration_rejected():
    line = np.c_[np.arange(6.0), np.zeros(6)]
    with pytest.raises(FormationError, match=r"does not affinely span R\^2 .*collinear"):
        StressFormation(line, list(itertools.combinations(range(6), 2)), 3)


def test_no_stress_rejected():
    with pytest.raises(
        FormationError,
        match=r"no non-zero equilibrium stress.*Followers "
        r"\[5\] have fewer than d \+ 1 = 3",
    ):
        StressFormation(
            PAPER, [(0, 1), (1, 2), (0, 2), (3, 1), (3, 2), (4, 0), (4, 1), (5, 3), (5, 4)], 3
        )


def test_no_psd_stress_of_full_rank_rejected():
    # K4 on agents 0..3 plus follower 4 with only two edges: the stress lives on K4 only,
    # so rank Omega = 1 < n - d - 1 = 2
    q = np.array([[0, 0], [2, 0], [0, 2], [2, 2], [3, 1]], float)
    edges = list(itertools.combinations(range(4), 2)) + [(3, 4), (1, 4)]
    with pytest.raises(
        FormationError,
        match=r"no positive semidefinite equilibrium stress of "
        r"rank n - d - 1 = 2 .*Followers \[4\] have "
        r"fewer than d \+ 1",
    ):
        StressFormation(q, edges, 3)


def test_given_stress_validated():
    S = StressFormation(HEX, _hex_edges(), 3)
    bad = S.omega.copy()
    bad[0] += 0.3
    with pytest.raises(FormationError, match=r"not in equilibrium at agents"):
        StressFormation(HEX, _hex_edges(), 3, stress=bad)
    with pytest.raises(FormationError, match=r"not positive semidefinite"):
        StressFormation(HEX, _hex_edges(), 3, stress=-S.omega)
    ok = StressFormation(HEX, _hex_edges(), 3, stress=5 * S.omega)
    np.testing.assert_allclose(ok.omega, S.omega, atol=1e-12)


def test_omega_ff_not_positive_definite_rejected():
    # without the rank requirement the PSD stress may vanish on a follower's edges
    q = np.array([[0, 0], [3, 0], [0, 3], [1, 1], [4, 4]], float)
    edges = [(0, 1), (0, 2), (1, 2), (0, 3), (1, 3), (2, 3), (3, 4), (1, 4)]
    with pytest.raises(
        FormationError,
        match=r"Omega_ff is not positive definite .* followers "
        r"\[4\] are not affinely localizable",
    ):
        StressFormation(q, edges, 3, require_full_rank=False)


@pytest.mark.parametrize(
    "edges, msg",
    [
        ([(0, 0)], r"self-loop on agent 0"),
        ([(0, 1), (1, 0)], r"edge \(0, 1\) is listed twice"),
        ([(0, 9)], r"9 is not an agent"),
        ([], r"edge set is empty"),
    ],
)
def test_bad_edges(edges, msg):
    with pytest.raises(FormationError, match=msg):
        StressFormation(HEX, edges, 3)


def test_stress_graph_builder_2d_and_3d():
    edges = stress_graph(PAPER, 3)
    S = StressFormation(PAPER, edges, 3)
    _check_stress(S)
    assert np.all(S.degrees()[3:] >= 3)
    rng = np.random.default_rng(5)
    q = rng.uniform(-2, 2, size=(9, 3))
    S3 = stress_formation(q, 4, prune_budget=20)
    _check_stress(S3)

"""The exact backward-Euler ff3 solver (eqs. (ff3)/(ff4); docs/paper-notes.md#ff3-step).

Problems are planted: pick the minimiser z* (a support S, exact zeros elsewhere) and a dual
u* with ``u*_j = tau z*_j/|z*_j|`` on S and ``|u*_j| < tau`` off S, and set
``b = A z* + u*``; the problem being strongly convex, z* is its only minimiser. Optimality
is also checked from scratch with an A formed by a dense inverse, independent of the solver.
"""

from __future__ import annotations

import numpy as np
import pytest
import scipy.sparse as sp
from hypothesis import given, settings
from hypothesis import strategies as st

from cplx_marl import dynamics as dyn
from cplx_marl import prox
from cplx_marl.generators import ring_formation


def random_D(rng, n: int, complex_: bool, density: float = 0.4) -> np.ndarray:
    """A well-conditioned D = W^H W with a sparse W (diagonal plus a few entries).

    W is made strictly diagonally dominant (each diagonal entry exceeds its row's off-diagonal
    sum by 1 + U(0, 1)), so ||W^-1||_inf <= 1 and cond(D) stays bounded. Without it, a rare
    draw (seed 2286 of the sparse test: cond(D) = 5.5e4) is ill-conditioned enough that the
    independent optimality check through a dense inverse of D loses 1e-8 to rounding, while
    the solver's own residual (in its y = D^-1 z coordinates) is 4e-12.
    """
    mask = rng.uniform(size=(n, n)) < density
    off = rng.normal(size=(n, n)) + (1j * rng.normal(size=(n, n)) if complex_ else 0)
    off = 0.5 * mask * off
    np.fill_diagonal(off, 0)
    W = np.diag(1.0 + rng.uniform(size=n) + np.abs(off).sum(axis=1)) + off
    return W.conj().T @ W


def planted(rng, D, dt: float, tau: float, batch: int, frac_zero: float):
    """b for a known minimiser z* (shape ``(batch, n)``), with A formed independently."""
    n = D.shape[0]
    cplx = np.iscomplexobj(D)
    A = np.linalg.inv(D) + dt * np.eye(n)
    A = 0.5 * (A + A.conj().T)

    def normal(*shape):
        x = rng.normal(size=shape)
        return x + 1j * rng.normal(size=shape) if cplx else x

    zero = rng.uniform(size=(batch, n)) < frac_zero
    z = np.where(zero, 0, normal(batch, n) * rng.uniform(0.1, 3.0, size=(batch, n)))
    inside = normal(batch, n)
    inside *= tau * rng.uniform(0, 0.999, size=(batch, n)) / np.abs(inside)
    u = np.where(zero, inside, tau * z / np.where(zero, 1, np.abs(z)))
    return A, z @ A.T + u, z


def assert_optimal(A, b, tau, z, rtol=1e-9):
    """The optimality conditions, from an independent A (complex or real entries)."""
    r = z @ A.T - b  # = -u
    zero = z == 0
    assert np.all(np.abs(r[zero]) <= tau * (1 + rtol))
    nz = ~zero
    np.testing.assert_allclose(r[nz] + tau * z[nz] / np.abs(z[nz]), 0, atol=rtol * tau)


@settings(max_examples=60, deadline=None)
@given(
    seed=st.integers(0, 10**6),
    n=st.integers(1, 12),
    complex_=st.booleans(),
    batch=st.integers(1, 5),
    frac_zero=st.sampled_from([0.0, 0.3, 0.7, 1.0]),
    dt=st.sampled_from([1e-3, 1e-2, 0.1]),
    alpha=st.floats(1.0, 200.0),
)
def test_planted_minimiser_dense(seed, n, complex_, batch, frac_zero, dt, alpha) -> None:
    rng = np.random.default_rng(seed)
    D = random_D(rng, n, complex_)
    tau = dt * alpha
    A, b, z_star = planted(rng, D, dt, tau, batch, frac_zero)
    sol = prox.solve_prox(prox.ProxOperator(D, dt), b, tau)
    assert sol.z.shape == b.shape and sol.z.dtype == b.dtype
    assert_optimal(A, b, tau, sol.z)
    # the same minimiser, with exact zeros where z* has them (the sliding followers)
    scale = np.abs(z_star).max(initial=1.0)
    np.testing.assert_allclose(sol.z, z_star, atol=1e-10 * scale)
    assert np.array_equal(sol.z == 0, z_star == 0)
    assert sol.violation <= prox.ACCEPT


@settings(max_examples=25, deadline=None)
@given(seed=st.integers(0, 10**6), complex_=st.booleans(), frac_zero=st.sampled_from([0.2, 0.6]))
def test_planted_minimiser_sparse(seed, complex_, frac_zero) -> None:
    """The sparse path (y = D^{-1} z and a sparse factorisation) on a 60-unknown problem."""
    rng = np.random.default_rng(seed)
    D = random_D(rng, 60, complex_, density=0.03)
    tau = 1.4
    A, b, z_star = planted(rng, D, 0.01, tau, 2, frac_zero)
    sol = prox.solve_prox(prox.ProxOperator(sp.csr_matrix(D), 0.01), b, tau)
    # Newton is tried first; where it gives up, the FISTA fallback must still be verified.
    assert sol.factorizations > 0 and sol.violation <= prox.ACCEPT
    assert_optimal(A, b, tau, sol.z)
    np.testing.assert_allclose(sol.z, z_star, atol=1e-10 * np.abs(z_star).max())
    assert np.array_equal(sol.z == 0, z_star == 0)


@pytest.mark.parametrize("complex_", [True, False])
def test_agrees_with_fista_reference(complex_) -> None:
    """Random (unplanted) b with sliding and reaching entries: Newton = FISTA to 1e-10."""
    rng = np.random.default_rng(3)
    for _ in range(20):
        n = int(rng.integers(2, 9))
        D = random_D(rng, n, complex_)
        op = prox.ProxOperator(D, 0.01)
        b = rng.normal(size=(4, n)) * 2.0
        b = b + 2j * rng.normal(size=(4, n)) if complex_ else b
        tau = 1.4
        ref, _ = prox.fista(op, b, tau, tol=1e-15, max_iter=20_000)
        sol = prox.solve_prox(op, b, tau)
        np.testing.assert_allclose(sol.z, ref, atol=1e-10 * np.abs(ref).max(initial=1.0))
        assert np.array_equal(sol.z == 0, ref == 0)


def test_batch_equals_single_and_sparse_equals_dense() -> None:
    rng = np.random.default_rng(11)
    D = random_D(rng, 30, True, density=0.08)
    tau = 0.5
    _, b, _ = planted(rng, D, 0.01, tau, 6, 0.5)
    dense, sparse = prox.ProxOperator(D, 0.01), prox.ProxOperator(sp.csc_matrix(D), 0.01)
    batched = prox.solve_prox(dense, b.reshape(2, 3, 30), tau).z.reshape(6, 30)
    single = np.stack([prox.solve_prox(dense, x, tau).z for x in b])
    from_sparse = prox.solve_prox(sparse, b, tau).z
    np.testing.assert_allclose(batched, single, atol=1e-12 * np.abs(single).max())
    np.testing.assert_allclose(from_sparse, single, atol=1e-10 * np.abs(single).max())
    assert np.array_equal(batched == 0, single == 0)
    assert np.array_equal(from_sparse == 0, single == 0)


def test_tau_zero_is_the_linear_solve() -> None:
    rng = np.random.default_rng(5)
    D = random_D(rng, 7, True)
    A = np.linalg.inv(D) + 0.01 * np.eye(7)
    b = rng.normal(size=7) + 1j * rng.normal(size=7)
    z = prox.solve_prox(prox.ProxOperator(D, 0.01), b, 0.0).z
    np.testing.assert_allclose(A @ z, b, atol=1e-12 * np.abs(b).max())


def test_fallback_to_fista_when_newton_is_denied() -> None:
    """With no Newton iteration allowed, FISTA answers, and the result is still verified."""
    rng = np.random.default_rng(8)
    D = random_D(rng, 6, True)
    A, b, z_star = planted(rng, D, 0.01, 1.4, 3, 0.5)
    sol = prox.solve_prox(prox.ProxOperator(D, 0.01), b, 1.4, newton_iter=0, tol=1e-16)
    assert sol.fallbacks == 3 and sol.fista_iterations > 0 and sol.newton_iterations == 0
    assert_optimal(A, b, 1.4, sol.z, rtol=1e-8)
    assert np.array_equal(sol.z == 0, z_star == 0)


def test_non_finite_b_is_refused() -> None:
    op = prox.ProxOperator(np.eye(3), 0.01)
    with pytest.raises(ValueError, match="not finite"):
        prox.solve_prox(op, np.array([1.0, np.nan, 0.0]), 0.1)


def test_ring_2000_reaching_step_matches_fista() -> None:
    """ff3_implicit_step on a sparse 2,000-agent ring, reaching phase, against FISTA."""
    F = ring_formation(2000)
    assert F.sparse
    rng = np.random.default_rng(0)
    p = F.r + 3.0 * (rng.normal(size=F.n) + 1j * rng.normal(size=F.n))
    p_L_next = F.r[: F.m] * np.exp(0.005j) + 0.02
    alpha_2, dt = 140.0, 0.01
    p_F = dyn.ff3_implicit_step(F, p, p_L_next, alpha_2, dt)
    st_ = dyn.last_prox_stats
    assert not st_.sliding and st_.fallbacks == 0 and st_.factorizations > 0
    assert st_.violation <= prox.ACCEPT
    op = dyn._prox_operator(F, dt)
    b = F.solve_ff(F.residual(np.concatenate([p_L_next, p[F.m :]])))
    z = F.zeta(np.concatenate([p_L_next, p_F]))  # zeta = W_ff^H W_f p
    ref, _ = prox.fista(op, b, dt * alpha_2, tol=1e-14, max_iter=20_000)
    np.testing.assert_allclose(z, ref, atol=1e-10 * np.abs(ref).max())
    ref_p = F.solve_ff(F.solve_ff_H(ref) - F.leader_term(p_L_next))
    np.testing.assert_allclose(p_F, ref_p, atol=1e-10 * np.abs(ref_p).max())
    assert 0 < np.count_nonzero(ref == 0) < F.n_f  # mixed sliding / reaching followers


def test_axis_channel_and_batch_through_the_step(paper_3d) -> None:
    """Real channel (heights) in a batch: the solver's optimum, and the step built on it."""
    zf = paper_3d.z
    rng = np.random.default_rng(2)
    tau_h = paper_3d.q[:, 2] + 3.0 * rng.normal(size=(64, 6))
    p_F = dyn.ff3_implicit_step(zf, tau_h, tau_h[:, :3], 140.0, 0.01)
    assert p_F.dtype == np.float64 and p_F.shape == (64, 3)
    st_ = dyn.last_prox_stats
    assert not st_.sliding and st_.fallbacks == 0 and st_.violation <= prox.ACCEPT
    b = zf.solve_ff(zf.residual(tau_h))
    sol = prox.solve_prox(dyn._prox_operator(zf, 0.01), b, 1.4)
    A = np.linalg.inv(zf.D_ff) + 0.01 * np.eye(3)
    assert_optimal(A, b, 1.4, sol.z)
    assert 0 < np.count_nonzero(sol.z == 0) < sol.z.size
    want = zf.solve_ff(zf.solve_ff_H(sol.z) - zf.leader_term(tau_h[:, :3]))
    np.testing.assert_allclose(p_F, want, atol=1e-12 * np.abs(want).max())

"""Large random layered formations: sparse path = dense path, O(n) ff1 step is exact."""

from __future__ import annotations

import numpy as np
import pytest

from cplx_marl import dynamics as dyn
from cplx_marl.errors import FormationError
from cplx_marl.large import random_layered_formation


@pytest.fixture(scope="module")
def mid_pair():
    """The same 300-agent random formation stored dense and sparse."""
    return (
        random_layered_formation(300, seed=4, sparse=False),
        random_layered_formation(300, seed=4, sparse=True),
    )


def test_sparse_matches_dense_on_a_mid_size_formation(mid_pair):
    dense, sparse = mid_pair
    assert sparse.sparse and not dense.sparse
    np.testing.assert_array_equal(sparse.W_f_sparse.toarray(), dense.W_f)
    rng = np.random.default_rng(0)
    p = dense.r + 0.2 * (rng.normal(size=(4, dense.n)) + 1j * rng.normal(size=(4, dense.n)))
    p_L_next = p[:, : dense.m] + 0.01 * (1 + 1j)
    for fn in (
        lambda F: F.follower_error(p),
        lambda F: dyn.ff1_exact_step(F, p, p_L_next, 2.0, 0.01),
        lambda F: dyn.ff3_implicit_step(F, p, p_L_next, 5.0, 0.01),
    ):
        a, b = fn(dense), fn(sparse)
        assert np.abs(a).max() > 1e-3
        np.testing.assert_allclose(b, a, rtol=1e-9, atol=1e-9)


def test_random_layered_formation_is_well_conditioned_and_two_neighbour():
    F = random_layered_formation(10_000, seed=1)
    assert F.sparse and F.n == 10_000 and F.m == 100
    assert F.condition_number < 1e5
    assert F.W_f_sparse.nnz == 3 * F.n_f
    G = random_layered_formation(10_000, seed=2)
    assert not np.array_equal(F.neighbors, G.neighbors)  # random graphs, not one lattice


def test_exact_ff1_step_contracts_the_residual_at_10k_agents():
    """eq. (ff1) exact step: W_f p(t + dt) = exp(-alpha_1 dt) W_f p(t), whatever the leaders do."""
    F = random_layered_formation(10_000, seed=1)
    rng = np.random.default_rng(3)
    p = F.r + 0.1 * (rng.normal(size=F.n) + 1j * rng.normal(size=F.n))
    p_L_next = 1.01 * p[: F.m] + 0.02j
    p_F_next = dyn.ff1_exact_step(F, p, p_L_next, 2.0, 0.01)
    after = F.residual(np.concatenate([p_L_next, p_F_next]))
    np.testing.assert_allclose(after, np.exp(-0.02) * F.residual(p), atol=1e-9)


@pytest.mark.parametrize(
    "kwargs, match",
    [
        (dict(n=5, layer_size=8), "must exceed the number of leaders"),
        (dict(n=50, layer_size=2), "at least 3"),
        (dict(n=50, angular_jitter=0.6), "angular_jitter"),
    ],
)
def test_bad_generator_arguments(kwargs, match):
    with pytest.raises(FormationError, match=match):
        random_layered_formation(**kwargs)

"""The shape lemma, eq. (sha): follower shapes from leader shapes, and leaders for a shape."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from cplx_marl.errors import FormationError
from cplx_marl.formation import AxisFormation, Formation
from cplx_marl.paper import PAPER_EPS as EPS
from cplx_marl.paper import PAPER_GRAPH as GRAPH
from cplx_marl.paper import PAPER_R as R  # eq. (sj1)
from cplx_marl.shape import ShapeSolution, follower_shape, leader_shape_for

# Every follower reads leaders only, and the leaders' columns are independent.
FULL_GRAPH = {3: (0, 1), 4: (1, 2), 5: (0, 2)}

finite = st.floats(-10, 10, allow_nan=False)


@pytest.fixture(scope="module")
def paper() -> Formation:
    return Formation(R, GRAPH, 3)


@pytest.fixture(scope="module")
def full_rank() -> Formation:
    return Formation(R, FULL_GRAPH, 3)


def test_follower_shape_is_minus_X_s_L_and_admissible(paper):
    s_L = np.array([5 + 17.5j, 6.5 + 18.5j, 8 + 17j])
    s_F = follower_shape(paper, s_L)
    np.testing.assert_allclose(s_F, -paper.follower_map @ s_L, atol=1e-12)
    np.testing.assert_allclose(paper.W_f @ np.r_[s_L, s_F], 0, atol=1e-12)
    # eq. (s6): the printed followers
    np.testing.assert_allclose(
        s_F, [55 / 8 + 127j / 8, 92 / 13 + 517j / 26, 127 / 32 + 577j / 32], atol=1e-12
    )


def test_paper_graph_is_not_full_row_rank_and_refuses_a_generic_shape(paper):
    # docs/paper-notes.md#shape-rank: follower 5 reads no leader, rank(W_fl) = 2 < 3.
    s_F = np.array([1 + 2j, -3 + 0.5j, 4 - 1j])
    with pytest.raises(FormationError) as err:
        leader_shape_for(paper, s_F)
    msg = str(err.value)
    assert "rank(X) = 2" in msg and "rank([X s_F]) = 3" in msg
    assert "not full row rank" in msg and "residual" in msg


def test_approximate_solution_is_reported_as_inexact(paper):
    s_F = np.array([1 + 2j, -3 + 0.5j, 4 - 1j])
    sol = leader_shape_for(paper, s_F, allow_approximate=True)
    assert isinstance(sol, ShapeSolution)
    assert not sol.exact and not sol.full_row_rank
    assert (sol.rank_X, sol.rank_augmented) == (2, 3)
    assert sol.residual > 1e-3
    np.testing.assert_allclose(sol.s_F, follower_shape(paper, sol.s_L), atol=1e-12)
    # least squares: no leader shape does better
    rng = np.random.default_rng(0)
    for _ in range(20):
        other = sol.s_L + 0.1 * (rng.normal(size=3) + 1j * rng.normal(size=3))
        assert np.linalg.norm(follower_shape(paper, other) - s_F) >= sol.residual - 1e-12


@settings(max_examples=50, deadline=None)
@given(st.lists(st.tuples(finite, finite), min_size=3, max_size=3))
def test_round_trip_of_a_produced_shape(paper, parts):
    s_L = np.array([complex(a, b) for a, b in parts])
    s_F = follower_shape(paper, s_L)
    sol = leader_shape_for(paper, s_F)
    assert sol.exact and sol.rank_X == sol.rank_augmented == 2
    np.testing.assert_allclose(sol.s_F, s_F, atol=1e-9 * (1 + np.linalg.norm(s_F)))
    np.testing.assert_allclose(paper.W_f @ sol.s, 0, atol=1e-9 * (1 + np.linalg.norm(s_F)))


@settings(max_examples=50, deadline=None)
@given(st.lists(st.tuples(finite, finite), min_size=3, max_size=3))
def test_full_row_rank_reaches_any_shape(full_rank, parts):
    s_F = np.array([complex(a, b) for a, b in parts])
    sol = leader_shape_for(full_rank, s_F)
    assert sol.full_row_rank and sol.exact and sol.rank_X == 3
    np.testing.assert_allclose(
        follower_shape(full_rank, sol.s_L), s_F, atol=1e-9 * (1 + np.linalg.norm(s_F))
    )


def test_height_channel_works_with_real_shapes():
    z = AxisFormation(EPS, GRAPH, 3)
    tau_L = np.array([1.0, -2.0, 0.5])
    tau_F = follower_shape(z, tau_L)
    assert tau_F.dtype == np.float64
    sol = leader_shape_for(z, tau_F)
    assert sol.exact and sol.s_L.dtype == np.float64
    with pytest.raises(FormationError, match="must be real"):
        leader_shape_for(z, tau_F + 1j)


# The reviewer's height formation: X is singular to 5e-12 (follower 5 sits a hair off the
# height where the three leader columns become dependent).
NEAR_EPS = np.array([0.0, 1.0, 2.0, -1.0, 0.0, -2 / 3 - 2e-11])
NEAR_S_F = np.array([1.0, -2.0, 0.3])


def test_ranks_use_one_tolerance_on_a_nearly_singular_X():
    z = AxisFormation(NEAR_EPS, FULL_GRAPH, 3)
    with pytest.raises(FormationError) as err:
        leader_shape_for(z, NEAR_S_F)
    msg = str(err.value)
    assert "rank(X) = 2" in msg and "rank([X s_F]) = 3" in msg and "sigma_min = 5.2" in msg
    sol = leader_shape_for(z, NEAR_S_F, allow_approximate=True)
    assert (sol.rank_X, sol.rank_augmented) == (2, 3) and not sol.exact
    assert not sol.full_row_rank
    assert sol.sigma_min_X == pytest.approx(5.25e-12, rel=0.01) and sol.condition_X > 1e11
    # the cut-off least squares does not blow the leaders up by 1/sigma_min
    assert np.linalg.norm(sol.s_L) < 10 * np.linalg.norm(NEAR_S_F)


def test_huge_leader_shape_is_flagged():
    eps = NEAR_EPS.copy()
    eps[5] = -2 / 3 - 1e-7  # sigma_min(X) = 2.6e-8: reachable, with |s_L| ~ 4e6 |s_F|
    z = AxisFormation(eps, FULL_GRAPH, 3)
    with pytest.raises(FormationError, match=r"leader shape .* times larger"):
        leader_shape_for(z, NEAR_S_F)
    sol = leader_shape_for(z, NEAR_S_F, allow_approximate=True)
    assert not sol.well_conditioned and sol.leader_gain > 1e6
    eps[5] = -2 / 3 - 1e-3  # a moderate gain is fine
    sol = leader_shape_for(AxisFormation(eps, FULL_GRAPH, 3), NEAR_S_F)
    assert sol.exact and sol.well_conditioned and 100 < sol.leader_gain < 1e3


def test_bad_input_is_rejected(paper):
    with pytest.raises(FormationError, match=r"one entry per follower \(3\)"):
        leader_shape_for(paper, np.zeros(2, complex))
    with pytest.raises(FormationError, match="non-finite"):
        leader_shape_for(paper, np.array([1, np.nan, 2], complex))

"""The complex-Laplacian formation: exact values, invariances and validation (eq. weight, loi)."""

from __future__ import annotations

from collections.abc import Mapping
from fractions import Fraction as Fr

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from cplx_marl import AxisFormation, Formation, Formation3D, FormationError
from cplx_marl.graph import not_two_reachable, parse_neighbors
from cplx_marl.paper import PAPER_GRAPH, PAPER_R


def c(re: Fr | int, im: Fr | int) -> complex:
    return float(re) + 1j * float(im)


# docs/paper-notes.md#simulation-graph, rows = followers 4, 5, 6 (paper numbering), columns 1..6.
W_F_EXACT = np.array(
    [
        [0, c(Fr(-3, 25), Fr(4, 25)), c(Fr(1, 3), 0), c(Fr(-16, 75), Fr(-4, 25)), 0, 0],
        [c(Fr(-3, 20), Fr(-1, 20)), c(Fr(1, 3), 0), 0, 0, c(Fr(-11, 60), Fr(1, 20)), 0],
        [0, 0, 0, c(Fr(-3, 13), Fr(-2, 13)), c(Fr(3, 13), Fr(-2, 13)), c(0, Fr(4, 13))],
    ]
)
X_EXACT = np.array(
    [
        [0, c(0, Fr(-3, 4)), c(-1, Fr(3, 4))],
        [c(Fr(9, 13), Fr(6, 13)), c(Fr(-22, 13), Fr(-6, 13)), 0],
        [c(0, Fr(3, 4)), c(Fr(-17, 16), Fr(-15, 8)), c(Fr(1, 16), Fr(9, 8))],
    ]
)


def test_paper_values_match_notes(paper_2d: Formation) -> None:
    # W_f is defined up to a per-row sign (which neighbour is "j"); compare row by row.
    for got, want in zip(paper_2d.W_f, W_F_EXACT, strict=True):
        assert min(np.abs(got - want).max(), np.abs(got + want).max()) < 1e-14
    np.testing.assert_allclose(paper_2d.follower_map, X_EXACT, atol=1e-14)
    assert paper_2d.xi == pytest.approx(np.sqrt(1189) / 16, rel=1e-14)
    np.testing.assert_allclose(paper_2d.D_ff_eigenvalues, [0.01549, 0.05504, 0.28522], atol=5e-6)


def test_blocks_and_targets(paper_2d: Formation, paper_r: np.ndarray) -> None:
    F = paper_2d
    np.testing.assert_array_equal(F.W_f, np.hstack([F.W_fl, F.W_ff]))
    np.testing.assert_allclose(F.W_f @ paper_r, 0, atol=1e-14)
    np.testing.assert_allclose(F.W_f.sum(axis=1), 0, atol=1e-15)
    np.testing.assert_allclose(F.follower_targets(paper_r[:3]), paper_r[3:], atol=1e-13)
    np.testing.assert_allclose(F.D_ff, F.W_ff.conj().T @ F.W_ff)
    np.testing.assert_allclose(F.D_fl, F.W_ff.conj().T @ F.W_fl)
    # batch axes broadcast in front
    batch = np.stack([paper_r[:3], 2 * paper_r[:3] + 1j])
    np.testing.assert_allclose(F.follower_targets(batch)[1], 2 * paper_r[3:] + 1j, atol=1e-12)


def test_sparse_path_equals_dense(paper_r: np.ndarray, paper_graph) -> None:
    dense = Formation(paper_r, paper_graph, 3, sparse=False)
    sparse = Formation(paper_r, paper_graph, 3, sparse=True)
    np.testing.assert_allclose(sparse.W_f, dense.W_f)
    np.testing.assert_allclose(sparse.follower_map, dense.follower_map, atol=1e-14)
    p = np.random.default_rng(1).normal(size=(4, 6)) * (1 + 1j)
    np.testing.assert_allclose(sparse.zeta(p), dense.zeta(p), atol=1e-13)
    np.testing.assert_allclose(sparse.follower_error(p), dense.follower_error(p), atol=1e-13)


# ----------------------------------------------------------------------------- properties
def random_formation(seed: int, n_leaders: int, n_followers: int) -> tuple[np.ndarray, dict]:
    """Random positions and a random graph where follower i reads two earlier agents."""
    rng = np.random.default_rng(seed)
    n = n_leaders + n_followers
    r = rng.uniform(-10, 10, n) + 1j * rng.uniform(-10, 10, n)
    nbrs = {
        i: tuple(int(x) for x in rng.choice(i, size=2, replace=False)) for i in range(n_leaders, n)
    }
    return r, nbrs


formations = st.builds(
    random_formation, st.integers(0, 10_000), st.integers(2, 4), st.integers(1, 8)
)


@settings(max_examples=60, deadline=None)
@given(
    formations,
    st.complex_numbers(min_magnitude=0.1, max_magnitude=10),
    st.complex_numbers(max_magnitude=100),
)
def test_weights_invariant_under_similarity(rf, a: complex, b: complex) -> None:
    r, nbrs = rf
    F = Formation(r, nbrs, len(r) - len(nbrs))
    G = Formation(a * r + b, nbrs, F.m)
    # W_f of a r + b equals W_f(r) / a row-wise: the constraints, X, targets are unchanged.
    np.testing.assert_allclose(G.W_f * a, F.W_f, rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(G.follower_map, F.follower_map, rtol=1e-7, atol=1e-9)
    np.testing.assert_allclose(G.W_f @ (a * r + b), 0, atol=1e-9 * np.abs(a * r + b).max())


@settings(max_examples=60, deadline=None)
@given(
    formations,
    st.complex_numbers(min_magnitude=0.1, max_magnitude=10),
    st.complex_numbers(max_magnitude=100),
)
def test_targets_commute_with_similarity(rf, a: complex, b: complex) -> None:
    r, nbrs = rf
    F = Formation(r, nbrs, len(r) - len(nbrs))
    p_L = np.random.default_rng(3).normal(size=F.m) * (2 - 1j)
    np.testing.assert_allclose(
        F.follower_targets(a * p_L + b),
        a * F.follower_targets(p_L) + b,
        rtol=1e-8,
        atol=1e-8 * (1 + abs(b)),
    )


@settings(max_examples=40, deadline=None)
@given(formations)
def test_D_ff_hermitian_positive_definite(rf) -> None:
    r, nbrs = rf
    F = Formation(r, nbrs, len(r) - len(nbrs))
    np.testing.assert_allclose(F.D_ff, F.D_ff.conj().T, atol=1e-12)
    assert F.D_ff_eigenvalues[0] > 0


@settings(max_examples=30, deadline=None)
@given(formations, st.integers(0, 1000))
def test_relabelling_followers_permutes_W_f(rf, seed: int) -> None:
    r, nbrs = rf
    m = len(r) - len(nbrs)
    n = len(r)
    perm_f = np.random.default_rng(seed).permutation(np.arange(m, n))
    perm = np.concatenate([np.arange(m), perm_f])  # new index -> old index
    old_to_new = np.argsort(perm)
    r2 = r[perm]
    nbrs2 = {
        int(old_to_new[i]): (int(old_to_new[j]), int(old_to_new[k])) for i, (j, k) in nbrs.items()
    }
    F, G = Formation(r, nbrs, m), Formation(r2, nbrs2, m)
    rows = perm_f - m
    np.testing.assert_allclose(G.W_f, F.W_f[rows][:, perm], atol=1e-12)


def test_axis_formation_is_the_real_analogue(paper_3d: Formation3D) -> None:
    z = paper_3d.z
    eps = paper_3d.q[:, 2]
    assert z.W_f.dtype == np.float64
    np.testing.assert_allclose(paper_3d.M_f @ eps, 0, atol=1e-13)
    np.testing.assert_allclose(z.follower_targets(eps[:3]), eps[3:], atol=1e-12)
    # follower 3 reads 1, 2 with eps 1.3 vs 1.1, 1.2: w = 1/(1.1-1.3), -1/(1.2-1.3)
    np.testing.assert_allclose(z.weights[0], [1 / (1.1 - 1.3), -1 / (1.2 - 1.3)])


# ----------------------------------------------------------------------------- validation
def test_collocated_neighbour_named(paper_r: np.ndarray, paper_graph) -> None:
    r = paper_r.copy()
    r[3] = r[1]
    with pytest.raises(FormationError, match=r"follower 3 is collocated with its neighbour 1"):
        Formation(r, paper_graph, 3)


def test_coinciding_neighbours_named(paper_r: np.ndarray, paper_graph) -> None:
    r = paper_r.copy()
    r[2] = r[1]
    with pytest.raises(FormationError, match=r"follower 3: its neighbours 1 and 2 coincide"):
        Formation(r, paper_graph, 3)


def test_not_two_reachable_named(paper_r: np.ndarray) -> None:
    # 3 reads the leaders 0 and 1; 4 reads (3, 5) and 5 reads (4, 3): the cycle 4 <-> 5 is
    # fed only through follower 3, a cut vertex on every path into 4 and 5, so neither is
    # two-reachable (the message names the first, 4).
    nbrs = {3: (0, 1), 4: (3, 5), 5: (4, 3)}
    with pytest.raises(FormationError, match=r"follower 4 is not two-reachable"):
        Formation(paper_r, nbrs, 3)


def test_two_reachability_matches_max_flow_on_cycles() -> None:
    nbr = parse_neighbors({2: (0, 3), 3: (1, 2)}, 4, 2)  # a 2-cycle fed by two leaders
    assert not_two_reachable(nbr, 2) == []
    nbr = parse_neighbors({2: (0, 3), 3: (0, 2)}, 4, 2)  # only leader 0 feeds the cycle
    assert not_two_reachable(nbr, 2) == [2, 3]


# With the paper's r, exactly two two-reachable graphs give a singular W_ff
# (docs/paper-notes.md#localizability).
SINGULAR_GRAPHS = [{3: (0, 4), 4: (1, 5), 5: (2, 3)}, {3: (2, 5), 4: (0, 3), 5: (1, 4)}]


@pytest.mark.parametrize("graph", SINGULAR_GRAPHS)
def test_singular_W_ff_reports_singular_value(paper_r: np.ndarray, graph) -> None:
    assert not_two_reachable(parse_neighbors(graph, 6, 3), 3) == []
    with pytest.raises(FormationError, match=r"smallest singular value .*condition number") as exc:
        Formation(paper_r, graph, 3)
    assert "Followers [" in str(exc.value) and "row-equilibrated" in str(exc.value)


@pytest.mark.parametrize("graph", SINGULAR_GRAPHS)
def test_singular_W_ff_rejected_by_the_sparse_path(paper_r: np.ndarray, graph) -> None:
    with pytest.raises(FormationError, match="singular|ill-conditioned"):
        Formation(paper_r, graph, 3, sparse=True)


@pytest.mark.parametrize("sparse", [False, True])
def test_near_singular_W_ff_rejected_by_condition_limit(paper_r: np.ndarray, sparse) -> None:
    r = paper_r.copy()
    r[5] += 1e-7  # a hair away from the singular configuration
    F = Formation(r, SINGULAR_GRAPHS[0], 3, sparse=sparse)  # accepted with the default 1e10
    assert 1e6 < F.condition_number < 1e10
    with pytest.raises(FormationError, match="condition number"):
        Formation(r, SINGULAR_GRAPHS[0], 3, max_condition=1e6, sparse=sparse)


def test_condition_number_is_that_of_the_row_equilibrated_W_ff(paper_2d: Formation) -> None:
    F = paper_2d
    E = F.W_ff / np.abs(np.diag(F.W_ff))[:, None]  # unit diagonal
    assert F.condition_number == pytest.approx(np.linalg.cond(E), rel=1e-12)
    assert F.smallest_singular_value == pytest.approx(np.linalg.svd(E)[1][-1], rel=1e-12)


@pytest.mark.parametrize("d", [1e-4, 1e-8, 1e-10, 1e-11])
@pytest.mark.parametrize("sparse", [False, True])
def test_follower_close_to_a_neighbour_is_not_ill_conditioned(paper_r, paper_graph, d, sparse):
    """Row scaling is arbitrary (docs/paper-notes.md#weight-conventions): follower 3 near its
    neighbour 1 only scales its row of W_ff; the formation stays localizable and its targets
    are unaffected."""
    r = paper_r.copy()
    r[3] = r[1] + d * (1 + 1j)
    F = Formation(r, paper_graph, 3, sparse=sparse)  # rejected before (raw cond ~ 1/d)
    assert F.condition_number < 20
    np.testing.assert_allclose(F.follower_targets(r[:3]), r[3:], rtol=1e-9, atol=1e-9)
    np.testing.assert_allclose(F.follower_error(r), 0, atol=1e-9)


def test_no_follower_blamed_when_the_null_vector_means_nothing(paper_r, paper_graph) -> None:
    """A well-conditioned W_ff refused by a strict limit has no null vector to point at."""
    with pytest.raises(FormationError, match="condition number") as exc:
        Formation(paper_r, paper_graph, 3, max_condition=2.0)
    assert "Followers [" not in str(exc.value) and "no single follower" in str(exc.value)


@pytest.mark.parametrize(
    ("nominal", "nbrs", "m", "match"),
    [
        (np.zeros((2, 3)), {2: (0, 1)}, 2, "1-D array"),
        ([0, 1, np.nan], {2: (0, 1)}, 2, "not finite"),
        ([0, 1, 1j], {2: (0, 1)}, 1, "at least two leaders"),
        ([0, 1, 1j], {2: (0, 0)}, 2, "same agent"),
        ([0, 1, 1j], {2: (0, 7)}, 2, "not an agent"),
        ([0, 1, 1j], {2: (2, 1)}, 2, "itself"),
        ([0, 1, 1j], {}, 2, "has no neighbours"),
        ([0, 1, 1j], {2: (0, 1), 1: (0, 2)}, 2, "a leader"),
        ([0, 1, 1j], {2: (0,)}, 2, "pair of agent indices"),
    ],
)
def test_bad_input_named(nominal, nbrs, m, match) -> None:
    with pytest.raises(FormationError, match=match):
        Formation(np.asarray(nominal), nbrs, m)


# ----------------------------------------------------------------------------- integers only
R6 = PAPER_R  # eq. (sj1)


@pytest.mark.parametrize(
    ("nbrs", "m", "match"),
    [
        ({3: (1, 2), 4: (0, 1), 5: (3, 4)}, 3.5, r"n_leaders must be an integer, got 3\.5"),
        ({3: (1, 2), 4: (0, 1), 5: (3, 4)}, 3.0, "n_leaders must be an integer"),
        ({3: (1, 2), 4: (0, 1), 5: (3, 4)}, np.float64(3), "n_leaders must be an integer"),
        ({3: (1, 2), 4: (0, 1), 5: (3, 4)}, True, "boolean"),
        ({3: (1, 2), 4: (0, 1), 5: (3, 4)}, "3", "n_leaders must be an integer"),
        ({3: (1.7, 2), 4: (0, 1), 5: (3, 4)}, 3, r"follower 3: neighbour 1\.7 must be an integer"),
        ({3: (1.0, 2), 4: (0, 1), 5: (3, 4)}, 3, "must be an integer"),
        ({3: "12", 4: (0, 1), 5: (3, 4)}, 3, "follower 3: neighbours must be a pair"),
        ({3: (True, 2), 4: (0, 1), 5: (3, 4)}, 3, "follower 3: neighbour True .*boolean"),
        ({3: (1, 2, 0), 4: (0, 1), 5: (3, 4)}, 3, "exactly two neighbours"),
        ({3.9: (1, 2), 4: (0, 1), 5: (3, 4)}, 3, r"neighbors key 3\.9 .*must be an integer"),
        ({3.0: (1, 2), 4: (0, 1), 5: (3, 4)}, 3, "neighbors key 3.0 .*must be an integer"),
        ({3: np.array([1.0, 2.0]), 4: (0, 1), 5: (3, 4)}, 3, "must be an integer"),
        ([(1, 2), (0, 1), (3, 4)], 3, "neighbors must be a mapping .*got a list"),
    ],
)
def test_integer_inputs_are_not_truncated(nbrs, m, match) -> None:
    with pytest.raises(FormationError, match=match):
        Formation(R6, nbrs, m)


def test_numpy_integers_are_accepted() -> None:
    F = Formation(R6, {np.int64(3): np.array([1, 2]), 4: (np.int32(0), 1), 5: [3, 4]}, np.int8(3))
    assert F.m == 3 and F.neighbors.tolist() == [[1, 2], [0, 1], [3, 4]]


class _PairsMapping(Mapping):
    """A mapping that may hold keys which compare unequal but share an integer index."""

    def __init__(self, pairs):
        self._pairs = list(pairs)

    def __getitem__(self, key):
        return next(v for k, v in self._pairs if k is key)

    def __iter__(self):
        return iter(k for k, _ in self._pairs)

    def __len__(self):
        return len(self._pairs)


class _Index:
    def __init__(self, i: int) -> None:
        self.i = i

    def __index__(self) -> int:
        return self.i


def test_colliding_keys_are_rejected() -> None:
    nbrs = _PairsMapping([(_Index(3), (1, 2)), (_Index(3), (0, 2)), (4, (0, 1)), (5, (3, 4))])
    with pytest.raises(FormationError, match="follower 3 twice"):
        Formation(R6, nbrs, 3)


def test_3d_integer_inputs(paper_3d: Formation3D) -> None:
    with pytest.raises(FormationError, match="n_leaders must be an integer"):
        Formation3D(paper_3d.q, {3: (1, 2), 4: (0, 1), 5: (3, 4)}, 3.5)
    with pytest.raises(FormationError, match="neighbors must be a mapping"):
        Formation3D(paper_3d.q, [(1, 2), (0, 1), (3, 4)], 3)


# ----------------------------------------------------------------------------- state arrays
@pytest.mark.parametrize(
    ("method", "arg", "match"),
    [
        ("follower_error", np.ones(5), r"p must have the 6 agents on its last axis.*\(5,\)"),
        ("zeta", np.ones(5), "6 agents on its last axis"),
        ("residual", np.ones((2, 7)), "6 agents on its last axis"),
        ("follower_targets", 1.0, r"p_L must have the 3 leaders on its last axis.*\(\)"),
        ("follower_targets", np.ones(2), "3 leaders"),
        ("leader_term", np.ones((4, 6)), "3 leaders"),
        ("solve_ff", np.ones(4), "3 followers"),
        ("check_positions", np.array(["a"] * 6), "must be an array of numbers"),
    ],
)
def test_wrong_length_states_named(paper_2d: Formation, method, arg, match) -> None:
    with pytest.raises(FormationError, match=match):
        getattr(paper_2d, method)(arg)


@pytest.mark.parametrize(
    ("nominal", "match"),
    [
        (np.array(["a"] * 6), "must be numbers, got an array of dtype <U1"),
        (np.array(["1"] * 6), "must be numbers"),
        ([10**400, 1, 2, 3, 4, 5], "representable as complex128"),
        (np.array([True, False] * 3), "must be numbers"),
    ],
)
def test_bad_nominal_values_named(nominal, match) -> None:
    with pytest.raises(FormationError, match=match):
        Formation(nominal, {3: (1, 2), 4: (0, 1), 5: (3, 4)}, 3)


@pytest.mark.parametrize("scale", [1e-160, 1e-120, 1e120, 1e200])
def test_extreme_nominal_scales_rejected_with_a_hint(paper_r, paper_graph, scale) -> None:
    with pytest.raises(FormationError, match="rescale the units"):
        Formation(paper_r * scale, paper_graph, 3)


@pytest.mark.parametrize("scale", [1e-90, 1e90])
def test_large_but_sane_nominal_scales_work(paper_r, paper_graph, scale) -> None:
    F = Formation(paper_r * scale, paper_graph, 3)
    np.testing.assert_allclose(
        F.follower_targets(paper_r[:3] * scale) / scale, paper_r[3:], atol=1e-12
    )
    assert np.all(np.isfinite(F.D_ff)) and F.D_ff_eigenvalues[0] > 0


# ----------------------------------------------------------------------------- real channel
@pytest.mark.parametrize(
    ("call", "match"),
    [
        (lambda z: z.check_positions(np.ones(6) + 1j), "p is complex"),
        (lambda z: z.follower_targets(np.array([1, 2, 3]) + 1j), "p_L is complex"),
        (lambda z: z.follower_error(np.ones(6) + 0.5j), "p is complex"),
        (lambda z: z.zeta(np.ones(6) + 0.5j), "p is complex"),
        (lambda z: z.solve_ff(np.ones(3) + 0.5j), "right-hand side is complex"),
    ],
)
def test_complex_input_to_a_height_channel_is_refused(call, match) -> None:
    z = AxisFormation(np.array([3.5, 1.1, 1.2, 1.3, 2.4, 3.5]), dict(PAPER_GRAPH), 3)
    with pytest.raises(FormationError, match=match):
        call(z)
    # a complex array with zero imaginary part is just real heights
    np.testing.assert_array_equal(
        z.follower_targets(np.array([1.0, 2.0, 3.0]) + 0j), z.follower_targets([1.0, 2.0, 3.0])
    )


def test_complex_3d_positions_are_refused(paper_3d: Formation3D) -> None:
    with pytest.raises(FormationError, match="imaginary part"):
        Formation3D(paper_3d.q + 1j, {3: (1, 2), 4: (0, 1), 5: (3, 4)}, 3)
    with pytest.raises(FormationError, match="imaginary part"):
        paper_3d.follower_targets(paper_3d.q[:3] + 1j)
    np.testing.assert_allclose(
        paper_3d.follower_targets(paper_3d.q[:3] + 0j), paper_3d.q[3:], atol=1e-12
    )


def test_3d_plane_errors_name_the_plane(paper_3d: Formation3D) -> None:
    planes = paper_3d.usable_planes()
    assert planes["a"] is None
    assert "pitch plane b" in planes["b"] and "follower" in planes["b"]
    assert "roll plane c" in planes["c"] and "follower" in planes["c"]
    with pytest.raises(FormationError, match="pitch plane b"):
        paper_3d.in_plane("b")


def test_3d_targets(paper_3d: Formation3D) -> None:
    q = paper_3d.q
    np.testing.assert_allclose(paper_3d.follower_targets(q[:3]), q[3:], atol=1e-12)
    with pytest.raises(FormationError, match=r"shape \(n, 3\)"):
        Formation3D(q[:, :2], {3: (1, 2), 4: (0, 1), 5: (3, 4)}, 3)


def test_axis_formation_rejects_complex_heights() -> None:
    with pytest.raises(FormationError, match="real"):
        AxisFormation(np.array([0, 1, 2 + 1j]), {2: (0, 1)}, 2)

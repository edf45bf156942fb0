r"""Minimal sensing graphs for each follower law, for a given nominal configuration and leaders.

So that a comparison uses each method's own minimum:

- :func:`complex_graph`: 2 neighbours per follower (the complex Laplacian, any d);
- :func:`barycentric_graph`: d + 1 affinely independent neighbours per follower;
- :func:`stress_graph`: an undirected edge set with a PSD equilibrium stress of rank
  n - d - 1 and Omega_ff > 0 (Zhao 2018).

All three place the followers greedily: the unplaced follower nearest to the placed agents
(leaders first) reads agents placed before it, so the follower graph is acyclic, the
constraint matrix W_ff or I - A_ff is triangular and every follower is two-reachable
(complex) or (d + 1)-reachable. Among the nearest ``candidates`` placed agents the builder
picks the neighbour set with the smallest cost: the largest weight magnitude (how much the
neighbours' errors are amplified) plus the neighbours' distance relative to the nearest one.

The stress builder starts from the union of the cliques ``{i} + N_i`` of the barycentric
graph: with m = d + 1 leaders, ``Omega = L_f^T L_f`` of the barycentric constraint is then a
PSD equilibrium stress of rank n - d - 1 on exactly these edges (the factorisation the paper
mentions in Section "dis"). It then drops edges (smallest |omega_e| first) while a valid
stress remains, up to ``prune_budget`` tests.
"""

from __future__ import annotations

import itertools
import math

import numpy as np

from ..errors import FormationError
from ..formation import Formation
from ..formation3d import Formation3D
from .barycentric import MIN_VOLUME_RATIO, BarycentricFormation, barycentric_weights, signed_volume
from .laws import check_nominal, config_scale, leaders_span_error
from .stress import StressFormation

#: Relative distance below which two nominal coordinates count as equal for the complex weights.
_COLLOCATED = 1e-6


def _as_real(nominal: np.ndarray) -> np.ndarray:
    r = np.asarray(nominal)
    if np.iscomplexobj(r) and r.ndim == 1:
        return np.column_stack([r.real, r.imag])
    return check_nominal(r, "graph builder")


def placement_order(r: np.ndarray, n_leaders: int) -> list[int]:
    """Followers in greedy order: each next one is the closest to the agents already placed."""
    n = r.shape[0]
    placed = list(range(n_leaders))
    rest = list(range(n_leaders, n))
    dmin = np.min(np.linalg.norm(r[rest][:, None, :] - r[placed][None, :, :], axis=-1), axis=1)
    order = []
    while rest:
        a = int(np.argmin(dmin))
        i = rest.pop(a)
        dmin = np.delete(dmin, a)
        order.append(i)
        if rest:
            dmin = np.minimum(dmin, np.linalg.norm(r[rest] - r[i], axis=1))
    return order


def _nearest(r: np.ndarray, i: int, placed: list[int], count: int) -> list[int]:
    cand = np.array(placed)
    dist = np.linalg.norm(r[cand] - r[i], axis=1)
    return [int(c) for c in cand[np.argsort(dist, kind="stable")[:count]]]


def complex_graph(
    nominal: np.ndarray, n_leaders: int, *, candidates: int = 8
) -> dict[int, tuple[int, int]]:
    r"""Two neighbours per follower for the complex Laplacian (2-D or 3-D nominal).

    ``nominal`` is complex ``(n,)`` or real ``(n, 2)`` / ``(n, 3)``. In 3-D both channels of
    :class:`~cplx_marl.Formation3D` must be usable: the planar parts and the heights of i, j,
    k pairwise distinct. Cost of a pair (j, k): ``max(|r_j - r_i|, |r_k - r_i|) / |r_k - r_j|``
    (the row of ``W_ff^{-1} W_fl`` of a triangular W_ff) in each channel, plus the mean
    distance relative to the nearest candidate. The result passes
    :class:`~cplx_marl.Formation` (or Formation3D) checks; raises FormationError naming the
    follower if no pair among the placed agents is usable.
    """
    q = _as_real(nominal)
    n, d = q.shape
    m = int(n_leaders)
    if m < 2 or m >= n:
        raise FormationError(f"complex graph: need 2 <= n_leaders < n, got {m} (n = {n})")
    z = q[:, 0] + 1j * q[:, 1]
    eps = q[:, 2] if d == 3 else None
    tol = _COLLOCATED * max(config_scale(q), 1e-300)
    placed = list(range(m))
    out: dict[int, tuple[int, int]] = {}
    for i in placement_order(q, m):
        cand = _nearest(q, i, placed, candidates)
        for attempt in (cand, placed):
            best, best_cost = None, np.inf
            d0 = max(float(np.linalg.norm(q[attempt[0]] - q[i])), 1e-300)
            for j, k in itertools.combinations(attempt, 2):
                chans = [(z[j] - z[i], z[k] - z[i], z[k] - z[j])]
                if eps is not None:
                    chans.append((eps[j] - eps[i], eps[k] - eps[i], eps[k] - eps[j]))
                cost = 0.0
                for a, b, c in chans:
                    if min(abs(a), abs(b), abs(c)) <= tol:
                        cost = np.inf
                        break
                    cost += max(abs(a), abs(b)) / abs(c)
                cost += 0.5 * (np.linalg.norm(q[j] - q[i]) + np.linalg.norm(q[k] - q[i])) / d0
                if cost < best_cost:
                    best, best_cost = (j, k), cost
            if best is not None:
                break
        if best is None:
            raise FormationError(
                f"complex graph: follower {i} has no pair of placed agents (leaders and "
                f"followers placed before it) that are pairwise distinct from it and from each "
                f"other in every channel"
            )
        out[i] = best
        placed.append(i)
    return dict(sorted(out.items()))


def complex_formation(nominal: np.ndarray, n_leaders: int, **kwargs) -> Formation | Formation3D:
    """:func:`complex_graph` and the validated Formation (2-D) or Formation3D (3-D)."""
    q = _as_real(nominal)
    nb = complex_graph(q, n_leaders, **kwargs)
    if q.shape[1] == 2:
        return Formation(q[:, 0] + 1j * q[:, 1], nb, n_leaders)
    return Formation3D(q, nb, n_leaders)


def barycentric_graph(
    nominal: np.ndarray, n_leaders: int, *, candidates: int = 8
) -> dict[int, tuple[int, ...]]:
    r"""``d + 1`` affinely independent neighbours per follower (Han et al. barycentric law).

    Cost of a neighbour set: ``max_j |a_ij|`` (the signed barycentric coordinates; 1 or less
    when the follower is inside the simplex) plus the mean distance relative to the nearest
    candidate. Sets whose simplex is flat (|volume| below MIN_VOLUME_RATIO * 1e3 of edge^d/d!)
    are skipped. Raises FormationError if the leaders do not affinely span R^d or a
    follower finds no affinely independent set among the placed agents.
    """
    q = _as_real(nominal)
    n, d = q.shape
    m = int(n_leaders)
    if m < 1 or m >= n:
        raise FormationError(f"barycentric graph: need 1 <= n_leaders < n, got {m} (n = {n})")
    span = leaders_span_error(q, m, "barycentric graph")
    if span is not None:
        raise span
    placed = list(range(m))
    out: dict[int, tuple[int, ...]] = {}
    for i in placement_order(q, m):
        cand = _nearest(q, i, placed, max(candidates, d + 1))
        best = None
        for attempt in (cand, placed if len(placed) <= 40 else placed[:40] + cand):
            best, best_cost = None, np.inf
            d0 = max(float(np.linalg.norm(q[attempt[0]] - q[i])), 1e-300)
            for combo in itertools.combinations(attempt, d + 1):
                pts = q[list(combo)]
                vol = signed_volume(pts)
                edge = np.max(np.linalg.norm(pts[:, None] - pts[None], axis=-1))
                if abs(vol) <= 1e3 * MIN_VOLUME_RATIO * edge**d / math.factorial(d):
                    continue
                a = barycentric_weights(q[i], pts)
                cost = (
                    float(np.max(np.abs(a)))
                    + 0.5 * float(np.mean(np.linalg.norm(pts - q[i], axis=1))) / d0
                )
                if cost < best_cost:
                    best, best_cost = combo, cost
            if best is not None:
                break
        if best is None:
            shape = "collinear" if d == 2 else "coplanar"
            raise FormationError(
                f"barycentric graph: follower {i}: every set of {d + 1} agents placed before it "
                f"is {shape}, so it has no barycentric coordinates (non-generic configuration)"
            )
        out[i] = tuple(int(x) for x in best)
        placed.append(i)
    return dict(sorted(out.items()))


def barycentric_formation(nominal: np.ndarray, n_leaders: int, **kwargs) -> BarycentricFormation:
    """:func:`barycentric_graph` and the validated BarycentricFormation."""
    q = _as_real(nominal)
    return BarycentricFormation(q, barycentric_graph(q, n_leaders, **kwargs), n_leaders)


def _valid(
    q: np.ndarray, edges: list[tuple[int, int]], m: int, restarts: int = 1
) -> StressFormation | None:
    try:
        return StressFormation(q, edges, m, design_restarts=restarts)
    except FormationError:
        return None


#: Pruning keeps lambda_min(Omega_ff) above this fraction of the unpruned graph's value, so
#: that removing edges does not leave a stress on the verge of failing (rate -> 0).
PRUNE_FLOOR = 0.25


def stress_graph(
    nominal: np.ndarray, n_leaders: int, *, prune_budget: int = 200, knn_rounds: int = 6
) -> list[tuple[int, int]]:
    r"""An undirected edge set with a valid stress for Zhao's laws (see module docstring).

    Start: the cliques of the barycentric graph; if that has no valid stress (more than d + 1
    leaders), add each agent's next nearest neighbour for up to ``knn_rounds`` rounds. Then
    drop edges (smallest |omega_e| first) while the conditions hold and lambda_min(Omega_ff)
    stays above PRUNE_FLOOR of its start value, at most ``prune_budget`` trials. Raises
    FormationError if no valid edge set is found.
    """
    q = _as_real(nominal)
    n, d = q.shape
    m = int(n_leaders)
    span = leaders_span_error(q, m, "stress graph")
    if span is not None:
        raise span
    nb = barycentric_graph(q, m)
    edges: set[tuple[int, int]] = set()
    for i, js in nb.items():
        for a, b in itertools.combinations((i, *js), 2):
            edges.add((min(a, b), max(a, b)))
    S = _valid(q, sorted(edges), m)
    order = np.argsort(np.linalg.norm(q[:, None] - q[None], axis=-1), axis=1)
    rounds = 0
    while S is None and rounds < knn_rounds:
        rounds += 1
        for i in range(n):
            for j in order[i, 1:]:
                key = (min(i, int(j)), max(i, int(j)))
                if key not in edges:
                    edges.add(key)
                    break
        S = _valid(q, sorted(edges), m)
    if S is None:
        raise FormationError(
            f"stress graph: no PSD equilibrium stress of rank n - d - 1 with Omega_ff > 0 found "
            f"on {len(edges)} edges after {rounds} nearest-neighbour rounds"
        )
    trials = 0
    current = [tuple(int(x) for x in e) for e in S.edges]
    weights = dict(zip(current, np.abs(S.omega), strict=True))
    floor = PRUNE_FLOOR * S.lambda_min_ff
    for e in sorted(current, key=lambda e: weights[e]):
        if trials >= prune_budget:
            break
        trials += 1
        trial = [x for x in current if x != e]
        T = _valid(q, trial, m, restarts=0)
        if T is not None and T.lambda_min_ff >= floor:
            current = trial
    return sorted(current)


def stress_formation(nominal: np.ndarray, n_leaders: int, **kwargs) -> StressFormation:
    """:func:`stress_graph` and the validated StressFormation."""
    q = _as_real(nominal)
    return StressFormation(q, stress_graph(q, n_leaders, **kwargs), n_leaders)

"""Sensing graphs with two neighbours per follower, and their two-reachability test.

Edge ``i -> j`` means agent ``i`` reads agent ``j`` (the paper's ``(i, j) in E``). A follower
is *two-reachable* from the leader set if two vertex-disjoint paths lead to it from two
distinct leaders (paper, Section "Notations"). This is the graph condition behind
localizability (Assumption "lle2"): necessary, not sufficient (docs/paper-notes.md#localizability).
"""

from __future__ import annotations

import operator
from collections.abc import Mapping, Sequence

import numpy as np
import scipy.sparse as sp
from scipy.sparse.csgraph import maximum_flow

from .errors import FormationError

NeighborMap = Mapping[int, tuple[int, int]]


def as_index(value: object, what: str) -> int:
    """``value`` as a Python int if it is an integer (``operator.index``), else FormationError.

    Floats (even ``3.0``), strings and booleans are refused rather than truncated, so that
    ``n_leaders=3.5`` or a neighbour ``1.7`` cannot silently become another agent.
    """
    if isinstance(value, bool | np.bool_):
        raise FormationError(f"{what} must be an integer, got the boolean {value!r}")
    try:
        return operator.index(value)  # type: ignore[arg-type]
    except TypeError:
        raise FormationError(
            f"{what} must be an integer, got {value!r} ({type(value).__name__})"
        ) from None


def parse_neighbors(neighbors: NeighborMap, n: int, n_leaders: int) -> np.ndarray:
    """Check a follower -> (j, k) mapping and return it as an ``(n - m, 2)`` int array.

    Row ``g`` holds the neighbours of agent ``m + g``. Leaders have no neighbours. Keys and
    neighbours must be integers (``operator.index``; no floats, strings or booleans).
    """
    n_leaders = as_index(n_leaders, "n_leaders")
    if n_leaders < 2:
        raise FormationError(
            f"n_leaders={n_leaders}: at least two leaders are needed, a follower is localized "
            "by two disjoint paths from two distinct leaders"
        )
    if n <= n_leaders:
        raise FormationError(f"n={n} agents with n_leaders={n_leaders}: there are no followers")
    if not isinstance(neighbors, Mapping):
        raise FormationError(
            "neighbors must be a mapping follower index -> (j, k), e.g. "
            f"{{{n_leaders}: (0, 1), ...}}; got a {type(neighbors).__name__}"
        )
    items: dict[int, object] = {}
    for key, pair in neighbors.items():
        i = as_index(key, f"neighbors key {key!r} (a follower index)")
        if i in items:
            raise FormationError(f"neighbors lists follower {i} twice (keys collide)")
        items[i] = pair
    followers = set(range(n_leaders, n))
    extra = sorted(set(items) - followers)
    if extra:
        bad = extra[0]
        what = "a leader" if 0 <= bad < n_leaders else "not an agent"
        raise FormationError(
            f"neighbors has an entry for agent {bad}, which is {what}; only followers "
            f"{n_leaders}..{n - 1} read neighbours"
        )
    missing = sorted(followers - set(items))
    if missing:
        raise FormationError(f"follower {missing[0]} has no neighbours in `neighbors`")
    out = np.empty((n - n_leaders, 2), dtype=np.intp)
    for i in range(n_leaders, n):
        pair = items[i]
        if (
            isinstance(pair, str | bytes)
            or not isinstance(pair, Sequence | np.ndarray)
            or np.ndim(pair) != 1
        ):
            raise FormationError(
                f"follower {i}: neighbours must be a pair of agent indices, got {pair!r}"
            )
        if len(pair) != 2:
            raise FormationError(
                f"follower {i}: neighbours must be a pair of agent indices, got {pair!r} "
                f"({len(pair)} entries; the method uses exactly two neighbours)"
            )
        j, k = (as_index(x, f"follower {i}: neighbour {x!r}") for x in pair)
        for x in (j, k):
            if not 0 <= x < n:
                raise FormationError(f"follower {i}: neighbour {x} is not an agent (0..{n - 1})")
            if x == i:
                raise FormationError(f"follower {i} lists itself as a neighbour")
        if j == k:
            raise FormationError(f"follower {i}: its two neighbours are the same agent {j}")
        out[i - n_leaders] = (j, k)
    return out


def not_two_reachable(nbr: np.ndarray, n_leaders: int) -> list[int]:
    """Followers that are not two-reachable from the leaders, in increasing order.

    A follower whose two (distinct) neighbours are each a leader or two-reachable is itself
    two-reachable (a single cut vertex would have to cut one of them), so most followers are
    settled by propagation in O(n). The rest, which sit on follower cycles, get an exact
    max-flow test with unit vertex capacities.
    """
    n_f = nbr.shape[0]
    n = n_leaders + n_f
    ok = np.zeros(n, dtype=bool)
    ok[:n_leaders] = True
    changed = True
    while changed:
        fresh = ~ok[n_leaders:] & ok[nbr[:, 0]] & ok[nbr[:, 1]]
        changed = bool(fresh.any())
        ok[n_leaders:] |= fresh
    pending = [int(n_leaders + g) for g in np.flatnonzero(~ok[n_leaders:])]
    if not pending:
        return []
    graph = _split_vertex_graph(nbr, n_leaders)
    return [i for i in pending if _disjoint_paths(graph, n, i) < 2]


def _split_vertex_graph(nbr: np.ndarray, n_leaders: int) -> sp.csr_matrix:
    """Flow network: agent v becomes v_in = 2v -> v_out = 2v + 1 (capacity 1); source is 2n."""
    n_f = nbr.shape[0]
    n = n_leaders + n_f
    src = 2 * n
    rows, cols = [], []
    agents = np.arange(n)
    rows.append(2 * agents)
    cols.append(2 * agents + 1)
    followers = np.arange(n_leaders, n)
    for c in (0, 1):
        rows.append(2 * nbr[:, c] + 1)
        cols.append(2 * followers)
    rows.append(np.full(n_leaders, src))
    cols.append(2 * np.arange(n_leaders))
    r = np.concatenate(rows)
    c = np.concatenate(cols)
    return sp.csr_matrix((np.ones(r.size, dtype=np.int32), (r, c)), shape=(2 * n + 1, 2 * n + 1))


def _disjoint_paths(graph: sp.csr_matrix, n: int, target: int) -> int:
    """Number of vertex-disjoint leader-to-``target`` paths (max flow into target's in-node)."""
    return int(maximum_flow(graph, 2 * n, 2 * target).flow_value)

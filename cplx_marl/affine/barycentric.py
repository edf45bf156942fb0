r"""Barycentric-coordinate followers (Han, Lin, Zheng, Fu 2017; Han, Lin, Fu 2015 in 3-D).

Each follower ``i`` has ``d + 1`` neighbours whose nominal positions are affinely
independent (not collinear in 2-D, not coplanar in 3-D) and keeps its (signed)
barycentric coordinates ``a_ij`` with respect to them:

    r_i = sum_j a_ij r_j,   sum_j a_ij = 1.

By Cramer's rule each ``a_ij`` is a ratio of signed areas (2-D) or volumes (3-D): the
simplex of the neighbours with ``r_j`` replaced by ``r_i`` over the neighbours' simplex.
Both are multiplied by ``det A`` under ``r -> A r + b``, so the weights are affine
invariant, and the constraint ``p_i = sum_j a_ij p_j`` holds on every affine image of the
nominal configuration. Stacking the rows gives ``A = [A_fl  A_ff]`` (``n_f x n``) and the
constraint ``L_f p = (I - A_ff) p_F - A_fl p_L = 0``: ``L_ff = I - A_ff``, ``L_fl = -A_fl``
in the notation of :mod:`cplx_marl.affine.laws`.

Laws (:class:`~cplx_marl.affine.laws.AffineFollowerController`):

- ``"relative"``: ``p_i' = -k (p_i - sum_j a_ij p_j)``, relative positions only;
- ``"feedforward"``: ``p_i' = sum_j a_ij v_j - k (p_i - sum_j a_ij p_j)``, solved in the
  matrix form ``(I - A_ff) v_F = A_fl v_L - k L_f p`` so that follower-follower edges work.

Han et al. use signed coordinates (the follower may lie outside its neighbours' simplex);
the convexity assumption of Han et al. 2015 is needed for positive weights only. What the
relative law needs is that ``-(I - A_ff)`` be Hurwitz, which the controller checks; the
graph builder :func:`cplx_marl.affine.graphs.barycentric_graph` gives acyclic graphs, for
which ``I - A_ff`` is unit triangular (all eigenvalues 1, but not normal).
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence

import numpy as np

from ..errors import FormationError
from .laws import MAX_CONDITION, LinearConstraintFormation, check_sizes, leaders_span_error

#: Smallest accepted |signed volume| of a follower's neighbour simplex relative to the
#: volume of a regular-ish simplex of the same size (edge^d / d!).
MIN_VOLUME_RATIO = 1e-9


def signed_volume(points: np.ndarray) -> np.ndarray:
    r"""Signed area (2-D) or volume (3-D) of simplices: ``det([1 ... 1; p_0 ... p_d]) / d!``.

    ``points`` has shape ``(..., d + 1, d)``.
    """
    pts = np.asarray(points, dtype=float)
    d = pts.shape[-1]
    M = np.concatenate([np.ones(pts.shape[:-1] + (1,)), pts], axis=-1)
    return np.linalg.det(M) / math.factorial(d)


def barycentric_weights(r_i: np.ndarray, r_nb: np.ndarray) -> np.ndarray:
    r"""Barycentric coordinates of ``r_i`` ``(..., d)`` in the simplex ``r_nb`` ``(..., d+1, d)``.

    ``a_k = V(r_nb with row k replaced by r_i) / V(r_nb)`` (ratios of signed areas/volumes,
    Cramer's rule), so ``sum_k a_k = 1`` and ``sum_k a_k r_nb[k] = r_i``. No validation here:
    a degenerate simplex gives a division by ~0 (see :class:`BarycentricFormation`).
    """
    r_i = np.asarray(r_i, dtype=float)
    r_nb = np.asarray(r_nb, dtype=float)
    k = r_nb.shape[-2]
    vol = signed_volume(r_nb)
    out = np.empty(r_nb.shape[:-1])
    for c in range(k):
        swapped = r_nb.copy()
        swapped[..., c, :] = r_i
        out[..., c] = signed_volume(swapped) / vol
    return out


def parse_neighbor_sets(
    neighbors: Mapping[int, Sequence[int]], n: int, n_leaders: int, size: int, what: str
) -> np.ndarray:
    """Check a follower -> neighbours mapping (``size`` distinct agents each); ``(n_f, size)``."""
    try:
        items = {int(k): tuple(int(x) for x in v) for k, v in dict(neighbors).items()}
    except (TypeError, ValueError) as exc:
        raise FormationError(
            f"{what}: neighbors must map follower -> agent indices: {exc}"
        ) from None
    followers = set(range(n_leaders, n))
    extra = sorted(set(items) - followers)
    if extra:
        bad = extra[0]
        kind = "a leader" if 0 <= bad < n_leaders else "not an agent"
        raise FormationError(
            f"{what}: neighbors has an entry for agent {bad}, which is {kind}; "
            f"only followers {n_leaders}..{n - 1} read neighbours"
        )
    missing = sorted(followers - set(items))
    if missing:
        raise FormationError(f"{what}: follower {missing[0]} has no neighbours in `neighbors`")
    out = np.empty((n - n_leaders, size), dtype=np.intp)
    for i in range(n_leaders, n):
        nb = items[i]
        if len(nb) != size:
            raise FormationError(
                f"{what}: follower {i} lists {len(nb)} neighbours {list(nb)}; barycentric "
                f"coordinates in R^{size - 1} need exactly {size} (d + 1)"
            )
        for x in nb:
            if not 0 <= x < n:
                raise FormationError(
                    f"{what}: follower {i}: neighbour {x} is not an agent (0..{n - 1})"
                )
            if x == i:
                raise FormationError(f"{what}: follower {i} lists itself as a neighbour")
        if len(set(nb)) != size:
            raise FormationError(f"{what}: follower {i} lists a neighbour twice: {list(nb)}")
        out[i - n_leaders] = nb
    return out


class BarycentricFormation(LinearConstraintFormation):
    r"""A nominal formation with barycentric-coordinate constraints (Han et al. 2017).

    Parameters
    ----------
    nominal : real array ``(n, d)``, d = 2 or 3
        Nominal configuration r, leaders first.
    neighbors : mapping ``follower -> (j, k, l)`` (2-D) or ``(j, k, l, q)`` (3-D)
        The ``d + 1`` agents follower i reads; 0-based over the whole formation.
    n_leaders : int
        m; the leaders must affinely span R^d (so m >= d + 1).
    max_condition : float
        Largest accepted condition number of ``I - A_ff``.
    label : str
        Prefix of error messages.

    Attributes
    ----------
    weights : ndarray ``(n_f, d + 1)``
        ``a_ij`` in the order of each follower's neighbours.
    A_fl, A_ff : ndarray
        Blocks of the barycentric matrix; ``L_ff = I - A_ff``, ``L_fl = -A_fl``.

    Raises
    ------
    FormationError
        Wrong neighbour counts or indices; a follower whose neighbours are collinear (2-D)
        or coplanar (3-D) in the nominal configuration (the coordinates are undefined);
        leaders that do not affinely span R^d (then, with followers off the leaders'
        line/plane, no real-weight constraint can hold the shape); a singular or
        ill-conditioned ``I - A_ff`` (followers not determined by the leaders).

    Notes
    -----
    Invariants checked by the tests: ``sum_j a_ij = 1``; ``sum_j a_ij r_j = r_i``; the
    weights are unchanged by ``r -> A r + b`` (det A != 0); the targets commute with affine
    maps of the leaders.
    """

    _what = "barycentric formation"
    _matrix_name = "I - A_ff"

    def __init__(
        self,
        nominal: np.ndarray,
        neighbors: Mapping[int, Sequence[int]],
        n_leaders: int,
        *,
        max_condition: float = MAX_CONDITION,
        label: str = "",
    ) -> None:
        self.label = label
        what = label or "barycentric formation"
        r, n, d, m = check_sizes(nominal, n_leaders, what)
        self.r, self.n, self.m, self.n_f, self.d = r, n, m, n - m, d
        span = leaders_span_error(r, m, what)
        if span is not None:
            raise span
        self.neighbors = parse_neighbor_sets(neighbors, n, m, d + 1, what)
        self.weights = self._build_weights(what)
        A = np.zeros((self.n_f, n))
        rows = np.repeat(np.arange(self.n_f), d + 1)
        np.add.at(A, (rows, self.neighbors.ravel()), self.weights.ravel())
        self.A = A
        L_f = -A
        L_f[np.arange(self.n_f), m + np.arange(self.n_f)] += 1.0
        self.L_f = L_f
        self._factorise(max_condition)

    def _build_weights(self, what: str) -> np.ndarray:
        r, d = self.r, self.d
        nb = r[self.neighbors]  # (n_f, d + 1, d)
        fol = r[self.m :]
        vol = signed_volume(nb)
        edge = np.max(np.linalg.norm(nb[:, :, None, :] - nb[:, None, :, :], axis=-1), axis=(1, 2))
        ref = np.maximum(edge, 1e-300) ** d / math.factorial(d)
        bad = np.flatnonzero(np.abs(vol) <= MIN_VOLUME_RATIO * ref)
        if bad.size:
            g = int(bad[0])
            i = self.m + g
            shape = "collinear" if d == 2 else "coplanar"
            area = "area" if d == 2 else "volume"
            all_bad = [int(self.m + b) for b in bad]
            raise FormationError(
                f"{what}: follower {i}: its neighbours {self.neighbors[g].tolist()} are "
                f"{shape} in the nominal configuration (signed {area} {vol[g]:.3g}), so its "
                f"barycentric coordinates are undefined: it needs {d + 1} affinely "
                f"independent neighbours (non-generic configuration for this graph). "
                f"All such followers: {all_bad}"
            )
        return barycentric_weights(fol, nb)

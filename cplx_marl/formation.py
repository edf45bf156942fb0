r"""Nominal formations and their complex (planar) or real (axis) constraint matrices.

A follower ``i`` with neighbours ``j, k`` keeps the constraint
``w_ij (r_j - r_i) + w_ik (r_k - r_i) = 0`` (eq. complexc) with the weights of eq. (weight),

    w_ij = conj(r_j - r_i) / |r_j - r_i|^2 = 1 / (r_j - r_i),   w_ik = -1 / (r_k - r_i).

Stacking the rows gives ``W_f r = 0`` (eq. g1, entries eq. zer1) and the blocks
``W_f = [W_fl  W_ff]`` (eq. loi). The same formulas with real numbers give the Z-axis
matrices ``M_f`` of the 3-D method, which the paper never writes out
(docs/paper-notes.md#real-weights-3d).

State arrays are batched with the agent axis last: positions ``p`` have shape ``(..., n)``,
leaders first, so ``p[..., :m]`` is p_L and ``p[..., m:]`` is p_F. Nothing here forms an
inverse: W_ff, with its rows scaled to a unit diagonal, is factorised once (dense LU for
small formations, sparse LU beyond ``SPARSE_THRESHOLD`` followers) and every solve goes
through that factorisation. State arrays are checked cheaply on entry (length of the last
axis; in the real height channel, no complex values with a non-zero imaginary part).
"""

from __future__ import annotations

from collections.abc import Sequence
from functools import cached_property

import numpy as np
import scipy.linalg as sla
import scipy.sparse as sp
import scipy.sparse.linalg as spla

from .errors import FormationError
from .graph import NeighborMap, as_index, not_two_reachable, parse_neighbors

#: Formations with more followers than this use sparse matrices and a sparse LU by default.
SPARSE_THRESHOLD = 400

#: Default largest accepted condition number of the row-equilibrated W_ff (see
#: ``_ConstraintFormation.condition_number``); beyond it the formation is rejected.
MAX_CONDITION = 1e10

#: Accepted range of the nominal spread ``max_i |r_i - mean(r)|``. Outside it the weights
#: (~1/spread) and D_ff (~1/spread^2) over- or underflow double precision later on.
NOMINAL_SPREAD_RANGE = (1e-100, 1e100)

#: The null vector of the equilibrated W_ff names "undetermined" followers only if its
#: smallest singular value is below this fraction of the largest and of the next smallest.
_NULL_VECTOR_GAP = 1e-6


def batched_matvec(A: np.ndarray | sp.spmatrix, x: np.ndarray) -> np.ndarray:
    """``A @ x`` over the last axis of ``x`` (shape ``(..., k)`` -> ``(..., rows)``)."""
    if sp.issparse(A):
        flat = x.reshape(-1, x.shape[-1])
        return np.asarray(A @ flat.T).T.reshape(*x.shape[:-1], A.shape[0])
    return x @ A.T


class _ConstraintFormation:
    """Weights, constraint matrices and the W_ff factorisation, for complex or real positions."""

    _dtype: type = np.complex128
    _what = "formation"
    _sym = "r"

    def __init__(
        self,
        nominal: Sequence[complex] | np.ndarray,
        neighbors: NeighborMap,
        n_leaders: int,
        *,
        sparse: bool | None = None,
        max_condition: float = MAX_CONDITION,
        label: str = "",
        symbol: str | None = None,
    ) -> None:
        self.label = label
        if symbol is not None:
            self._sym = symbol
        self.r = r = self._nominal_array(nominal)
        self.n = int(r.size)
        self.m = as_index(n_leaders, "n_leaders")
        self.n_f = self.n - self.m
        self.neighbors = parse_neighbors(neighbors, self.n, self.m)
        self.sparse = self.n_f > SPARSE_THRESHOLD if sparse is None else bool(sparse)
        self.max_condition = float(max_condition)
        self.weights = self._build_weights()
        self._check_reachability()
        self._factorise()

    def _nominal_array(self, nominal: Sequence[complex] | np.ndarray) -> np.ndarray:
        """The nominal positions as a finite 1-D array of ``_dtype``, or a FormationError."""
        try:
            r = np.asarray(nominal)
        except (TypeError, ValueError, OverflowError) as exc:
            raise self._error(f"nominal positions are not an array of numbers: {exc}") from None
        if r.ndim != 1:
            raise self._error(
                f"nominal positions must be a 1-D array of n agents, got shape {r.shape}"
            )
        if r.dtype.kind not in "iufcO":
            raise self._error(f"nominal positions must be numbers, got an array of dtype {r.dtype}")
        if self._dtype is np.float64 and np.iscomplexobj(r) and np.any(r.imag != 0):
            raise self._error("nominal heights must be real numbers")
        try:
            with np.errstate(over="ignore", invalid="ignore"):
                r = (
                    r.astype(self._dtype)
                    if self._dtype is np.complex128
                    else np.real(r).astype(float)
                )
        except (TypeError, ValueError, OverflowError) as exc:
            raise self._error(
                f"nominal positions must be numbers representable as {np.dtype(self._dtype)}: {exc}"
            ) from None
        if not np.all(np.isfinite(r)):
            bad = int(np.flatnonzero(~np.isfinite(r))[0])
            raise self._error(f"nominal position of agent {bad} is not finite ({r[bad]})")
        if r.size:
            with np.errstate(over="ignore", invalid="ignore"):
                spread = float(np.max(np.abs(r - r.mean())))
            lo, hi = NOMINAL_SPREAD_RANGE
            if not lo <= spread <= hi:
                raise self._error(
                    f"the nominal {self._what} spans {spread:.3g} (max |{self._sym}_i - mean|), "
                    f"outside {lo:.0e}..{hi:.0e}: its weights and D_ff would over- or underflow; "
                    "rescale the units (e.g. metres to kilometres)"
                )
        return r

    # ------------------------------------------------------------------ construction
    def _error(self, message: str) -> FormationError:
        return FormationError(f"{self.label}: {message}" if self.label else message)

    def _build_weights(self) -> np.ndarray:
        """Per-follower weights ``(w_ij, w_ik)``, eq. (weight); shape ``(n_f, 2)``."""
        r = self.r
        idx = np.arange(self.m, self.n)
        j, k = self.neighbors[:, 0], self.neighbors[:, 1]
        d_ij = r[j] - r[idx]
        d_ik = r[k] - r[idx]
        d_jk = r[k] - r[j]
        scale = max(float(np.max(np.abs(r - r.mean()))), 1e-300)
        tol = 1e-12 * scale
        for g in range(self.n_f):
            i = self.m + g
            for nb, d in ((j[g], d_ij[g]), (k[g], d_ik[g])):
                if abs(d) <= tol:
                    raise self._error(
                        f"follower {i} is collocated with its neighbour {nb} in the nominal "
                        f"{self._what} ({self._sym}_{i} = {self._sym}_{nb} = {r[i]}); "
                        "its weights (eq. weight) are undefined"
                    )
            if abs(d_jk[g]) <= tol:
                raise self._error(
                    f"follower {i}: its neighbours {j[g]} and {k[g]} coincide in the nominal "
                    f"{self._what} ({self._sym} = {r[j[g]]}); then w_ij + w_ik = 0 and W_ff is "
                    f"singular (Assumption lle2 needs {self._sym}_j != {self._sym}_k)"
                )
        return np.stack([1.0 / d_ij, -1.0 / d_ik], axis=1)

    def _check_reachability(self) -> None:
        bad = not_two_reachable(self.neighbors, self.m)
        if bad:
            raise self._error(
                f"follower {bad[0]} is not two-reachable from the leaders 0..{self.m - 1} "
                f"(no two vertex-disjoint paths from two leaders); all such followers: {bad}. "
                "The formation is not localizable on this graph"
            )

    @cached_property
    def W_f_sparse(self) -> sp.csr_matrix:
        """W_f of eq. (g1)/(zer1) as a sparse ``(n_f, n)`` matrix."""
        g = np.arange(self.n_f)
        i = g + self.m
        w = self.weights
        rows = np.concatenate([g, g, g])
        cols = np.concatenate([i, self.neighbors[:, 0], self.neighbors[:, 1]])
        vals = np.concatenate([w[:, 0] + w[:, 1], -w[:, 0], -w[:, 1]])
        return sp.csr_matrix((vals, (rows, cols)), shape=(self.n_f, self.n), dtype=self._dtype)

    @cached_property
    def W_fl_sparse(self) -> sp.csr_matrix:
        return self.W_f_sparse[:, : self.m].tocsr()

    @cached_property
    def W_ff_sparse(self) -> sp.csc_matrix:
        return self.W_f_sparse[:, self.m :].tocsc()

    @cached_property
    def _row_scale(self) -> np.ndarray:
        """``1 / |w_ij + w_ik|`` per follower: scales each row of W_ff to a unit diagonal."""
        return 1.0 / np.abs(self.weights.sum(axis=1))

    def _factorise(self) -> None:
        r"""Factorise W_ff once; reject singular or ill-conditioned W_ff (Definition 2dd).

        Each row of W_f may be scaled freely (docs/paper-notes.md#weight-conventions): a follower
        close to a neighbour has a large row without being any less determined. So the test uses the
        row-equilibrated ``E = diag(1/|w_ij + w_ik|) W_ff`` (unit diagonal), and the LU is
        of E too; solves scale the right-hand side accordingly. Sets
        ``condition_number`` (2-norm condition number of E; in the sparse path a 1-norm
        estimate, ``onenormest``) and ``smallest_singular_value`` (sigma_min of E; NaN in the
        sparse path).
        """
        s = self._row_scale
        if self.sparse:
            E = (sp.diags(s) @ self.W_ff_sparse).tocsc()
            try:
                self._lu = spla.splu(E)
            except RuntimeError as exc:
                raise self._error(
                    f"W_ff is exactly singular ({exc}): every follower is two-reachable but this "
                    f"nominal {self._what} is not localizable (docs/paper-notes.md#localizability)"
                ) from None
            inv = spla.LinearOperator(
                E.shape,
                matvec=lambda x: self._lu.solve(np.asarray(x, dtype=self._dtype)),
                rmatvec=lambda x: self._lu.solve(np.asarray(x, dtype=self._dtype), trans="H"),
                dtype=self._dtype,
            )
            with np.errstate(over="ignore", invalid="ignore"):
                cond = float(spla.onenormest(E) * spla.onenormest(inv))
            self.condition_number = cond
            self.smallest_singular_value = float("nan")  # not computed at this size
            if not np.isfinite(cond) or cond > self.max_condition:
                raise self._error(
                    f"W_ff is ill-conditioned (1-norm condition number estimate of the "
                    f"row-equilibrated W_ff, rows scaled by 1/|w_ij + w_ik|: {cond:.3g} > "
                    f"max_condition = {self.max_condition:.3g}): the nominal {self._what} is "
                    "nearly not localizable"
                )
            return
        E = self.W_ff * s[:, None]
        sv = sla.svdvals(E)
        smin, smax = float(sv[-1]), float(sv[0])
        cond = smax / smin if smin > 0 else float("inf")
        self.smallest_singular_value = smin
        self.condition_number = cond
        if not np.isfinite(cond) or cond > self.max_condition:
            raise self._error(
                f"W_ff is singular or ill-conditioned (row-equilibrated W_ff, rows scaled by "
                f"1/|w_ij + w_ik| to a unit diagonal: smallest singular value {smin:.3g}, "
                f"2-norm condition number {cond:.3g} > max_condition = "
                f"{self.max_condition:.3g}): the nominal {self._what} is not localizable "
                f"although every follower is two-reachable (docs/paper-notes.md#localizability). "
                + self._blame(E, sv)
            )
        self._lu = sla.lu_factor(E, check_finite=False)

    def _blame(self, E: np.ndarray, sv: np.ndarray) -> str:
        """Name the followers of the null vector of E, when it is well defined."""
        smin = sv[-1]
        gap = sv[-2] if sv.size > 1 else sv[0]
        if smin > _NULL_VECTOR_GAP * min(sv[0], gap):
            return (
                "No nearly-null direction stands out (the smallest singular value is not "
                "separated from the others), so no single follower is to blame; change the "
                "nominal positions or the graph"
            )
        _, _, vh = np.linalg.svd(E)
        null = np.abs(vh[-1])
        worst = [int(self.m + g) for g in np.flatnonzero(null > 0.1 * null.max())]
        return (
            f"Followers {worst} are not determined by the leaders; move them or change their "
            "neighbours"
        )

    # ------------------------------------------------------------------ dense views
    @cached_property
    def W_f(self) -> np.ndarray:
        """Dense W_f, shape ``(n_f, n)`` (eq. zer1)."""
        return self.W_f_sparse.toarray()

    @cached_property
    def W_fl(self) -> np.ndarray:
        """Dense W_fl, shape ``(n_f, m)`` (eq. loi)."""
        return self.W_f[:, : self.m]

    @cached_property
    def W_ff(self) -> np.ndarray:
        """Dense W_ff, shape ``(n_f, n_f)`` (eq. loi)."""
        return self.W_f[:, self.m :]

    @cached_property
    def D_ff_sparse(self) -> sp.csr_matrix:
        return (self.W_ff_sparse.conj().T @ self.W_ff_sparse).tocsr()

    @cached_property
    def D_fl_sparse(self) -> sp.csr_matrix:
        return (self.W_ff_sparse.conj().T @ self.W_fl_sparse).tocsr()

    @cached_property
    def D_ff(self) -> np.ndarray:
        r"""D_ff = W_ff^H W_ff, eq. (dsl1); Hermitian positive definite when W_ff is invertible."""
        return self.W_ff.conj().T @ self.W_ff

    @cached_property
    def D_fl(self) -> np.ndarray:
        r"""D_fl = W_ff^H W_fl, eq. (dsl1)."""
        return self.W_ff.conj().T @ self.W_fl

    @cached_property
    def follower_map(self) -> np.ndarray:
        r"""X = W_ff^{-1} W_fl, shape ``(n_f, m)``, by the factorisation; p_F* = -X p_L*."""
        return (
            self.solve_ff(self.W_fl.T).T if not self.sparse else self._solve_cols(self.W_fl_sparse)
        )

    def _solve_cols(self, B: sp.spmatrix) -> np.ndarray:
        rhs = np.asarray(B.toarray(), dtype=self._dtype) * self._row_scale[:, None]
        return self._lu.solve(rhs)

    @cached_property
    def xi(self) -> float:
        r"""xi = max_ij |[W_ff^{-1} W_fl]_ij|, the constant of the gain bound (fgh3)."""
        return float(np.max(np.abs(self.follower_map)))

    @cached_property
    def D_ff_eigenvalues(self) -> np.ndarray:
        """Eigenvalues of D_ff in increasing order (dense formations only)."""
        if self.sparse:
            raise FormationError("D_ff eigenvalues are only computed for dense formations")
        return np.linalg.eigvalsh(self.D_ff)

    @property
    def followers(self) -> np.ndarray:
        return np.arange(self.m, self.n)

    @cached_property
    def readers(self) -> list[list[tuple[int, int]]]:
        """For follower ``i`` (row ``i - m``): the pairs ``(g, slot)`` of followers g reading i.

        ``slot`` is 0 if i is g's "j" neighbour and 1 if it is g's "k" neighbour.
        """
        out: list[list[tuple[int, int]]] = [[] for _ in range(self.n_f)]
        for g in range(self.n_f):
            for slot in (0, 1):
                nb = int(self.neighbors[g, slot])
                if nb >= self.m:
                    out[nb - self.m].append((self.m + g, slot))
        return out

    # ------------------------------------------------------------------ batched algebra
    def solve_ff(self, rhs: np.ndarray) -> np.ndarray:
        """W_ff^{-1} rhs over the last axis (``(..., n_f)``), by the stored factorisation."""
        return self._solve(rhs, trans=False)

    def solve_ff_H(self, rhs: np.ndarray) -> np.ndarray:
        """W_ff^{-H} rhs over the last axis (``(..., n_f)``)."""
        return self._solve(rhs, trans=True)

    def _solve(self, rhs: np.ndarray, *, trans: bool) -> np.ndarray:
        # The LU is of E = diag(s) W_ff: W_ff x = b is E x = s b, and W_ff^H y = c is
        # E^H z = c with y = s z.
        rhs = self._channel_array(rhs, self.n_f, "right-hand side", "followers")
        flat = rhs.reshape(-1, self.n_f).T.astype(self._dtype, copy=False)
        s = self._row_scale[:, None]
        if not trans:
            flat = flat * s
        if self.sparse:
            out = self._lu.solve(np.ascontiguousarray(flat), trans="H" if trans else "N")
        else:
            out = sla.lu_solve(self._lu, flat, trans=2 if trans else 0, check_finite=False)
        if trans:
            out = out * s
        return out.T.reshape(rhs.shape)

    def _channel_array(self, x: np.ndarray, size: int, name: str, what: str) -> np.ndarray:
        """``x`` as an array with ``size`` entries on its last axis, real in a real channel.

        Cheap on the hot path: a shape test, and a dtype test (the imaginary part is only
        inspected when a complex array reaches the real height channel).
        """
        x = np.asarray(x)
        if x.ndim < 1 or x.shape[-1] != size:
            raise self._error(
                f"{name} must have the {size} {what} on its last axis, got shape {x.shape}"
            )
        if self._dtype is np.float64 and np.iscomplexobj(x):
            if np.any(x.imag != 0):
                raise self._error(
                    f"{name} is complex with a non-zero imaginary part, but this channel is "
                    "real (an AxisFormation of heights); pass the real heights, not x + i y"
                )
            x = x.real
        return x

    def residual(self, p: np.ndarray) -> np.ndarray:
        r"""epsilon_F = W_f p = W_ff p_F + W_fl p_L, shape ``(..., n_f)``; zero on target."""
        p = self._channel_array(p, self.n, "p", "agents")
        return batched_matvec(self.W_f_sparse if self.sparse else self.W_f, p)

    def leader_term(self, p_L: np.ndarray) -> np.ndarray:
        """W_fl p_L over the last axis: ``(..., m) -> (..., n_f)``."""
        p_L = self._channel_array(p_L, self.m, "p_L", "leaders")
        return batched_matvec(self.W_fl_sparse if self.sparse else self.W_fl, p_L)

    def follower_targets(self, p_L: np.ndarray) -> np.ndarray:
        r"""Follower positions implied by the leaders, eq. (pro): p_F* = -W_ff^{-1} W_fl p_L.

        Requires a localizable nominal formation (Definition "2dd"), checked at construction.
        """
        return -self.solve_ff(self.leader_term(p_L))

    def follower_error(self, p: np.ndarray) -> np.ndarray:
        r"""e_F = p_F + W_ff^{-1} W_fl p_L, eq. (eff1); shape ``(..., n_f)``."""
        return self.solve_ff(self.residual(p))

    def zeta(self, p: np.ndarray) -> np.ndarray:
        r"""zeta_F = D_ff p_F + D_fl p_L = W_ff^H W_f p = D_ff e_F (below eq. ff3)."""
        return batched_matvec(self._W_ff_H, self.residual(p))

    @cached_property
    def _W_ff_H(self) -> np.ndarray | sp.csr_matrix:
        return self.W_ff_sparse.conj().T.tocsr() if self.sparse else self.W_ff.conj().T.copy()

    def full_positions(self, p_L: np.ndarray) -> np.ndarray:
        """Concatenate leaders and their implied followers: ``(..., m) -> (..., n)``."""
        return np.concatenate([p_L, self.follower_targets(p_L)], axis=-1)

    def check_positions(self, p: np.ndarray, name: str = "p") -> np.ndarray:
        """Validate a ``(..., n)`` state array: right length, finite, real in a real channel;
        returns it typed."""
        p = np.asarray(p)
        if p.dtype.kind not in "biufc":
            raise FormationError(f"{name} must be an array of numbers, got dtype {p.dtype}")
        p = self._channel_array(p, self.n, name, "agents")
        if not np.all(np.isfinite(p)):
            bad = np.argwhere(~np.isfinite(p))[0]
            raise FormationError(f"{name} is not finite at index {tuple(int(b) for b in bad)}")
        return p.astype(self._dtype, copy=False)


class Formation(_ConstraintFormation):
    r"""A planar nominal formation ``(G, r)`` with complex weights (Section "Complex Constraint").

    Parameters
    ----------
    nominal : complex array, shape ``(n,)``
        Nominal positions r, leaders first.
    neighbors : mapping ``follower -> (j, k)``
        Each follower's two neighbours, 0-based over the whole formation; e.g. the paper's
        simulation graph is ``{3: (1, 2), 4: (0, 1), 5: (3, 4)}``
        (docs/paper-notes.md#simulation-graph).
    n_leaders : int
        m, the number of leaders (agents ``0..m-1``).
    sparse : bool, optional
        Use sparse matrices and a sparse LU; default: when there are more than
        ``SPARSE_THRESHOLD`` followers.
    max_condition : float
        Largest accepted condition number of the row-equilibrated W_ff (below).

    Attributes
    ----------
    condition_number : float
        Condition number of ``E = diag(1/|w_ij + w_ik|) W_ff``, W_ff with each row scaled to
        a unit diagonal: the 2-norm condition number (dense path) or scipy's 1-norm estimate
        ``onenormest(E) onenormest(E^{-1})`` (sparse path). Each row of W_f may be scaled
        freely (docs/paper-notes.md#weight-conventions), so this is the scale-free measure of how
        close the nominal formation is to not localizable; a follower close to a neighbour inflates
        cond(W_ff) but not cond(E).
    smallest_singular_value : float
        sigma_min(E) (dense path; NaN in the sparse path, where it is not computed).

    Raises
    ------
    FormationError
        Non-numeric, non-finite or badly scaled nominal positions (spread outside
        ``NOMINAL_SPREAD_RANGE``), non-integer or inconsistent neighbours, collocated or
        coinciding neighbours, followers that are not two-reachable from the leaders, or a
        singular / ill-conditioned W_ff. The message names the follower.

    Notes
    -----
    Invariants checked by the tests: ``W_f @ r == 0``; rows of W_f sum to zero; the weights
    are unchanged by ``r -> a r + b`` (a != 0 complex); ``follower_targets`` commutes with
    ``p -> a p + b``.
    """

    _dtype = np.complex128
    _what = "formation"


class AxisFormation(_ConstraintFormation):
    r"""The real 1-D constraint formation of the Z axis, ``(G, epsilon)`` (eq. loi1).

    The real weights are eq. (weight) with reals, ``w_ij = 1/(eps_j - eps_i)``,
    ``w_ik = -1/(eps_k - eps_i)``; the paper omits them (docs/paper-notes.md#real-weights-3d).
    Its matrices are the paper's ``M_f, M_fl, M_ff``.
    """

    _dtype = np.float64
    _what = "heights"
    _sym = "eps"

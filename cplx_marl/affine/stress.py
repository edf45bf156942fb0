r"""Stress-matrix followers: affine formation maneuver control (Zhao 2018, IEEE TAC 63(12)).

An *equilibrium stress* of the nominal framework ``(G, r)`` on an undirected edge set is a
set of edge weights ``omega_ij = omega_ji`` (of any sign) with

    sum_{j in N_i} omega_ij (r_j - r_i) = 0   for every agent i,

i.e. ``Omega r = 0`` for the stress matrix ``Omega = H^T diag(omega) H`` (H the incidence
matrix; ``Omega_ij = -omega_ij``, ``Omega_ii = gamma_i = sum_j omega_ij``), and
``Omega 1 = 0`` by construction. Stacking the equilibrium equations of all agents gives a
linear system ``E omega = 0`` (``E`` is ``d n x |edges|``), so the stresses are the null
space of E (computed by SVD, as in Zhao's reference code).

Zhao's conditions, checked here:

- ``Omega`` positive semidefinite with ``rank Omega = n - d - 1`` (the framework is then
  universally rigid). The null space of Omega then is exactly ``span[1 r]``. If the stress
  space is one-dimensional this is a sign choice; otherwise we maximise the smallest
  eigenvalue of ``Q^T Omega(x) Q`` over unit-norm combinations x of the basis (Q an
  orthonormal basis of the complement of ``span[1 r]``), which equals
  ``lambda_{d+2}(Omega)``: a concave maximisation over the unit ball, solved with scipy's
  SLSQP instead of an SDP solver (Zhao uses an LMI feasibility problem).
- *Affine localizability*: the leaders affinely span R^d and ``Omega_ff`` is positive
  definite. Then the followers' targets ``p_F* = -Omega_ff^{-1} Omega_fl p_L`` are the
  affine image of the nominal followers under the affine map the leaders define.

The laws (see :mod:`cplx_marl.affine.laws`, ``L_fl = Omega_fl``, ``L_ff = Omega_ff``):

- ``"feedforward"``, Zhao's single-integrator law for time-varying leader velocities,
  ``p_i' = -(1/gamma_i) sum_j omega_ij (k (p_i - p_j) - p_j')`` (with gain k; Zhao's has
  k = 1). It uses the neighbours' velocities, an algebraic loop solved in matrix form:
  ``Omega_ff v_F + Omega_fl v_L = -k (Omega_ff p_F + Omega_fl p_L)``. Tracks any leader
  motion exactly after an ``exp(-k t)`` transient; needs ``gamma_i != 0``, which holds since
  ``gamma_i = [Omega_ff]_ii > 0``.
- ``"relative"``, Zhao's law for stationary leaders, ``p_i' = -k sum_j omega_ij (p_i - p_j)``,
  i.e. ``p_F' = -k (Omega_ff p_F + Omega_fl p_L)``: converges exponentially at rate
  ``k lambda_min(Omega_ff)`` for static leaders; for moving leaders the error is bounded but
  not zero (constant leader velocity: ``e_F -> -(k Omega_ff)^{-1} X v_L``). Zhao removes it
  with integral or sign terms, not implemented here.

Equation numbers of Zhao's paper are not quoted: the journal text was not available to
check them; the laws above were checked against the reference implementation's structure
(null space of E, sign flip, ``(1/gamma_i) sum omega_ij`` with neighbour derivatives) and
by the closed-loop tests.

Stress normalisation: ``max_i gamma_i = 1`` over the followers, so a follower's own gain in
the relative law is at most k, as in the barycentric law (whose diagonal is 1).
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence

import numpy as np
from scipy.optimize import minimize

from ..errors import FormationError
from .laws import (
    MAX_CONDITION,
    LinearConstraintFormation,
    affine_rank,
    check_sizes,
    config_scale,
    leaders_span_error,
)

#: Relative tolerance for zero singular values / eigenvalues in the stress computations.
STRESS_RTOL = 1e-9


def parse_edges(edges: Iterable[Sequence[int]], n: int, what: str = "edges") -> np.ndarray:
    """Validate an undirected edge list; returns ``(E, 2)`` with ``i < j`` per row."""
    out = []
    seen: set[tuple[int, int]] = set()
    try:
        pairs = [tuple(int(x) for x in e) for e in edges]
    except (TypeError, ValueError) as exc:
        raise FormationError(f"{what}: edges must be pairs of agent indices: {exc}") from None
    for e in pairs:
        if len(e) != 2:
            raise FormationError(f"{what}: edge {e} is not a pair of agents")
        a, b = e
        for x in (a, b):
            if not 0 <= x < n:
                raise FormationError(f"{what}: edge {e}: {x} is not an agent (0..{n - 1})")
        if a == b:
            raise FormationError(f"{what}: edge {e} is a self-loop on agent {a}")
        key = (min(a, b), max(a, b))
        if key in seen:
            raise FormationError(f"{what}: edge {key} is listed twice (edges are undirected)")
        seen.add(key)
        out.append(key)
    if not out:
        raise FormationError(f"{what}: the edge set is empty")
    return np.array(out, dtype=np.intp)


def incidence(edges: np.ndarray, n: int) -> np.ndarray:
    """Incidence matrix H ``(E, n)``: row e has -1 at its first agent and +1 at its second."""
    H = np.zeros((edges.shape[0], n))
    e = np.arange(edges.shape[0])
    H[e, edges[:, 0]] = -1.0
    H[e, edges[:, 1]] = 1.0
    return H


def stress_matrix(omega: np.ndarray, edges: np.ndarray, n: int) -> np.ndarray:
    r"""``Omega = H^T diag(omega) H``: ``Omega_ij = -omega_ij``, ``Omega_ii = sum_j omega_ij``."""
    H = incidence(edges, n)
    return H.T @ (omega[:, None] * H)


def equilibrium_matrix(r: np.ndarray, edges: np.ndarray) -> np.ndarray:
    r"""The stacked equilibrium equations E ``(n d, E)``: ``E omega = vec(Omega r)``.

    Column e = (a, b) holds ``r_a - r_b`` in agent a's rows and ``r_b - r_a`` in agent b's,
    so that ``(E omega)_i = sum_j omega_ij (r_i - r_j) = (Omega r)_i``.
    """
    n, d = r.shape
    E = np.zeros((n, d, edges.shape[0]))
    a, b = edges[:, 0], edges[:, 1]
    cols = np.arange(edges.shape[0])
    E[a, :, cols] = r[a] - r[b]
    E[b, :, cols] = r[b] - r[a]
    return E.reshape(n * d, -1)


def stress_basis(r: np.ndarray, edges: np.ndarray) -> np.ndarray:
    """Orthonormal basis ``(E, q)`` of the equilibrium stresses (null space of E)."""
    E = equilibrium_matrix(r, edges)
    _, s, vt = np.linalg.svd(E, full_matrices=True)
    tol = STRESS_RTOL * max(float(s[0]) if s.size else 0.0, 1e-300) * max(E.shape)
    rank = int(np.sum(s > tol))
    return vt[rank:].T


def affine_complement(r: np.ndarray) -> np.ndarray:
    """Orthonormal basis Q ``(n, n - d - 1)`` of the complement of ``span[1 r]``."""
    n = r.shape[0]
    P = np.column_stack([np.ones(n), r])
    U, _, _ = np.linalg.svd(P, full_matrices=True)
    return U[:, P.shape[1] :]


def max_min_eigenvalue(
    Ms: np.ndarray, *, seed: int = 0, restarts: int = 1, x0: np.ndarray | None = None
) -> tuple[np.ndarray, float]:
    r"""Maximise ``lambda_min(sum_k x_k M_k)`` over unit vectors x; returns ``(x, value)``.

    The objective is concave and positively homogeneous, so over the unit ball this is a
    convex problem whose optimum (if positive) lies on the sphere. It is solved by L-BFGS on
    a smoothed objective, the soft-min ``-mu log sum_i exp(-lambda_i / mu)`` of the
    eigenvalues of ``M(y / |y|)`` with the eigenvector gradient ``v_i^T M_k v_i``, with mu
    decreasing (1e-1, 1e-2, 1e-3 of the eigenvalue spread), from a trace start, ``x0`` and a
    few random starts; the value returned is the exact smallest eigenvalue. For one matrix
    it is a sign choice.
    """
    q = Ms.shape[0]
    if q == 1:
        w = np.linalg.eigvalsh(Ms[0])
        if w[0] >= -w[-1]:
            return np.array([1.0]), float(w[0])
        return np.array([-1.0]), float(-w[-1])

    s_ = Ms.shape[1]
    flat = Ms.reshape(q, s_ * s_)

    def mat(x: np.ndarray) -> np.ndarray:
        return (x @ flat).reshape(s_, s_)

    def exact(x: np.ndarray) -> float:
        return float(np.linalg.eigvalsh(mat(x))[0])

    def smooth(y: np.ndarray, mu: float) -> tuple[float, np.ndarray]:
        ny = max(float(np.linalg.norm(y)), 1e-300)
        x = y / ny
        w, V = np.linalg.eigh(mat(x))
        z = -(w - w[0]) / mu
        p = np.exp(z)
        p /= p.sum()
        val = w[0] - mu * np.log(np.sum(np.exp(z)))
        keep = p > 1e-12
        Vk = V[:, keep]
        g = flat @ ((Vk * p[keep]) @ Vk.T).ravel()
        g = (g - x * (x @ g)) / ny
        return -val, -g

    rng = np.random.default_rng(seed)
    tr = np.trace(Ms, axis1=1, axis2=2)
    starts = [tr] if np.linalg.norm(tr) > 0 else []
    if x0 is not None:
        starts.append(np.asarray(x0, dtype=float))
    starts += [rng.normal(size=q) for _ in range(restarts)]
    best_x, best = None, -np.inf
    for y in starts:
        y = y / np.linalg.norm(y)
        for frac in (1e-1, 1e-2, 1e-3):
            w = np.linalg.eigvalsh(mat(y))
            mu = frac * max(float(w[-1] - w[0]), 1e-12)
            res = minimize(
                smooth,
                y,
                args=(mu,),
                jac=True,
                method="BFGS",
                options={"maxiter": 100, "gtol": 1e-9},
            )
            y = res.x / max(np.linalg.norm(res.x), 1e-300)
        val = exact(y)
        if val > best:
            best_x, best = y, val
    return best_x, best


class StressFormation(LinearConstraintFormation):
    r"""A nominal formation with an equilibrium stress on an undirected graph (Zhao 2018).

    Parameters
    ----------
    nominal : real array ``(n, d)``, d = 2 or 3
        Nominal configuration r, leaders first.
    edges : iterable of pairs
        Undirected edges; each follower senses all its neighbours.
    n_leaders : int
        m; the leaders must affinely span R^d.
    stress : array ``(E,)``, optional
        Edge weights omega in the order of ``edges``. If omitted, one is designed from the
        null space of the equilibrium equations (module docstring).
    require_full_rank : bool
        Require ``rank Omega = n - d - 1`` (Zhao's assumption). If False, only ``Omega``
        PSD with ``Omega_ff`` positive definite is required (enough for localizability).
    max_condition : float
        Largest accepted condition number of Omega_ff.
    label : str
        Prefix of error messages.
    design_restarts : int
        Random restarts of the stress design (besides the trace start).

    Attributes
    ----------
    omega : ndarray ``(E,)``
        The stress, normalised so that the largest follower ``gamma_i`` is 1.
    Omega, Omega_ff, Omega_fl : ndarray
        The stress matrix and its blocks.
    stress_dimension : int
        Dimension of the space of equilibrium stresses on these edges.
    lambda_d2 : float
        ``lambda_{d+2}(Omega)`` of the chosen (normalised) stress.

    Raises
    ------
    FormationError
        Invalid edges; a nominal configuration or leader set that does not affinely span
        R^d; no non-zero equilibrium stress; no PSD stress of rank n - d - 1 (the message
        lists followers with fewer than d + 1 neighbours); a given stress that is not in
        equilibrium, not PSD or of the wrong rank; Omega_ff not positive definite.
    """

    _what = "stress formation"
    _matrix_name = "Omega_ff"

    def __init__(
        self,
        nominal: np.ndarray,
        edges: Iterable[Sequence[int]],
        n_leaders: int,
        *,
        stress: np.ndarray | None = None,
        require_full_rank: bool = True,
        max_condition: float = MAX_CONDITION,
        label: str = "",
        design_restarts: int = 1,
    ) -> None:
        self.label = label
        what = label or "stress formation"
        r, n, d, m = check_sizes(nominal, n_leaders, what)
        self.r, self.n, self.m, self.n_f, self.d = r, n, m, n - m, d
        scale = config_scale(r)
        if affine_rank(r, scale) < d:
            raise FormationError(
                f"{what}: the nominal configuration does not affinely span R^{d} (all agents "
                f"{'collinear' if d == 2 else 'coplanar'}): Omega would need rank n - d - 1 "
                f"with a null space larger than span[1 r] (non-generic configuration)"
            )
        span = leaders_span_error(r, m, what)
        if span is not None:
            raise span
        self.edges = parse_edges(edges, n, what)
        self.require_full_rank = bool(require_full_rank)
        self._restarts = int(design_restarts)
        basis = stress_basis(r, self.edges)
        self.stress_dimension = int(basis.shape[1])
        if stress is None:
            omega = self._design(basis, what)
        else:
            omega = np.asarray(stress, dtype=float)
            if omega.shape != (self.edges.shape[0],) or not np.all(np.isfinite(omega)):
                raise FormationError(
                    f"{what}: stress must be finite with one weight per edge "
                    f"({self.edges.shape[0]},), got {omega.shape}"
                )
        self._check_stress(omega, what)
        gamma = np.diag(stress_matrix(omega, self.edges, n))[m:]
        omega = omega / float(np.max(gamma))
        self.omega = omega
        self.Omega = stress_matrix(omega, self.edges, n)
        self.L_f = self.Omega[m:, :].copy()
        self._check_localizable(what)
        self._factorise(max_condition)
        Q = affine_complement(r)
        self.lambda_d2 = float(np.linalg.eigvalsh(Q.T @ self.Omega @ Q)[0])

    @property
    def Omega_ff(self) -> np.ndarray:
        return self.L_ff

    @property
    def Omega_fl(self) -> np.ndarray:
        return self.L_fl

    def degrees(self) -> np.ndarray:
        """Number of neighbours of each agent."""
        return np.bincount(self.edges.ravel(), minlength=self.n)

    def _few_neighbours(self) -> str:
        deg = self.degrees()
        few = [int(i) for i in range(self.m, self.n) if deg[i] < self.d + 1]
        if not few:
            return ""
        return (
            f" Followers {few} have fewer than d + 1 = {self.d + 1} neighbours; in a "
            "generic configuration their stresses vanish"
        )

    def _design(self, basis: np.ndarray, what: str) -> np.ndarray:
        if basis.shape[1] == 0:
            raise FormationError(
                f"{what}: the edge set has no non-zero equilibrium stress (the equilibrium "
                f"equations E omega = 0 have only omega = 0): add edges." + self._few_neighbours()
            )
        Q = affine_complement(self.r)
        H = incidence(self.edges, self.n)
        HQ = H @ Q
        Ms = np.stack([HQ.T @ (b[:, None] * HQ) for b in basis.T])
        x, val = max_min_eigenvalue(Ms, restarts=self._restarts)
        scale = max(float(np.max(np.abs(np.linalg.eigvalsh(np.tensordot(x, Ms, axes=1))))), 1e-300)
        if self.require_full_rank and val <= STRESS_RTOL * scale * 1e3:
            raise FormationError(
                f"{what}: no positive semidefinite equilibrium stress of rank n - d - 1 = "
                f"{self.n - self.d - 1} on these {self.edges.shape[0]} edges (stress space of "
                f"dimension {basis.shape[1]}, best lambda_(d+2)(Omega) = {val:.3g} relative "
                f"to {scale:.3g}): the framework is not universally rigid with this graph; "
                "add edges." + self._few_neighbours()
            )
        omega = basis @ x
        if not self.require_full_rank:
            w = np.linalg.eigvalsh(stress_matrix(omega, self.edges, self.n))
            if w[0] < -STRESS_RTOL * max(abs(w[-1]), 1e-300) * 1e3:
                omega = -omega
        return omega

    def _check_stress(self, omega: np.ndarray, what: str) -> None:
        """Omega [1 r] = 0 (equilibrium), Omega PSD, and rank n - d - 1 if required."""
        n, d = self.n, self.d
        Omega = stress_matrix(omega, self.edges, n)
        size = max(float(np.max(np.abs(Omega))), 1e-300)
        scale = max(config_scale(self.r), 1e-300)
        eq = Omega @ self.r
        bad = np.flatnonzero(np.linalg.norm(eq, axis=1) > 1e-8 * size * scale)
        if bad.size:
            raise FormationError(
                f"{what}: the stress is not in equilibrium at agents {bad.tolist()}: "
                f"sum_j omega_ij (r_j - r_i) = {eq[bad[0]].round(6).tolist()} at agent "
                f"{int(bad[0])} (need Omega r = 0)"
            )
        w = np.linalg.eigvalsh(Omega)
        tol = 1e-9 * max(abs(w[-1]), 1e-300)
        if w[0] < -tol:
            raise FormationError(
                f"{what}: the stress matrix is not positive semidefinite (smallest eigenvalue "
                f"{w[0]:.3g}): Zhao's laws need Omega >= 0"
            )
        rank = int(np.sum(w > tol))
        if self.require_full_rank and rank != n - d - 1:
            raise FormationError(
                f"{what}: the stress matrix has rank {rank}, not n - d - 1 = {n - d - 1}: "
                "the framework is not universally rigid with this stress." + self._few_neighbours()
            )

    def _check_localizable(self, what: str) -> None:
        # Decided on the eigenvalues, not on whether a Cholesky factorisation happens to
        # break down: on a numerically singular Omega_ff the latter depends on the rounding
        # of the machine's LAPACK (a pivot of 1e-17 passes on one, fails on another).
        w, V = np.linalg.eigh(self.L_ff)
        if w[0] <= 1e-9 * max(abs(w[-1]), 1e-300):
            v = np.abs(V[:, 0])
            worst = [int(self.m + g) for g in np.flatnonzero(v > 0.1 * v.max())]
            raise FormationError(
                f"{what}: Omega_ff is not positive definite (smallest eigenvalue {w[0]:.3g}): "
                f"the followers {worst} are not affinely localizable by the leaders "
                "(Zhao 2018 needs Omega_ff > 0)." + self._few_neighbours()
            )

    @property
    def lambda_min_ff(self) -> float:
        """``lambda_min(Omega_ff)``: the decay rate of the relative law per unit gain."""
        return float(np.linalg.eigvalsh(self.L_ff)[0])

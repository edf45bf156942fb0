r"""Exact solver of the backward-Euler ff3 problem (eqs. (ff3)/(ff4)).

Each implicit ff3 step solves, per formation of a batch,

    min_z  1/2 z^H A z - Re(z^H b) + tau sum_j |z_j|,     A = D^{-1} + dt I,

with D = D_ff Hermitian positive definite (real symmetric for the height channel). Its
optimality conditions, with ``u = b - A z``, are

    u_j = tau z_j / |z_j|  where z_j != 0,      |u_j| <= tau  where z_j = 0.

Method
------
Semismooth Newton on the prox fixed point ``z = S_{gamma tau}(z + gamma u)`` (S the group
soft-thresholding). With ``w = z + gamma u``, the active set is ``{|w_j| > gamma tau}``; off
it the step sets ``z_j = 0`` *exactly* (so followers on their sliding manifold stay there to
rounding), on it the derivative of S linearises ``u_j ~ tau w^_j + K_j z_j`` with the real
2x2 curvature ``K_j = tau / (|w_j| - gamma tau) (I - w^_j w^_j^T)`` (|z| is only real-linear,
so complex entries are handled as real pairs; for real entries K_j = 0 and the method is a
primal-dual active-set method). The Newton system on the active set,
``(A_AA + K) z_A = b_A - tau w^_A``, is

- dense and solved in batch (``numpy.linalg.solve``) for small formations, and
- for sparse formations, where A is dense but D is not, rewritten with ``y = D^{-1} z``:
  ``(D + E_A (dt I + K)^{-1} E_A^T) y = E_A (dt I + K)^{-1} (b_A - tau w^_A)``, a sparse
  symmetric positive definite system with the pattern of D, factorised by
  ``scipy.sparse.linalg.splu`` (minimum degree on A^T + A, no pivoting); then
  ``z_A = (dt I + K)^{-1} (b_A - tau w^_A - y_A)`` and ``u = b - y - dt z``.

Every answer is checked against the optimality conditions above with an independent
product ``A z`` (:func:`optimality_violation`). Formations that Newton does not settle (or
settles outside the tolerance) are finished by FISTA (:func:`fista`), warm-started from the
best Newton iterate, so the solver is never wrong when Newton misbehaves.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from functools import cached_property

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla

#: Relative violation of the optimality conditions accepted as solved (units of tau).
ACCEPT = 1e-10

#: Newton step sizes gamma, in units of 1/mu (mu the smallest eigenvalue of A), tried in turn.
#: Measured on ring and paper formations: 0.3 needs the fewest iterations, gamma <= 0.1 cycles
#: often, larger gamma cycles less but needs more iterations; the retries catch the cycles.
GAMMAS = (0.3, 1.0, 3.0)


# ---------------------------------------------------------------------------- helpers
def soft_threshold(x: np.ndarray, tau: float | np.ndarray) -> np.ndarray:
    """Group soft-thresholding per entry: the prox of ``tau |x|`` (complex or real entries)."""
    a = np.abs(x)
    scale = np.maximum(1.0 - tau / np.where(a > 0, a, 1.0), 0.0)
    return x * scale


def _as_pairs(z: np.ndarray) -> np.ndarray:
    """Complex ``(..., n)`` -> real ``(..., n, 2)``; real ``(..., n)`` -> ``(..., n, 1)``."""
    if np.iscomplexobj(z):
        return np.stack([z.real, z.imag], axis=-1)
    return z[..., None]


def _from_pairs(x: np.ndarray) -> np.ndarray:
    return x[..., 0] + 1j * x[..., 1] if x.shape[-1] == 2 else x[..., 0]


def _real_form_dense(A: np.ndarray) -> np.ndarray:
    """The real ``(n c, n c)`` matrix of ``z -> A z`` on interleaved (Re, Im) pairs."""
    if not np.iscomplexobj(A):
        return np.asarray(A, dtype=float)
    n = A.shape[0]
    R = np.empty((n, 2, n, 2))
    R[:, 0, :, 0] = A.real
    R[:, 0, :, 1] = -A.imag
    R[:, 1, :, 0] = A.imag
    R[:, 1, :, 1] = A.real
    return R.reshape(2 * n, 2 * n)


def _real_form_sparse(C: sp.spmatrix, c: int) -> sp.csc_matrix:
    """Sparse analogue of :func:`_real_form_dense`, with every diagonal 2x2 block stored.

    The diagonal blocks are kept (explicit zeros included) so the Newton curvature can be
    added in place: the pattern, and with it the fill-reducing ordering, never changes.
    """
    C = sp.coo_matrix(C)
    n = C.shape[0]
    d = np.arange(n)
    if c == 1:
        rows, cols = np.r_[C.row, d], np.r_[C.col, d]
        vals = np.r_[C.data.real, np.zeros(n)]
    else:
        r, k, v = C.row, C.col, C.data
        rows = np.concatenate([2 * r, 2 * r, 2 * r + 1, 2 * r + 1, 2 * d, 2 * d + 1])
        cols = np.concatenate([2 * k, 2 * k + 1, 2 * k, 2 * k + 1, 2 * d + 1, 2 * d])
        vals = np.concatenate([v.real, -v.imag, v.imag, v.real, np.zeros(2 * n)])
    return sp.csc_matrix((vals, (rows, cols)), shape=(c * n, c * n))


def _curvature(w: np.ndarray, active: np.ndarray, tau: float, gamma: float):
    """Unit directions w^ (pairs) and the 2x2 (or 1x1) blocks K_j on the active set."""
    wp = _as_pairs(w)
    aw = np.abs(w)
    safe = np.where(active, aw, 1.0)
    wh = np.where(active[..., None], wp / safe[..., None], 0.0)
    kap = np.where(active, tau / np.maximum(safe - gamma * tau, 1e-300), 0.0)
    c = wp.shape[-1]
    K = kap[..., None, None] * (np.eye(c) - wh[..., :, None] * wh[..., None, :])
    return wh, K


# ---------------------------------------------------------------------------- operator
@dataclass
class ProxOperator:
    r"""The operator ``A = D^{-1} + dt I`` of the backward-Euler ff3 problem.

    Parameters
    ----------
    D : ndarray or sparse matrix, shape ``(n, n)``
        D_ff, Hermitian (complex channel) or symmetric (real channel) positive definite.
    dt : float
        The time step.
    solve_D : callable, optional
        ``x -> D^{-1} x`` over the last axis of ``x``; for a formation, ``W^{-1} W^{-H} x``
        through the LU of W_ff (better conditioned than a factorisation of D). Built from D
        when omitted.
    """

    D: np.ndarray | sp.spmatrix
    dt: float
    solve_D: Callable[[np.ndarray], np.ndarray] | None = None
    sparse: bool = field(init=False)

    def __post_init__(self) -> None:
        self.sparse = sp.issparse(self.D)
        self.n = self.D.shape[0]
        self.complex = bool(np.iscomplexobj(self.D.data if self.sparse else self.D))
        self.c = 2 if self.complex else 1
        if self.solve_D is None:
            if self.sparse:
                lu = spla.splu(sp.csc_matrix(self.D))
                self.solve_D = lambda x: _batched(lu.solve, x)
            else:
                Dinv = np.linalg.inv(self.D)
                self.solve_D = lambda x: x @ Dinv.T

    @cached_property
    def A(self) -> np.ndarray:
        """Dense A (only formed for dense D)."""
        eye = np.eye(self.n, dtype=complex if self.complex else float)
        A = self.solve_D(eye).T + self.dt * eye
        return 0.5 * (A + A.conj().T)

    @cached_property
    def A_real(self) -> np.ndarray:
        return _real_form_dense(self.A)

    @cached_property
    def D_real(self) -> sp.csc_matrix:
        return _real_form_sparse(self.D, self.c)

    @cached_property
    def _diag_slots(self) -> np.ndarray:
        """Data positions of the diagonal c x c blocks of D_real, shape ``(n, c, c)``."""
        R = self.D_real
        n, c = self.n, self.c
        marker = sp.csc_matrix((np.arange(1, R.nnz + 1, dtype=float), R.indices, R.indptr))
        rows = (c * np.arange(n))[:, None, None] + np.arange(c)[None, :, None]
        cols = (c * np.arange(n))[:, None, None] + np.arange(c)[None, None, :]
        rows, cols = np.broadcast_arrays(rows, cols)
        return np.asarray(marker[rows.ravel(), cols.ravel()]).astype(int).reshape(n, c, c) - 1

    @cached_property
    def bounds(self) -> tuple[float, float]:
        """(mu, L): smallest and largest eigenvalues of A (5 % margins when estimated)."""
        if not self.sparse:
            lam = np.linalg.eigvalsh(self.A)
            return float(lam[0]), float(lam[-1])
        n = self.n
        dtype = self.D.dtype
        Dop = spla.LinearOperator((n, n), matvec=lambda x: self.D @ x, dtype=dtype)
        Dinv = spla.LinearOperator((n, n), matvec=self.solve_D, dtype=dtype)
        lam_max = float(np.real(spla.eigsh(Dop, k=1, return_eigenvectors=False, tol=1e-3)[0]))
        inv_max = float(np.real(spla.eigsh(Dinv, k=1, return_eigenvectors=False, tol=1e-3)[0]))
        # eigsh at tol 1e-3 may be off a little: a smaller mu / larger L only slows FISTA.
        return 0.95 / lam_max + self.dt, 1.05 * inv_max + self.dt

    def apply(self, z: np.ndarray) -> np.ndarray:
        """``A z`` over the last axis, independently of any Newton factorisation."""
        if not self.sparse:
            return z @ self.A.T
        return self.solve_D(z) + self.dt * z


def _batched(solve: Callable[[np.ndarray], np.ndarray], x: np.ndarray) -> np.ndarray:
    flat = x.reshape(-1, x.shape[-1]).T
    return np.ascontiguousarray(solve(np.ascontiguousarray(flat)).T).reshape(x.shape)


# ---------------------------------------------------------------------------- checks
def optimality_violation(op: ProxOperator, b: np.ndarray, tau: float, z: np.ndarray):
    r"""Largest violation of the optimality conditions per formation, in units of tau.

    With ``u = b - A z``: ``(|u_j| - tau)_+`` where ``z_j = 0`` and ``|u_j - tau z_j/|z_j||``
    elsewhere, divided by tau (by ``max |b|`` when tau = 0). Non-finite z gives inf.
    """
    u = b - op.apply(z)
    return _violation(u, z, b, tau)


def _violation(u: np.ndarray, z: np.ndarray, b: np.ndarray, tau: float) -> np.ndarray:
    az = np.abs(z)
    nz = az > 0
    on = np.abs(u - tau * np.where(nz, z / np.where(nz, az, 1.0), 0.0))
    off = np.maximum(np.abs(u) - tau, 0.0)
    v = np.max(np.where(nz, on, off), axis=-1)
    denom = tau if tau > 0 else np.maximum(np.max(np.abs(b), axis=-1), 1e-300)
    v = v / denom
    return np.where(np.all(np.isfinite(z), axis=-1), v, np.inf)


# ---------------------------------------------------------------------------- FISTA
def fista(
    op: ProxOperator,
    b: np.ndarray,
    tau: float,
    z0: np.ndarray | None = None,
    *,
    tol: float = 1e-13,
    max_iter: int = 20_000,
) -> tuple[np.ndarray, int]:
    r"""Accelerated proximal gradient with the strongly convex momentum (the reference).

    Stops when no entry moves by more than ``tol * max |b|``; ``sqrt(L / mu)`` iterations
    per digit, each one product with A (dense) or two triangular solves (sparse). Returns
    ``(z, iterations)``; zeros are exact (soft-thresholding).
    """
    mu, L = op.bounds
    step = 1.0 / L
    momentum = (np.sqrt(L) - np.sqrt(mu)) / (np.sqrt(L) + np.sqrt(mu))
    scale = max(float(np.max(np.abs(b), initial=0.0)), 1e-300)
    z = np.zeros_like(b) if z0 is None else np.array(z0, dtype=b.dtype)
    y = z
    it = 0
    for it in range(1, max_iter + 1):  # noqa: B007 (it is reported after the loop)
        z_new = soft_threshold(y - step * (op.apply(y) - b), step * tau)
        delta = float(np.max(np.abs(z_new - z), initial=0.0))
        y = z_new + momentum * (z_new - z)
        z = z_new
        if delta <= tol * scale:
            break
    return z, it


# ---------------------------------------------------------------------------- Newton
def _dual_start(z: np.ndarray, u: np.ndarray, tau: float) -> np.ndarray:
    """The dual start consistent with the support of z: ``tau z^`` on it, ``u`` clipped off it.

    Then the first active set is the support of z itself (a warm start keeps the previous
    step's support rather than ``{|b_j - [A z]_j| > tau}``, which is far larger; measured).
    A formation with z = 0 (a cold start) keeps ``u = b``: its first active set is
    ``{|b_j| > tau}``.
    """
    az = np.abs(z)
    nz = az > 0
    cold = ~np.any(nz, axis=-1, keepdims=True)
    au = np.abs(u)
    clipped = u * np.minimum(1.0, tau / np.where(au > 0, au, 1.0))
    return np.where(nz, tau * z / np.where(nz, az, 1.0), np.where(cold, u, clipped))


def _newton_dense(op, b, tau, z, gamma, max_iter, accept):
    """Batched semismooth Newton with the dense A; ``b, z`` of shape ``(B, n)``.

    Returns (z, violation per formation, iterations). Formations leave the batch as soon as
    their (exact, since A is explicit) violation is below ``accept``.
    """
    n, c = op.n, op.c
    nc = n * c
    A, Ar = op.A, op.A_real
    z = z.copy()
    r = b - z @ A.T
    viol = _violation(r, z, b, tau)
    u = _dual_start(z, r, tau)
    todo = np.flatnonzero(~(viol <= accept))
    idx, diag = np.arange(n), np.arange(nc)
    it = 0
    while todo.size and it < max_iter:
        it += 1
        bt = b[todo]
        w = z[todo] + gamma * u[todo]
        act = np.abs(w) > gamma * tau
        wh, K = _curvature(w, act, tau, gamma)
        m = todo.size
        H = np.broadcast_to(Ar, (m, nc, nc)).copy()
        H.reshape(m, n, c, n, c)[:, idx, :, idx, :] += np.moveaxis(K, 1, 0)
        # off the active set z_j = 0: identity rows and columns decouple those unknowns
        keep = np.repeat(act, c, axis=-1)
        H *= keep[:, :, None] & keep[:, None, :]
        H[:, diag, diag] += ~keep
        rhs = np.where(act[..., None], _as_pairs(bt) - tau * wh, 0.0).reshape(m, nc)
        try:
            x = np.linalg.solve(H, rhs[..., None])[..., 0]
        except np.linalg.LinAlgError:
            break  # H is SPD in exact arithmetic; if rounding says otherwise, FISTA takes over
        zn = np.where(act, _from_pairs(x.reshape(m, n, c)), 0.0)
        if not np.iscomplexobj(b):
            zn = zn.real
        un = bt - zn @ A.T
        vn = _violation(un, zn, bt, tau)
        better = ~(vn > viol[todo])  # keep the best iterate for a FISTA warm start
        sel = todo[better]
        z[sel], u[sel], viol[sel] = zn[better], un[better], vn[better]
        # continue from the new iterate even when it is worse: Newton is not monotone
        z[todo[~better]], u[todo[~better]] = zn[~better], un[~better]
        todo = todo[~(vn <= accept)]
    viol = optimality_violation(op, b, tau, z)
    return z, viol, it


def _newton_sparse(op, b, tau, z, gamma, max_iter, accept):
    """Semismooth Newton for one formation with sparse D, through ``y = D^{-1} z``.

    Returns (z, violation, iterations, factorisations).
    """
    n, c, dt = op.n, op.c, op.dt
    R, slots = op.D_real, op._diag_slots
    r = b - op.apply(z)
    best_z, best_v = z, float(_violation(r, z, b, tau))
    u = _dual_start(z, r, tau)
    it = 0
    while best_v > accept and it < max_iter:
        it += 1
        w = z + gamma * u
        act = np.abs(w) > gamma * tau
        wh, K = _curvature(w, act, tau, gamma)
        G = np.linalg.inv(dt * np.eye(c) + K) * act[:, None, None]  # (dt I + K)^{-1} on A
        data = R.data.copy()
        np.add.at(data, slots, G)
        N = sp.csc_matrix((data, R.indices, R.indptr), shape=R.shape)
        r = np.where(act[:, None], _as_pairs(b) - tau * wh, 0.0)
        rhs = np.einsum("nij,nj->ni", G, r)
        try:
            # D + E_A G E_A^T is symmetric positive definite: no pivoting is needed
            lu = spla.splu(
                N,
                permc_spec="MMD_AT_PLUS_A",
                diag_pivot_thresh=0.0,
                options={"SymmetricMode": True},
            )
            y = lu.solve(rhs.ravel()).reshape(n, c)
        except RuntimeError:
            break
        zp = np.einsum("nij,nj->ni", G, r - y)
        zn = np.where(act, _from_pairs(zp), 0.0)
        if not op.complex:
            zn = zn.real
        un = b - _from_pairs(y) - dt * zn
        if _violation(un, zn, b, tau) <= accept:
            # confirm with an independent product A z before accepting
            un = b - op.apply(zn)
        v = float(_violation(un, zn, b, tau))
        if v <= best_v:
            best_z, best_v = zn, v
        z, u = zn, un
    return best_z, best_v, it, it


# ---------------------------------------------------------------------------- driver
@dataclass(frozen=True)
class ProxSolution:
    """Result of :func:`solve_prox`: the minimiser and what it cost."""

    z: np.ndarray
    newton_iterations: int  # summed over the starts, largest over the batch
    factorizations: int  # sparse factorisations (0 on the dense path)
    fista_iterations: int  # of the fallback, 0 when Newton settled every formation
    fallbacks: int  # formations finished by FISTA
    violation: float  # largest verified optimality violation over the batch (units of tau)


def solve_prox(
    op: ProxOperator,
    b: np.ndarray,
    tau: float,
    z0: np.ndarray | None = None,
    *,
    tol: float = 1e-13,
    max_iter: int = 20_000,
    newton_iter: int | None = None,
    accept: float = ACCEPT,
) -> ProxSolution:
    r"""Minimise ``1/2 z^H A z - Re(z^H b) + tau sum_j |z_j|`` over the last axis of ``b``.

    Semismooth Newton (module docstring) from ``z0`` if given, then from 0 with each step
    size of :data:`GAMMAS` for the formations still unsolved (a start that cycles is given up
    after ``newton_iter`` iterations), then FISTA from the best Newton iterate for whatever
    is left, to ``tol`` within ``max_iter`` iterations. Every result is
    verified by :func:`optimality_violation`; ``violation`` reports the worst one.

    Parameters
    ----------
    op : ProxOperator
    b : array ``(..., n)``, complex for complex D, real for real D
    tau : float, ``>= 0`` (``dt * alpha_2`` in eq. (ff3))
    z0 : array like ``b``, optional; a warm start
    tol, max_iter : FISTA fallback controls (as the reference solver)
    newton_iter : Newton iterations per start before giving up on it; default 25 dense (a
        restart is cheap), 60 sparse (25 iterations were measured at n = 10,000)
    accept : largest accepted violation of the optimality conditions, in units of tau
    """
    if not np.all(np.isfinite(b)):
        raise ValueError("the backward-Euler ff3 problem has a b that is not finite")
    if newton_iter is None:
        newton_iter = 60 if op.sparse else 25
    shape = b.shape
    bb = b.reshape(-1, op.n)
    nb = bb.shape[0]
    zero = np.zeros_like(bb)
    starts = [(g, zero) for g in GAMMAS]
    if z0 is not None:
        starts.insert(0, (GAMMAS[0], np.asarray(z0, dtype=bb.dtype).reshape(nb, op.n)))
    z = np.zeros_like(bb)
    viol = np.full(nb, np.inf)
    its = np.zeros(nb, dtype=int)
    facts = 0
    for g, start in starts:
        todo = np.flatnonzero(~(viol <= accept))
        if not todo.size:
            break
        gamma = g / op.bounds[0]
        if op.sparse:
            for k in todo:
                zk, vk, ik, fk = _newton_sparse(
                    op, bb[k], tau, start[k], gamma, newton_iter, accept
                )
                its[k] += ik
                facts += fk
                if vk < viol[k]:
                    z[k], viol[k] = zk, vk
        else:
            zk, vk, ik = _newton_dense(op, bb[todo], tau, start[todo], gamma, newton_iter, accept)
            its[todo] += ik
            better = ~(vk >= viol[todo])
            z[todo[better]], viol[todo[better]] = zk[better], vk[better]
    failed = np.flatnonzero(~(viol <= accept))
    f_its = 0
    if failed.size:
        zf = np.where(np.isfinite(viol[failed])[:, None], z[failed], 0.0)
        # FISTA's own stop (no entry moves by tol |b|) can fire at once from a good Newton
        # iterate; keep tightening it until the optimality check passes or the budget ends.
        tol_f = tol
        while f_its < max_iter:
            zf, n_it = fista(op, bb[failed], tau, zf, tol=tol_f, max_iter=max_iter - f_its)
            f_its += n_it
            vf = optimality_violation(op, bb[failed], tau, zf)
            if np.all(vf <= accept) or tol_f < 1e-20:
                break
            tol_f *= 1e-2
        z[failed] = zf
        viol[failed] = optimality_violation(op, bb[failed], tau, zf)
    return ProxSolution(
        z.reshape(shape),
        int(its.max(initial=0)),
        facts,
        f_its,
        int(failed.size),
        float(np.max(viol, initial=0.0)),
    )

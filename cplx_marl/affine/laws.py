r"""Shared machinery of the real-Laplacian follower laws: one linear constraint, two laws.

Both real-Laplacian families the paper compares against (Section "dis") describe the target
formation by a real linear constraint on the followers,

    L_f p = L_fl p_L + L_ff p_F = 0,   L_f [1  r] = 0,

with the same real weights acting on every coordinate:

=============================  =====================  =======================
family                         L_fl                   L_ff
=============================  =====================  =======================
barycentric (Han et al. 2017)  -A_fl                  I - A_ff
stress (Zhao 2018)             Omega_fl               Omega_ff
=============================  =====================  =======================

Row ``i`` of ``L_f p`` is follower ``i``'s local residual ``eps_i = sum_j c_ij (p_i - p_j)``
(``c_ij = a_ij`` or ``omega_ij``), which it measures from relative positions. Because
``L_f 1 = 0`` and ``L_f r = 0``, any affine image ``A r + b`` of the nominal configuration
satisfies the constraint, so the targets ``p_F* = -L_ff^{-1} L_fl p_L`` follow the leaders
under every affine maneuver (translation, rotation, scaling, shear).

Laws (single integrators ``p_i' = v_i``), both with gain ``k > 0``:

- ``"feedforward"`` (neighbour velocities): ``L_ff v_F + L_fl v_L = -k L_f p``. Per agent
  this is ``v_i = sum_j c_ij (v_j - k (p_i - p_j)) / sum_j c_ij``: for the barycentric
  family ``v_i = sum_j a_ij v_j - k (p_i - sum_j a_ij p_j)``; for the stress family Zhao's
  ``v_i = -(1/gamma_i) sum_j omega_ij (k (p_i - p_j) - v_j)``, ``gamma_i = sum_j omega_ij``.
  Follower-follower edges make it an algebraic loop, solved in matrix form as ff2 is.
  In closed loop ``d/dt (L_f p) = -k L_f p`` whatever the leaders do, so the follower
  error ``e_F = p_F - p_F*`` decays as ``exp(-k t)`` exactly (the analogue of Theorem "3ll").
- ``"relative"`` (relative positions only, no messages): ``v_F = -k L_f p``. For static
  leaders ``e_F' = -k L_ff e_F``: exponential convergence iff ``-L_ff`` is Hurwitz (always
  for a positive definite Omega_ff; for barycentric weights it must be checked, and an
  acyclic follower graph gives ``eig(I - A_ff) = {1}``). For moving leaders the error is
  only bounded: ``e_F' = -k L_ff e_F - X v_L`` with ``X = -L_ff^{-1} L_fl``, so for a
  constant leader velocity it settles at ``-(k L_ff)^{-1} X v_L`` (not zero).

Steppers: ``"exact"`` and ``"euler"``. The exact feed-forward step is
``L_f p(t+dt) = exp(-k dt) L_f p(t)`` (as :func:`cplx_marl.dynamics.ff1_exact_step`). The
exact relative step is the exact flow for leaders that move at constant velocity over the
step: ``e(t+dt) = E e(t) - G X (p_L(t+dt) - p_L(t)) / dt`` with ``E = expm(-k dt L_ff)`` and
``G = (k L_ff)^{-1} (I - E)`` (by the stored factorisation).

Positions are real arrays ``(..., n, d)``, ``d`` in {2, 3}, leaders first, batch axes first.
"""

from __future__ import annotations

from functools import cached_property

import numpy as np
import scipy.linalg as sla

from ..errors import FormationError
from ..graph import as_index

#: Follower laws of the real-Laplacian families.
AFFINE_LAWS = ("feedforward", "relative")
#: Steppers of :class:`AffineFollowerController`.
AFFINE_INTEGRATORS = ("exact", "euler")
#: Bandwidth (fastest linear mode, 1/s) to which the relative-position laws' gains are
#: normalised when they are compared with the complex Laplacian: k = BANDWIDTH / max|eig|.
BANDWIDTH = 10.0
#: Gain of the velocity-feed-forward laws in those comparisons (alpha_1 of eq. ff1).
K_FF = 2.0
#: Default largest accepted condition number of L_ff.
MAX_CONDITION = 1e10
#: Relative tolerance for affine (in)dependence tests, scaled by the configuration size.
AFFINE_RTOL = 1e-9


def check_nominal(nominal: np.ndarray, what: str) -> np.ndarray:
    """Validate a real nominal configuration ``(n, d)`` with ``d`` in {2, 3}."""
    r = np.asarray(nominal)
    if np.iscomplexobj(r):
        raise FormationError(f"{what}: nominal positions must be real (n, d) arrays, got complex")
    if r.ndim != 2 or r.shape[1] not in (2, 3):
        raise FormationError(
            f"{what}: nominal positions must have shape (n, 2) or (n, 3), got {r.shape}"
        )
    r = r.astype(float)
    if not np.all(np.isfinite(r)):
        bad = int(np.argwhere(~np.isfinite(r))[0][0])
        raise FormationError(f"{what}: nominal position of agent {bad} is not finite ({r[bad]})")
    return r


def check_sizes(
    nominal: np.ndarray, n_leaders: object, what: str
) -> tuple[np.ndarray, int, int, int]:
    """Validated ``(r, n, d, m)`` of a real nominal configuration and its leader count."""
    r = check_nominal(nominal, what)
    n, d = r.shape
    m = as_index(n_leaders, f"{what}: n_leaders")
    if m < 1 or m >= n:
        raise FormationError(f"{what}: need 1 <= n_leaders < n, got n_leaders={m}, n={n}")
    return r, n, d, m


def affine_rank(points: np.ndarray, scale: float) -> int:
    """Dimension of the affine hull of ``points`` ``(k, d)`` (rank of ``[1 P]`` minus one)."""
    if points.shape[0] == 0:
        return -1
    diff = points[1:] - points[0]
    if diff.shape[0] == 0:
        return 0
    sv = np.linalg.svd(diff, compute_uv=False)
    return int(np.sum(sv > AFFINE_RTOL * max(scale, 1e-300)))


def config_scale(r: np.ndarray) -> float:
    """Size of a configuration: largest distance from its centroid."""
    return float(np.max(np.linalg.norm(r - r.mean(axis=0), axis=1)))


def leaders_span_error(r: np.ndarray, m: int, what: str) -> FormationError | None:
    r"""The error to raise if the leaders do not affinely span R^d, else None.

    With real weights each coordinate is constrained separately, so a direction ``u`` normal
    to the leaders' affine hull satisfies ``u^T p_L = c 1`` and hence ``u^T p_F* = c 1``
    (``L_f 1 = 0``): the followers' targets stay in the leaders' hull. A nominal
    configuration whose followers leave that hull therefore admits no invertible L_ff.
    """
    n, d = r.shape
    scale = config_scale(r)
    k = affine_rank(r[:m], scale)
    if k >= d:
        return None
    hull = {0: "coincide", 1: "are collinear", 2: "are coplanar"}[k]
    span = "a point" if k == 0 else ("a line" if k == 1 else "a plane")
    if m < d + 1:
        cause = f"{m} leaders span at most {'a line' if m == 2 else 'a plane'} in R^{d}"
    else:
        cause = f"the leaders 0..{m - 1} {hull}"
    # Followers off the leaders' affine hull make the shape unreachable for any real weights.
    P = r[:m]
    base = P[0]
    if k >= 1:
        _, _, vt = np.linalg.svd(P[1:] - base)
        basis = vt[:k]
        off = r[m:] - base
        resid = off - (off @ basis.T) @ basis
    else:
        resid = r[m:] - base
    dist = np.linalg.norm(resid, axis=1)
    outside = [int(m + g) for g in np.flatnonzero(dist > AFFINE_RTOL * max(scale, 1e-300))]
    msg = (
        f"{what}: {cause}, so they do not affinely span R^{d} (Zhao 2018, affine "
        f"localizability needs leaders that affinely span R^d)."
    )
    if outside:
        where = "point" if k == 0 else span.split(" ", 1)[1]
        msg += (
            f" Followers {outside} lie off the leaders' {where}: with real weights the "
            "followers' targets stay in the leaders' affine hull, so no barycentric or "
            "stress constraint can hold this nominal shape (the complex Laplacian can)"
        )
    return FormationError(msg)


def _lu_solve(lu, rhs: np.ndarray, n_f: int, trans: int = 0) -> np.ndarray:
    """Solve over the agent axis (second-last) of ``rhs`` ``(..., n_f, d)``."""
    rhs = np.asarray(rhs, dtype=float)
    moved = np.moveaxis(rhs, -2, 0)
    flat = moved.reshape(n_f, -1)
    out = sla.lu_solve(lu, flat, trans=trans, check_finite=False)
    return np.moveaxis(out.reshape(moved.shape), 0, -2)


class LinearConstraintFormation:
    """Base of :class:`BarycentricFormation` and :class:`StressFormation` (see module doc).

    Subclasses set ``self.r, self.n, self.m, self.n_f, self.d`` and the dense ``L_f``
    ``(n_f, n)``, then call :meth:`_factorise`.
    """

    r: np.ndarray
    n: int
    m: int
    n_f: int
    d: int
    L_f: np.ndarray
    label: str = ""
    _what = "formation"

    def _error(self, message: str) -> FormationError:
        return FormationError(f"{self.label}: {message}" if self.label else message)

    @property
    def L_fl(self) -> np.ndarray:
        return self.L_f[:, : self.m]

    @property
    def L_ff(self) -> np.ndarray:
        return self.L_f[:, self.m :]

    def _factorise(self, max_condition: float) -> None:
        """LU of L_ff once; reject singular or ill-conditioned L_ff naming the followers."""
        sv = sla.svdvals(self.L_ff)
        smin, smax = float(sv[-1]), float(sv[0])
        cond = smax / smin if smin > 0 else float("inf")
        self.smallest_singular_value = smin
        self.condition_number = cond
        if not np.isfinite(cond) or cond > max_condition:
            _, _, vh = np.linalg.svd(self.L_ff)
            null = np.abs(vh[-1])
            worst = [int(self.m + g) for g in np.flatnonzero(null > 0.1 * null.max())]
            raise self._error(
                f"{self._matrix_name} is singular or ill-conditioned (smallest singular value "
                f"{smin:.3g}, condition number {cond:.3g} > {max_condition:.3g}): the "
                f"followers {worst} are not determined by the leaders (not localizable)"
            )
        self._lu = sla.lu_factor(self.L_ff, check_finite=False)

    _matrix_name = "L_ff"

    # ---------------------------------------------------------------- algebra
    def solve_ff(self, rhs: np.ndarray) -> np.ndarray:
        """``L_ff^{-1} rhs`` over the agent axis of ``(..., n_f, d)``, by the stored LU."""
        return _lu_solve(self._lu, rhs, self.n_f)

    def check_positions(self, p: np.ndarray, name: str = "p") -> np.ndarray:
        """Validate a real ``(..., n, d)`` state array; returns it as float."""
        p = np.asarray(p)
        if np.iscomplexobj(p) or p.ndim < 2 or p.shape[-2:] != (self.n, self.d):
            raise FormationError(
                f"{name} must be real with shape (..., {self.n}, {self.d}), "
                f"got {p.shape} of {p.dtype}"
            )
        if not np.all(np.isfinite(p)):
            bad = np.argwhere(~np.isfinite(p))[0]
            raise FormationError(f"{name} is not finite at index {tuple(int(b) for b in bad)}")
        return p.astype(float, copy=False)

    def residual(self, p: np.ndarray) -> np.ndarray:
        """``eps_F = L_f p``, shape ``(..., n_f, d)``: each follower's local residual."""
        return self.L_f @ p

    def follower_targets(self, p_L: np.ndarray) -> np.ndarray:
        r"""Follower targets implied by the leaders, ``p_F* = -L_ff^{-1} L_fl p_L``."""
        p_L = np.asarray(p_L, dtype=float)
        if p_L.ndim < 2 or p_L.shape[-2:] != (self.m, self.d):
            raise FormationError(f"p_L must have shape (..., {self.m}, {self.d}), got {p_L.shape}")
        return -self.solve_ff(self.L_fl @ p_L)

    def full_positions(self, p_L: np.ndarray) -> np.ndarray:
        """Leaders and their implied followers: ``(..., m, d) -> (..., n, d)``."""
        return np.concatenate([p_L, self.follower_targets(p_L)], axis=-2)

    def follower_error(self, p: np.ndarray) -> np.ndarray:
        """``e_F = p_F - p_F*(p_L) = L_ff^{-1} L_f p``, shape ``(..., n_f, d)``."""
        return self.solve_ff(self.residual(p))

    @cached_property
    def follower_map(self) -> np.ndarray:
        """``X = -L_ff^{-1} L_fl`` ``(n_f, m)``: ``p_F* = X p_L`` (the same on every axis)."""
        return -sla.lu_solve(self._lu, self.L_fl, check_finite=False)

    @cached_property
    def xi(self) -> float:
        """``max |X_ij|``, the leader-error amplification (compare Formation.xi)."""
        return float(np.max(np.abs(self.follower_map)))

    @cached_property
    def row_norms(self) -> np.ndarray:
        r"""``sqrt(sum_j c_ij^2)`` per follower: the gain from measurement noise to eps_i."""
        L = self.L_f.copy()
        L[np.arange(self.n_f), self.m + np.arange(self.n_f)] = 0.0
        return np.linalg.norm(L, axis=1)

    @cached_property
    def L_ff_eigenvalues(self) -> np.ndarray:
        """Eigenvalues of L_ff (complex in general for barycentric weights), by real part."""
        ev = np.linalg.eigvals(self.L_ff)
        return ev[np.argsort(ev.real)]

    @property
    def relative_law_stable(self) -> bool:
        """Whether ``-L_ff`` is Hurwitz, i.e. the relative law converges for static leaders."""
        return bool(self.L_ff_eigenvalues[0].real > 0)

    @cached_property
    def sensing_pairs(self) -> list[tuple[int, int]]:
        """Directed sensing links ``(i, j)``: follower i measures ``p_j - p_i``."""
        L = self.L_f
        out = []
        for g in range(self.n_f):
            i = self.m + g
            for j in np.flatnonzero(L[g] != 0):
                if int(j) != i:
                    out.append((i, int(j)))
        return out


class AffineFollowerController:
    """A real-Laplacian follower law with its stepper (mirrors ``simulate.FollowerController``).

    Parameters
    ----------
    formation : BarycentricFormation or StressFormation
    law : {"feedforward", "relative"}
        See the module docstring.
    gain : float
        k > 0.
    integrator : {"exact", "euler"}

    Raises
    ------
    FormationError
        Unknown law or integrator, a non-positive gain, or the relative law on a formation
        whose ``-L_ff`` is not Hurwitz (the law would diverge; the message gives the
        eigenvalue).
    """

    def __init__(
        self, formation: LinearConstraintFormation, law: str, gain: float, integrator: str = "exact"
    ) -> None:
        if law not in AFFINE_LAWS:
            raise FormationError(
                f"unknown follower law {law!r}; choose one of {', '.join(AFFINE_LAWS)}"
            )
        if integrator not in AFFINE_INTEGRATORS:
            raise FormationError(
                f"unknown integrator {integrator!r}; choose one of {', '.join(AFFINE_INTEGRATORS)}"
            )
        k = float(gain)
        if not (np.isfinite(k) and k > 0):
            raise FormationError(f"bad gain {gain!r} for the {law} law: need a finite k > 0")
        if law == "relative" and not formation.relative_law_stable:
            lam = formation.L_ff_eigenvalues[0]
            raise formation._error(
                f"the relative-position law p_F' = -k L_f p diverges: {formation._matrix_name} "
                f"has an eigenvalue {lam:.4g} with non-positive real part; use the "
                "feed-forward law or another graph"
            )
        self.formation = formation
        self.law = law
        self.gain = k
        self.integrator = integrator
        self._cache: dict[float, tuple[np.ndarray, np.ndarray]] = {}

    def velocity(self, p: np.ndarray, v_L: np.ndarray, eta: np.ndarray | None = None) -> np.ndarray:
        """Follower velocities ``(..., n_f, d)``; ``eta`` is noise on the residuals eps_F."""
        F = self.formation
        eps = F.residual(p)
        if eta is not None:
            eps = eps + eta
        if self.law == "relative":
            return -self.gain * eps
        return F.solve_ff(-(F.L_fl @ v_L) - self.gain * eps)

    def _matrices(self, dt: float) -> tuple[np.ndarray, np.ndarray]:
        """``E = expm(-k dt L_ff)`` and ``L_ff^{-1} (I - E)`` for the exact relative step."""
        if dt not in self._cache:
            F = self.formation
            E = sla.expm(-self.gain * dt * F.L_ff)
            IE = sla.lu_solve(F._lu, np.eye(F.n_f) - E, check_finite=False)
            self._cache[dt] = (E, IE)
        return self._cache[dt]

    def step(
        self, p: np.ndarray, p_L_next: np.ndarray, dt: float, eta: np.ndarray | None = None
    ) -> np.ndarray:
        """Followers at ``t + dt`` given the state at t and the leaders at ``t + dt``.

        ``eta`` (optional) is a residual-noise sample held over the step. The exact steps
        are exact for this zero-order-held noise too.
        """
        F = self.formation
        m = F.m
        p_L = p[..., :m, :]
        if self.integrator == "euler":
            v_L = (p_L_next - p_L) / dt
            return p[..., m:, :] + dt * self.velocity(p, v_L, eta)
        k = self.gain
        if self.law == "feedforward":
            a = np.exp(-k * dt)
            eps = F.residual(p)
            eps_next = a * eps if eta is None else a * eps + (a - 1.0) * eta
            return F.solve_ff(eps_next - F.L_fl @ p_L_next)
        E, IE = self._matrices(dt)
        e = F.follower_error(p)
        X = F.follower_map
        e_next = E @ e - (IE @ (X @ (p_L_next - p_L))) / (k * dt)
        if eta is not None:
            e_next = e_next - IE @ eta
        return X @ p_L_next + e_next

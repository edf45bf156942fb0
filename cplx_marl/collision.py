r"""Inter-agent collision certificates: the paper's radius (eq. kh) and a corrected one.

Theorem "intas" certifies collision avoidance when, for every pair and every t,
``|p_i*(t) - p_j*(t)| - psi_i - psi_j > 0`` (eq. trw), where psi_i must bound agent i's
distance to its target, ``|p_i(t) - p_i*(t)| <= psi_i`` for all t >= 0. Eq. (kh) sets

* leaders: ``psi_i = |p_i(0) - p_i*(0)|`` -- valid: each real component of the leader error
  obeys ``de/dt = -tanh(e)`` (Lemma "2l"), so it never grows;
* followers: ``psi_i = sqrt(kappa(D_ff)) ||e_F(0)||`` with ``kappa = lambda_max/lambda_min``
  -- this bounds ``||e_F(t)||`` (from V_3 of eq. vk3), but **not** the distance to the target.

Why the printed theorem fails
-----------------------------
``e_F = p_F + X p_L`` (eq. eff1, ``X = W_ff^{-1} W_fl``) measures the followers against where
the *current* leaders put them, while ``p_F* = -X p_L*``. Hence

    p_F - p_F* = e_F - X (p_L - p_L*),

and a follower whose e_F is zero is still displaced by ``-X e_L`` while the leaders converge.
With e_F(0) = 0 eq. (kh) gives the followers radius 0, yet they move; on the paper's own
formation this lets two followers collide while the paper's certificate is positive
(docs/paper-notes.md#collision-radius; ``tests/test_collision.py`` reproduces it). The
corrected radius adds the leaders' contribution through X:

    psi_i = rho_F + sum_{j leader} |X_ij| psi_j,      i follower,

with ``rho_F = sqrt(kappa(D_ff)) ||e_F(0)||`` for ff3 (V_3 = 1/2 e_F^H D_ff e_F does not grow
when alpha_2 is at least the sharp bound of :mod:`cplx_marl.gains`, which eq. (fgh3)
implies) and ``rho_F = ||e_F(0)||`` for ff1 (``e_F(t) = exp(-alpha_1 t) e_F(0)``,
Theorem "3ll"). Both follow from ``|[e_F]_i| <= ||e_F||`` and the triangle inequality.

3-D
---
The planar and the height channel are independent (eq. 3dm12), each with its own leader
law (vi23), follower law (vif23) and matrices (W and M). Each channel's radius bounds that
channel's error at every instant, and the two errors are orthogonal components of the 3-D
error, so ``|rho_i - rho_i*| <= sqrt((psi_i^p)^2 + (psi_i^tau)^2)``: the quadrature sum is a
valid bound (and tighter than the plain sum, which is also valid). Note that the leader's
3-D radius is then the planar error combined with the height error, which is just
``||rho_i(0) - rho_i*(0)||``, and that each channel uses its own ``kappa`` (of D_ff and of
``M_ff^T M_ff``); mixing both channels' ``e_F`` under one kappa would not be a bound.

The certificate is checked on the sampled target history only; between samples it relies
on the targets' continuity (sample finely enough for the targets' speed).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .errors import FormationError
from .formation import Formation, _ConstraintFormation
from .formation3d import Formation3D, real_xyz

__all__ = [
    "Certificate",
    "certificate",
    "corrected_radii",
    "corrected_radii_3d",
    "paper_radii",
    "paper_radii_3d",
]

_LAWS = ("ff1", "ff3")


def _kappa(F: _ConstraintFormation) -> float:
    lam = np.linalg.eigvalsh(F.D_ff)
    return float(lam[-1] / lam[0])


def _split_errors(
    F: _ConstraintFormation, p0: np.ndarray, p_star0: np.ndarray, name: str = "p0"
) -> tuple[np.ndarray, np.ndarray]:
    """Leader errors ``p_L(0) - p_L*(0)`` and ``e_F(0)`` (eq. eff1) on one channel."""
    p0 = F.check_positions(p0, name)
    p_star0 = F.check_positions(p_star0, "p_star0")
    if p0.ndim != 1 or p_star0.ndim != 1:
        raise FormationError(f"{name} and p_star0 must be single states of shape ({F.n},)")
    return p0[: F.m] - p_star0[: F.m], F.follower_error(p0)


def _check_law(law: str) -> str:
    if law not in _LAWS:
        raise FormationError(f"unknown follower law {law!r}; choose ff1 or ff3")
    return law


def paper_radii(formation: Formation, p0: np.ndarray, p_star0: np.ndarray) -> np.ndarray:
    r"""Radii psi of eq. (kh) exactly as printed (Theorem "intas"); shape ``(n,)``.

    Leaders ``|p_i(0) - p_i*(0)|``; followers, all alike, ``sqrt(kappa(D_ff)) ||e_F(0)||``.
    The follower radius ignores the leaders' errors (module docstring), so a certificate
    built on it may be positive while agents collide.
    """
    F = formation
    e_L, e_F = _split_errors(F, p0, p_star0)
    psi = np.empty(F.n)
    psi[: F.m] = np.abs(e_L)
    psi[F.m :] = np.sqrt(_kappa(F)) * np.linalg.norm(e_F)
    return psi


def corrected_radii(
    formation: Formation, p0: np.ndarray, p_star0: np.ndarray, law: str = "ff3"
) -> np.ndarray:
    r"""Valid radii ``|p_i(t) - p_i*(t)| <= psi_i`` for all t >= 0; shape ``(n,)``.

    Leaders as in eq. (kh); follower i:
    ``psi_i = rho_F + sum_j |X_ij| psi_j`` (j over leaders, ``X = W_ff^{-1} W_fl``), with
    ``rho_F = sqrt(kappa(D_ff)) ||e_F(0)||`` for ``law="ff3"`` and ``||e_F(0)||`` for
    ``law="ff1"``. Derivation: ``p_F - p_F* = e_F - X (p_L - p_L*)`` and the two
    monotonicity facts in the module docstring.

    For ff3 the bound assumes alpha_2 >= the sharp bound of
    :func:`cplx_marl.gains.sharp_gain_bound_for` along the leaders' motion (then V_3 of
    eq. vk3 is non-increasing); eq. (fgh3) is sufficient for that.
    """
    _check_law(law)
    F = formation
    e_L, e_F = _split_errors(F, p0, p_star0)
    psi_L = np.abs(e_L)
    rho_F = float(np.linalg.norm(e_F))
    if law == "ff3":
        rho_F *= np.sqrt(_kappa(F))
    psi = np.empty(F.n)
    psi[: F.m] = psi_L
    psi[F.m :] = rho_F + np.abs(F.follower_map) @ psi_L
    return psi


def _split3(F3: Formation3D, xyz: np.ndarray, name: str) -> tuple[np.ndarray, np.ndarray]:
    xyz = np.asarray(xyz, dtype=float)
    if xyz.shape != (F3.n, 3):
        raise FormationError(f"{name} must have shape ({F3.n}, 3), got {xyz.shape}")
    if not np.all(np.isfinite(xyz)):
        raise FormationError(f"{name} is not finite")
    return F3.split(xyz)


def paper_radii_3d(formation: Formation3D, xyz0: np.ndarray, xyz_star0: np.ndarray) -> np.ndarray:
    r"""The 3-D analogue of eq. (kh) (the paper states none): per channel, in quadrature.

    Leaders ``||rho_i(0) - rho_i*(0)||``; followers
    ``sqrt(kappa(D_ff) ||e_F^p(0)||^2 + kappa(D_M) ||e_F^tau(0)||^2)``. It inherits the flaw
    of eq. (kh) (it ignores the leaders' errors) and is offered for comparison only.
    """
    p0, tau0 = _split3(formation, xyz0, "xyz0")
    ps, taus = _split3(formation, xyz_star0, "xyz_star0")
    return np.hypot(paper_radii(formation.xy, p0, ps), paper_radii(formation.z, tau0, taus))


def corrected_radii_3d(
    formation: Formation3D, xyz0: np.ndarray, xyz_star0: np.ndarray, law: str = "ff3"
) -> np.ndarray:
    r"""Valid 3-D radii: the two channels' :func:`corrected_radii` in quadrature.

    ``psi_i = sqrt((psi_i^p)^2 + (psi_i^tau)^2)``, valid because the planar and height
    errors are orthogonal and each is bounded by its channel's radius at every instant
    (module docstring). The height channel uses M_f and its own kappa.
    """
    p0, tau0 = _split3(formation, xyz0, "xyz0")
    ps, taus = _split3(formation, xyz_star0, "xyz_star0")
    return np.hypot(
        corrected_radii(formation.xy, p0, ps, law), corrected_radii(formation.z, tau0, taus, law)
    )


@dataclass(frozen=True)
class Certificate:
    r"""Result of the collision test of Theorem "intas", eq. (trw).

    Attributes
    ----------
    margin : float
        ``min_{t, i<j} |p_i*(t) - p_j*(t)| - psi_i - psi_j`` over the sampled targets.
    pair : tuple[int, int]
        The pair ``(i, j)`` (0-based, leaders first) where the margin is smallest.
    time_index : int
        Index into the target history where it is smallest.
    time : float
        The time at ``time_index`` (NaN when no times were given).
    initially_separated : bool
        ``p_i(0) != p_j(0)`` for every pair (the theorem's other hypothesis).
    certified : bool
        ``margin > 0`` and ``initially_separated``: then, if the radii are valid bounds,
        ``|p_i(t) - p_j(t)| >= margin`` at the sampled times.
    """

    margin: float
    pair: tuple[int, int]
    time_index: int
    time: float
    initially_separated: bool
    certified: bool

    def describe(self) -> str:
        verdict = "certified" if self.certified else "NOT certified"
        when = f"t = {self.time:.4g} s" if np.isfinite(self.time) else f"sample {self.time_index}"
        return (
            f"{verdict}: margin {self.margin:.4g} at agents {self.pair[0]} and "
            f"{self.pair[1]}, {when}"
        )


def certificate(
    formation: Formation | Formation3D,
    p0: np.ndarray,
    target_history: np.ndarray,
    radii: np.ndarray,
    t: np.ndarray | None = None,
) -> Certificate:
    r"""Check eq. (trw), ``|p_i*(t) - p_j*(t)| - psi_i - psi_j > 0``, on a target history.

    Parameters
    ----------
    formation : Formation or Formation3D
    p0 : initial positions, complex ``(n,)`` (2-D) or real ``(n, 3)`` (3-D)
    target_history : complex ``(T, n)`` or real ``(T, n, 3)``
        Targets p*(t) (e.g. ``maneuver.targets(t)[0]``) at the sampled times.
    radii : ``(n,)``
        From :func:`corrected_radii` (valid) or :func:`paper_radii` (eq. kh, not valid).
    t : ``(T,)``, optional
        Sample times (finite, one per row of ``target_history``), only used to report when
        the margin is smallest.
    """
    n = formation.n
    P = np.asarray(target_history)
    three_d = isinstance(formation, Formation3D)
    if three_d:
        if P.ndim != 3 or P.shape[1:] != (n, 3):
            raise FormationError(f"target_history must have shape (T, {n}, 3), got {P.shape}")
        x0 = real_xyz(p0, "p0")
        if x0.shape != (n, 3):
            raise FormationError(f"p0 must have shape ({n}, 3), got {x0.shape}")
    else:
        if P.ndim != 2 or P.shape[1] != n:
            raise FormationError(f"target_history must have shape (T, {n}), got {P.shape}")
        x0 = np.asarray(p0)
        if x0.shape != (n,):
            raise FormationError(f"p0 must have shape ({n},), got {x0.shape}")
        P = np.stack([P.real, P.imag], axis=-1)
        x0 = np.stack([x0.real, x0.imag], axis=-1)
    psi = np.asarray(radii, dtype=float)
    if psi.shape != (n,) or not np.all(np.isfinite(psi)) or np.any(psi < 0):
        bad = ""
        if psi.shape == (n,):
            bad = f" (agent {int(np.argmax(~np.isfinite(psi) | (psi < 0)))})"
        raise FormationError(f"radii must be {n} finite numbers >= 0{bad}, got {radii!r}")
    if not np.all(np.isfinite(P)):
        raise FormationError("target_history is not finite")
    if not np.all(np.isfinite(x0)):
        bad = int(np.flatnonzero(~np.all(np.isfinite(x0), axis=-1))[0])
        raise FormationError(f"p0 is not finite (agent {bad}: {np.asarray(p0)[bad]})")
    if t is not None:
        t = np.asarray(t)
        if t.shape != (P.shape[0],) or t.dtype.kind not in "iuf" or not np.all(np.isfinite(t)):
            raise FormationError(
                f"t must hold {P.shape[0]} finite sample times, one per row of target_history, "
                f"got shape {t.shape} (dtype {t.dtype})"
            )
    iu, ju = np.triu_indices(n, k=1)
    dist = np.linalg.norm(P[:, iu] - P[:, ju], axis=-1)  # (T, pairs)
    slack = dist - psi[iu] - psi[ju]
    k_t, k_p = np.unravel_index(int(np.argmin(slack)), slack.shape)
    d0 = np.linalg.norm(x0[iu] - x0[ju], axis=-1)
    separated = bool(np.all(d0 > 0))
    margin = float(slack[k_t, k_p])
    time = float(np.asarray(t)[k_t]) if t is not None else float("nan")
    return Certificate(
        margin=margin,
        pair=(int(iu[k_p]), int(ju[k_p])),
        time_index=int(k_t),
        time=time,
        initially_separated=separated,
        certified=bool(margin > 0 and separated),
    )

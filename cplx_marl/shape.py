r"""The shape lemma (Section "Shape Change and Nominal configuration"), eq. (sha).

With a localizable nominal formation every admissible shape ``s = [s_L, s_F]`` of eq. (vcon)
has its follower part fixed by the leaders: ``s_F = -W_ff^{-1} W_fl s_L = -X s_L`` (eq. sha).
The lemma that follows says a desired follower shape ``s_F`` is reachable by tuning the leaders
only if ``rank(X) = rank([X s_F])``, and that every ``s_F`` is reachable when W_fl has full
row rank (``rank(X) = rank(W_fl)`` since W_ff is invertible).

The paper's own example does not have full row rank: follower 5 (0-based) reads no leader,
so ``rank(W_fl) = 2 < 3`` (docs/paper-notes.md#shape-rank): most follower shapes are out of reach.
:func:`leader_shape_for` says so instead of returning a silently wrong least-squares answer.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.linalg as sla

from .errors import FormationError
from .formation import AxisFormation, Formation

_AnyFormation = Formation | AxisFormation


def follower_shape(formation: _AnyFormation, s_L: np.ndarray) -> np.ndarray:
    r"""The follower shape implied by a leader shape, eq. (sha): ``s_F = -W_ff^{-1} W_fl s_L``.

    ``s_L`` has shape ``(..., m)``; the result ``(..., n_f)``. Works for the complex planar
    formation and for the real height formation (M_f) alike.
    """
    return formation.follower_targets(np.asarray(s_L))


#: A leader shape more than this many times larger (2-norm) than the requested follower
#: shape is flagged: X is then nearly rank-deficient and the answer, although it solves the
#: equations, asks the leaders to spread absurdly (``ShapeSolution.well_conditioned``).
MAX_LEADER_GAIN = 1e6


@dataclass(frozen=True, eq=False)
class ShapeSolution:
    r"""Result of :func:`leader_shape_for`.

    Attributes
    ----------
    s_L : ndarray, shape ``(m,)``
        Leader shape (least squares, minimum norm if several solve it; directions of X with
        singular values below the rank tolerance are left out).
    s_F : ndarray, shape ``(n_f,)``
        The follower shape it produces, ``-X s_L``; equals the request when ``exact``.
    residual : float
        ``|-X s_L - s_F_desired|`` (2-norm).
    rank_X : int
        ``rank(X)``, X = W_ff^{-1} W_fl (= rank W_fl), singular values above
        ``rtol * sigma_max(X)`` (at least numpy's default tolerance).
    rank_augmented : int
        ``rank([X s_F_desired])`` with the same tolerance, ``s_F_desired`` scaled to norm
        ``sigma_max(X)``; the lemma's condition is ``rank_X == rank_augmented``.
    full_row_rank : bool
        Whether X (equivalently W_fl) has full row rank ``n - m`` at that tolerance, in which
        case every s_F is reachable.
    exact : bool
        Whether the desired shape is reached (residual within tolerance).
    sigma_min_X, condition_X : float
        Smallest singular value of X and ``sigma_max / sigma_min`` (inf if singular).
    leader_gain : float
        ``|s_L| / |s_F_desired|`` (0 for a zero request).
    well_conditioned : bool
        ``leader_gain <= MAX_LEADER_GAIN``.
    """

    s_L: np.ndarray
    s_F: np.ndarray
    residual: float
    rank_X: int
    rank_augmented: int
    full_row_rank: bool
    exact: bool
    sigma_min_X: float = float("nan")
    condition_X: float = float("nan")
    leader_gain: float = float("nan")
    well_conditioned: bool = True

    @property
    def s(self) -> np.ndarray:
        """The full shape ``[s_L, s_F]``, admissible by construction (``W_f s = 0``)."""
        return np.concatenate([self.s_L, self.s_F])


def leader_shape_for(
    formation: _AnyFormation,
    s_F_desired: np.ndarray,
    *,
    rtol: float = 1e-9,
    allow_approximate: bool = False,
) -> ShapeSolution:
    r"""Leader shape s_L that makes the followers form ``s_F_desired``, by eq. (sha).

    Solves ``-X s_L = s_F`` in the least-squares sense (``scipy.linalg.lstsq``, singular
    values of X below the rank tolerance cut off) and checks the rank condition of the shape
    lemma, ``rank(X) = rank([X s_F])``. One tolerance serves both ranks: singular values
    below ``max(rtol, n eps) * sigma_max(X)`` count as zero, and s_F enters the augmented
    matrix scaled to norm ``sigma_max(X)`` (so the decision does not depend on its units).

    Parameters
    ----------
    formation : Formation or AxisFormation
        A localizable nominal formation (planar W_f, or the height matrices M_f).
    s_F_desired : array, shape ``(n_f,)``
        Desired follower shape.
    rtol : float
        The shape counts as reached when the residual is at most ``rtol * |s_F_desired|``;
        also the relative rank tolerance.
    allow_approximate : bool
        Return the least-squares solution (``exact=False``) instead of raising, and return
        an ill-conditioned exact one (``well_conditioned=False``) instead of raising.

    Raises
    ------
    FormationError
        If the desired shape is not reachable, or reachable only with a leader shape more
        than ``MAX_LEADER_GAIN`` times larger than it, and ``allow_approximate`` is False;
        the message gives both ranks, the residual, sigma_min and cond of X, and whether
        W_fl has full row rank.
    """
    F = formation
    s_F = np.asarray(s_F_desired)
    if s_F.shape != (F.n_f,):
        raise FormationError(
            f"s_F_desired must have one entry per follower ({F.n_f}), got shape {s_F.shape}"
        )
    if s_F.dtype.kind not in "biufc":
        raise FormationError(f"s_F_desired must be numbers, got dtype {s_F.dtype}")
    if not np.all(np.isfinite(s_F)):
        raise FormationError("s_F_desired has non-finite entries")
    if not rtol > 0:
        raise FormationError(f"rtol must be positive, got {rtol}")
    is_complex = np.issubdtype(F.r.dtype, np.complexfloating)
    if not is_complex and np.iscomplexobj(s_F) and np.any(s_F.imag != 0):
        raise FormationError("s_F_desired must be real for a height (axis) formation")
    s_F = (s_F if is_complex else np.real(s_F)).astype(F.r.dtype)
    X = F.follower_map
    sv = sla.svdvals(X)
    smax = float(sv[0]) if sv.size else 0.0
    smin = float(sv[-1]) if sv.size else 0.0
    cond_X = smax / smin if smin > 0 else float("inf")
    tol = _rank_tol(X, rtol)
    norm = float(np.linalg.norm(s_F))
    if smax > 0:
        s_L, *_ = sla.lstsq(-X, s_F, cond=tol / smax)
    else:
        s_L = np.zeros(F.m, dtype=F.r.dtype)
    achieved = -X @ s_L
    residual = float(np.linalg.norm(achieved - s_F))
    rank_X = int(np.sum(sv > tol))
    if norm > 0 and smax > 0:
        aug = np.column_stack([X, s_F * (smax / norm)])
        rank_aug = int(np.sum(sla.svdvals(aug) > tol))
    else:
        rank_aug = rank_X
    full = rank_X == F.n_f
    exact = residual <= rtol * max(norm, np.finfo(float).tiny)
    gain = float(np.linalg.norm(s_L)) / norm if norm > 0 else 0.0
    well = gain <= MAX_LEADER_GAIN
    conditioning = f"X = W_ff^{{-1}} W_fl has sigma_min = {smin:.3g}, condition number {cond_X:.3g}"
    if not well and rank_aug == rank_X and not allow_approximate:
        raise FormationError(
            f"the desired follower shape needs a leader shape {gain:.3g} times larger than "
            f"itself (|s_L| = {np.linalg.norm(s_L):.3g}, |s_F| = {norm:.3g}, above "
            f"MAX_LEADER_GAIN = {MAX_LEADER_GAIN:.0e}; residual {residual:.3g}): "
            f"{conditioning}, nearly rank-deficient. Change the graph or the nominal "
            "formation, or pass allow_approximate=True"
        )
    if not exact and not allow_approximate:
        why = (
            "W_fl has full row rank, so this should not happen; the residual is a numerical "
            "problem (check the condition number of W_ff)"
            if full
            else f"W_fl is not full row rank at this tolerance (rank {rank_X} < n - m = "
            f"{F.n_f}: followers that read no leader, leaders' columns that are dependent, or "
            "nearly so), so only follower shapes in the range of X are reachable"
        )
        raise FormationError(
            f"the desired follower shape is not reachable by tuning the leaders (shape lemma, "
            f"eq. sha): rank(X) = {rank_X} but rank([X s_F]) = {rank_aug} (singular values "
            f"below {tol:.3g} count as zero; {conditioning}); least-squares residual "
            f"|-X s_L - s_F| = {residual:.3g} > rtol * |s_F| = {rtol * norm:.3g}. {why}. "
            "Pass allow_approximate=True for the closest reachable shape"
        )
    return ShapeSolution(
        s_L=s_L,
        s_F=achieved,
        residual=residual,
        rank_X=rank_X,
        rank_augmented=rank_aug,
        full_row_rank=full,
        exact=bool(exact),
        sigma_min_X=smin,
        condition_X=cond_X,
        leader_gain=gain,
        well_conditioned=bool(well),
    )


def _rank_tol(A: np.ndarray, rtol: float) -> float:
    """Singular values below this count as zero: the larger of numpy's default and rtol."""
    sv = sla.svdvals(A)
    if sv.size == 0 or sv[0] == 0:
        return 0.0
    default = sv[0] * max(A.shape) * np.finfo(float).eps
    return max(default, rtol * sv[0])

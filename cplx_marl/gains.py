r"""Gain conditions for the relative-position follower law, eq. (ff3)/(vif23).

Two bounds on the gain alpha_2 are offered (docs/paper-notes.md#gain-bounds):

* the paper's sufficient condition, Theorem "2df", eq. (fgh3),
  ``alpha_2 >= xi (sqrt(2) + delta) m`` (Theorem "3df" in 3-D with ``xi_u`` and
  ``delta_u``), which bounds every leader speed by ``sqrt(2) + delta`` (eq. bd) and every
  entry of ``X = W_ff^{-1} W_fl`` by ``xi`` (eq. eq1);
* the sharp condition for keeping the sliding mode ``e_F = 0``,
  ``alpha_2 >= sup_t max_i |[X v_L(t)]_i|``, evaluated along the leaders' actual velocity
  history v_L. It is exactly the term the proof bounds in eq. (vp3): with it the set-valued
  derivative of ``V_3 = 1/2 e_F^H D_ff e_F`` is still ``<= -e_F^H D_ff^2 e_F``. On the
  manifold ``zeta_F = 0`` the Filippov set of eq. (ff5) contains ``d e_F/dt = 0`` iff
  ``[X v_L]_i`` lies in the disc of radius alpha_2 for every follower i, so below this bound
  the followers cannot stay on target (the tests show it by bisection in simulation).

With ``alpha_2 = 0`` the linear part alone converges at the rate ``lambda_min(D_ff)``
(eq. ff5), reported as :attr:`GainReport.lambda_min_D_ff`.

``targets`` arguments are duck-typed: a callable ``t -> (p_L*, dp_L*)`` (arrays of shape
``t.shape + (m,)``), or an object with ``leader_targets(t)`` (a 2-D maneuver) or
``leader_targets_split(t) -> ((p_L*, dp_L*), (tau_L*, dtau_L*))`` (a 3-D maneuver).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from . import dynamics as dyn
from .errors import FormationError
from .formation import Formation, _ConstraintFormation
from .formation3d import Formation3D

TargetFn = Callable[[np.ndarray], tuple[np.ndarray, np.ndarray]]

__all__ = [
    "GainReport",
    "gain_report",
    "leader_speed_bound",
    "paper_gain_bound",
    "sharp_gain_bound",
    "sharp_gain_bound_for",
]


# ---------------------------------------------------------------------------- helpers
def _channels(formation: Formation | Formation3D) -> list[_ConstraintFormation]:
    if isinstance(formation, Formation3D):
        return [formation.xy, formation.z]
    if isinstance(formation, _ConstraintFormation):
        return [formation]
    raise FormationError(f"expected a Formation or Formation3D, got {type(formation).__name__}")


def _channel_targets(formation: Formation | Formation3D, targets: object) -> list[TargetFn]:
    """Per-channel leader target functions ``t -> (p_L*, dp_L*)`` (see module docstring)."""
    if isinstance(formation, Formation3D):
        if hasattr(targets, "leader_targets_split"):
            split = targets.leader_targets_split
        elif callable(targets):
            split = targets
        else:
            raise FormationError(
                "3-D targets must have leader_targets_split(t) or be a callable returning "
                "((p_L*, dp_L*), (tau_L*, dtau_L*))"
            )
        return [lambda t: split(t)[0], lambda t: split(t)[1]]
    if hasattr(targets, "leader_targets"):
        return [targets.leader_targets]
    if callable(targets):
        return [targets]
    raise FormationError("targets must have leader_targets(t) or be a callable t -> (p_L*, dp_L*)")


def _grid(t_grid: np.ndarray) -> np.ndarray:
    t = np.asarray(t_grid, dtype=float)
    if t.ndim != 1 or t.size < 2 or not np.all(np.isfinite(t)) or np.any(np.diff(t) <= 0):
        raise FormationError("t_grid must be a finite, strictly increasing 1-D array of >= 2 times")
    return t


def _check_finite(x: np.ndarray, what: str) -> np.ndarray:
    if not np.all(np.isfinite(x)):
        bad = np.argwhere(~np.isfinite(x))[0]
        raise FormationError(f"{what} is not finite at index {tuple(int(b) for b in bad)}")
    return x


# ---------------------------------------------------------------------------- bounds
def paper_gain_bound(formation: Formation | Formation3D, delta: float) -> float:
    r"""The paper's sufficient gain, eq. (fgh3): ``alpha_2 >= xi (sqrt(2) + delta) m``.

    For a :class:`~cplx_marl.Formation3D` this is Theorem "3df":
    ``alpha_2 >= xi_u (sqrt(2) + delta_u) m`` with ``xi_u`` the larger of the two channels'
    xi; pass ``delta = delta_u`` (Assumption "lle13").

    Parameters
    ----------
    formation : Formation or Formation3D
    delta : float
        Bound on the leaders' target speeds, Assumption "lle1" (see
        :func:`leader_speed_bound`).

    Returns
    -------
    float
        The bound; it relies on eq. (bd), ``|v_i| <= sqrt(2) + delta`` for the tanh leader
        law (vi2), and on eq. (eq1), ``|[X v_L]_i| <= xi sum_j |v_j|``.
    """
    delta = float(delta)
    if not np.isfinite(delta) or delta < 0:
        raise FormationError(f"delta must be a finite number >= 0, got {delta}")
    xi = formation.xi_u if isinstance(formation, Formation3D) else _channels(formation)[0].xi
    m = _channels(formation)[0].m
    return float(xi * (np.sqrt(2.0) + delta) * m)


def leader_speed_bound(targets: object, t_grid: np.ndarray) -> float:
    r"""delta of Assumption "lle1": ``sup_t max_i |dp_i*(t)|`` sampled on ``t_grid``.

    For a 3-D maneuver (``leader_targets_split``) this is delta_u of Assumption "lle13",
    the larger of the planar and the height target speeds. A ``max_leader_speed`` method
    of the maneuver is not used, so the same grid serves both bounds.
    """
    t = _grid(t_grid)
    if hasattr(targets, "leader_targets_split"):
        (_, dp), (_, dtau) = targets.leader_targets_split(t)
        speeds = [np.abs(np.asarray(dp)), np.abs(np.asarray(dtau))]
    else:
        fn = targets.leader_targets if hasattr(targets, "leader_targets") else targets
        if not callable(fn):
            raise FormationError("targets must be a callable t -> (p_L*, dp_L*) or a maneuver")
        first, second = fn(t)
        if isinstance(first, tuple):  # a split 3-D callable: ((p, dp), (tau, dtau))
            speeds = [np.abs(np.asarray(first[1])), np.abs(np.asarray(second[1]))]
        else:
            speeds = [np.abs(np.asarray(second))]
    return float(max(float(np.max(_check_finite(s, "target velocity"))) for s in speeds))


def sharp_gain_bound(
    formation: Formation | Formation3D, v_L: np.ndarray | tuple[np.ndarray, np.ndarray]
) -> float:
    r"""Sharp sliding condition ``sup_t max_i |[X v_L(t)]_i|`` (docs/paper-notes.md#gain-bounds).

    Parameters
    ----------
    formation : Formation or Formation3D
    v_L : array ``(T, m)``, or for a Formation3D a pair ``(v_L^p, v_L^tau)``
        Leader-velocity history (complex in the plane, real on the height axis). A tuple is
        refused for a 2-D formation (it would be read as a batch axis of two histories).

    Returns
    -------
    float
        The smallest alpha_2 for which the equivalent control of eq. (ff5) on the manifold
        ``e_F = 0`` stays inside ``alpha_2 F(.)``'s unit discs, i.e. for which ff3 keeps
        sliding along this leader motion. In 3-D each channel slides on its own and the
        bound is the larger of the two.
    """
    chans = _channels(formation)
    if isinstance(formation, Formation3D):
        if not (isinstance(v_L, tuple | list) and len(v_L) == 2):
            raise FormationError("for a Formation3D pass v_L = (v_L_planar, v_L_height)")
        vs = list(v_L)
    else:
        if isinstance(v_L, tuple):
            raise FormationError(
                "v_L is a tuple, the (v_L_planar, v_L_height) form of a Formation3D; for a "
                f"{type(formation).__name__} pass one array of shape (T, {chans[0].m})"
            )
        vs = [v_L]
    out = 0.0
    for F, v in zip(chans, vs, strict=True):
        v = _check_finite(np.asarray(v), "v_L")
        if v.shape[-1] != F.m:
            raise FormationError(f"v_L must have the {F.m} leaders on its last axis, got {v.shape}")
        out = max(out, float(np.max(np.abs(F.solve_ff(F.leader_term(v))), initial=0.0)))
    return out


def _leader_velocity_history(
    F: _ConstraintFormation, fn: TargetFn, t: np.ndarray, p_L0: np.ndarray | None
) -> np.ndarray:
    """Run eq. (vi2) exactly (dynamics.leader_exact_step) and return v_L on the grid."""
    tgt, dtgt = fn(t)
    tgt, dtgt = np.asarray(tgt), np.asarray(dtgt)
    if tgt.shape != (t.size, F.m):
        raise FormationError(f"leader targets must have shape ({t.size}, {F.m}), got {tgt.shape}")
    p = np.array(tgt[0] if p_L0 is None else p_L0, dtype=tgt.dtype)
    if p.shape != (F.m,):
        raise FormationError(f"p_L0 must hold the {F.m} leaders, got shape {p.shape}")
    p_L = np.empty_like(tgt)
    p_L[0] = p
    for s in range(t.size - 1):
        p_L[s + 1] = dyn.leader_exact_step(p_L[s], tgt[s], tgt[s + 1], t[s + 1] - t[s])
    return _check_finite(dyn.leader_velocity(p_L, tgt, dtgt), "leader velocity")


def sharp_gain_bound_for(
    formation: Formation | Formation3D,
    targets: object,
    t_grid: np.ndarray,
    p_L0: np.ndarray | None = None,
) -> float:
    r"""Sharp bound of :func:`sharp_gain_bound` along the leader law (vi2)/(vi23).

    The leaders start at ``p_L0`` (default: on target; complex ``(m,)`` in 2-D, real
    ``(m, 3)`` world coordinates in 3-D) and follow the exact tanh flow on ``t_grid``; the
    bound is evaluated on their velocities ``v_L = -tanh(e_L) + dp_L*`` at the grid times.
    """
    t = _grid(t_grid)
    chans = _channels(formation)
    fns = _channel_targets(formation, targets)
    if p_L0 is None:
        starts: list[np.ndarray | None] = [None] * len(chans)
    elif isinstance(formation, Formation3D):
        xyz = np.asarray(p_L0, dtype=float)
        if xyz.shape != (formation.m, 3):
            raise FormationError(f"p_L0 must have shape ({formation.m}, 3), got {xyz.shape}")
        starts = list(formation.split(xyz))
    else:
        starts = [np.asarray(p_L0)]
    vs = [
        _leader_velocity_history(F, fn, t, s) for F, fn, s in zip(chans, fns, starts, strict=True)
    ]
    return sharp_gain_bound(formation, tuple(vs) if len(vs) == 2 else vs[0])


# ---------------------------------------------------------------------------- report
@dataclass(frozen=True)
class GainReport:
    """Both gain bounds of a formation and maneuver, and the constants they use.

    Attributes
    ----------
    paper_bound : float
        eq. (fgh3) (Theorem "3df" in 3-D).
    sharp_bound : float
        ``sup_t max_i |[X v_L]_i|`` along the leader law (docs/paper-notes.md#gain-bounds).
    xi : float
        ``max |[W_ff^{-1} W_fl]_ij|`` (xi_u in 3-D).
    delta : float
        Leader target speed bound, Assumption "lle1" (delta_u in 3-D).
    m : int
        Number of leaders.
    lambda_min_D_ff : float
        Smallest eigenvalue of D_ff (in 3-D the smaller of D_ff and M_ff^T M_ff): the rate of
        the linear part of eq. (ff5) alone, i.e. with alpha_2 = 0.
    """

    paper_bound: float
    sharp_bound: float
    xi: float
    delta: float
    m: int
    lambda_min_D_ff: float

    @property
    def ratio(self) -> float:
        """How conservative eq. (fgh3) is: paper_bound / sharp_bound."""
        return self.paper_bound / self.sharp_bound if self.sharp_bound > 0 else float("inf")


def gain_report(
    formation: Formation | Formation3D,
    targets: object,
    t_grid: np.ndarray,
    p_L0: np.ndarray | None = None,
) -> GainReport:
    """Evaluate :func:`paper_gain_bound` and :func:`sharp_gain_bound_for` on one maneuver."""
    delta = leader_speed_bound(targets, t_grid)
    chans = _channels(formation)
    lam = min(float(np.linalg.eigvalsh(F.D_ff)[0]) for F in chans)
    xi = formation.xi_u if isinstance(formation, Formation3D) else chans[0].xi
    return GainReport(
        paper_bound=paper_gain_bound(formation, delta),
        sharp_bound=sharp_gain_bound_for(formation, targets, t_grid, p_L0),
        xi=float(xi),
        delta=delta,
        m=chans[0].m,
        lambda_min_D_ff=lam,
    )

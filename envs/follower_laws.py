r"""The real-Laplacian follower laws of ``formation_maneuver_v0``, on their own graphs.

The paper's comparison (Section "dis") is against two real-Laplacian families, which the core
implements in :mod:`cplx_marl.affine`; the env offers them as ``follower_law`` values:

==================  ==============================  ==========================================
``follower_law``    core law                        follower i moves by
==================  ==============================  ==========================================
``barycentric_ff``  barycentric, ``"feedforward"``  ``v_i = sum_j a_ij v_j - k eps_i``
``barycentric``     barycentric, ``"relative"``     ``v_i = -k eps_i``
``stress_ff``       stress, ``"feedforward"``       ``v_i = (sum_j w_ij v_j - k eps_i) / g_i``
``stress``          stress, ``"relative"``          ``v_i = -k eps_i``
==================  ==============================  ==========================================

with the local residual ``eps_i = sum_j c_ij (p_i - p_j)`` (``c_ij = a_ij``, Han et al.'s
barycentric coordinates, or ``w_ij = omega_ij``, Zhao 2018's equilibrium stress) and
``g_i = gamma_i = sum_j c_ij``. Each law runs on its method's *own minimal graph*, built once from
the scenario's nominal positions and leader set by :mod:`cplx_marl.affine.graphs` (d + 1
neighbours per follower for the barycentric family, an edge set carrying a valid stress for
Zhao's), not on the scenario's complex-Laplacian graph. The graph and its stress are cached
per (method, nominal positions, leaders), so every env of a process, and every formation of
a batch, shares one design.

:class:`RealLaplacianLaw` holds the formation, the stepper (the core's
:class:`~cplx_marl.affine.AffineFollowerController` with its ``"exact"`` step, batch axis
first), the follower-target map ``X`` (``p_F* = X p_L``: the method's own targets, which
differ from the complex Laplacian's whenever the leaders leave a similarity of the nominal
shape) and the observation of a follower agent under the method's information model.
"""

from __future__ import annotations

import functools

import numpy as np

from cplx_marl.affine import (
    AffineFollowerController,
    BarycentricFormation,
    StressFormation,
    barycentric_formation,
    stress_formation,
)
from cplx_marl.affine.laws import BANDWIDTH  # default gain of the relative laws (docstring)
from cplx_marl.errors import FormationError

from .config import ConfigError

#: ``follower_law`` value -> (core family, core law of :data:`cplx_marl.affine.AFFINE_LAWS`).
REAL_LAWS: dict[str, tuple[str, str]] = {
    "barycentric_ff": ("barycentric", "feedforward"),
    "barycentric": ("barycentric", "relative"),
    "stress_ff": ("stress", "feedforward"),
    "stress": ("stress", "relative"),
}


@functools.lru_cache(maxsize=16)
def _design(
    family: str, nominal: bytes, shape: tuple[int, int], m: int
) -> BarycentricFormation | StressFormation:
    q = np.frombuffer(nominal, dtype=float).reshape(shape)
    build = barycentric_formation if family == "barycentric" else stress_formation
    return build(q, m)


def nominal_world(formation) -> np.ndarray:
    """The scenario's nominal positions as real ``(n, d)`` (leaders first)."""
    if hasattr(formation, "q"):
        return np.asarray(formation.q, dtype=float)
    r = formation.r
    return np.stack([r.real, r.imag], axis=-1)


class RealLaplacianLaw:
    r"""A real-Laplacian follower law of the env (module docstring) for one scenario.

    Parameters
    ----------
    scenario : cplx_marl.scenario.Scenario
    law : str
        A key of :data:`REAL_LAWS`.
    gain : float or None
        k > 0; default the scenario's alpha_1 for the ``_ff`` laws (the same
        ``exp(-k t)`` error decay as eq. ff1), ``BANDWIDTH / max|eig(L_ff)|`` for the relative
        ones (``BANDWIDTH`` = 10 1/s, the normalisation of ``cplx-marl compare-laws``, so the
        env's numbers compare with its report).

    Raises
    ------
    ConfigError
        The method cannot use the scenario (the core's reason is quoted: e.g. leaders that do
        not affinely span R^d), or the relative law diverges on the method's graph.
    """

    def __init__(self, scenario, law: str, gain: float | None) -> None:
        self.name = law
        self.family, self.law = REAL_LAWS[law]
        self.feedforward = self.law == "feedforward"
        q = nominal_world(scenario.formation)
        self.n, self.d = q.shape
        self.m = scenario.formation.m
        self.n_f = self.n - self.m
        where = getattr(scenario, "name", None) or "this scenario"
        try:
            F = _design(self.family, np.ascontiguousarray(q).tobytes(), q.shape, self.m)
        except FormationError as exc:
            raise ConfigError(
                f"formation_maneuver_v0: argument 'follower_law': {law!r} cannot "
                f"be used with scenario {where!r}: {exc}"
            ) from None
        self.formation = F
        if gain is None:
            gain = (
                scenario.alpha_1
                if self.feedforward
                else BANDWIDTH / float(np.max(np.abs(F.L_ff_eigenvalues)))
            )
        if not gain > 0:
            raise ConfigError(
                f"formation_maneuver_v0: argument 'follower_gain': k of the "
                f"{law!r} law must be > 0, got {gain:g}"
            )
        self.gain = float(gain)
        try:
            self.controller = AffineFollowerController(F, self.law, self.gain, "exact")
        except FormationError as exc:
            raise ConfigError(
                f"formation_maneuver_v0: argument 'follower_law': {law!r} on "
                f"scenario {where!r}: {exc}"
            ) from None
        #: X ``(n_f, m)``: the method's follower targets ``p_F* = X p_L`` (every axis alike).
        self.follower_map = F.follower_map
        #: ``L_ff^{-1} L_f`` ``(n_f, n)``: ``e_F = p_F - X p_L`` as one product.
        self.error_map = F.solve_ff(F.L_f)
        self._neighbour_tables()

    def _neighbour_tables(self) -> None:
        """Slot tables ``(n_f, K)``: neighbour index (padding: the follower itself), c_ij, mask."""
        F, m = self.formation, self.m
        if isinstance(F, BarycentricFormation):
            lists = [
                list(zip(F.neighbors[g].tolist(), F.weights[g].tolist(), strict=True))
                for g in range(self.n_f)
            ]
        else:
            lists = [[] for _ in range(self.n_f)]
            for (a, b), w in zip(F.edges.tolist(), F.omega.tolist(), strict=True):
                for i, j in ((a, b), (b, a)):
                    if i >= m:
                        lists[i - m].append((j, w))
            lists = [sorted(nb) for nb in lists]
        K = max(len(nb) for nb in lists)
        self.max_neighbors = K
        self.neighbors = np.repeat(np.arange(m, self.n)[:, None], K, axis=1)
        self.coefficients = np.zeros((self.n_f, K))
        self.mask = np.zeros((self.n_f, K))
        for g, nb in enumerate(lists):
            for s, (j, c) in enumerate(nb):
                self.neighbors[g, s], self.coefficients[g, s], self.mask[g, s] = j, c, 1.0

    # ------------------------------------------------------------ dynamics and errors
    def step(self, x: np.ndarray, x_leaders_next: np.ndarray, h: float) -> np.ndarray:
        """Followers ``(B, n_f, d)`` after h, from world ``x`` ``(B, n, d)`` and the leaders at
        t + h (the core's exact step; it broadcasts over the batch axis)."""
        return self.controller.step(x, x_leaders_next, h)

    def follower_errors(self, x: np.ndarray) -> np.ndarray:
        """``|e_F,i|`` against the method's own targets ``X p_L``, ``(B, n_f)``."""
        e = self.error_map @ x
        return np.sqrt(np.einsum("...ik,...ik->...i", e, e))

    def with_targets(self, p: np.ndarray) -> np.ndarray:
        """A copy of world positions ``(..., n, d)`` whose followers are ``X p_L``."""
        out = np.array(p, dtype=float, copy=True)
        out[..., self.m :, :] = self.follower_map @ out[..., : self.m, :]
        return out

    @property
    def sensing_pairs(self) -> list[tuple[int, int]]:
        """``(i, j)``: follower i measures ``p_j - p_i`` (each once)."""
        return list(self.formation.sensing_pairs)

    # ------------------------------------------------------------ follower agents
    def layout(self) -> list[tuple[str, int]]:
        """The follower observation blocks under this method's information model."""
        K, d = self.max_neighbors, self.d
        out = [("neighbors_minus_self", K * d), ("neighbor_weights", K)]
        if self.feedforward:
            out.append(("neighbor_velocities", K * d))
        return out + [("neighbor_mask", K)]

    def observe(self, x: np.ndarray, v: np.ndarray) -> np.ndarray:
        """Follower observations ``(B, n_f, size)`` (float64) from world ``x``, ``v``."""
        B = x.shape[0]
        K, d, nb, mask = self.max_neighbors, self.d, self.neighbors, self.mask
        rel = x[:, nb] - x[:, self.m :, None]  # padded slots point at i itself: 0
        parts = [
            rel.reshape(B, self.n_f, K * d),
            np.broadcast_to(self.coefficients, (B, self.n_f, K)),
        ]
        if self.feedforward:
            parts.append((v[:, nb] * mask[..., None]).reshape(B, self.n_f, K * d))
        parts.append(np.broadcast_to(mask, (B, self.n_f, K)))
        return np.concatenate(parts, axis=-1)

r"""Random large formations that stay well-conditioned: two neighbours per follower, O(n) steps.

:func:`cplx_marl.generators.ring_formation` places agents on a regular lattice of rings;
:func:`random_layered_formation` draws them at random. Both use the same principle, which
keeps W_ff well-conditioned at any size: agents come in layers (concentric rings, the
innermost ring leads), and every follower reads the two agents of the previous layer that
straddle it, sitting close to the chord between them. Its target is then a complex
combination ``(1 - lam) p_j + lam p_k`` of its neighbours with ``|1 - lam| + |lam|``
close to 1, so follower errors are averaged, not amplified, from layer to layer (the
random graphs of :func:`cplx_marl.generators.random_formation`, whose neighbours are
spatially unrelated, amplify them exponentially with depth).

Every follower reads two distinct agents of an earlier layer, so by induction every
follower is two-reachable from the leaders (removing one vertex leaves one of its two
neighbours, which still reaches a leader) and W_ff is triangular in layer order with a
non-zero diagonal ``w_ij + w_ik``: localizable. W_f has three non-zeros a row; beyond
:data:`~cplx_marl.formation.SPARSE_THRESHOLD` followers it is stored sparse with one sparse
LU, so eq. (ff1)'s exact step and the leader law cost O(n) per step.
"""

from __future__ import annotations

import numpy as np

from .errors import FormationError
from .formation import MAX_CONDITION, Formation
from .maneuver import Maneuver, Segment
from .scenario import Scenario


def random_layered_formation(
    n: int,
    *,
    layer_size: int | None = None,
    seed: int = 0,
    spacing: float = 1.0,
    radial_step: float = 0.05,
    angular_jitter: float = 0.3,
    radial_jitter: float = 0.2,
    sparse: bool | None = None,
    max_condition: float = MAX_CONDITION,
) -> Formation:
    r"""``n`` agents in random concentric layers of ``layer_size``; the innermost layer leads.

    Parameters
    ----------
    n : int
        Number of agents (> ``layer_size``).
    layer_size : int, optional
        Agents per layer, K (default ``max(8, round(sqrt(n)))``); the first K are the
        leaders, m = K.
    seed : int
        Seed of the random angles and radii.
    spacing : float
        Mean distance between neighbours on a layer; the innermost radius is
        ``spacing K / (2 pi)``.
    radial_step : float
        Mean radial distance between layers, in units of ``spacing``.
    angular_jitter : float
        Each agent's angle is its slot's centre plus a uniform offset of at most this
        fraction of a slot (< 0.5 keeps consecutive agents apart).
    radial_jitter : float
        Each agent's radius varies by up to this fraction of ``radial_step``.
    sparse, max_condition
        As for :class:`~cplx_marl.Formation`.

    Returns
    -------
    Formation
        Follower i reads the two agents of the previous layer whose angles straddle its own.

    Raises
    ------
    FormationError
        Bad sizes or jitters; or W_ff rejected by :class:`~cplx_marl.Formation`.
    """
    K = layer_size if layer_size is not None else max(8, int(round(np.sqrt(n))))
    if K < 3:
        raise FormationError(f"layer_size must be at least 3, got {K}")
    if n <= K:
        raise FormationError(f"n={n} must exceed the number of leaders layer_size={K}")
    if not 0 <= angular_jitter < 0.5:
        raise FormationError(f"angular_jitter must be in [0, 0.5), got {angular_jitter}")
    if not 0 <= radial_jitter < 1:
        raise FormationError(f"radial_jitter must be in [0, 1), got {radial_jitter}")
    rng = np.random.default_rng(seed)
    layers = -(-n // K)
    slot = np.arange(K)
    # odd layers are turned by half a slot, so their agents fall between the previous ones
    angle = (
        2
        * np.pi
        * (
            slot[None, :]
            + 0.5 * (np.arange(layers)[:, None] % 2)
            + rng.uniform(-angular_jitter, angular_jitter, (layers, K))
        )
        / K
    )
    R0 = spacing * K / (2 * np.pi)
    radius = R0 + radial_step * spacing * (
        np.arange(layers)[:, None] + rng.uniform(-radial_jitter, radial_jitter, (layers, K))
    )
    r = (radius * np.exp(1j * angle)).reshape(-1)[:n]
    neighbors: dict[int, tuple[int, int]] = {}
    for layer in range(1, layers):
        prev = np.mod(angle[layer - 1], 2 * np.pi)
        order = np.argsort(prev)
        sorted_prev = prev[order]
        for c in range(K):
            i = layer * K + c
            if i >= n:
                break
            a = np.mod(angle[layer, c], 2 * np.pi)
            hi = int(np.searchsorted(sorted_prev, a)) % K
            lo = (hi - 1) % K
            base = (layer - 1) * K
            neighbors[i] = (int(base + order[lo]), int(base + order[hi]))
    return Formation(r, neighbors, K, sparse=sparse, max_condition=max_condition)


def large_scenario(
    formation: Formation,
    *,
    duration: float = 10.0,
    dt: float = 0.01,
    follower_law: str = "ff1",
    alpha_1: float = 2.0,
    alpha_2: float = 5.0,
    name: str = "large",
) -> Scenario:
    r"""A scenario on a large formation: translate, rotate by 0.5 rad and grow by 20 %.

    The maneuver (eq. ti) keeps every target speed bounded independently of n, so it serves
    for timing the env and the core at any size. Write it with
    ``path.write_text(scenario.to_toml())`` to pass it to ``formation_maneuver_v0`` as
    ``scenario=path``.
    """
    half = 0.5 * duration
    segments = [
        Segment("translation", 0.0, duration, complex(0.2 * duration, 0.0)),
        Segment("rotation", 0.0, half, 0.5),
        Segment("scale", half, duration, 1.2),
    ]
    return Scenario(
        name=name,
        description=f"{formation.n} agents, {formation.m} leaders",
        dim=2,
        formation=formation,
        maneuver=Maneuver(formation, segments),
        alpha_1=alpha_1,
        alpha_2=alpha_2,
        dt=dt,
        duration=duration,
        integrator="exact",
        follower_law=follower_law,
        initial_offsets=np.zeros(formation.n, dtype=complex),
    )

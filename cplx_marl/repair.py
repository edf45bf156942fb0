r"""Graph repair after agent failures: the followers that read a failed agent re-wire.

When an agent fails (it stops and no longer takes part), every follower that reads it has
lost a neighbour, and the followers downstream of it lose their localization. :func:`repair`
builds the formation of the *live* agents:

- failed agents are removed; the live agents are renumbered, live leaders first, in their
  original order (:attr:`Repair.live` maps new indices to old ones);
- each follower that read a failed agent picks two new neighbours among the live agents that
  are already localized (the live leaders and the followers that stay two-reachable without
  it), nearest first, with the pair cost of :func:`cplx_marl.affine.graphs.complex_graph`;
  its weights come from the *nominal* configuration r, eq. (weight), as for any follower;
- every other follower keeps its two neighbours and weights;
- the result is a :class:`~cplx_marl.Formation`, so localizability (Definition "2dd") and
  two-reachability are checked again and W_ff is factorised once more. A follower whose best
  pair gives a singular W_ff tries its next pairs.

No repair exists when fewer than two leaders are alive (a follower needs two disjoint paths
from two distinct leaders), or when a follower has no usable pair; both raise a
:class:`~cplx_marl.errors.FormationError` that names the reason.
"""

from __future__ import annotations

import itertools
from collections.abc import Iterable
from dataclasses import dataclass

import numpy as np

from .errors import FormationError
from .formation import Formation

#: Live localized agents, nearest first, among which a re-wired follower picks its pair.
REPAIR_CANDIDATES = 8


@dataclass(frozen=True)
class Repair:
    """A repaired formation on the live agents.

    Attributes
    ----------
    formation : Formation
        The live agents' formation (renumbered, leaders first).
    live : ndarray of int
        ``live[a]`` is the original index of agent ``a`` of ``formation``.
    failed : tuple of int
        Original indices of the failed agents.
    rewired : dict
        Original follower index -> its new pair of neighbours (original indices).
    """

    formation: Formation
    live: np.ndarray
    failed: tuple[int, ...]
    rewired: dict[int, tuple[int, int]]

    def restrict(self, x: np.ndarray) -> np.ndarray:
        """A ``(..., n)`` array of the original formation restricted to the live agents."""
        return np.asarray(x)[..., self.live]


def _pair_cost(r: np.ndarray, i: int, j: int, k: int, d0: float) -> float:
    a, b, c = r[j] - r[i], r[k] - r[i], r[k] - r[j]
    if min(abs(a), abs(b), abs(c)) <= 1e-12 * max(d0, 1e-300):
        return np.inf
    return max(abs(a), abs(b)) / abs(c) + 0.5 * (abs(a) + abs(b)) / d0


def _ranked_pairs(r: np.ndarray, i: int, pool: list[int], candidates: int) -> list[tuple[int, int]]:
    pool = sorted(pool, key=lambda a: (abs(r[a] - r[i]), a))
    near = pool[:candidates]
    d0 = max(abs(r[near[0]] - r[i]), 1e-300)
    pairs = [(_pair_cost(r, i, j, k, d0), (j, k)) for j, k in itertools.combinations(near, 2)]
    pairs = [(c, p) for c, p in pairs if np.isfinite(c)]
    return [p for _, p in sorted(pairs)]


def repair(
    formation: Formation,
    failed: Iterable[int],
    *,
    candidates: int = REPAIR_CANDIDATES,
    max_condition: float | None = None,
) -> Repair:
    """The formation of the live agents after ``failed`` agents drop out (module docstring).

    Parameters
    ----------
    formation : Formation
        The nominal (planar) formation before the failures.
    failed : iterable of int
        Original indices of the failed agents (leaders or followers).
    candidates : int
        How many nearest localized live agents a re-wired follower considers (>= 2).
    max_condition : float, optional
        Passed to the repaired :class:`Formation`; default the original formation's.

    Raises
    ------
    FormationError
        Bad ``failed`` (not agents, repeated), fewer than two live leaders, no live
        follower left, or no pair of live neighbours that keeps the formation localizable.
    """
    if not isinstance(formation, Formation):
        raise FormationError(
            f"repair: argument 'formation' must be a planar Formation, got "
            f"{type(formation).__name__}"
        )
    n, m = formation.n, formation.m
    dead: set[int] = set()
    for a in failed:
        if isinstance(a, bool) or not isinstance(a, int | np.integer):
            raise FormationError(f"repair: argument 'failed' must hold agent indices, got {a!r}")
        a = int(a)
        if not 0 <= a < n:
            raise FormationError(f"repair: argument 'failed': {a} is not an agent (0..{n - 1})")
        if a in dead:
            raise FormationError(f"repair: argument 'failed' lists agent {a} twice")
        dead.add(a)
    if isinstance(candidates, bool) or not isinstance(candidates, int) or candidates < 2:
        raise FormationError(
            f"repair: argument 'candidates' must be an integer >= 2, got {candidates!r}"
        )
    live_leaders = [a for a in range(m) if a not in dead]
    live_followers = [a for a in range(m, n) if a not in dead]
    if len(live_leaders) < 2:
        raise FormationError(
            f"repair: no repair exists, only {len(live_leaders)} leader(s) alive after the "
            f"failures {sorted(dead)}: a follower needs two disjoint paths from two distinct "
            "leaders (two-reachability), so the formation is no longer localizable"
        )
    if not live_followers:
        raise FormationError(
            f"repair: no repair exists, no follower is alive after the failures {sorted(dead)}"
        )
    r = formation.r
    nbr = {m + g: tuple(int(x) for x in formation.neighbors[g]) for g in range(formation.n_f)}
    broken = [i for i in live_followers if dead & set(nbr[i])]

    def localized(pending: set[int]) -> set[int]:
        ok = set(live_leaders)
        changed = True
        while changed:
            changed = False
            for i in live_followers:
                if i not in ok and i not in pending and all(x in ok for x in nbr[i]):
                    ok.add(i)
                    changed = True
        return ok

    def build(choice: dict[int, tuple[int, int]]) -> Formation:
        live = live_leaders + live_followers
        new = {a: b for b, a in enumerate(live)}
        neighbors = {}
        for i in live_followers:
            j, k = choice.get(i, nbr[i])
            neighbors[new[i]] = (new[j], new[k])
        return Formation(
            r[live],
            neighbors,
            len(live_leaders),
            sparse=formation.sparse,
            max_condition=formation.max_condition if max_condition is None else max_condition,
            label=(formation.label + " (repaired)") if formation.label else "repaired formation",
        )

    # greedy placement: the broken follower nearest to the localized set goes first
    pending = set(broken)
    choice: dict[int, tuple[int, int]] = {}
    ranked: dict[int, list[tuple[int, int]]] = {}
    while pending:
        ok = localized(pending)
        i = min(pending, key=lambda f: (min(abs(r[a] - r[f]) for a in ok), f))
        pairs = _ranked_pairs(r, i, [a for a in ok if a != i], candidates)
        if not pairs:
            raise FormationError(
                f"repair: no repair exists for follower {i}: among the live localized agents "
                "no two are distinct from it and from each other in the nominal formation"
            )
        ranked[i] = pairs
        choice[i] = nbr[i] = pairs[0]  # later broken followers may read i
        pending.discard(i)
    last: FormationError | None = None
    for i in [None, *broken]:
        alternatives = [None] if i is None else ranked[i][1:]
        for pair in alternatives:
            trial = dict(choice)
            if pair is not None:
                trial[i] = pair
            try:
                F = build(trial)
            except FormationError as exc:
                last = exc
                continue
            live = np.array(live_leaders + live_followers, dtype=np.intp)
            return Repair(F, live, tuple(sorted(dead)), {k: trial[k] for k in broken})
    raise FormationError(f"repair: no repair exists after the failures {sorted(dead)}: {last}")

r"""Cooperation for learning leaders: the ``formation_maneuver_v1`` observation blocks and rewards.

The paper's information model for a leader (Assumption lle1 and the passage mission) is its
own position, its target (here: the mission) and what it can sense or be told. Version 1 of
the env appends to every ``leader_*`` observation what a leader can *sense or be told* about
the others, so that several leaders can agree on a maneuver from local views:

* ``other_leaders`` -- for each other leader j (in index order, ``m - 1`` slots):
  ``p_j - p_i``, ``v_j - v_i`` and a 0/1 mask, 1 where the leaders' communication graph
  (``comm_graph``) has the edge i-j (entries are 0 where the mask is 0);
* ``nearest_agents`` -- the ``k_nearest`` nearest other agents (leaders or followers) within
  ``sensing_radius``, nearest first: ``p_j - p_i``, ``v_j - v_i`` and a mask (padded slots 0),
  so that a leader sees the followers it pulls along;
* ``wall_geometry`` (``passage``) -- the nearest point of the upper and of the lower wall and
  the two corners of the gap's mouth (entry side), each minus the leader's position
  (:func:`~cplx_marl.envs.tasks.wall_features`; in 3-D without a window the walls are
  infinite in z and every z entry is 0; with a ``window_height`` the nearest points are those
  of the wall's upper and lower half in 3-D and the corners carry the window's z edges).

Velocities are the last step's ``(x(t) - x(t - dt)) / dt``. The new blocks are not noised by
``observation_noise`` (the v0 blocks are, as in v0), so the v0 part of a v1 observation
equals the v0 observation for the same seed.

``reward_sharing`` mixes a leader's (and a follower agent's) individual collision term with
the **team** term: ``(1 - w) * individual + w * team`` with ``w = 0`` for ``"individual"``
(v0's rewards), ``1`` for ``"team"`` or a number in [0, 1]. Progress, formation error and
success are already team terms in v0 (they read the centroid of all agents and every
follower's error); the team collision term is ``-collision_weight`` at every step at which
*any* agent of the formation (followers included) is in collision. Infos stay decomposed:
``reward_collision`` is the weighted individual part and ``reward_team_collision`` the
weighted team part, so the reward terms still sum to the reward.

``clearance_weight`` (>= 0, default 0: off) and ``clearance_distance`` (> 0, default 0.25)
add a dense **team** shaping term ``reward_clearance`` that warns before a collision. The
*clearance* of a formation is its smallest margin to a collision,
``c = min(min_ij |p_i - p_j| - safety_radius, min_i dist(p_i, walls) - agent_radius)`` (the
wall part in ``passage`` only), and every leader and follower agent gets
``-clearance_weight * clip(1 - c / clearance_distance, 0, 1)`` per step: 0 while every
margin exceeds ``clearance_distance``, growing linearly to ``-clearance_weight`` at contact.
With ``clearance_region = "after_gap"`` (``passage`` only) the term counts only at steps at
which every agent is past the walls (x beyond the walls' far face): the formation is asked to
open up again after the gap, while the squeeze through it is left to the collision term.
Both parts count because the learned passage leaders failed on both: a wall clipped at the
gap's mouth, and -- more often -- a formation left shrunk after the gap until two agents
touched. The key ``reward_clearance`` is in the infos only with ``clearance_weight > 0``.

``wall_clearance_weight`` (>= 0, default 0: off; ``passage`` only) and
``wall_clearance_distance`` (> 0, default 0.15) add a second team term,
``reward_wall_clearance``, of the same ramp on the wall margin alone,
``min_i dist(p_i, walls) - agent_radius``, at every step. It exists beside the first so that
one run can ask for both: the formation to open up after the gap (``clearance_region =
"after_gap"``) and to keep off the walls at the gap's mouth, the last failure of the learned
leaders (models/README.md, study 1c), without the pairwise margin, which must shrink in the squeeze,
counting before the gap. Its key is in the infos only with ``wall_clearance_weight > 0``.

``heading_weight`` (>= 0, default 0: off; ``passage`` only) adds the team term
``reward_heading``, ``-heading_weight * (1 - cos theta) / 2`` per step, where theta is the
rotation of the leaders' best similar copy ``a s_L + b`` of their nominal shape in the complex
(x-y) plane, ``theta = arg a`` (:func:`leader_heading_penalty`). The passage mission is a
target formation of eq. (pro) with theta = 0 (translation and scale only), and its formation
term (``leader_shape_residual``) is blind to theta: any rotated copy is "in formation". The
3-D passage leaders learned to turn the whole formation about 180 degrees before the window
and to fly it backwards (docs/passage.md, "Heading"); this term prices that turn, 0 when the
formation keeps its heading and the full weight when it is reversed. Its key is in the infos
only with ``heading_weight > 0``.

The v1 arguments (each range-checked, the error naming it):

* ``reward_sharing`` -- ``"individual"`` (default), ``"team"`` or a mix weight in [0, 1];
* ``sensing_radius`` -- range of ``nearest_agents``, > 0, may be inf (default twice the
  formation radius);
* ``k_nearest`` -- slots of ``nearest_agents``, integer >= 0 (default 3);
* ``comm_graph`` -- ``"complete"`` (default), ``"ring"``, ``"none"`` or a list of edges;
* ``clearance_weight`` -- weight of ``reward_clearance``, finite >= 0 (default 0: off);
* ``clearance_distance`` -- margin below which ``reward_clearance`` is nonzero, finite > 0
  (default 0.25);
* ``clearance_region`` -- ``"everywhere"`` (default) or ``"after_gap"`` (``passage`` only);
* ``wall_clearance_weight`` -- weight of ``reward_wall_clearance``, finite >= 0 (default 0:
  off; > 0 needs ``passage``);
* ``wall_clearance_distance`` -- wall margin below which ``reward_wall_clearance`` is
  nonzero, finite > 0 (default 0.15);
* ``heading_weight`` -- weight of ``reward_heading``, finite >= 0 (default 0: off; > 0 needs
  ``passage``).

Everything here is a pure function of arrays (batch axis first) plus
:class:`CooperativeBatch`, the batched engine with these blocks and rewards and a cheap
global state for a centralised critic (:meth:`CooperativeBatch.critic_state`).
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from .batched import FormationBatch, StepResult
from .config import ConfigError, FormationManeuverConfig
from .nearest import nearest_others
from .tasks import wall_features

#: The arguments that ``formation_maneuver_v1`` adds to v0's.
V1_ARGUMENTS = (
    "reward_sharing",
    "sensing_radius",
    "k_nearest",
    "comm_graph",
    "clearance_weight",
    "clearance_distance",
    "clearance_region",
    "wall_clearance_weight",
    "wall_clearance_distance",
    "progress_potential",
    "heading_weight",
)
COMM_GRAPHS = ("complete", "ring", "none")
#: Where ``reward_clearance`` counts: at every step, or only once the whole formation is past
#: the passage walls (the observed failure of the learned leaders: a formation left shrunk
#: after the gap), so that the squeeze through the gap is not penalised.
CLEARANCE_REGIONS = ("everywhere", "after_gap")
#: What the passage ``progress`` reward's potential measures: the centroid's path to the goal
#: through the gap centre (v0), or the mean over agents of each agent's path through the
#: part of the opening it can use (:meth:`~cplx_marl.envs.tasks.MissionArrays.agent_potential`).
PROGRESS_POTENTIALS = ("centroid", "agents")


def _err(name: str, message: str) -> ConfigError:
    return ConfigError(f"formation_maneuver_v1: argument {name!r}: {message}")


# ---------------------------------------------------------------------- argument checks
def _finite_number(name: str, value: Any, positive: bool) -> float:
    """``value`` as a float if it is a finite number > 0 (``positive``) or >= 0, else a
    :class:`ConfigError` naming ``name``."""
    bound = "> 0" if positive else ">= 0"
    if (
        isinstance(value, bool)
        or not isinstance(value, int | float | np.integer | np.floating)
        or not math.isfinite(value)
        or not (value > 0 if positive else value >= 0)
    ):
        raise _err(name, f"must be a finite number {bound}, got {value!r}")
    return float(value)


def reward_sharing_weight(value: Any) -> float:
    """The team weight w of ``reward_sharing``: 0 (``"individual"``), 1 (``"team"``) or a number
    in [0, 1]; anything else raises :class:`ConfigError` naming ``reward_sharing``."""
    if isinstance(value, str):
        try:
            return {"individual": 0.0, "team": 1.0}[value]
        except KeyError:
            raise _err(
                "reward_sharing",
                f"must be 'individual', 'team' or a mix weight in [0, 1], got {value!r}",
            ) from None
    if isinstance(value, bool) or not isinstance(value, int | float | np.integer | np.floating):
        raise _err(
            "reward_sharing",
            f"must be 'individual', 'team' or a mix weight in [0, 1], got {value!r}",
        )
    w = float(value)
    if not (0.0 <= w <= 1.0):
        raise _err("reward_sharing", f"mix weight must be in [0, 1], got {value!r}")
    return w


def comm_adjacency(value: Any, m: int) -> np.ndarray:
    """``(m, m)`` bool adjacency of the leaders' communication graph (no self loops).

    ``"complete"`` (every pair), ``"ring"`` (i - i+1 mod m), ``"none"`` or a list of
    undirected edges ``[[i, j], ...]`` between leader indices.
    """
    A = np.zeros((m, m), dtype=bool)
    if isinstance(value, str):
        if value == "complete":
            A[:] = True
        elif value == "ring":
            for i in range(m):
                A[i, (i + 1) % m] = A[(i + 1) % m, i] = True
        elif value != "none":
            raise _err(
                "comm_graph",
                f"must be one of {', '.join(map(repr, COMM_GRAPHS))} or a "
                f"list of leader index pairs, got {value!r}",
            )
    else:
        try:
            edges = [tuple(e) for e in value]
        except TypeError:
            raise _err(
                "comm_graph",
                f"must be one of {', '.join(map(repr, COMM_GRAPHS))} or a "
                f"list of leader index pairs, got {value!r}",
            ) from None
        for e in edges:
            if (
                len(e) != 2
                or any(
                    isinstance(i, bool) or not isinstance(i, int | np.integer) or not 0 <= i < m
                    for i in e
                )
                or e[0] == e[1]
            ):
                raise _err(
                    "comm_graph",
                    f"edge {list(e)!r} is not a pair of two different leader indices in 0..{m - 1}",
                )
            A[e[0], e[1]] = A[e[1], e[0]] = True
    np.fill_diagonal(A, False)
    return A


@dataclass(frozen=True)
class CooperationConfig:
    """The v1 arguments (module docstring), checked on construction."""

    reward_sharing: str | float = "individual"
    """``"individual"`` (v0), ``"team"`` or a mix weight in [0, 1]."""
    sensing_radius: float | None = None
    """Radius within which a leader senses other agents (> 0, may be ``inf``); default twice
    the formation's radius max_i |s_i| (the whole nominal formation from any leader)."""
    k_nearest: int = 3
    """Sensed agents per leader (>= 0; padded with a 0 mask if fewer are in range)."""
    comm_graph: Any = "complete"
    """The leaders' communication graph (:func:`comm_adjacency`)."""
    clearance_weight: float = 0.0
    """Weight of the team shaping term ``reward_clearance`` (>= 0, finite; 0: off)."""
    clearance_distance: float = 0.25
    """Margin to a collision below which ``reward_clearance`` is nonzero (> 0, finite)."""
    clearance_region: str = "everywhere"
    """``"everywhere"`` or ``"after_gap"`` (:data:`CLEARANCE_REGIONS`; the latter ``passage``
    only): where ``reward_clearance`` counts."""
    wall_clearance_weight: float = 0.0
    """Weight of the team term ``reward_wall_clearance`` (>= 0, finite; 0: off)."""
    wall_clearance_distance: float = 0.15
    """Wall margin below which ``reward_wall_clearance`` is nonzero (> 0, finite)."""
    progress_potential: str = "centroid"
    """``"centroid"`` or ``"agents"`` (:data:`PROGRESS_POTENTIALS`; the latter ``passage``
    only): the potential whose increase is the ``progress`` reward."""
    heading_weight: float = 0.0
    """Weight of the team term ``reward_heading`` (>= 0, finite; 0: off; ``passage`` only)."""

    def __post_init__(self) -> None:
        reward_sharing_weight(self.reward_sharing)
        r = self.sensing_radius
        if r is not None:
            if (
                isinstance(r, bool)
                or not isinstance(r, int | float | np.integer | np.floating)
                or math.isnan(r)
                or not r > 0
            ):
                raise _err("sensing_radius", f"must be a number > 0 (inf allowed), got {r!r}")
        k = self.k_nearest
        if isinstance(k, bool) or not isinstance(k, int | np.integer) or k < 0:
            raise _err("k_nearest", f"must be an integer >= 0, got {k!r}")
        if isinstance(self.comm_graph, list):
            object.__setattr__(self, "comm_graph", [list(e) for e in self.comm_graph])
        comm_adjacency(self.comm_graph, 64)  # form check; index range is checked per env
        _finite_number("clearance_weight", self.clearance_weight, positive=False)
        _finite_number("clearance_distance", self.clearance_distance, positive=True)
        if self.clearance_region not in CLEARANCE_REGIONS:
            raise _err(
                "clearance_region",
                f"must be one of {', '.join(map(repr, CLEARANCE_REGIONS))}, "
                f"got {self.clearance_region!r}",
            )
        _finite_number("wall_clearance_weight", self.wall_clearance_weight, positive=False)
        _finite_number("wall_clearance_distance", self.wall_clearance_distance, positive=True)
        if self.progress_potential not in PROGRESS_POTENTIALS:
            raise _err(
                "progress_potential",
                f"must be one of {', '.join(map(repr, PROGRESS_POTENTIALS))}, "
                f"got {self.progress_potential!r}",
            )
        _finite_number("heading_weight", self.heading_weight, positive=False)

    @property
    def team_weight(self) -> float:
        return reward_sharing_weight(self.reward_sharing)

    def check_task(self, task: str) -> None:
        """A :class:`ConfigError` naming the first argument set to an option that needs the
        ``passage`` walls when ``task`` is another task (called by the engine and by
        ``TrainConfig``, so that a training run is refused before its folder is made)."""
        if task == "passage":
            return
        if self.clearance_region == "after_gap":
            raise _err(
                "clearance_region",
                f"'after_gap' needs task='passage' (walls and a gap), got task={task!r}",
            )
        if self.wall_clearance_weight > 0:
            raise _err(
                "wall_clearance_weight", f"> 0 needs task='passage' (walls), got task={task!r}"
            )
        if self.progress_potential == "agents":
            raise _err(
                "progress_potential",
                f"'agents' needs task='passage' (walls and a gap), got task={task!r}",
            )
        if self.heading_weight > 0:
            # track's target formation rotates with the maneuver's theta(t): heading 0 is
            # the passage mission's target only
            raise _err(
                "heading_weight",
                f"> 0 needs task='passage' (a mission without rotation), got task={task!r}",
            )

    @classmethod
    def from_kwargs(cls, **kwargs: Any) -> CooperationConfig:
        unknown = sorted(set(kwargs) - set(V1_ARGUMENTS))
        if unknown:
            raise _err(unknown[0], f"unknown v1 argument; v1 adds {', '.join(V1_ARGUMENTS)}")
        return cls(**kwargs)


def split_v1_kwargs(kwargs: dict[str, Any]) -> tuple[dict[str, Any], dict[str, Any]]:
    """``(v0 arguments, v1 arguments)`` of a ``formation_maneuver_v1`` keyword dict."""
    v0 = {k: v for k, v in kwargs.items() if k not in V1_ARGUMENTS}
    v1 = {k: v for k, v in kwargs.items() if k in V1_ARGUMENTS}
    return v0, v1


# ---------------------------------------------------------------------- observation blocks
def other_leaders_block(x: np.ndarray, v: np.ndarray, m: int, adjacency: np.ndarray) -> np.ndarray:
    """``(B, m, (m - 1) (2 d + 1))``: for each leader i and each other leader j (index order),
    ``[p_j - p_i, v_j - v_i, mask_ij]``, zeros where the graph has no edge i-j."""
    B, _, d = x.shape
    if m < 2:
        return np.zeros((B, m, 0))
    others = np.array([[j for j in range(m) if j != i] for i in range(m)], dtype=np.intp)
    mask = adjacency[np.arange(m)[:, None], others].astype(float)[None, :, :, None]
    xl, vl = x[:, :m], v[:, :m]
    rel = np.concatenate(
        [xl[:, others] - xl[:, :, None], vl[:, others] - vl[:, :, None], np.ones((B, m, m - 1, 1))],
        axis=-1,
    )
    return (rel * mask).reshape(B, m, -1)


def nearest_agents_block(x: np.ndarray, v: np.ndarray, m: int, k: int, radius: float) -> np.ndarray:
    """``(B, m, k (2 d + 1))``: for each leader its ``k`` nearest other agents within
    ``radius``, nearest first, ``[p_j - p_i, v_j - v_i, 1]``; empty slots are all 0."""
    return nearest_others(x, v, slice(0, m), k, radius)


def wall_block(xl: np.ndarray, rects: np.ndarray) -> np.ndarray:
    """``(B, m, 4 d)``: nearest point of the upper and of the lower wall, then the upper and
    lower corner of the gap's mouth (entry side), each minus the leader's position.

    ``xl`` are the leaders' world positions ``(B, m, d)``; ``rects`` the walls ``(B, 2, 4)``
    as rows ``(x0, x1, y0, y1)`` (upper wall first, :meth:`PassageGeometry.rectangles`).
    """
    return _wall_points(xl, rects)


#: Columns of ``rects.reshape(B, 8)`` (rows ``x0, x1, y0, y1`` of the upper, then the lower
#: wall) that bound each of the 4 points of :func:`wall_block` from below, then from above,
#: as (x, y) pairs: the two walls' rectangles, then each corner of the gap's mouth as a
#: degenerate box (upper wall's x0 with its y0, upper wall's x0 with the lower wall's y1).
_WALL_BOUNDS = np.array([0, 2, 4, 6, 0, 2, 0, 7, 1, 3, 5, 7, 0, 2, 0, 7], dtype=np.intp)


@functools.lru_cache(maxsize=64)
def _wall_index(m: int, d: int) -> tuple[np.ndarray, np.ndarray]:
    """Gather indices of :func:`_wall_points`: leader i's (x, y) for each of its 4 points,
    into ``xl.reshape(B, m d)``, and the points' lower then upper bounds, into
    ``rects.reshape(B, 8)``; each ``(m 4 2)`` in (leader, point, x/y) order."""
    pos = (np.arange(m)[:, None, None] * d + np.arange(2)[None, None, :]).repeat(4, axis=1)
    lo, hi = _WALL_BOUNDS[:8].reshape(4, 2), _WALL_BOUNDS[8:].reshape(4, 2)
    bounds = np.concatenate([np.tile(lo, (m, 1, 1)).ravel(), np.tile(hi, (m, 1, 1)).ravel()])
    return pos.ravel(), bounds


def _wall_points(xl: np.ndarray, rects: np.ndarray) -> np.ndarray:
    """:func:`wall_block` as ``(B, m, 4 d)``: every point is the leader's position clamped
    into a box (a wall, or a corner as a box of zero size, where the clamp gives the corner
    exactly), minus the position."""
    B, m, d = xl.shape
    pos, bounds = _wall_index(m, d)
    gathered = np.concatenate(
        [xl.reshape(B, m * d).take(pos, axis=1), rects.reshape(B, 8).take(bounds, axis=1)], axis=1
    )
    return _clamp_walls(gathered, B, m, d)


def _clamp_walls(gathered: np.ndarray, batch: int, m: int, d: int) -> np.ndarray:
    """``(B, m, 4 d)`` wall points from ``[positions | lower bounds | upper bounds]``, each
    ``m 4 2`` columns in (leader, point, x/y) order (:func:`_wall_index`): three same-shape
    operations for all points, because this runs at every step and reset and numpy's
    per-call cost, not the arithmetic, dominates at this size."""
    q = m * 8
    p, lo, hi = gathered[:, :q], gathered[:, q : 2 * q], gathered[:, 2 * q :]
    pts = np.minimum(np.maximum(p, lo), hi) - p
    if d > 2:  # the walls are infinite along z
        pts = np.concatenate([pts.reshape(batch, m, 4, 2), np.zeros((batch, m, 4, d - 2))], axis=-1)
    return pts.reshape(batch, m, 4 * d)


@functools.lru_cache(maxsize=64)
def _block_index(batch: int, m: int, n: int, d: int, adjacency: bytes, walls: bool) -> tuple:
    """Gather plan of :func:`_leader_parts`, built once per shape and graph.

    A formation's ``row`` is ``[x (n d) | v (n d) | 1 | 0 | rects (8)]`` (the walls only
    with ``walls``). For ``w = 2 d + 1`` fields ``[p, v, 1]``:

    * ``take_j``, ``take_i``: columns of ``row`` such that ``row[take_j][:L] - row[take_i]``
      is ``[p_j - p_i, v_j - v_i, 1]`` for every leader i and every other agent j in index
      order (``L = m (n - 1) w`` columns, the candidates of ``nearest_agents``), then for
      every leader i and every other *leader* j (``other_leaders``); ``take_j`` goes on
      with the wall geometry's positions and bounds (:func:`_wall_points`);
    * ``mask``: the other-leader 0/1 mask per column (None when every edge is there:
      multiplying by 1 changes nothing); ``onezero`` ``(batch, 2)`` the constant columns;
    * ``near_offsets``, ``d2_offsets`` ``(batch, m, 1)``: the row starts that make a
      candidate index a flat index of the difference rows and of the distances.
    """
    A = np.frombuffer(adjacency, dtype=bool).reshape(m, m)
    w, nd = 2 * d + 1, n * d
    fields = np.arange(w)

    def columns(agent: np.ndarray, constant: int) -> np.ndarray:
        a, f = agent[..., None], fields
        pos, vel = a * d + f, nd + a * d + f - d
        return np.where(f < d, pos, np.where(f < 2 * d, vel, constant)).reshape(-1)

    cand = np.array([[j for j in range(n) if j != i] for i in range(m)], dtype=np.intp)
    others = cand[:, : m - 1]  # the other leaders are the first candidates
    lead = np.arange(m)[:, None]
    take_j = [columns(cand, 2 * nd), columns(others, 2 * nd)]
    take_i = [
        columns(np.broadcast_to(lead, cand.shape), 2 * nd + 1),
        columns(np.broadcast_to(lead, others.shape), 2 * nd + 1),
    ]
    if walls:
        pos, bounds = _wall_index(m, d)
        take_j += [pos, 2 * nd + 2 + bounds]
    mask = np.repeat(A[lead, others].astype(float).reshape(-1), w)[None, :]
    if m < 2 or mask.all():
        mask = None
    n_rows = (m * (n - 1) + m * (m - 1)) if n > 1 else 0  # difference rows per formation
    near_offsets = np.arange(batch)[:, None, None] * n_rows + lead[None] * (n - 1)
    d2_offsets = (np.arange(batch * m) * (n - 1)).reshape(batch, m, 1)
    return (
        np.concatenate(take_j),
        np.concatenate(take_i),
        mask,
        np.tile([1.0, 0.0], (batch, 1)),
        near_offsets,
        d2_offsets,
    )


def _leader_parts(
    x: np.ndarray,
    v: np.ndarray,
    m: int,
    adjacency: np.ndarray,
    k: int,
    radius: float,
    rects: np.ndarray | None,
) -> list[np.ndarray]:
    """The blocks of :func:`leader_blocks` as a list of ``(B, m, size_i)`` arrays: every
    difference, the other leaders and the wall points come from two gathers of one row
    per formation (:func:`_block_index`)."""
    B, n, d = x.shape
    w = 2 * d + 1
    walls = rects is not None
    take_j, take_i, mask, onezero, near_offsets, d2_offsets = _block_index(
        B, m, n, d, np.ascontiguousarray(adjacency, dtype=bool).tobytes(), walls
    )
    cols = [x.reshape(B, n * d), v.reshape(B, n * d), onezero]
    if walls:
        cols.append(rects.reshape(B, 8))
    row = np.concatenate(cols, axis=1)
    gathered = row.take(take_j, axis=1)
    n_diff = take_i.size
    diff = gathered[:, :n_diff] - row.take(take_i, axis=1)
    n_near = m * (n - 1) * w  # candidates first, then the other leaders
    parts = []
    if m > 1:
        other = diff[:, n_near:]
        if mask is not None:
            other = other * mask
        parts.append(other.reshape(B, m, (m - 1) * w))
    if k > 0 and n > 1:
        cand = diff[:, :n_near].reshape(B, m, n - 1, w)
        d2 = cand[..., 0] * cand[..., 0]  # |p_j - p_i|^2, summed in order as einsum does
        for c in range(1, d):
            d2 += cand[..., c] * cand[..., c]
        # A stable sort of the candidates (every agent but i, in index order), then the
        # taken slots beyond the radius masked: nearest_agents_block's blocks, which sets
        # i itself and the agents beyond the radius to inf before its stable sort -- the
        # agents within the radius come first and in the same order either way.
        kk = min(k, n - 1)
        order = np.argsort(d2, axis=2, kind="stable")[:, :, :kk]
        near = diff.reshape(-1, w).take((order + near_offsets).reshape(-1), axis=0)
        near *= (d2.reshape(-1).take((order + d2_offsets).reshape(-1)) <= radius * radius)[:, None]
        parts.append(near.reshape(B, m, kk * w))
        if kk < k:
            parts.append(np.zeros((B, m, (k - kk) * w)))
    elif k > 0:
        parts.append(np.zeros((B, m, k * w)))
    if walls:
        parts.append(_clamp_walls(gathered[:, n_diff:], B, m, d))
    return parts


def leader_blocks(
    x: np.ndarray,
    v: np.ndarray,
    m: int,
    adjacency: np.ndarray,
    k: int,
    radius: float,
    rects: np.ndarray | None,
) -> np.ndarray:
    """``other_leaders | nearest_agents [| wall_geometry]`` of every leader, ``(B, m, size)``.

    Equal to concatenating :func:`other_leaders_block`, :func:`nearest_agents_block` and
    :func:`wall_block` (``rects`` None: no walls), entry by entry (a test checks it), with
    the relative positions and velocities formed once and few array operations (the engine
    calls :func:`_leader_parts`, these blocks before the one concatenation): at its sizes
    (B x 3 leaders x 6 agents) numpy's cost per call, not the arithmetic, is what a step pays.
    """
    parts = _leader_parts(x, v, m, adjacency, k, radius, rects)
    if not parts:
        return np.zeros((x.shape[0], m, 0))
    return np.concatenate(parts, axis=-1)


def cooperation_layout(m: int, d: int, k: int, passage: bool) -> list[tuple[str, int]]:
    """The blocks v1 appends to a leader's v0 observation, ``(name, size)``."""
    out = [("other_leaders", max(m - 1, 0) * (2 * d + 1)), ("nearest_agents", k * (2 * d + 1))]
    if passage:
        out.append(("wall_geometry", 4 * d))
    return out


# ---------------------------------------------------------------------- rewards
def share_collision(
    individual: np.ndarray, any_collision: np.ndarray, collision_weight: float, team_weight: float
) -> tuple[np.ndarray, np.ndarray]:
    """``(weighted individual term, weighted team term)``, both ``(B, count)``.

    ``individual`` is the agent's own weighted collision term ``(B, count)`` (``-weight`` or
    0), ``any_collision`` ``(B,)`` whether any agent of the formation collides.
    """
    w = float(team_weight)
    # w * where(any, -weight, 0) + 0.0 entry by entry, with the product taken once
    team = np.where(any_collision, w * -float(collision_weight) + 0.0, 0.0)[:, None]
    team = team.repeat(individual.shape[1], axis=1)
    if w == 1.0:  # (1 - w) * individual + 0.0 is exactly 0 (the term is finite)
        return np.zeros_like(individual), team
    return (1.0 - w) * individual + 0.0, team


def clearance_penalty(
    dmin: np.ndarray | None,
    wall_distance: np.ndarray | None,
    safety_radius: float,
    agent_radius: float,
    weight: float,
    distance: float,
) -> np.ndarray:
    """The weighted team clearance term ``(B,)`` (module docstring): ``-weight * clip(1 - c /
    distance, 0, 1)`` with the clearance ``c = min(dmin - safety_radius, min_i wall_distance
    - agent_radius)``; ``dmin`` ``(B,)`` is the minimum pairwise distance (None: the wall
    margin alone, ``reward_wall_clearance``), ``wall_distance`` ``(B, n)`` each agent's
    distance to the nearest wall (None: no walls). One of the two must be given."""
    walls = None if wall_distance is None else wall_distance.min(axis=1) - agent_radius
    if dmin is None:
        c = walls
    else:
        c = dmin - safety_radius
        if walls is not None:
            c = np.minimum(c, walls)
    return -float(weight) * np.clip(1.0 - c / float(distance), 0.0, 1.0) + 0.0


def leader_heading(x: np.ndarray, shape: np.ndarray, m: int) -> np.ndarray:
    """The leaders' heading theta ``(...)`` in (-pi, pi] of positions ``x`` ``(..., n, d)``
    against the nominal ``shape`` ``(n, d)``: the angle of ``a`` in the least-squares fit
    ``p_L ~ a s_L + b`` over the m leaders in the complex x-y plane (eq. pro with beta = b and
    h e^{i theta} = a). A degenerate fit (a = 0: every leader at one point) has theta = 0."""
    s = shape[:m, 0] + 1j * shape[:m, 1]
    s = s - s.mean()
    p = x[..., :m, 0] + 1j * x[..., :m, 1]
    p = p - p.mean(axis=-1, keepdims=True)
    a = p @ np.conj(s)  # the fit's a times |s|^2 > 0: the same angle
    return np.angle(a)


def leader_heading_penalty(x: np.ndarray, shape: np.ndarray, m: int, weight: float) -> np.ndarray:
    """The weighted team heading term ``(B,)`` (module docstring): ``-weight * (1 - cos
    theta) / 2`` with theta :func:`leader_heading` of ``x`` ``(B, n, d)``; 0 at the mission's
    heading theta = 0, ``-weight`` with the formation reversed."""
    theta = leader_heading(x, shape, m)
    return -float(weight) * 0.5 * (1.0 - np.cos(theta)) + 0.0


# ---------------------------------------------------------------------- the engine
class CooperativeBatch(FormationBatch):
    """:class:`FormationBatch` with v1's leader blocks and reward sharing (``coop`` given) and
    a global state for a centralised critic.

    Parameters
    ----------
    config : FormationManeuverConfig
    num_formations : int
    coop : CooperationConfig, optional
        ``None``: v0 observations and rewards (only :meth:`critic_state` is added).
    """

    def __init__(
        self,
        config: FormationManeuverConfig,
        num_formations: int = 1,
        coop: CooperationConfig | None = None,
    ) -> None:
        super().__init__(config, num_formations)
        self.coop = coop
        self.terminal_states: dict[int, np.ndarray] = {}
        self.record_terminal_states = False
        if coop is None:
            return
        self.comm = comm_adjacency(coop.comm_graph, self.m)
        R = float(np.max(np.linalg.norm(self.nominal, axis=1)))
        self.sensing_radius = 2.0 * R if coop.sensing_radius is None else float(coop.sensing_radius)
        self.k_nearest = int(coop.k_nearest)
        self.team_weight = coop.team_weight
        self.clearance_weight = float(coop.clearance_weight)
        self.clearance_distance = float(coop.clearance_distance)
        self.clearance_after_gap = coop.clearance_region == "after_gap"
        self.wall_clearance_weight = float(coop.wall_clearance_weight)
        self.wall_clearance_distance = float(coop.wall_clearance_distance)
        self.agent_progress = coop.progress_potential == "agents"
        self.heading_weight = float(coop.heading_weight)
        coop.check_task(self.config.task)
        self.coop_layout = cooperation_layout(
            self.m, self.dim, self.k_nearest, self.config.task == "passage"
        )
        self.coop_size = sum(s for _, s in self.coop_layout)

    # ------------------------------------------------------------ layouts
    def leader_layout(self) -> list[tuple[str, int]]:
        """Blocks of a leader observation (v0's, then v1's)."""
        base = self.obs_model.layout("leader")
        return base + (self.coop_layout if self.coop is not None else [])

    def obs_size(self, kind: str) -> int:
        extra = self.coop_size if self.coop is not None and kind == "leader" else 0
        return self.obs_model.size(kind) + extra

    # ------------------------------------------------------------ observations
    def observe(self, idx=None) -> dict[str, np.ndarray]:
        obs = super().observe(idx)
        if self.coop is None or "leader" not in obs:
            return obs
        sl = slice(None) if idx is None else idx
        M = self.missions
        window = M is not None and M.has_window
        # with a window the wall is 3-D (lintel and sill): wall_geometry, the last block, is
        # the whole wall's (wall_features; without a window it equals wall_block's exactly),
        # so the planar wall points are not formed at all
        rects = None if M is None or window else M.rects[sl]
        parts = _leader_parts(
            self.x[sl], self.v[sl], self.m, self.comm, self.k_nearest, self.sensing_radius, rects
        )
        if window:
            parts.append(wall_features(self.x[sl][:, : self.m], M, sl))
        # one concatenation, cast to float32 on the way (as astype would round)
        obs["leader"] = np.concatenate([obs["leader"], *parts], axis=-1, dtype=np.float32)
        return obs

    # ------------------------------------------------------------ rewards
    @property
    def reward_keys(self) -> tuple[str, ...]:
        keys = super().reward_keys
        if self.coop is None:
            return keys
        i = keys.index("reward_collision") + 1
        extra = ("reward_team_collision",)
        if self.clearance_weight > 0:
            extra += ("reward_clearance",)
        if self.wall_clearance_weight > 0:
            extra += ("reward_wall_clearance",)
        if self.heading_weight > 0:
            extra += ("reward_heading",)
        return keys[:i] + extra + keys[i:]

    agent_progress = False

    def _potential_and_success(self) -> tuple[np.ndarray, np.ndarray]:
        """v0's potential and success, or (``progress_potential="agents"``) the mean over all
        agents of :meth:`~cplx_marl.envs.tasks.MissionArrays.agent_potential` (margin: the
        agent radius, at which an agent touches the wall) with the centroid's success."""
        if not self.agent_progress:
            return super()._potential_and_success()
        per_agent = self.missions.agent_potential(self.x, self.agent_radius)
        return per_agent.mean(axis=1), self.missions.success(self.centroids())

    def _score(self, acts: dict[str, np.ndarray]) -> StepResult:
        res = super()._score(acts)
        if self.coop is None:
            return res
        wc = self.config.reward_weights.collision
        # the shaping terms (B, 1), in reward_keys order; the wall distances are found once
        shaping: dict[str, np.ndarray] = {}
        walls = None
        if self.missions is not None and (
            self.clearance_weight > 0 or self.wall_clearance_weight > 0
        ):
            walls = self.missions.obstacle_distance(self.x)
        if self.clearance_weight > 0:
            clear = clearance_penalty(
                res.min_pairwise_distance,
                walls,
                self.safety_radius,
                self.agent_radius,
                self.clearance_weight,
                self.clearance_distance,
            )
            if self.clearance_after_gap:
                clear = np.where(self.missions.past_walls(self.x), clear, 0.0)
            shaping["reward_clearance"] = clear[:, None]
        if self.wall_clearance_weight > 0:
            shaping["reward_wall_clearance"] = clearance_penalty(
                None,
                walls,
                self.safety_radius,
                self.agent_radius,
                self.wall_clearance_weight,
                self.wall_clearance_distance,
            )[:, None]
        if self.heading_weight > 0:
            shaping["reward_heading"] = leader_heading_penalty(
                self.x, self.nominal, self.m, self.heading_weight
            )[:, None]
        for kind in self.kinds:
            if kind == "commander":  # already counts every agent's collision
                continue
            terms = res.terms[kind]
            own, team = share_collision(
                terms["reward_collision"], res.collision, wc, self.team_weight
            )
            reward = res.rewards[kind] - terms["reward_collision"]
            if self.team_weight != 1.0:  # else own is 0
                reward += own
            reward += team
            shaped = {key: term.repeat(own.shape[1], axis=1) for key, term in shaping.items()}
            for term in shaped.values():
                reward += term
            res.rewards[kind] = reward
            new = {}
            for name, val in terms.items():
                new[name] = own if name == "reward_collision" else val
                if name == "reward_collision":
                    new["reward_team_collision"] = team
                    new.update(shaped)
            res.terms[kind] = new
        res.joint = None  # the kinds' rewards and terms were rewritten: the joint block is stale
        return res

    # ------------------------------------------------------------ centralised critic
    def critic_layout(self) -> list[tuple[str, int]]:
        """:meth:`critic_state` blocks: ``state()`` without its ``reference_targets`` block."""
        return [(n, s) for n, s in self.obs_model.layout("state") if n != "reference_targets"]

    def critic_size(self) -> int:
        return sum(s for _, s in self.critic_layout())

    def critic_state(self, idx=None) -> np.ndarray:
        """Global states ``(len(idx), size)`` for a centralised critic: every agent's position
        and velocity, the time and the mission -- the blocks of ``state()`` except the scripted
        plan's ``reference_targets`` (the learned leaders do not follow that plan). When this
        was written ``state()`` cost 12 ms per call at B = 32 (15x a step); with the vectorised
        passage reference it costs about 0.26 ms against 0.03 ms for this (measured on the
        shared 2 cores), so feeding the full ``state()`` to the critic is now affordable; the
        shipped model was trained on this layout."""
        sl = slice(None) if idx is None else idx
        x, v, t = self.x[sl], self.v[sl], self.t[sl]
        B = x.shape[0]
        parts = [x.reshape(B, -1), v.reshape(B, -1), t[:, None]]
        if self.missions is not None:
            M = self.missions
            parts += [M.start[sl], M.gap_center[sl], M.goal[sl], M.mission[sl]]
        return np.concatenate(parts, axis=1).astype(np.float32)

    def reset(self, idx=None, seeds=None) -> dict[str, np.ndarray]:
        if self.record_terminal_states and idx is not None:
            rows = np.asarray(idx, dtype=np.intp)
            states = self.critic_state(rows)
            self.terminal_states = {int(b): states[r] for r, b in enumerate(rows)}
        return super().reset(idx, seeds)

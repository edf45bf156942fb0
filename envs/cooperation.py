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

Everything here is a pure function of arrays (batch axis first) plus
:class:`CooperativeBatch`, the batched engine with these blocks and rewards and a cheap
global state for a centralised critic (:meth:`CooperativeBatch.critic_state`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from .batched import FormationBatch, StepResult
from .config import ConfigError, FormationManeuverConfig
from .tasks import wall_features

#: The arguments that ``formation_maneuver_v1`` adds to v0's.
V1_ARGUMENTS = ("reward_sharing", "sensing_radius", "k_nearest", "comm_graph")
COMM_GRAPHS = ("complete", "ring", "none")


def _err(name: str, message: str) -> ConfigError:
    return ConfigError(f"formation_maneuver_v1: argument {name!r}: {message}")


# ---------------------------------------------------------------------- argument checks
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

    @property
    def team_weight(self) -> float:
        return reward_sharing_weight(self.reward_sharing)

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
    B, n, d = x.shape
    if k == 0:
        return np.zeros((B, m, 0))
    rel = np.concatenate(
        [x[:, None, :, :] - x[:, :m, None, :], v[:, None, :, :] - v[:, :m, None, :]], axis=-1
    )  # (B, m, n, 2d)
    d2 = np.einsum("bink,bink->bin", rel[..., :d], rel[..., :d])
    d2[:, np.arange(m), np.arange(m)] = np.inf
    d2[d2 > radius * radius] = np.inf
    kk = min(k, n - 1)
    order = np.argsort(d2, axis=2, kind="stable")[:, :, :kk]  # (B, m, kk)
    flat = (order + (np.arange(B * m) * n).reshape(B, m, 1)).reshape(-1)
    mask = np.isfinite(d2.reshape(-1)[flat]).reshape(B, m, kk, 1)
    near = rel.reshape(B * m * n, 2 * d)[flat].reshape(B, m, kk, 2 * d)
    out = np.concatenate([near, np.ones((B, m, kk, 1))], axis=-1) * mask
    if kk < k:
        out = np.concatenate([out, np.zeros((B, m, k - kk, 2 * d + 1))], axis=2)
    return out.reshape(B, m, -1)


def wall_block(xl: np.ndarray, rects: np.ndarray) -> np.ndarray:
    """``(B, m, 4 d)``: nearest point of the upper and of the lower wall, then the upper and
    lower corner of the gap's mouth (entry side), each minus the leader's position.

    ``xl`` are the leaders' world positions ``(B, m, d)``; ``rects`` the walls ``(B, 2, 4)``
    as rows ``(x0, x1, y0, y1)`` (upper wall first, :meth:`PassageGeometry.rectangles`).
    """
    B, m, d = xl.shape
    px, py = xl[..., 0, None], xl[..., 1, None]  # (B, m, 1)
    r = rects[:, None]  # (B, 1, 2, 4)
    near_x = np.minimum(np.maximum(px, r[..., 0]), r[..., 1]) - px  # (B, m, 2)
    near_y = np.minimum(np.maximum(py, r[..., 2]), r[..., 3]) - py
    corner_x = np.broadcast_to(r[:, :, 0:1, 0] - px, near_x.shape)
    corner_y = np.concatenate([r[:, :, 0:1, 2] - py, r[:, :, 1:2, 3] - py], axis=-1)
    pts = np.stack(
        [np.concatenate([near_x, corner_x], axis=-1), np.concatenate([near_y, corner_y], axis=-1)],
        axis=-1,
    )  # (B, m, 4, 2)
    if d > 2:
        pts = np.concatenate([pts, np.zeros((B, m, 4, d - 2))], axis=-1)
    return pts.reshape(B, m, 4 * d)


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
    :func:`wall_block` (``rects`` None: no walls), with the relative positions and velocities
    formed once (what the engine calls every step).
    """
    B, n, d = x.shape
    rel = np.concatenate(
        [x[:, None, :, :] - x[:, :m, None, :], v[:, None, :, :] - v[:, :m, None, :]], axis=-1
    )  # (B, m, n, 2d)
    ones = np.ones((B, m, n, 1))
    rel1 = np.concatenate([rel, ones], axis=-1)  # (B, m, n, 2d + 1)
    parts = []
    if m > 1:
        others = np.array([[j for j in range(m) if j != i] for i in range(m)], dtype=np.intp)
        mask = adjacency[np.arange(m)[:, None], others].astype(float)[None, :, :, None]
        parts.append((rel1[:, np.arange(m)[:, None], others] * mask).reshape(B, m, -1))
    if k > 0:
        d2 = np.einsum("bink,bink->bin", rel[..., :d], rel[..., :d])
        d2[:, np.arange(m), np.arange(m)] = np.inf
        d2[d2 > radius * radius] = np.inf
        kk = min(k, n - 1)
        order = np.argsort(d2, axis=2, kind="stable")[:, :, :kk]
        flat = (order + (np.arange(B * m) * n).reshape(B, m, 1)).reshape(-1)
        mask = np.isfinite(d2.reshape(-1)[flat]).reshape(B, m, kk, 1)
        near = rel1.reshape(B * m * n, 2 * d + 1)[flat].reshape(B, m, kk, 2 * d + 1) * mask
        parts.append(near.reshape(B, m, -1))
        if kk < k:
            parts.append(np.zeros((B, m, (k - kk) * (2 * d + 1))))
    if rects is not None:
        parts.append(wall_block(x[:, :m], rects))
    return np.concatenate(parts, axis=-1) if parts else np.zeros((B, m, 0))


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
    team = np.where(any_collision, -float(collision_weight), 0.0)[:, None]
    team = np.broadcast_to(team, individual.shape)
    return (1.0 - team_weight) * individual + 0.0, team_weight * team + 0.0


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
        rects = None if M is None else M.rects[sl]
        extra = leader_blocks(
            self.x[sl], self.v[sl], self.m, self.comm, self.k_nearest, self.sensing_radius, rects
        )
        if M is not None and M.has_window:
            # the wall is 3-D (lintel and sill): wall_geometry, the last block, is the whole
            # wall's (wall_features); without a window it is wall_block's exactly
            extra[..., -4 * self.dim :] = wall_features(self.x[sl][:, : self.m], M, sl)
        obs["leader"] = np.concatenate([obs["leader"], extra.astype(np.float32)], axis=-1)
        return obs

    # ------------------------------------------------------------ rewards
    @property
    def reward_keys(self) -> tuple[str, ...]:
        keys = super().reward_keys
        if self.coop is None:
            return keys
        i = keys.index("reward_collision") + 1
        return keys[:i] + ("reward_team_collision",) + keys[i:]

    def _score(self, acts: dict[str, np.ndarray]) -> StepResult:
        res = super()._score(acts)
        if self.coop is None:
            return res
        wc = self.config.reward_weights.collision
        for kind in self.kinds:
            if kind == "commander":  # already counts every agent's collision
                continue
            terms = res.terms[kind]
            own, team = share_collision(
                terms["reward_collision"], res.collision, wc, self.team_weight
            )
            res.rewards[kind] = res.rewards[kind] - terms["reward_collision"] + own + team
            new = {}
            for name, val in terms.items():
                new[name] = own if name == "reward_collision" else val
                if name == "reward_collision":
                    new["reward_team_collision"] = team
            res.terms[kind] = new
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

"""Success on ``passage`` against the goal's lateral offset from the gap.

The passage task draws the heights of the start, of the gap and of the goal independently
(``cplx_marl.envs.tasks.PassageTask.reset``), so in some episodes the goal lies far to one
side of the gap and the formation has to turn once it is through. A policy that holds its
heading after the gap fails exactly there, and a single success rate hides it. This module
groups a row's episodes by ``|goal_y - gap_y|`` in units of the formation size R (the goal
region's radius is R / 2), in the same bins for every row, which evaluates on the same seeds.
With ``signed=True`` the offset keeps its sign (``goal_y - gap_y``) and the bins split the
far goals by side, which shows a policy that turns one way only (``cplx-marl evaluate
--by-goal-offset``). :func:`steering_table` asks why: once every agent is past the walls, does
the centroid move towards the goal's side (``v_y`` of the sign of ``goal_y - y``)?
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Sequence
from typing import Any

import numpy as np

from .evaluate import EpisodeMetrics, make_env

#: Bin edges of ``|goal_y - gap_y| / R``; the draws reach at most 2 * start_spread / R.
EDGES = (0.0, 0.25, 0.5, math.inf)
#: Bin edges of the signed ``(goal_y - gap_y) / R``: far to the -y side, near, far to +y.
SIGNED_EDGES = (-math.inf, -0.5, 0.5, math.inf)
#: Bin edges of ``(goal_y - y) / R`` at a step, ``y`` the centroid's (:func:`steering_table`).
STEER_EDGES = (-math.inf, -0.5, -0.1, 0.1, 0.5, math.inf)


def goal_offsets(
    env_kwargs: dict[str, Any], seeds: Iterable[int], signed: bool = False
) -> np.ndarray:
    """``|goal_y - gap_y| / R`` of the episodes with these seeds (one env, reset per seed);
    ``signed``: ``(goal_y - gap_y) / R``."""
    tap = make_env(env_kwargs)
    if tap.unwrapped.config.task != "passage":
        tap.close()
        raise ValueError(
            f"goal offsets need task='passage', got task={tap.unwrapped.config.task!r}"
        )
    out = []
    for s in seeds:
        tap.reset(seed=int(s))
        g = tap.unwrapped.task.geometry
        d = (float(g.goal[1]) - float(g.gap_y)) / (2.0 * float(g.goal_radius))
        out.append(d if signed else abs(d))
    tap.close()
    return np.asarray(out)


def success_by_offset(
    success: Sequence[bool], offsets: Sequence[float], edges: Sequence[float] = EDGES
) -> list[tuple[float, int]]:
    """``(success rate, episodes)`` per bin ``[edges[i], edges[i + 1])``; NaN for an empty
    bin."""
    s, o = np.asarray(success, bool), np.asarray(offsets, float)
    if s.shape != o.shape:
        raise ValueError(f"success {s.shape} and offsets {o.shape} differ in shape")
    out = []
    for lo, hi in zip(edges[:-1], edges[1:], strict=True):
        inside = (o >= lo) & (o < hi)
        n = int(inside.sum())
        out.append((float(s[inside].mean()) if n else math.nan, n))
    return out


def _head(lo: float, hi: float) -> str:
    if not math.isfinite(lo):
        return f"offset < {hi:g} R"
    if not math.isfinite(hi):
        return f"offset >= {lo:g} R"
    return f"{lo:g} R <= offset < {hi:g} R"


def offset_cells(
    rows: dict[str, list[EpisodeMetrics]],
    envs: dict[str, dict[str, Any]],
    signed: bool = False,
) -> dict[str, list[tuple[float, int]]]:
    """Each row's ``(success rate, episodes)`` per offset bin (``envs``: each row's env
    arguments, from which the episodes' geometry is redrawn; ``signed``: the bins of
    :data:`SIGNED_EDGES` on ``goal_y - gap_y``, else :data:`EDGES` on its size)."""
    edges = SIGNED_EDGES if signed else EDGES
    out = {}
    for label, eps in rows.items():
        offsets = goal_offsets(envs[label], (e.seed for e in eps), signed)
        out[label] = success_by_offset([e.success for e in eps], offsets, edges)
    return out


def offset_table(
    rows: dict[str, list[EpisodeMetrics]],
    envs: dict[str, dict[str, Any]],
    signed: bool = False,
    cells: dict[str, list[tuple[float, int]]] | None = None,
) -> list[str]:
    """Markdown lines: each row's success per offset bin (:func:`offset_cells`, or the
    ``cells`` it already gave)."""
    edges = SIGNED_EDGES if signed else EDGES
    cells = offset_cells(rows, envs, signed) if cells is None else cells
    heads = [_head(lo, hi) for lo, hi in zip(edges[:-1], edges[1:], strict=True)]
    what = "`goal_y - gap_y`" if signed else "`|goal_y - gap_y|`"
    lines = [
        f"Success by the goal's lateral offset from the gap ({what}, R the "
        "formation size; episodes per bin in brackets):",
        "",
        "| policy | " + " | ".join(heads) + " |",
        "|---|" + "---:|" * len(heads),
    ]
    for label in rows:
        shown = ["-" if n == 0 else f"{100 * rate:.0f} % ({n})" for rate, n in cells[label]]
        lines.append(f"| {label} | " + " | ".join(shown) + " |")
    return [*lines, ""]


def post_wall_steering(
    eps: Sequence[EpisodeMetrics], env_kwargs: dict[str, Any]
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``(goal_y - y) / R``, ``v_y`` and ``v_x`` of the centroid at every step at which every
    agent is past the walls (``x > wall_x + wall_thickness``), over the episodes ``eps``
    (their recorded positions; the geometry redrawn from their seeds)."""
    off, vy, vx = [], [], []
    for e, g, env in episode_geometries(eps, env_kwargs):
        c = e.positions.mean(axis=1)
        v = np.diff(c, axis=0) / float(env.dt)
        past = past_walls(e.positions[:-1], g)
        off.append((float(g.goal[1]) - c[:-1, 1][past]) / (2.0 * float(g.goal_radius)))
        vy.append(v[past, 1])
        vx.append(v[past, 0])
    return np.concatenate(off), np.concatenate(vy), np.concatenate(vx)


def episode_geometries(eps: Sequence[EpisodeMetrics], env_kwargs: dict[str, Any]):
    """``(episode, its PassageGeometry, the env)`` for each of ``eps``: one env of
    ``env_kwargs``, reset to each episode's seed (the geometry is redrawn, not recorded)."""
    tap = make_env(env_kwargs)
    try:
        for e in eps:
            tap.reset(seed=int(e.seed))
            yield e, tap.unwrapped.task.geometry, tap.unwrapped
    finally:
        tap.close()


def past_walls(positions: np.ndarray, g) -> np.ndarray:
    """``(steps,)``: every agent of the recorded ``positions`` ``(steps, n, d)`` is beyond the
    walls' far face."""
    return positions[:, :, 0].min(axis=1) > g.wall_x + g.wall_thickness


def steering_table(
    rows: dict[str, list[EpisodeMetrics]], envs: dict[str, dict[str, Any]]
) -> list[str]:
    """Markdown lines: per row, the centroid's mean ``v_y`` past the walls in bins of the goal's
    lateral offset from it at that step, with the mean ``v_x`` beside it. A policy that steers
    for the goal has ``v_y`` of the bin's sign, rising with the offset."""
    heads = [_head(lo, hi) for lo, hi in zip(STEER_EDGES[:-1], STEER_EDGES[1:], strict=True)]
    lines = [
        "Past the walls: the centroid's mean v_y (v_x in brackets) by the goal's lateral offset "
        "from it at that step (`goal_y - y`, R the formation size):",
        "",
        "| policy | steps | " + " | ".join(heads) + " |",
        "|---|---:|" + "---:|" * len(heads),
    ]
    for label, eps in rows.items():
        off, vy, vx = post_wall_steering(eps, envs[label])
        cells = []
        for lo, hi in zip(STEER_EDGES[:-1], STEER_EDGES[1:], strict=True):
            inside = (off >= lo) & (off < hi)
            cells.append(
                f"{vy[inside].mean():+.2f} ({vx[inside].mean():.2f})" if inside.any() else "-"
            )
        lines.append(f"| {label} | {len(off)} | " + " | ".join(cells) + " |")
    return [*lines, ""]

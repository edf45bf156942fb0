"""Success on ``passage`` against the goal's lateral offset from the gap.

The passage task draws the heights of the start, of the gap and of the goal independently
(``cplx_marl.envs.tasks.PassageTask.reset``), so in some episodes the goal lies far to one
side of the gap and the formation has to turn once it is through. A policy that holds its
heading after the gap fails exactly there, and a single success rate hides it. This module
groups a row's episodes by ``|goal_y - gap_y|`` in units of the formation size R (the goal
region's radius is R / 2), in the same bins for every row, which evaluates on the same seeds.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Sequence
from typing import Any

import numpy as np

from .evaluate import EpisodeMetrics, make_env

#: Bin edges of ``|goal_y - gap_y| / R``; the draws reach at most 2 * start_spread / R.
EDGES = (0.0, 0.25, 0.5, math.inf)


def goal_offsets(env_kwargs: dict[str, Any], seeds: Iterable[int]) -> np.ndarray:
    """``|goal_y - gap_y| / R`` of the episodes with these seeds (one env, reset per seed)."""
    tap = make_env(env_kwargs)
    out = []
    for s in seeds:
        tap.reset(seed=int(s))
        g = tap.unwrapped.task.geometry
        out.append(abs(float(g.goal[1]) - float(g.gap_y)) / (2.0 * float(g.goal_radius)))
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


def offset_table(
    rows: dict[str, list[EpisodeMetrics]], envs: dict[str, dict[str, Any]]
) -> list[str]:
    """Markdown lines: each row's success per offset bin (``envs``: each row's env arguments,
    from which the episodes' geometry is redrawn)."""
    heads = [
        f"{lo:g} R <= offset < {hi:g} R" if math.isfinite(hi) else f"offset >= {lo:g} R"
        for lo, hi in zip(EDGES[:-1], EDGES[1:], strict=True)
    ]
    lines = [
        "Success by the goal's lateral offset from the gap (`|goal_y - gap_y|`, R the "
        "formation size; episodes per bin in brackets):",
        "",
        "| policy | " + " | ".join(heads) + " |",
        "|---|" + "---:|" * len(heads),
    ]
    for label, eps in rows.items():
        offsets = goal_offsets(envs[label], (e.seed for e in eps))
        cells = success_by_offset([e.success for e in eps], offsets)
        shown = ["-" if n == 0 else f"{100 * rate:.0f} % ({n})" for rate, n in cells]
        lines.append(f"| {label} | " + " | ".join(shown) + " |")
    return [*lines, ""]

"""Success on ``passage`` against the goal's lateral offset from the gap.

The passage task draws the heights of the start, of the gap and of the goal independently
(``cplx_marl.envs.tasks.PassageTask.reset``), so in some episodes the goal lies far to one
side of the gap and the formation has to turn once it is through. A policy that holds its
heading after the gap fails exactly there, and a single success rate hides it. This module
groups a row's episodes by ``|goal_y - gap_y|`` in units of the formation size R (the goal
region's radius is R / 2), in the same bins for every row, which evaluates on the same seeds.
With ``signed=True`` the offset keeps its sign (``goal_y - gap_y``) and the bins split the
far goals by side, which shows a policy that turns one way only (``cplx-marl evaluate
--by-goal-offset``).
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


def offset_table(
    rows: dict[str, list[EpisodeMetrics]],
    envs: dict[str, dict[str, Any]],
    signed: bool = False,
) -> list[str]:
    """Markdown lines: each row's success per offset bin (``envs``: each row's env arguments,
    from which the episodes' geometry is redrawn; ``signed``: the bins of
    :data:`SIGNED_EDGES` on ``goal_y - gap_y``)."""
    edges = SIGNED_EDGES if signed else EDGES
    heads = [_head(lo, hi) for lo, hi in zip(edges[:-1], edges[1:], strict=True)]
    what = "`goal_y - gap_y`" if signed else "`|goal_y - gap_y|`"
    lines = [
        f"Success by the goal's lateral offset from the gap ({what}, R the "
        "formation size; episodes per bin in brackets):",
        "",
        "| policy | " + " | ".join(heads) + " |",
        "|---|" + "---:|" * len(heads),
    ]
    for label, eps in rows.items():
        offsets = goal_offsets(envs[label], (e.seed for e in eps), signed)
        cells = success_by_offset([e.success for e in eps], offsets, edges)
        shown = ["-" if n == 0 else f"{100 * rate:.0f} % ({n})" for rate, n in cells]
        lines.append(f"| {label} | " + " | ".join(shown) + " |")
    return [*lines, ""]

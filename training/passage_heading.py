"""The leaders' heading over ``passage`` episodes: does the formation keep the mission's
heading, or turn itself around?

The passage mission is a target formation of eq. (pro) with theta = 0 (translation and
scale), and the formation reward is blind to theta. :func:`heading_summary` measures theta
(:func:`~cplx_marl.envs.cooperation.leader_heading`: the rotation of the leaders' best
similar copy of their nominal shape in the x-y plane) from an episode's recorded positions:
the largest |theta| of each episode and the mean |theta| once every agent is past the walls.
``cplx-marl evaluate ... --by-goal-offset`` prints it beside the goal-offset tables
(docs/passage.md, "Heading").
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np

from cplx_marl.envs.config import FormationManeuverConfig
from cplx_marl.envs.cooperation import leader_heading

from .evaluate import EpisodeMetrics
from .goal_offset import episode_geometries, past_walls

#: An episode whose |theta| exceeds this (degrees) at some step has turned the formation
#: more than a quarter turn: its front leader is no longer in front.
TURNED_DEG = 90.0


def heading_summary(eps: Sequence[EpisodeMetrics], env_kwargs: dict[str, Any]) -> dict:
    """``{episodes, turned (episodes with max |theta| > TURNED_DEG), median_max_deg,
    past_walls_mean_deg (None if no step has every agent past the walls)}`` over ``eps``
    (their recorded positions; the walls redrawn from their seeds)."""
    task = env_kwargs.get("task", FormationManeuverConfig.task)
    if task != "passage":
        raise ValueError(f"the heading summary needs task='passage', got {task!r}")
    peaks, past = [], []
    for e, g, env in episode_geometries(eps, env_kwargs):
        theta = np.degrees(np.abs(leader_heading(e.positions, env.nominal, env.m)))
        peaks.append(float(theta.max()))
        past.append(theta[past_walls(e.positions, g)])
    after = np.concatenate(past) if past else np.zeros(0)
    return {
        "episodes": len(peaks),
        "turned": int(np.sum(np.asarray(peaks) > TURNED_DEG)),
        "median_max_deg": float(np.median(peaks)) if peaks else None,
        "past_walls_mean_deg": float(after.mean()) if after.size else None,
    }


def heading_table(summaries: dict[str, dict]) -> list[str]:
    """Markdown lines of :func:`heading_summary` per row."""
    lines = [
        "The leaders' heading theta (rotation of their best similar copy of the nominal shape; "
        "the mission's is 0):",
        "",
        f"| policy | episodes turned > {TURNED_DEG:g} deg | median of the largest abs(theta) "
        "| mean abs(theta) past the walls |",
        "|---|---:|---:|---:|",
    ]
    for label, s in summaries.items():
        past = s["past_walls_mean_deg"]
        lines.append(
            f"| {label} | {s['turned']} of {s['episodes']} | {s['median_max_deg']:.0f} deg | "
            + ("-" if past is None else f"{past:.0f} deg")
            + " |"
        )
    return [*lines, ""]

"""The leaders' heading over passage episodes (``cplx_marl.training.passage_heading``)."""

from __future__ import annotations

import numpy as np
import pytest

from cplx_marl.training.evaluate import evaluate_many_episodes
from cplx_marl.training.passage_heading import heading_summary, heading_table

ENV = {
    "task": "passage",
    "leaders": "agents",
    "leader_action": "velocity",
    "dt": 0.1,
    "max_leader_speed": 4.0,
}


def _rotated(eps, theta: float):
    """The episodes with every recorded position turned by ``theta`` about the x-y origin."""
    c, s = np.cos(theta), np.sin(theta)
    out = []
    for e in eps:
        x = e.positions.copy()
        x[..., 0], x[..., 1] = (
            c * e.positions[..., 0] - s * e.positions[..., 1],
            (s * e.positions[..., 0] + c * e.positions[..., 1]),
        )
        out.append(type(e)(**{**e.__dict__, "positions": x}))
    return out


def test_scripted_leaders_keep_the_heading_and_a_turned_copy_is_counted():
    _, episodes, kw = evaluate_many_episodes(["scripted"], ENV, 4, 0, {})
    eps = episodes["scripted"]
    kept = heading_summary(eps, kw)
    assert kept["episodes"] == 4 and kept["turned"] == 0
    assert kept["median_max_deg"] < 30 and kept["past_walls_mean_deg"] < 30
    # the same paths turned half a turn: every episode is reversed at every step (the
    # walls are redrawn from the seeds, so "past the walls" now selects other steps)
    turned = heading_summary(_rotated(eps, np.pi), kw)
    assert turned["turned"] == 4
    assert turned["median_max_deg"] == pytest.approx(180.0, abs=1e-6)
    lines = heading_table({"scripted": kept, "turned": turned})
    assert any(ln.startswith("| scripted | 0 of 4 |") for ln in lines)
    assert any(ln.startswith("| turned | 4 of 4 | 180 deg |") for ln in lines)


def test_the_heading_summary_needs_passage():
    with pytest.raises(ValueError, match="passage"):
        heading_summary([], {"task": "track"})

"""``goal_offset``: the passage goal's lateral offset from the gap drawn from a given range.

A curriculum knob: the start, the gap and the window of a seed must stay those of the default
draw, and only the goal's y may move, to ``gap_y + U(lo, hi)``.
"""

from __future__ import annotations

import numpy as np
import pytest

from cplx_marl.envs import formation_maneuver_v1 as fm
from cplx_marl.envs.config import ConfigError

ENV = dict(scenario="paper_3d", task="passage", window_height="auto", leaders="agents", dt=0.1)


def _geometries(seeds, **kw):
    env = fm.parallel_env(**ENV, **kw)
    out = []
    for s in seeds:
        env.reset(seed=s)
        out.append(env.unwrapped.task.geometry)
    return out


def test_goal_offset_moves_only_the_goal_into_its_range():
    seeds = range(40)
    plain = _geometries(seeds)
    lo, hi = -4.5, -2.0
    moved = _geometries(seeds, goal_offset=[lo, hi])
    offsets = []
    for a, b in zip(plain, moved, strict=True):
        np.testing.assert_array_equal(a.start, b.start)
        assert (a.gap_y, a.gap_z) == (b.gap_y, b.gap_z)
        assert a.goal[0] == b.goal[0] and a.goal[2] == b.goal[2]
        offsets.append(b.goal[1] - b.gap_y)
    offsets = np.array(offsets)
    assert (offsets >= lo).all() and (offsets <= hi).all()
    # a range to one side: every goal lies there, where the default draw puts both signs
    assert (
        np.sign([a.goal[1] - a.gap_y for a in plain]).min()
        == -1
        < 0
        < max(a.goal[1] - a.gap_y for a in plain)
    )
    assert np.ptp(offsets) > 0.5 * (hi - lo)  # drawn, not a constant


def test_a_point_range_fixes_the_offset_and_the_draw_is_seeded():
    g1 = _geometries([5, 6], goal_offset=(1.5, 1.5))
    assert [round(g.goal[1] - g.gap_y, 12) for g in g1] == [1.5, 1.5]
    a = _geometries([9], goal_offset=(-3.0, 3.0))[0]
    b = _geometries([9], goal_offset=(-3.0, 3.0))[0]
    assert a.goal[1] == b.goal[1]


@pytest.mark.parametrize(
    "value, match",
    [
        ([2.0, 1.0], "lo <= hi"),
        ([1.0], "pair"),
        (1.0, "pair"),
        (["a", 1.0], r"goal_offset\[0\]"),
        ([0.0, float("inf")], r"goal_offset\[1\]"),
        ([0.0, 1e300], "goal_offset.*beyond"),
    ],
)
def test_bad_goal_offset_is_an_error_naming_it(value, match):
    with pytest.raises(ConfigError, match=match):
        fm.parallel_env(**ENV, goal_offset=value)


def test_goal_offset_on_track_is_an_error():
    with pytest.raises(ConfigError, match="goal_offset.*is a .passage. argument"):
        fm.parallel_env(task="track", goal_offset=[0.0, 1.0])

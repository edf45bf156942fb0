"""The fused ``leader_blocks`` of ``formation_maneuver_v1`` equals its pure blocks, everywhere.

``leader_blocks`` gathers every block from one row per formation (the engine's fast path);
``other_leaders_block`` and ``nearest_agents_block`` are the direct definitions. They must
agree entry by entry on every shape, graph, radius and on ties (coincident agents), and
``wall_block`` is checked against hand-computed points, in 2-D and 3-D.
"""

from __future__ import annotations

import numpy as np
import pytest

from cplx_marl.envs.cooperation import (
    comm_adjacency,
    leader_blocks,
    nearest_agents_block,
    other_leaders_block,
    wall_block,
)


def _pure(x, v, m, A, k, radius, rects):
    parts = [other_leaders_block(x, v, m, A), nearest_agents_block(x, v, m, k, radius)]
    if rects is not None:
        parts.append(wall_block(x[:, :m], rects))
    return np.concatenate(parts, axis=-1)


@pytest.mark.parametrize("d", [2, 3])
@pytest.mark.parametrize("graph", ["complete", "ring", "none", [[0, 1]]])
@pytest.mark.parametrize("radius", [1.5, 4.0, np.inf])
def test_fused_blocks_equal_the_pure_blocks_on_many_shapes(d, graph, radius):
    rng = np.random.default_rng(hash((d, str(graph), radius)) % 2**32)
    for trial in range(40):
        m = int(rng.integers(2, 5))
        n = m + int(rng.integers(0, 5))
        B = int(rng.integers(1, 5))
        k = int(rng.integers(0, n + 2))
        x = rng.normal(size=(B, n, d)) * 2
        if trial % 3 == 0:  # ties: agents on a grid, some on top of each other
            x = np.round(x)
            x[:, -1] = x[:, 0]
        v = rng.normal(size=(B, n, d))
        rects = np.sort(rng.normal(size=(B, 2, 4)) * 3, axis=-1) if trial % 2 else None
        A = comm_adjacency(graph, m)
        got = leader_blocks(x, v, m, A, k, radius, rects)
        np.testing.assert_array_equal(got, _pure(x, v, m, A, k, radius, rects))


def test_fused_blocks_of_a_single_leader_and_agent():
    x, v = np.ones((2, 1, 2)), np.zeros((2, 1, 2))
    A = comm_adjacency("complete", 1)
    got = leader_blocks(x, v, 1, A, 2, 3.0, None)
    assert got.shape == (2, 1, 10) and not got.any()  # no other agent: padding only


def test_wall_block_in_3d_points_at_the_walls_with_zero_z():
    rects = np.array([[[10.0, 12.0, 1.0, 5.0], [10.0, 12.0, -5.0, -1.0]]])
    xl = np.array([[[11.0, 3.0, 7.0], [8.0, 0.0, -2.0]]])
    out = wall_block(xl, rects).reshape(2, 4, 3)
    np.testing.assert_array_equal(out[0], [[0, 0, 0], [0, -4, 0], [-1, -2, 0], [-1, -4, 0]])
    np.testing.assert_array_equal(out[1], [[2, 1, 0], [2, -1, 0], [2, 1, 0], [2, -1, 0]])

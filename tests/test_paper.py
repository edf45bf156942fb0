"""The paper's example is defined once (cplx_marl.paper) and the shipped scenarios load it."""

from __future__ import annotations

import numpy as np
import pytest

from cplx_marl.paper import (
    PAPER_EPS,
    PAPER_GRAPH,
    PAPER_N_LEADERS,
    PAPER_Q,
    PAPER_R,
    paper_formation,
    paper_formation_3d,
)
from cplx_marl.scenario import load_scenario


def test_paper_2d_scenario_loads_the_paper_formation():
    F, S = paper_formation(), load_scenario("paper_2d").formation
    np.testing.assert_array_equal(S.r, PAPER_R)
    np.testing.assert_array_equal(S.neighbors, F.neighbors)
    assert S.m == F.m == PAPER_N_LEADERS
    assert {3 + g: tuple(nb) for g, nb in enumerate(S.neighbors.tolist())} == dict(PAPER_GRAPH)
    np.testing.assert_allclose(S.W_f, F.W_f, rtol=0, atol=0)


def test_paper_3d_scenario_loads_the_paper_formation():
    F, S = paper_formation_3d(), load_scenario("paper_3d").formation
    np.testing.assert_array_equal(S.q, PAPER_Q)
    np.testing.assert_array_equal(PAPER_Q[:, 2], PAPER_EPS)
    assert S.neighbors_map == F.neighbors_map == dict(PAPER_GRAPH)
    np.testing.assert_array_equal(S.xy.neighbors, F.xy.neighbors)
    assert S.m == F.m == PAPER_N_LEADERS


def test_paper_constants_are_read_only():
    with pytest.raises(ValueError):
        PAPER_R[0] = 0
    with pytest.raises(TypeError):
        PAPER_GRAPH[3] = (0, 1)

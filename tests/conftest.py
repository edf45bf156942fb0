"""Shared fixtures: paper formation (eq. sj1) and graph (docs/paper-notes.md#simulation-graph)."""

from __future__ import annotations

import os

import numpy as np
import pytest
from hypothesis import settings

from cplx_marl import Formation, Formation3D

# CI runs the property tests on a fixed set of examples, so a green run stays green; locally
# hypothesis explores new examples each run (and replays failures from its database).
settings.register_profile("ci", derandomize=True, deadline=None, print_blob=True)
_default_profile = "ci" if os.environ.get("CI") else "default"
settings.load_profile(os.environ.get("HYPOTHESIS_PROFILE", _default_profile))

PAPER_R = np.array([1 + 1j, -2 + 3j, -2 - 1j, -5 - 1j, -5 + 3j, -8 + 1j])
PAPER_EPS = np.array([3.5, 1.1, 1.2, 1.3, 2.4, 3.5])
PAPER_GRAPH = {3: (1, 2), 4: (0, 1), 5: (3, 4)}


@pytest.fixture
def paper_r() -> np.ndarray:
    return PAPER_R.copy()


@pytest.fixture
def paper_graph() -> dict[int, tuple[int, int]]:
    return dict(PAPER_GRAPH)


@pytest.fixture
def paper_2d() -> Formation:
    return Formation(PAPER_R, PAPER_GRAPH, 3)


@pytest.fixture
def paper_3d() -> Formation3D:
    return Formation3D(np.c_[PAPER_R.real, PAPER_R.imag, PAPER_EPS], PAPER_GRAPH, 3)

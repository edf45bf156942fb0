r"""The paper's simulation example, defined once: formation of eq. (sj1), its graph, leaders.

Fang & Xie, Section "Simulation": six agents, leaders 1-3 (indices 0, 1, 2 here, leaders
first), nominal configuration r of eq. (sj1) and, for the 3-D example, the heights ``EPS``.
The paper's figure of the graph is missing; ``N4 = {2, 3}, N5 = {1, 2}, N6 = {4, 5}``
(1-based) is the only graph that reproduces the printed s(6) of eq. (s6), so it is the graph
here (0-based: follower -> its two neighbours j, k).

The shipped scenarios ``paper_2d`` and ``paper_3d`` load exactly this formation (a test
checks it). Arrays are read-only; :func:`paper_formation` and :func:`paper_formation_3d`
build fresh formations.
"""

from __future__ import annotations

from types import MappingProxyType

import numpy as np

from .formation import Formation
from .formation3d import Formation3D

__all__ = [
    "PAPER_EPS",
    "PAPER_GRAPH",
    "PAPER_N_LEADERS",
    "PAPER_Q",
    "PAPER_R",
    "paper_formation",
    "paper_formation_3d",
]


def _frozen(a: np.ndarray) -> np.ndarray:
    a.setflags(write=False)
    return a


#: Nominal positions r_1..r_6 of eq. (sj1), complex ``(6,)``.
PAPER_R = _frozen(np.array([1 + 1j, -2 + 3j, -2 - 1j, -5 - 1j, -5 + 3j, -8 + 1j]))
#: Heights of the 3-D example (the z coordinates of ``paper_3d``), ``(6,)``.
PAPER_EPS = _frozen(np.array([3.5, 1.1, 1.2, 1.3, 2.4, 3.5]))
#: The 3-D nominal positions ``[Re r, Im r, eps]``, ``(6, 3)``.
PAPER_Q = _frozen(np.c_[PAPER_R.real, PAPER_R.imag, PAPER_EPS])
#: Follower -> (j, k), 0-based (module docstring).
PAPER_GRAPH = MappingProxyType({3: (1, 2), 4: (0, 1), 5: (3, 4)})
#: m: agents 0, 1, 2 are the leaders.
PAPER_N_LEADERS = 3


def paper_formation(**kwargs) -> Formation:
    """The planar formation of eq. (sj1) on :data:`PAPER_GRAPH` (``kwargs`` to Formation)."""
    return Formation(PAPER_R.copy(), dict(PAPER_GRAPH), PAPER_N_LEADERS, **kwargs)


def paper_formation_3d(**kwargs) -> Formation3D:
    """The 3-D example: eq. (sj1) in the plane, heights :data:`PAPER_EPS`."""
    return Formation3D(PAPER_Q.copy(), dict(PAPER_GRAPH), PAPER_N_LEADERS, **kwargs)

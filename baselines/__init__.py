r"""Analytical baseline policies for ``formation_maneuver_v0``, with the call shape of SB3.

Every policy has ``predict(obs, state=None, episode_start=None, deterministic=True) ->
(action, None)`` and uses one agent's own observation only (design-time constants such as
the gains, dt and the nominal formation are given at construction, as a control engineer
designs a controller). :func:`make_baseline_policies` builds the right policy for every agent
of an env; :func:`evaluate` runs episodes with any mapping agent -> policy (baselines or
trained SB3 models alike).
"""

from __future__ import annotations

from .base import BaselinePolicy
from .commander import CommanderPolicy
from .evaluate import EpisodeResult, evaluate, make_baseline_policies, run_episode
from .followers import (
    BarycentricFollowerPolicy,
    FollowerFF1Policy,
    FollowerFF3Policy,
    StressFollowerPolicy,
)
from .leaders import LeaderTrackingPolicy, PassageLeaderPolicy

__all__ = [
    "BarycentricFollowerPolicy",
    "BaselinePolicy",
    "CommanderPolicy",
    "EpisodeResult",
    "FollowerFF1Policy",
    "FollowerFF3Policy",
    "LeaderTrackingPolicy",
    "PassageLeaderPolicy",
    "StressFollowerPolicy",
    "evaluate",
    "make_baseline_policies",
    "run_episode",
]

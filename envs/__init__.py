"""PettingZoo environments of cplx_marl; importing this package registers them.

``pettingzoo.make("parallel", "cplx_marl/formation_maneuver-v0", **kwargs)`` and
``pettingzoo.make("aec", "cplx_marl/formation_maneuver-v0", **kwargs)`` work after
``import cplx_marl.envs``; likewise ``cplx_marl/formation_maneuver-v1``.
"""

from __future__ import annotations

from pettingzoo import register

from . import formation_maneuver_v0, formation_maneuver_v1
from .config import FormationManeuverConfig, RewardWeights
from .formation_maneuver import ActionError, FormationManeuverEnv
from .spec import ResolvedConfig, resolve

ENV_ID = "cplx_marl/formation_maneuver-v0"
ENV_ID_V1 = "cplx_marl/formation_maneuver-v1"

register("parallel", ENV_ID, "cplx_marl.envs.formation_maneuver_v0:parallel_env")
register("aec", ENV_ID, "cplx_marl.envs.formation_maneuver_v0:env")
register("parallel", ENV_ID_V1, "cplx_marl.envs.formation_maneuver_v1:parallel_env")
register("aec", ENV_ID_V1, "cplx_marl.envs.formation_maneuver_v1:env")

__all__ = [
    "ENV_ID",
    "ENV_ID_V1",
    "ActionError",
    "FormationManeuverConfig",
    "FormationManeuverEnv",
    "ResolvedConfig",
    "RewardWeights",
    "formation_maneuver_v0",
    "formation_maneuver_v1",
    "resolve",
]

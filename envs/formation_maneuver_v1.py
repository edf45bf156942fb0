r"""``formation_maneuver_v1``: v0 plus what cooperating leaders sense, and team rewards.

Everything of :mod:`cplx_marl.envs.formation_maneuver_v0` holds (agents, actions, dynamics,
tasks, follower and commander observations, ``state()``), with these changes:

* every ``leader_*`` observation is v0's followed by the blocks ``other_leaders``
  (``(m - 1) (2 d + 1)``), ``nearest_agents`` (``k_nearest (2 d + 1)``) and, in ``passage``,
  ``wall_geometry`` (``4 d``) -- see :mod:`cplx_marl.envs.cooperation`;
* new arguments ``reward_sharing`` ("individual" | "team" | a mix weight in [0, 1], default
  "individual"), ``sensing_radius`` (> 0, default twice the formation radius), ``k_nearest``
  (>= 0, default 3) and ``comm_graph`` ("complete" | "ring" | "none" | list of leader index
  pairs, default "complete"), ``clearance_weight`` (>= 0, default 0: off) and
  ``clearance_distance`` (> 0, default 0.25) and ``clearance_region`` ("everywhere" |
  "after_gap", default "everywhere"), ``wall_clearance_weight`` (>= 0, default 0: off) and
  ``wall_clearance_distance`` (> 0, default 0.15), each range-checked with an error naming it;
* with ``clearance_weight > 0`` every leader and follower agent also gets the team shaping
  term ``reward_clearance`` (info key of the same name): ``-clearance_weight`` times how far
  the formation's smallest margin to a collision (agent pairs and walls) is below
  ``clearance_distance``, as a fraction of it
  (:func:`~cplx_marl.envs.cooperation.clearance_penalty`); with ``clearance_region =
  "after_gap"`` (``passage`` only) only at steps at which every agent is past the walls;
* with ``wall_clearance_weight > 0`` (``passage`` only) every leader and follower agent also
  gets ``reward_wall_clearance``: the same ramp on the wall margin alone (the formation's
  smallest distance to a wall minus the agent radius) below ``wall_clearance_distance``, at
  every step, so that it can be combined with an after-gap ``reward_clearance``;
* ``progress_potential`` ("centroid" | "agents", default "centroid"; ``passage`` only for
  "agents"): the potential whose increase is the ``progress`` reward. "centroid" is v0's
  (the centroid's path to the goal through the gap centre); "agents" is the mean over all
  agents of each agent's own path through the part of the gap (and window) its centre can
  use (:meth:`~cplx_marl.envs.tasks.MissionArrays.agent_potential`), so that an agent
  heading for the wall beside the gap gains less than one heading into it;
* with ``heading_weight > 0`` (``passage`` only) every leader and follower agent also gets
  ``reward_heading``: ``-heading_weight (1 - cos theta) / 2`` with theta the rotation of the
  leaders' best similar copy of their nominal shape in the x-y plane
  (:func:`~cplx_marl.envs.cooperation.leader_heading_penalty`), the mission's target being
  theta = 0 (eq. pro);
* with ``reward_sharing`` other than "individual", every leader and follower agent has the
  info key ``reward_team_collision`` (the weighted team collision term) beside its weighted
  individual ``reward_collision``.

Quick start::

    from cplx_marl.envs import formation_maneuver_v1

    env = formation_maneuver_v1.parallel_env(task="passage", reward_sharing="team")
    obs, infos = env.reset(seed=0)

Version history
---------------
* v1: leader observations for cooperation (other leaders over a communication graph, the k
  nearest agents within a sensing radius with a mask, wall geometry relative to the leader);
  ``reward_sharing``. v0 stays importable and unchanged.
* v1 (later, same version: the default is off, so existing v1 rewards and infos are
  unchanged): ``clearance_weight`` / ``clearance_distance``, the ``reward_clearance`` term.
* v1 (later, same version, default unchanged): ``clearance_region``.
* v1 (later, same version, default unchanged): ``progress_potential``.
* v1 (later, same version, default off): ``wall_clearance_weight`` /
  ``wall_clearance_distance``, the ``reward_wall_clearance`` term.
* v1 (later, same version, default off): ``heading_weight``, the ``reward_heading`` term.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from gymnasium import spaces
from pettingzoo.utils.conversions import parallel_to_aec

from .config import FormationManeuverConfig
from .cooperation import CooperationConfig, CooperativeBatch, split_v1_kwargs
from .formation_maneuver import FormationManeuverEnv

__all__ = ["FormationManeuverV1Env", "env", "parallel_env", "raw_env"]


class FormationManeuverV1Env(FormationManeuverEnv):
    """The v1 ParallelEnv (module docstring); ``coop`` or the v1 keyword arguments."""

    metadata = {**FormationManeuverEnv.metadata, "name": "formation_maneuver_v1"}

    def __init__(
        self,
        config: FormationManeuverConfig | None = None,
        coop: CooperationConfig | None = None,
        **kwargs: Any,
    ) -> None:
        v0, v1 = split_v1_kwargs(kwargs)
        if coop is not None and v1:
            raise ValueError(
                "formation_maneuver_v1: give either coop= or the v1 keyword "
                f"arguments, not both (got coop and {sorted(v1)})"
            )
        self.coop = coop if coop is not None else CooperationConfig.from_kwargs(**v1)
        super().__init__(config, **v0)

    def _make_engine(self, resolved) -> CooperativeBatch:
        return CooperativeBatch(resolved, 1, self.coop)

    def _build(self) -> None:
        super()._build()
        eng = self.engine
        for a in self.possible_agents:
            if a.startswith("leader_"):
                self.observation_spaces[a] = spaces.Box(
                    -np.inf, np.inf, (eng.obs_size("leader"),), np.float32
                )


def raw_env(**kwargs: Any) -> FormationManeuverV1Env:
    return FormationManeuverV1Env(**kwargs)


def parallel_env(**kwargs: Any) -> FormationManeuverV1Env:
    """The v1 ``ParallelEnv``; v0's keyword arguments plus the v1 ones (module docstring)."""
    return raw_env(**kwargs)


def env(**kwargs: Any):
    """The AEC version (``parallel_to_aec``)."""
    return parallel_to_aec(raw_env(**kwargs))

r"""``formation_maneuver_v0`` as an RLlib ``MultiAgentEnv`` (current API stack), and policy maps.

RLlib's generic ``PettingZooEnv`` wrapper sets neither per-agent spaces nor a stable agent
order, so RLlib falls back to an old-stack code path. :class:`FormationManeuverRLlibEnv`
gives RLlib what the new stack reads:

* ``possible_agents`` / ``agents`` in the env's own order (leaders, or ``commander_0``,
  first, then ``follower_0 ..``), the same on every worker and every episode;
* ``observation_spaces`` / ``action_spaces``: one ``Box`` per agent (RLlib builds each
  module's spaces from the agents mapped to it);
* ``terminateds`` / ``truncateds`` with the ``"__all__"`` key (all agents of a formation end
  together, so ``__all__`` is the value of any agent).

Importing this module registers nothing and starts nothing: RLlib re-imports env creators
and mapping functions on every worker, so both are plain module-level definitions.

Policy mappings (``policy_mapping_fn`` of ``AlgorithmConfig.multi_agent``):

===========  ====================================  =========================================
mapping      policies                              agents
===========  ====================================  =========================================
``shared``   ``"shared"``                          every agent (all spaces must be equal)
``group``    ``"leader"``, ``"commander"``,        ``leader_i``, ``commander_0``,
             ``"follower"`` (those present)        ``follower_i``
===========  ====================================  =========================================

Example::

    from ray.rllib.algorithms.ppo import PPOConfig
    from cplx_marl.envs.rllib import FormationManeuverRLlibEnv, group_policy, policy_ids

    env_config = {"task": "track", "followers": "agents"}
    config = (PPOConfig()
              .environment(FormationManeuverRLlibEnv, env_config=env_config)
              .multi_agent(policies=policy_ids(env_config, "group"),
                           policy_mapping_fn=group_policy))
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

from ray.rllib.env.multi_agent_env import MultiAgentEnv

from .formation_maneuver import FormationManeuverEnv

__all__ = [
    "MAPPINGS",
    "FormationManeuverRLlibEnv",
    "agent_group",
    "group_policy",
    "mapping_fn",
    "policy_ids",
    "shared_policy",
]

#: The policy mappings by name.
MAPPINGS = ("shared", "group")

#: Policy id of the ``shared`` mapping.
SHARED_POLICY = "shared"


class FormationManeuverRLlibEnv(MultiAgentEnv):
    """RLlib ``MultiAgentEnv`` over one ``formation_maneuver_v0`` formation.

    Parameters
    ----------
    config : mapping, optional
        ``formation_maneuver_v0`` keyword arguments (RLlib passes its ``env_config``, an
        ``EnvContext``; its worker and vector indices are not env arguments and are ignored).

    Notes
    -----
    Observations, rewards and infos are those of the PettingZoo env, per agent; the episode
    ends for all agents at once, so ``terminateds["__all__"]`` equals any agent's flag.
    """

    metadata = FormationManeuverEnv.metadata

    def __init__(self, config: Mapping[str, Any] | None = None) -> None:
        super().__init__()
        self.env = FormationManeuverEnv(**dict(config or {}))
        self.render_mode = self.env.render_mode
        self.possible_agents = list(self.env.possible_agents)
        self.agents = list(self.possible_agents)
        self.observation_spaces = {a: self.env.observation_space(a) for a in self.possible_agents}
        self.action_spaces = {a: self.env.action_space(a) for a in self.possible_agents}

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        """Reset the formation; ``(obs, infos)`` keyed by agent, in agent order."""
        obs, infos = self.env.reset(seed=seed, options=options)
        self.agents = list(self.env.agents)
        return obs, infos

    def step(self, action_dict: Mapping[str, Any]):
        """One env step with every live agent's action; adds the ``"__all__"`` keys."""
        obs, rew, term, trunc, infos = self.env.step(dict(action_dict))
        done = any(term.values())
        cut = any(trunc.values()) and not done
        term = {**term, "__all__": done}
        trunc = {**trunc, "__all__": cut}
        self.agents = list(self.env.agents)
        return obs, rew, term, trunc, infos

    def render(self):
        """The PettingZoo env's frame (``render_mode="rgb_array"``)."""
        return self.env.render()

    def close(self) -> None:
        self.env.close()


def agent_group(agent_id: str) -> str:
    """``"leader"``, ``"commander"`` or ``"follower"``: the agent's name without its index."""
    return agent_id.rpartition("_")[0]


def shared_policy(agent_id: str, episode: Any = None, **kwargs: Any) -> str:
    """Policy mapping ``shared``: every agent uses the policy ``"shared"``."""
    return SHARED_POLICY


def group_policy(agent_id: str, episode: Any = None, **kwargs: Any) -> str:
    """Policy mapping ``group``: one policy per agent group (``leader_2`` -> ``"leader"``)."""
    return agent_group(agent_id)


def mapping_fn(mapping: str):
    """The policy mapping function called ``mapping`` (one of :data:`MAPPINGS`)."""
    if mapping == "shared":
        return shared_policy
    if mapping == "group":
        return group_policy
    raise ValueError(
        f"policy mapping must be one of {', '.join(map(repr, MAPPINGS))}, got {mapping!r}"
    )


def policy_ids(env_config: Mapping[str, Any], mapping: str) -> list[str]:
    """Policy ids of ``mapping`` for the env of ``env_config``, in agent order.

    Raises
    ------
    ValueError
        For the ``shared`` mapping when the agents' spaces differ (e.g. leaders and
        followers are both agents): one network cannot take both observation sizes.
    """
    env = FormationManeuverEnv(**dict(env_config))
    fn = mapping_fn(mapping)
    ids = list(dict.fromkeys(fn(a) for a in env.possible_agents))
    if mapping == "shared":
        sizes = {
            (env.observation_space(a).shape, env.action_space(a).shape) for a in env.possible_agents
        }
        if len(sizes) > 1:
            raise ValueError(
                "policy mapping 'shared' needs equal spaces for all agents, but "
                + ", ".join(
                    f"{a}: obs {env.observation_space(a).shape} act {env.action_space(a).shape}"
                    for a in env.possible_agents
                )
                + "; use the 'group' mapping"
            )
    env.close()
    return ids

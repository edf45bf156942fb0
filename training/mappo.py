r"""MAPPO with stable-baselines3: a centralised critic, decentralised actors, SB3's PPO unchanged.

The route (why it is this one)
------------------------------
SB3's ``PPO`` calls its policy on one observation tensor per sub-env and asks it for the
action distribution (``forward_actor``) and the value (``forward_critic``) of its
``mlp_extractor``. So the split needs only two things:

1. :class:`CriticStateVecEnv` -- a ``VecEnvWrapper`` over the batched leader VecEnv
   (:class:`~cplx_marl.envs.vector.FormationVecEnv`, whose sub-envs are the (formation,
   leader) pairs) whose observation of sub-env ``b k + i`` is
   ``[local obs of agent i | one-hot(i) | global state of formation b]``. The global state is
   the engine's vectorised :meth:`~cplx_marl.envs.cooperation.CooperativeBatch.critic_state`
   (every agent's position and velocity, time, mission), computed once per formation per
   step, so the VecEnv keeps its speed; ``terminal_observation`` carries the state *before*
   the auto-reset (recorded by the engine), so time-out bootstrapping reads the right value.
2. :class:`MAPPOPolicy` -- SB3's ``ActorCriticPolicy`` with its ``mlp_extractor`` replaced by
   :class:`SplitExtractor`: the actor MLP reads only the columns ``[local | one-hot]``, the
   critic MLP only ``[one-hot | state]``. Parameters are shared across the leaders (one
   network, the agent told by its one-hot index). ``VecNormalize`` normalises the whole
   vector column by column, so the local columns are normalised exactly as without the
   state.

Everything else -- rollout buffer, GAE, clipping, ``VecNormalize``, ``save``/``load`` -- is
SB3's own (``PPO.load`` rebuilds :class:`MAPPOPolicy` from the saved ``policy_kwargs``). A
custom features extractor per network (``share_features_extractor=False``) was the other
candidate; SB3 builds both from one class and one ``features_dim`` and both feed one
``MlpExtractor``, so the two networks could not get inputs of different sizes without the
same slicing done less visibly.

Deployment needs only the local observation: :class:`MAPPOActor` ``.predict(local_obs,
agent_index)`` appends the one-hot and zeros for the state (which the actor never reads; a
test checks the action does not depend on them), normalises with the training statistics
and calls SB3's ``predict``; :class:`MAPPOMember` is agent i's ``predict(local_obs)`` for the
PettingZoo env, ``cplx-marl evaluate`` and ``make_baseline_policies``-style code.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import torch as th
from gymnasium import spaces
from stable_baselines3.common.policies import ActorCriticPolicy
from stable_baselines3.common.vec_env import VecEnvWrapper
from torch import nn


# ---------------------------------------------------------------------- the VecEnv
class CriticStateVecEnv(VecEnvWrapper):
    """Observations ``[local | one-hot(agent) | global state]`` for MAPPO (module docstring).

    ``venv`` is a :class:`~cplx_marl.envs.vector.FormationVecEnv` whose engine is a
    :class:`~cplx_marl.envs.cooperation.CooperativeBatch`.
    """

    def __init__(self, venv) -> None:
        eng = venv.engine
        if not hasattr(eng, "critic_state"):
            raise TypeError("CriticStateVecEnv needs a FormationVecEnv over a CooperativeBatch")
        self.k = venv.k
        self.local_dim = int(venv.observation_space.shape[0])
        self.state_dim = eng.critic_size()
        size = self.local_dim + self.k + self.state_dim
        eng.record_terminal_states = True
        super().__init__(venv, observation_space=spaces.Box(-np.inf, np.inf, (size,), np.float32))
        self._onehot = np.tile(np.eye(self.k, dtype=np.float32), (eng.B, 1))

    def _full(self, local: np.ndarray, states: np.ndarray) -> np.ndarray:
        return np.concatenate([local, self._onehot, np.repeat(states, self.k, axis=0)], axis=1)

    def reset(self) -> np.ndarray:
        local = self.venv.reset()
        return self._full(local, self.venv.engine.critic_state())

    def step_wait(self):
        eng = self.venv.engine
        eng.terminal_states = {}
        local, rewards, dones, infos = self.venv.step_wait()
        obs = self._full(local, eng.critic_state())
        for e in np.flatnonzero(dones):
            info = infos[e]
            if "terminal_observation" in info:
                b, i = divmod(int(e), self.k)
                info["terminal_observation"] = np.concatenate(
                    [info["terminal_observation"], self._onehot[i], eng.terminal_states[b]]
                )
        return obs, rewards, dones, infos


def _cooperative_vec_env(
    group: str,
    num_formations: int,
    seed: int | None,
    other_policies: dict | None,
    infos: str,
    env_version: int,
    env_kwargs: dict[str, Any],
):
    from cplx_marl.envs.cooperation import CooperationConfig, CooperativeBatch, split_v1_kwargs
    from cplx_marl.envs.vector import FormationVecEnv, group_config

    v0, v1 = split_v1_kwargs(env_kwargs)
    if env_version == 0 and v1:
        raise ValueError(
            f"{sorted(v1)[0]!r} is a formation_maneuver_v1 argument; use env_version=1"
        )
    coop = CooperationConfig.from_kwargs(**v1) if env_version == 1 else None
    config = group_config(group, **v0)
    venv = FormationVecEnv(config, num_formations, group, other_policies, infos)
    # The same engine with the v1 blocks (FormationVecEnv builds a plain FormationBatch).
    venv.engine = eng = CooperativeBatch(config, num_formations, coop)
    venv.observation_space = spaces.Box(-np.inf, np.inf, (eng.obs_size(group),), np.float32)
    if seed is not None:
        venv.seed(seed)
    return venv


def make_v1_vec_env(
    group: str,
    num_formations: int,
    seed: int | None = None,
    other_policies: dict | None = None,
    *,
    infos: str = "episode",
    **env_kwargs: Any,
):
    """:func:`~cplx_marl.envs.vector.make_sb3_vec_env` on ``formation_maneuver_v1`` (v1
    arguments in ``env_kwargs``): the IPPO / shared-PPO path with the v1 observations."""
    return _cooperative_vec_env(group, num_formations, seed, other_policies, infos, 1, env_kwargs)


def make_mappo_vec_env(
    group: str,
    num_formations: int,
    seed: int | None = None,
    other_policies: dict | None = None,
    *,
    infos: str = "episode",
    env_version: int = 1,
    **env_kwargs: Any,
) -> CriticStateVecEnv:
    """The MAPPO training VecEnv: ``group``'s (formation, agent) sub-envs over a
    :class:`~cplx_marl.envs.cooperation.CooperativeBatch` (``env_version=1``: the v1
    observations and rewards of ``env_kwargs``' v1 arguments; 0: v0's), wrapped in
    :class:`CriticStateVecEnv`. A group of one agent per formation is an error naming
    ``algo``."""
    venv = _cooperative_vec_env(
        group, num_formations, seed, other_policies, infos, env_version, env_kwargs
    )
    if venv.k < 2:
        raise ValueError(
            f"algo 'mappo' needs a group of several agents; group {group!r} has "
            f"{venv.k} agent per formation (use algo 'ppo')"
        )
    return CriticStateVecEnv(venv)


# ---------------------------------------------------------------------- the policy
def _mlp(n_in: int, sizes: list[int], act: type[nn.Module]) -> tuple[nn.Sequential, int]:
    layers: list[nn.Module] = []
    for h in sizes:
        layers += [nn.Linear(n_in, h), act()]
        n_in = h
    return nn.Sequential(*layers), n_in


class SplitExtractor(nn.Module):
    """``mlp_extractor`` of :class:`MAPPOPolicy`: actor on ``[local | one-hot]``, critic on
    ``[one-hot | state]`` (the columns of :class:`CriticStateVecEnv`)."""

    def __init__(
        self,
        feature_dim: int,
        net_arch,
        activation_fn: type[nn.Module],
        local_dim: int,
        n_agents: int,
    ) -> None:
        super().__init__()
        if isinstance(net_arch, dict):
            pi_sizes, vf_sizes = list(net_arch.get("pi", [])), list(net_arch.get("vf", []))
        else:
            pi_sizes = vf_sizes = list(net_arch)
        self.actor_end = local_dim + n_agents
        self.critic_start = local_dim
        if not 0 < self.actor_end <= feature_dim:
            raise ValueError(
                f"SplitExtractor: local_dim + n_agents = {self.actor_end} does not "
                f"fit the {feature_dim} observation columns"
            )
        self.policy_net, self.latent_dim_pi = _mlp(self.actor_end, pi_sizes, activation_fn)
        self.value_net, self.latent_dim_vf = _mlp(feature_dim - local_dim, vf_sizes, activation_fn)

    def forward(self, features: th.Tensor) -> tuple[th.Tensor, th.Tensor]:
        return self.forward_actor(features), self.forward_critic(features)

    def forward_actor(self, features: th.Tensor) -> th.Tensor:
        return self.policy_net(features[:, : self.actor_end])

    def forward_critic(self, features: th.Tensor) -> th.Tensor:
        return self.value_net(features[:, self.critic_start :])


class MAPPOPolicy(ActorCriticPolicy):
    """``ActorCriticPolicy`` with a centralised critic (module docstring).

    Extra keyword arguments (``policy_kwargs``): ``local_dim`` (length of the local
    observation) and ``n_agents`` (length of the one-hot index).
    """

    def __init__(self, *args, local_dim: int, n_agents: int, **kwargs) -> None:
        self.local_dim, self.n_agents = int(local_dim), int(n_agents)
        super().__init__(*args, **kwargs)

    def _build_mlp_extractor(self) -> None:
        self.mlp_extractor = SplitExtractor(
            self.features_dim, self.net_arch, self.activation_fn, self.local_dim, self.n_agents
        )

    def _get_constructor_parameters(self) -> dict[str, Any]:
        data = super()._get_constructor_parameters()
        data.update(local_dim=self.local_dim, n_agents=self.n_agents)
        return data


def mappo_policy_kwargs(venv, net_arch: list[int]) -> dict[str, Any]:
    """``policy_kwargs`` of a :class:`MAPPOPolicy` on a (possibly wrapped) CriticStateVecEnv."""
    inner = venv
    while not isinstance(inner, CriticStateVecEnv):
        inner = inner.venv
    return {"net_arch": list(net_arch), "local_dim": inner.local_dim, "n_agents": inner.k}


# ---------------------------------------------------------------------- deployment
class MAPPOActor:
    """The deployed actor of a MAPPO model: ``predict(local_obs, agent_index)``.

    ``normalize`` is the training ``VecNormalize``'s observation transform of the full vector
    (identity if None); the state columns are zeros, which the actor does not read.
    """

    def __init__(self, model, normalize=None) -> None:
        pol = model.policy
        if not isinstance(pol, MAPPOPolicy):
            raise TypeError(f"MAPPOActor needs a model with MAPPOPolicy, got {type(pol).__name__}")
        self.model, self.normalize = model, normalize
        self.local_dim, self.n_agents = pol.local_dim, pol.n_agents
        self.size = int(model.observation_space.shape[0])

    def full(self, local_obs, agent_index) -> np.ndarray:
        """``[local | one-hot | 0]`` rows ``(N, size)`` for local observations ``(N, L)``."""
        local = np.atleast_2d(np.asarray(local_obs, dtype=np.float32))
        if local.shape[1] != self.local_dim:
            raise ValueError(
                f"MAPPOActor: local observation has {local.shape[1]} entries, the "
                f"model was trained on {self.local_dim}"
            )
        idx = np.broadcast_to(np.asarray(agent_index, dtype=np.intp), (local.shape[0],))
        if (idx < 0).any() or (idx >= self.n_agents).any():
            raise ValueError(
                f"MAPPOActor: agent_index must be in 0..{self.n_agents - 1}, got {agent_index!r}"
            )
        out = np.zeros((local.shape[0], self.size), dtype=np.float32)
        out[:, : self.local_dim] = local
        out[np.arange(local.shape[0]), self.local_dim + idx] = 1.0
        return out

    def predict(
        self, local_obs, agent_index, state=None, episode_start=None, deterministic: bool = True
    ):
        single = np.ndim(local_obs) == 1
        full = self.full(local_obs, agent_index)
        if self.normalize is not None:
            full = self.normalize(full)
        act, _ = self.model.predict(full, deterministic=deterministic)
        return (act[0] if single else act), None


class MAPPOMember:
    """Agent ``index``'s deployed policy: SB3-style ``predict(local_obs)``."""

    def __init__(self, actor: MAPPOActor, index: int) -> None:
        self.actor, self.index = actor, int(index)

    def predict(self, observation, state=None, episode_start=None, deterministic=True):
        return self.actor.predict(observation, self.index, deterministic=deterministic)


def is_mappo_model(model) -> bool:
    return isinstance(getattr(model, "policy", None), MAPPOPolicy)

r"""A single-agent Gymnasium view of ``formation_maneuver_v0``: one policy drives all leaders.

:class:`LeaderGroupEnv` concatenates the leaders' observations and takes their joint action
(``m * d`` entries in velocity mode, the commander's action in maneuver mode), so a
single-agent learner (SB3 PPO/SAC) can train the leader group while the followers stay
analytical -- or are driven by given policies (e.g. the ff1/ff3 baselines). The reward is the
sum of the leaders' rewards; ``info`` holds the infos of every agent.

:func:`checked_aec` is the AEC form of the env (``formation_maneuver_v0.env()``):
PettingZoo's ``parallel_to_aec`` with each action checked at the step that gives it.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces
from pettingzoo.utils.conversions import parallel_to_aec_wrapper
from pettingzoo.utils.wrappers import OrderEnforcingWrapper

from .config import ConfigError
from .formation_maneuver import ActionError, FormationManeuverEnv, real_action


class LeaderGroupEnv(gym.Env):
    """Gymnasium env whose single agent is the leader group of a ``formation_maneuver_v0``.

    Parameters
    ----------
    follower_policies : mapping agent -> policy, optional
        Needed when the followers are agents: their actions come from ``policy.predict``.
    **kwargs
        Arguments of ``formation_maneuver_v0`` (``leaders`` must stay ``"agents"``).
    """

    metadata = {"render_modes": ["rgb_array", "human"], "render_fps": 20}

    def __init__(self, follower_policies: Mapping[str, Any] | None = None, **kwargs: Any) -> None:
        if kwargs.get("leaders", "agents") != "agents":
            raise ConfigError(
                "LeaderGroupEnv: leaders must be 'agents' (the wrapped policy "
                f"is the leader group), got leaders={kwargs['leaders']!r}"
            )
        self.env = FormationManeuverEnv(**kwargs)
        self.render_mode = self.env.render_mode
        self.group = self.env.leader_agents
        self.others = self.env.follower_agents
        missing = [a for a in self.others if a not in (follower_policies or {})]
        if missing:
            raise ConfigError(
                f"LeaderGroupEnv: followers are agents, so follower_policies "
                f"needs a policy for {', '.join(missing)}"
            )
        self.follower_policies = dict(follower_policies or {})
        obs_sizes = [self.env.observation_space(a).shape[0] for a in self.group]
        self._act_sizes = [self.env.action_space(a).shape[0] for a in self.group]
        self.observation_space = spaces.Box(-np.inf, np.inf, (sum(obs_sizes),), np.float32)
        self.action_space = spaces.Box(-1.0, 1.0, (sum(self._act_sizes),), np.float32)
        self._obs: dict[str, np.ndarray] = {}

    def _joint(self, obs: dict[str, np.ndarray]) -> np.ndarray:
        return np.concatenate([obs[a] for a in self.group]).astype(np.float32)

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        self._obs, infos = self.env.reset(seed=seed, options=options)
        return self._joint(self._obs), {"agents": infos}

    def step(self, action):
        a = real_action(action, "LeaderGroupEnv: joint action of the leader group")
        if a.shape != self.action_space.shape:
            raise ActionError(
                f"LeaderGroupEnv: joint action of the leader group has shape "
                f"{a.shape}, expected {self.action_space.shape}"
            )
        parts = np.split(a, np.cumsum(self._act_sizes)[:-1])
        actions = dict(zip(self.group, parts, strict=True))
        for f in self.others:
            actions[f] = self.follower_policies[f].predict(self._obs[f])[0]
        self._obs, rew, term, trunc, infos = self.env.step(actions)
        reward = float(sum(rew[g] for g in self.group))
        terminated = any(term.values())
        truncated = any(trunc.values()) and not terminated
        return self._joint(self._obs), reward, terminated, truncated, {"agents": infos}

    def render(self):
        return self.env.render()

    def close(self) -> None:
        self.env.close()


class CheckedParallelToAEC(parallel_to_aec_wrapper):
    """``parallel_to_aec`` that checks each agent's action when that agent steps.

    PettingZoo's wrapper stores the actions and hands them to the parallel ``step`` only at
    the last agent's turn, so a bad action of ``leader_0`` would be reported at another
    agent's step, and every later step would fail until ``reset()`` (the bad action stays
    stored). Here the action is validated by :meth:`FormationManeuverEnv.check_action` first:
    a bad one raises :class:`ActionError` naming the agent, nothing is stored, and the same
    agent can step again with a valid action.
    """

    def step(self, action):
        agent = self.agent_selection
        done = self.terminations.get(agent, False) or self.truncations.get(agent, False)
        if not done:
            action = self.env.check_action(agent, action)
        elif action is not None:
            raise ActionError(f"agent {agent!r} is done: its action must be None, got {action!r}")
        super().step(action)


def checked_aec(env: FormationManeuverEnv) -> OrderEnforcingWrapper:
    """The AEC env of ``env``: :class:`CheckedParallelToAEC` in PettingZoo's order enforcer."""
    return OrderEnforcingWrapper(CheckedParallelToAEC(env))

r"""One SB3 ``VecEnv`` over the (formation, agent) pairs of *both* groups: leaders and followers.

:class:`~cplx_marl.envs.vector.FormationVecEnv` makes the agents of one group the sub-envs
and drives the other group with fixed policies. To train learned leaders and learned
followers in the same run with one SB3 ``PPO`` (the MAPPO route of
:mod:`cplx_marl.training.mappo`, unchanged), :class:`JointFormationVecEnv` makes every agent
of every formation a sub-env of one *heterogeneous* VecEnv over a
:class:`~cplx_marl.envs.cooperation.CooperativeBatch` (``formation_maneuver_v1``: the
leaders' cooperation blocks and ``reward_sharing``):

* sub-env ``b K + j`` is agent j of formation b, ``K = m + n_f``; j < m is ``leader_j``,
  j >= m is ``follower_{j - m}`` (the engine's order);
* its observation is ``[local | one-hot(kind) | one-hot(j) | global state]``: the agent's own
  observation zero-padded to the larger of the two groups' sizes (leaders' v1 observation,
  followers' v0 one), the kind (leader, follower), the agent's slot in the formation, and the
  formation's :meth:`~cplx_marl.envs.cooperation.CooperativeBatch.critic_state` (every
  agent's position and velocity, time, mission), computed once per formation per step;
* its action has the larger of the two groups' action sizes; a group with a smaller one reads
  its first entries (both are velocity actions of dimension d on the shipped scenarios, so
  nothing is cut there);
* its reward is the agent's own: with ``reward_sharing="team"`` every term of a passage reward
  is a team term except the agent's effort.

The columns ``[local | kind | slot]`` are what an actor may read, ``[kind | slot | state]``
what a centralised critic reads: :class:`~cplx_marl.training.mappo.MAPPOPolicy` with
``local_dim = local size`` and ``n_agents = 2 + K`` (its "index" block is the kind and slot
one-hots together) splits them as it does for one group. An episode ends for all K
sub-envs of a formation at once; ``terminal_observation`` is the full vector of the last
step, global state included, taken before the auto-reset.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from gymnasium import spaces
from stable_baselines3.common.vec_env import VecEnv

from .config import ConfigError, FormationManeuverConfig
from .cooperation import CooperationConfig, CooperativeBatch, split_v1_kwargs
from .formation_maneuver import ActionError, real_action
from .vector import INFO_MODES, FormationVecEnv, _Episodes, group_config

#: The two learning groups, in sub-env order within a formation.
KINDS = ("leader", "follower")
#: The ``group`` name of a run in which both learn.
JOINT_GROUP = "leader+follower"


def pad_columns(a: np.ndarray, size: int) -> np.ndarray:
    """``a`` with its last axis zero-padded to ``size`` (``size`` >= its length)."""
    extra = size - a.shape[-1]
    if extra < 0:
        raise ValueError(f"pad_columns: {a.shape[-1]} columns do not fit in {size}")
    if extra == 0:
        return a
    return np.concatenate([a, np.zeros((*a.shape[:-1], extra), dtype=a.dtype)], axis=-1)


def joint_config(**env_kwargs: Any) -> tuple[FormationManeuverConfig, CooperationConfig]:
    """The env config with leaders *and* followers as agents (velocity leaders), and the v1
    arguments; a ``followers`` other than ``"agents"`` is an error naming it."""
    v0, v1 = split_v1_kwargs(env_kwargs)
    followers = v0.setdefault("followers", "agents")
    if followers != "agents":
        raise ConfigError(
            f"group {JOINT_GROUP!r} makes the followers agents; got followers={followers!r}"
        )
    return group_config("leader", **v0), CooperationConfig.from_kwargs(**v1)


class JointFormationVecEnv(FormationVecEnv):
    """SB3 ``VecEnv`` over every (formation, agent) pair of leaders and followers.

    Parameters
    ----------
    config : FormationManeuverConfig
        Leaders and followers both ``"agents"``, velocity leaders (:func:`joint_config`).
    num_formations : int
    coop : CooperationConfig
        The v1 arguments.
    infos : {"full", "episode"}
        Per-step infos with the agent's reward terms and diagnostics, or only the episode
        ends.

    Seeding, ``get_attr``/``set_attr``/``env_method`` and the other plumbing are
    :class:`~cplx_marl.envs.vector.FormationVecEnv`'s (``self.k`` is K, the agents per
    formation).
    """

    def __init__(
        self,
        config: FormationManeuverConfig,
        num_formations: int,
        coop: CooperationConfig,
        infos: str = "episode",
    ) -> None:
        if infos not in INFO_MODES:
            raise ConfigError(f"infos must be one of {INFO_MODES}, got {infos!r}")
        self.engine = eng = CooperativeBatch(config, num_formations, coop)
        missing = [kind for kind in KINDS if kind not in eng.counts]
        if missing or eng.commander:
            raise ConfigError(
                f"group {JOINT_GROUP!r} needs velocity leaders and followers as agents "
                f"(agent kinds here: {', '.join(eng.kinds) or 'none'})"
            )
        self.counts = {kind: eng.counts[kind] for kind in KINDS}
        few = [kind for kind in KINDS if self.counts[kind] < 2]
        if few:
            raise ConfigError(
                f"group {JOINT_GROUP!r} needs at least 2 agents in each group (one actor "
                f"shared within a group); this scenario has {self.counts[few[0]]} {few[0]} "
                "per formation"
            )
        self.group, self.full_infos, self.render_mode = JOINT_GROUP, infos == "full", None
        self.k = K = sum(self.counts.values())
        self.m = self.counts["leader"]
        self.drivers: list = []
        self.local_sizes = {kind: eng.obs_size(kind) for kind in KINDS}
        self.action_sizes = {kind: int(eng.action_sizes[kind]) for kind in KINDS}
        self.local_dim = max(self.local_sizes.values())
        self.action_dim = max(self.action_sizes.values())
        self.id_dim = len(KINDS) + K
        self.state_dim = eng.critic_size()
        size = self.local_dim + self.id_dim + self.state_dim
        VecEnv.__init__(
            self,
            eng.B * K,
            spaces.Box(-np.inf, np.inf, (size,), np.float32),
            spaces.Box(-1.0, 1.0, (self.action_dim,), np.float32),
        )
        #: ``(K, id_dim)``: kind one-hot then slot one-hot of each agent of a formation.
        self.ids = np.zeros((K, self.id_dim), dtype=np.float32)
        self.kind_index = np.repeat(np.arange(len(KINDS)), list(self.counts.values()))
        self.ids[np.arange(K), self.kind_index] = 1.0
        self.ids[np.arange(K), len(KINDS) + np.arange(K)] = 1.0
        self._episodes = _Episodes(eng.B, K)
        self._obs: dict[str, np.ndarray] = {}
        self._actions: np.ndarray | None = None
        self._formation_seeds: list[int | None] = [None] * eng.B

    # ------------------------------------------------------------ observations
    def full(self, obs: dict[str, np.ndarray], states: np.ndarray) -> np.ndarray:
        """``(rows, K, size)`` full vectors of formations with observations ``obs``
        (``{kind: (rows, count, local size)}``) and global states ``(rows, state_dim)``."""
        L = self.local_dim
        local = np.concatenate([pad_columns(obs[kind], L) for kind in KINDS], axis=1)
        rows = local.shape[0]
        ids = np.broadcast_to(self.ids, (rows, *self.ids.shape))
        st = np.broadcast_to(states[:, None, :], (rows, self.k, self.state_dim))
        return np.concatenate([local, ids, st], axis=-1).astype(np.float32)

    def reset(self) -> np.ndarray:
        self._obs = self.engine.reset(None, self._formation_seeds)
        self._formation_seeds = [None] * self.engine.B
        self._episodes = _Episodes(self.engine.B, self.k)
        self.reset_infos = [{} for _ in range(self.num_envs)]
        return self.full(self._obs, self.engine.critic_state()).reshape(self.num_envs, -1)

    # ------------------------------------------------------------ step
    def step_async(self, actions: np.ndarray) -> None:
        """Check and store the actions ``(num_envs, action_dim)``."""
        if not self._obs:
            raise ActionError(
                "JointFormationVecEnv: step() called before reset(): call reset() first"
            )
        a = real_action(actions, "JointFormationVecEnv: actions")
        want = (self.num_envs, self.action_dim)
        if a.shape != want:
            raise ActionError(
                f"JointFormationVecEnv: actions have shape {a.shape}, expected {want} "
                "(num_envs, action_dim)"
            )
        if not np.isfinite(a).all():
            row = int(np.argwhere(~np.isfinite(a))[0][0])
            b, j = divmod(row, self.k)
            raise ActionError(
                f"JointFormationVecEnv: action of sub-env {row} (formation {b}, "
                f"{self.agent_name(j)}) is not finite: {a[row].tolist()}"
            )
        self._actions = a

    def agent_name(self, j: int) -> str:
        """The PettingZoo name of slot ``j`` of a formation."""
        return f"leader_{j}" if j < self.m else f"follower_{j - self.m}"

    def step_wait(self):
        eng, k, m = self.engine, self.k, self.m
        a = self._actions.reshape(eng.B, k, self.action_dim)
        acts = {
            "leader": a[:, :m, : self.action_sizes["leader"]],
            "follower": a[:, m:, : self.action_sizes["follower"]],
        }
        res = eng.step(acts)
        obs = eng.observe()
        full = self.full(obs, eng.critic_state())  # before any reset: the terminal vectors
        rewards = np.concatenate([res.rewards[kind] for kind in KINDS], axis=1)
        self._episodes.add(rewards)
        ended = res.terminated | res.truncated
        infos = self._infos(res)
        if ended.any():
            idx = np.flatnonzero(ended)
            last = full[idx].copy()
            fresh = eng.reset(idx)
            for kind in obs:
                obs[kind][idx] = fresh[kind]
            full[idx] = self.full(fresh, eng.critic_state(idx))
            for r, b in enumerate(idx):
                summaries = self._episodes.close(b)
                for j in range(k):
                    info = infos[b * k + j]
                    info["terminal_observation"] = last[r, j]
                    info["TimeLimit.truncated"] = bool(res.truncated[b])
                    info["episode"] = summaries[j]
        self._obs = obs
        dones = np.repeat(ended, k)
        return full.reshape(self.num_envs, -1), rewards.reshape(-1).astype(np.float32), dones, infos

    def _infos(self, res) -> list[dict[str, Any]]:
        if not self.full_infos:
            return [{} for _ in range(self.num_envs)]
        diag = res.diagnostics()
        out = []
        for b in range(self.engine.B):
            common = {name: v[b].item() for name, v in diag.items()}
            for kind in KINDS:
                terms = res.terms[kind]
                for i in range(self.counts[kind]):
                    out.append({**{n: float(v[b, i]) for n, v in terms.items()}, **common})
        return out


def make_joint_vec_env(
    num_formations: int,
    seed: int | None = None,
    *,
    infos: str = "episode",
    **env_kwargs: Any,
) -> JointFormationVecEnv:
    """A :class:`JointFormationVecEnv` of ``num_formations`` formations.

    ``env_kwargs`` are ``formation_maneuver_v1`` arguments (v0's plus ``reward_sharing``,
    ``sensing_radius``, ``k_nearest``, ``comm_graph``); leaders are made velocity agents and
    followers agents. Formation b is seeded with ``seed + b`` at the first ``reset()``.
    """
    config, coop = joint_config(**env_kwargs)
    venv = JointFormationVecEnv(config, num_formations, coop, infos)
    if seed is not None:
        venv.seed(seed)
    return venv

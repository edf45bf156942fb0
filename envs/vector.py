r"""Vector envs over the batched engine: an SB3 ``VecEnv`` and a Gymnasium ``VectorEnv``.

Both step B formations of :class:`~cplx_marl.envs.batched.FormationBatch` in one vectorised
call, so they give the trajectories, observations and rewards of ``formation_maneuver_v0``
(the PettingZoo env is the same engine at B = 1).

* :func:`make_sb3_vec_env` -- a Stable-Baselines3 ``VecEnv`` whose sub-envs are the
  (formation, agent) pairs of one group (``"leader"``, ``"commander"`` or ``"follower"``):
  sub-env ``b * k + i`` is agent i of formation b (k agents in the group). One SB3 model
  then shares its parameters across the group's agents, with PPO/SAC/TD3 unchanged. Agents
  of the other group, if the config makes them agents too, are driven by ``other_policies``
  or by the analytical baselines of :mod:`cplx_marl.baselines`.
* :func:`make_gym_vector_env` -- a Gymnasium ``VectorEnv`` with one sub-env per formation,
  whose single agent is the leader group (the semantics of
  :class:`~cplx_marl.envs.wrappers.LeaderGroupEnv`: joint observation and action, reward the
  sum of the leaders' rewards).

Episodes
--------
Each formation resets on its own when it terminates (passage success, or a collision with
``terminate_on_collision``) or reaches ``max_cycles`` (truncation). In the SB3 env the
sub-env's info then holds ``terminal_observation`` (the last observation, before the
reset), ``TimeLimit.truncated`` (True for a time-out, so SB3 bootstraps the value there) and
``episode = {"r", "l", "t"}`` as SB3's ``Monitor`` writes it (return, length, seconds since
the env was made), so SB3 logs ``ep_rew_mean`` without a wrapper. The Gymnasium env resets
in the same step (``AutoresetMode.SAME_STEP``: ``final_obs`` and ``final_info`` in infos).

Seeding: ``seed(s)`` (SB3) or ``reset(seed=s)`` (Gymnasium) seeds formation b with
``s + b``; formation b then replays the episode ``formation_maneuver_v0`` gives after
``reset(seed=s + b)``. Later episodes continue each formation's own generator.

Why not SuperSuit: ``pettingzoo_env_to_vec_env_v1`` + ``concat_vec_envs_v1`` (supersuit
3.11) has no ``seed`` method, which SB3 2.9 calls when a model gets a seed
(``AttributeError: 'ConcatVecEnv' object has no attribute 'seed'``), and its infos never
carry ``TimeLimit.truncated``, so SB3 treats every time-out as a real end (PettingZoo issue
https://github.com/Farama-Foundation/PettingZoo/issues/1126). :func:`supersuit_vec_env`
builds that path with both fixed, for comparison.
"""

from __future__ import annotations

import time
from collections.abc import Mapping
from typing import Any

import gymnasium
import numpy as np
from gymnasium import spaces
from stable_baselines3.common.vec_env import VecEnv, VecEnvWrapper

from .batched import RESOLVED_ATTRIBUTES, FormationBatch, StepResult
from .config import (
    GROUP_ENV,
    GROUP_KEYS,
    GROUPS,
    ConfigError,
    FormationManeuverConfig,
    check_num_formations,
    check_seed,
)
from .formation_maneuver import ActionError, real_action
from .random_formation import random_formations_of, random_vec_env
from .step_infos import INFO_MODES, step_infos


def group_config(group: str, **env_kwargs: Any) -> FormationManeuverConfig:
    """The validated config for training ``group``; the group is made agents if unset.

    The settings that define a group are those of :data:`~cplx_marl.envs.config.GROUP_ENV`
    for the keys :data:`~cplx_marl.envs.config.GROUP_KEYS` (the other group's mode is free).
    """
    if group not in GROUPS:
        raise ConfigError(f"group must be one of {', '.join(map(repr, GROUPS))}, got {group!r}")
    kw = dict(env_kwargs)
    for key in GROUP_KEYS[group]:
        want = GROUP_ENV[group][key]
        if kw.setdefault(key, want) != want:
            raise ConfigError(f"group {group!r} needs {key}={want!r}, got {key}={kw[key]!r}")
    return FormationManeuverConfig.from_kwargs(**kw)


def _other_drivers(
    engine: FormationBatch, kinds: list[str], policies: Mapping[str, Any] | None
) -> list[tuple[str, list[int], Any]]:
    """``(kind, agent indices, policy)`` triples that act for the agents of ``kinds``.

    Agents of a kind that share one policy object are evaluated in one ``predict`` call.
    """
    if not kinds:
        return []
    if policies is None:
        # The analytical baselines live a layer above the envs, so they are not a silent
        # default here: the caller passes them (cplx_marl.training does for `train`).
        names = ", ".join(f"{k}_*" for k in kinds)
        raise ConfigError(
            f"other_policies: the {names} agents are agents in this config too; "
            "give their policies, or use cplx_marl.baselines.vector, whose "
            "vector envs default them to the analytical baselines"
        )
    out = []
    for kind in kinds:
        names = [f"{kind}_{i}" for i in range(engine.counts[kind])]
        missing = [a for a in names if a not in policies]
        if missing:
            raise ConfigError(
                f"other_policies needs a policy for {', '.join(missing)} (the "
                f"{kind}s are agents in this config)"
            )
        by_policy: dict[int, tuple[list[int], Any]] = {}
        for i, a in enumerate(names):
            by_policy.setdefault(id(policies[a]), ([], policies[a]))[0].append(i)
        out += [(kind, rows, pol) for rows, pol in by_policy.values()]
    return out


def _drive(
    engine: FormationBatch, obs: dict[str, np.ndarray], drivers: list[tuple[str, list[int], Any]]
) -> dict[str, np.ndarray]:
    """Actions ``{kind: (B, count, size)}`` of the policy-driven agents."""
    out: dict[str, np.ndarray] = {}
    B = engine.B
    for kind, rows, pol in drivers:
        if kind not in out:
            out[kind] = np.zeros((B, engine.counts[kind], engine.action_sizes[kind]))
        o = obs[kind][:, rows].reshape(B * len(rows), -1)
        act, _ = pol.predict(o, deterministic=True)
        out[kind][:, rows] = np.asarray(act, dtype=float).reshape(B, len(rows), -1)
    return out


class _Episodes:
    """Running return and length per formation and agent, and Monitor-style summaries."""

    def __init__(self, batch: int, k: int) -> None:
        self.returns = np.zeros((batch, k))
        self.lengths = np.zeros(batch, dtype=np.int64)
        self.t0 = time.time()

    def add(self, rewards: np.ndarray) -> None:
        self.returns += rewards
        self.lengths += 1

    def close(self, b: int) -> list[dict[str, float]]:
        t = round(time.time() - self.t0, 6)
        out = [
            {"r": round(float(r), 6), "l": int(self.lengths[b]), "t": t} for r in self.returns[b]
        ]
        self.returns[b] = 0.0
        self.lengths[b] = 0
        return out


class FormationVecEnv(VecEnv):
    """SB3 ``VecEnv`` over the (formation, agent) pairs of one group (module docstring).

    Parameters
    ----------
    config : FormationManeuverConfig
    num_formations : int
    group : {"leader", "commander", "follower"}
    other_policies : mapping agent -> policy, optional
        SB3-style ``predict(obs) -> (action, state)`` for the agents outside the group.
    infos : {"full", "episode"}
    """

    def __init__(
        self,
        config: FormationManeuverConfig,
        num_formations: int,
        group: str,
        other_policies: Mapping[str, Any] | None = None,
        infos: str = "full",
    ) -> None:
        if infos not in INFO_MODES:
            raise ConfigError(f"infos must be one of {INFO_MODES}, got {infos!r}")
        self.engine = eng = FormationBatch(config, num_formations)
        if group not in eng.counts:
            raise ConfigError(
                f"group {group!r} is not agents in this config (agent kinds: "
                f"{', '.join(eng.kinds) or 'none'})"
            )
        self.group, self.k, self.full_infos = group, eng.counts[group], infos == "full"
        self.render_mode = None
        self.drivers = _other_drivers(eng, [k for k in eng.kinds if k != group], other_policies)
        obs_space = spaces.Box(-np.inf, np.inf, (eng.obs_model.size(group),), np.float32)
        act_space = spaces.Box(-1.0, 1.0, (eng.action_sizes[group],), np.float32)
        super().__init__(eng.B * self.k, obs_space, act_space)
        self._episodes = _Episodes(eng.B, self.k)
        self._obs: dict[str, np.ndarray] = {}
        self._actions: np.ndarray | None = None
        self._formation_seeds: list[int | None] = [None] * eng.B

    # ------------------------------------------------------------ seeding and reset
    def seed(self, seed: int | None = None) -> list[int | None]:
        """Seed formation b with ``seed + b`` at the next :meth:`reset`; per-sub-env seeds."""
        seed = check_seed(seed)
        if seed is None:
            seed = int(np.random.randint(0, np.iinfo(np.uint32).max, dtype=np.uint32))
        self._formation_seeds = [seed + b for b in range(self.engine.B)]
        return [s for s in self._formation_seeds for _ in range(self.k)]

    def reset(self) -> np.ndarray:
        self._obs = self.engine.reset(None, self._formation_seeds)
        self._formation_seeds = [None] * self.engine.B
        self._episodes = _Episodes(self.engine.B, self.k)
        self.reset_infos = [{} for _ in range(self.num_envs)]
        return self._flat(self._obs[self.group])

    def _flat(self, a: np.ndarray) -> np.ndarray:
        return a.reshape(self.num_envs, *a.shape[2:])

    # ------------------------------------------------------------ step
    def step_async(self, actions: np.ndarray) -> None:
        """Check and store the actions ``(num_envs, action_dim)``.

        ``(num_envs,)`` is accepted when ``action_dim == 1`` (one entry per sub-env). Any other
        shape is refused, even of the right size: a transposed ``(action_dim, num_envs)``
        array would otherwise be read scrambled.
        """
        if not self._obs:
            raise ActionError("FormationVecEnv: step() called before reset(): call reset() first")
        a = real_action(actions, "FormationVecEnv: actions")
        want = (self.num_envs, *self.action_space.shape)
        if a.shape == (self.num_envs,) and want[1:] == (1,):
            a = a[:, None]
        if a.shape != want:
            raise ActionError(
                f"FormationVecEnv: actions have shape {a.shape}, expected "
                f"{want} (num_envs, action_dim)"
            )
        if not np.isfinite(a).all():
            row = int(np.argwhere(~np.isfinite(a))[0][0])
            raise ActionError(
                f"FormationVecEnv: action of sub-env {row} (formation "
                f"{row // self.k}, {self.group}_{row % self.k}) is not finite: "
                f"{a[row].tolist()}"
            )
        self._actions = a

    def step_wait(self):
        eng, k = self.engine, self.k
        acts = _drive(eng, self._obs, self.drivers)
        acts[self.group] = self._actions.reshape(eng.B, k, -1)
        res = eng.step(acts)
        obs = eng.observe()
        rewards = res.rewards[self.group]
        self._episodes.add(rewards)
        ended = res.terminated | res.truncated
        infos = self._infos(res)
        flat_obs = self._flat(obs[self.group])
        if ended.any():
            idx = np.flatnonzero(ended)
            last = flat_obs.copy()
            fresh = eng.reset(idx)
            for kind in obs:
                obs[kind][idx] = fresh[kind]
            for b in idx:
                summaries = self._episodes.close(b)
                for i in range(k):
                    info = infos[b * k + i]
                    info["terminal_observation"] = last[b * k + i]
                    info["TimeLimit.truncated"] = bool(res.truncated[b])
                    info["episode"] = summaries[i]
        self._obs = obs
        dones = np.repeat(ended, k)
        return (self._flat(obs[self.group]), rewards.reshape(-1).astype(np.float32), dones, infos)

    def _infos(self, res: StepResult) -> list[dict[str, Any]]:
        return step_infos(res, self.group, self.k, self.full_infos)

    # ------------------------------------------------------------ VecEnv plumbing
    def close(self) -> None:
        pass

    def get_images(self):
        return [None] * self.num_envs

    def _indices(self, indices) -> list[int]:
        return list(self._get_indices(indices))

    def get_attr(self, attr_name: str, indices=None) -> list[Any]:
        """The engine's attribute (shared by every sub-env), once per index."""
        if attr_name == "render_mode":
            return [self.render_mode] * len(self._indices(indices))
        return [getattr(self.engine, attr_name)] * len(self._indices(indices))

    def set_attr(self, attr_name: str, value: Any, indices=None) -> None:
        if attr_name in RESOLVED_ATTRIBUTES:
            raise ConfigError(
                f"set_attr: {attr_name!r} is resolved once when the env is built "
                "(cplx_marl.envs.spec.resolve); build a new env with that "
                "argument instead"
            )
        setattr(self.engine, attr_name, value)

    def env_method(self, method_name: str, *method_args, indices=None, **method_kwargs):
        fn = getattr(self.engine, method_name)
        return [fn(*method_args, **method_kwargs) for _ in self._indices(indices)]

    def env_is_wrapped(self, wrapper_class, indices=None) -> list[bool]:
        return [False] * len(self._indices(indices))


def make_sb3_vec_env(
    group: str,
    num_formations: int,
    seed: int | None = None,
    other_policies: dict | None = None,
    *,
    infos: str = "full",
    **env_kwargs: Any,
) -> VecEnv:
    """An SB3 ``VecEnv`` of ``num_formations`` formations for training ``group``.

    Parameters
    ----------
    group : {"leader", "commander", "follower"}
        ``"leader"``: one sub-env per leader agent (velocity actions); ``"commander"``: one
        per formation (maneuver actions); ``"follower"``: one per follower agent.
        ``num_envs = num_formations * agents in the group``.
    num_formations : int
    seed : int, optional
        Formation b is seeded with ``seed + b`` at the first ``reset()`` (as ``seed()``).
    other_policies : dict agent -> policy, optional
        For the agents outside the group when the config makes them agents; default the
        analytical baselines (:func:`cplx_marl.baselines.make_baseline_policies`).
    infos : {"full", "episode"}
        Per-step infos with reward terms and diagnostics, or only the episode-end entries.
    **env_kwargs
        Arguments of ``formation_maneuver_v0``; the group is made agents if not given. A
        ``scenario`` file with a ``[formation.random]`` table gives a
        :class:`~cplx_marl.envs.random_formation.RandomFormationVecEnv` (a new formation at
        every episode; its rules in :mod:`cplx_marl.envs.random_formation`).
    """
    config = group_config(group, **env_kwargs)
    rf = random_formations_of(config)
    if rf is not None:  # a [formation.random] file: a new formation at every reset
        return random_vec_env(config, rf, num_formations, group, seed, other_policies, infos)
    venv = FormationVecEnv(config, num_formations, group, other_policies, infos)
    if seed is not None:
        venv.seed(seed)
    return venv


class LeaderGroupVectorEnv(gymnasium.vector.VectorEnv):
    """Gymnasium ``VectorEnv``: one sub-env per formation, its agent the leader group.

    Observation: the leaders' observations concatenated (velocity mode) or the commander's
    (maneuver mode); action: the joint action; reward: the sum of the leaders' rewards.
    Infos are arrays over the sub-envs: the summed reward terms, ``t``,
    ``min_pairwise_distance``, ``collision`` (``success`` in passage) and, where an episode
    ended, ``episode`` (``r``, ``l``, ``t``) with its mask ``_episode``. ``reset(seed=s)``
    seeds sub-env b with ``s + b`` (or takes a list of seeds); ``options={"reset_mask": m}``
    resets only the sub-envs where ``m`` is True.
    """

    metadata = {"autoreset_mode": gymnasium.vector.AutoresetMode.SAME_STEP, "render_modes": []}

    #: Seed of the first :meth:`reset` when that call gives none (``make_gym_vector_env``).
    first_seed: int | None = None

    def __init__(
        self,
        config: FormationManeuverConfig,
        num_envs: int,
        follower_policies: Mapping[str, Any] | None = None,
    ) -> None:
        if config.leaders != "agents":
            raise ConfigError(
                "make_gym_vector_env: leaders must be 'agents' (the policy is "
                f"the leader group), got leaders={config.leaders!r}"
            )
        self.engine = eng = FormationBatch(config, check_num_formations(num_envs, "num_envs"))
        self.kind = eng.kinds[0]
        self.num_envs = eng.B
        self.drivers = _other_drivers(
            eng, [k for k in eng.kinds if k != self.kind], follower_policies
        )
        k = eng.counts[self.kind]
        self.single_observation_space = spaces.Box(
            -np.inf, np.inf, (k * eng.obs_model.size(self.kind),), np.float32
        )
        self.single_action_space = spaces.Box(
            -1.0, 1.0, (k * eng.action_sizes[self.kind],), np.float32
        )
        self.observation_space = gymnasium.vector.utils.batch_space(
            self.single_observation_space, self.num_envs
        )
        self.action_space = gymnasium.vector.utils.batch_space(
            self.single_action_space, self.num_envs
        )
        self.render_mode = None
        self._obs: dict[str, np.ndarray] = {}
        self._episodes = _Episodes(eng.B, 1)

    def _joint(self, obs: dict[str, np.ndarray]) -> np.ndarray:
        return obs[self.kind].reshape(self.num_envs, -1)

    def reset(self, *, seed: int | list[int | None] | None = None, options: dict | None = None):
        """Reset all sub-envs, or those of ``options["reset_mask"]``.

        The mask follows Gymnasium's ``SyncVectorEnv``: a bool array of shape ``(num_envs,)``
        with at least one True. It is refused before the first full reset, since the
        sub-envs outside the mask would have no episode to continue.
        """
        if seed is None and self.first_seed is not None and not self._obs:
            seed = self.first_seed
        if seed is None:
            seeds = None
        elif isinstance(seed, list | tuple | np.ndarray):
            seeds = [check_seed(s, f"seed[{b}]") for b, s in enumerate(seed)]
            if len(seeds) != self.num_envs:
                raise ConfigError(f"reset: {len(seeds)} seeds for {self.num_envs} sub-envs")
        else:
            seeds = [check_seed(seed) + b for b in range(self.num_envs)]
        mask = (options or {}).get("reset_mask")
        if mask is None:
            self._obs = self.engine.reset(None, seeds)
            self._episodes = _Episodes(self.engine.B, 1)
            self.first_seed = None
            return self._joint(self._obs), {}
        idx = np.flatnonzero(self._check_mask(mask))  # Gymnasium's partial reset
        fresh = self.engine.reset(idx, None if seeds is None else [seeds[b] for b in idx])
        for kind in self._obs:
            self._obs[kind][idx] = fresh[kind]
        for b in idx:
            self._episodes.close(b)
        return self._joint(self._obs), {}

    def _check_mask(self, mask: Any) -> np.ndarray:
        if not self._obs:
            raise ConfigError(
                "reset_mask: given before the first reset(); call reset() "
                "without a reset_mask first (a partial reset needs every other "
                "sub-env to have an episode)"
            )
        m = np.asarray(mask)
        if m.dtype != np.bool_:
            raise ConfigError(f"reset_mask: must be a bool array, got dtype {m.dtype}")
        if m.shape != (self.num_envs,):
            raise ConfigError(
                f"reset_mask: must have shape ({self.num_envs},) (num_envs), got {m.shape}"
            )
        if not m.any():
            raise ConfigError(
                "reset_mask: must contain at least one True (as Gymnasium's vector envs require)"
            )
        return m

    def step(self, actions):
        eng = self.engine
        if not self._obs:
            raise ActionError(
                "LeaderGroupVectorEnv: step() called before reset(): call reset() first"
            )
        a = real_action(actions, "LeaderGroupVectorEnv: actions")
        if a.shape != self.action_space.shape:
            raise ActionError(
                f"LeaderGroupVectorEnv: actions have shape {a.shape}, expected "
                f"{self.action_space.shape}"
            )
        if not np.isfinite(a).all():
            row = int(np.argwhere(~np.isfinite(a))[0][0])
            raise ActionError(
                f"LeaderGroupVectorEnv: action of sub-env {row} is not finite: {a[row].tolist()}"
            )
        acts = _drive(eng, self._obs, self.drivers)
        acts[self.kind] = a.reshape(eng.B, eng.counts[self.kind], -1)
        res = eng.step(acts)
        obs = eng.observe()
        reward = res.rewards[self.kind].sum(axis=1)
        self._episodes.add(reward[:, None])
        infos: dict[str, Any] = {name: v.sum(axis=1) for name, v in res.terms[self.kind].items()}
        infos.update(
            t=res.t.copy(), min_pairwise_distance=res.min_pairwise_distance, collision=res.collision
        )
        if res.success is not None:
            infos["success"] = res.success
        ended = res.terminated | res.truncated
        if ended.any():
            idx = np.flatnonzero(ended)
            final = self._joint(obs).copy()
            fresh = eng.reset(idx)
            for kind in obs:
                obs[kind][idx] = fresh[kind]
            ep = {"r": np.zeros(eng.B), "l": np.zeros(eng.B, dtype=np.int64), "t": np.zeros(eng.B)}
            for b in idx:
                s = self._episodes.close(b)[0]
                ep["r"][b], ep["l"][b], ep["t"][b] = s["r"], s["l"], s["t"]
            infos.update(
                episode=ep, _episode=ended.copy(), final_obs=final, _final_obs=ended.copy()
            )
        self._obs = obs
        return self._joint(obs), reward, res.terminated.copy(), res.truncated.copy(), infos


def make_gym_vector_env(
    num_envs: int,
    seed: int | None = None,
    follower_policies: Mapping[str, Any] | None = None,
    **env_kwargs: Any,
) -> gymnasium.vector.VectorEnv:
    """A Gymnasium ``VectorEnv`` of ``num_envs`` formations for a joint leader policy.

    ``seed`` is applied at the first ``reset()`` if that call gives none (formation b gets
    ``seed + b``); follower agents, if any, are driven by ``follower_policies``
    (:func:`cplx_marl.baselines.vector.make_gym_vector_env` defaults them to the analytical
    baselines).
    """
    env = LeaderGroupVectorEnv(
        FormationManeuverConfig.from_kwargs(**env_kwargs), num_envs, follower_policies
    )
    env.first_seed = seed  # state, not a patched reset: the env pickles and copies
    return env


# ---------------------------------------------------------------------- SuperSuit path
class SuperSuitFix(VecEnvWrapper):
    """Makes SuperSuit's SB3 vector env usable with SB3 2.9: ``seed`` and time-limit flags.

    ``seed(s)`` is remembered and passed to the next ``reset`` (SuperSuit's
    ``ConcatVecEnv`` has no ``seed``), and ``TimeLimit.truncated`` is set in the info of
    every sub-env whose episode ended (SuperSuit keeps only ``terminal_observation``,
    see https://github.com/Farama-Foundation/PettingZoo/issues/1126): True when the episode
    lasted ``max_cycles`` steps and did not end by success (nor by a collision under
    ``terminate_on_collision``). The step count is kept here because SuperSuit overwrites
    the last step's ``t`` and ``success`` with the reset's infos.
    """

    def __init__(self, venv, max_cycles: int, terminate_on_collision: bool = False) -> None:
        super().__init__(venv)
        self._seed: int | None = None
        self.max_cycles = int(max_cycles)
        self.terminate_on_collision = bool(terminate_on_collision)
        self._lengths = np.zeros(self.num_envs, dtype=np.int64)

    def seed(self, seed: int | None = None) -> list[int | None]:
        self._seed = seed
        return [None if seed is None else seed + i for i in range(self.num_envs)]

    def reset(self) -> np.ndarray:
        self._lengths[:] = 0
        if self._seed is None:
            return self.venv.reset()
        # SuperSuit's own reset(seed) calls the missing ConcatVecEnv.seed: seed the inner env
        obs, self.venv.reset_infos = self.venv.venv.reset(seed=self._seed)
        self._seed = None
        return obs

    def step_wait(self):
        obs, rewards, dones, infos = self.venv.step_wait()
        self._lengths += 1
        for e in np.flatnonzero(dones):
            info = infos[e]
            ended_early = info.get("reward_success", 0.0) > 0 or (
                self.terminate_on_collision and info.get("reward_collision", 0.0) < 0
            )
            info["TimeLimit.truncated"] = bool(
                self._lengths[e] >= self.max_cycles and not ended_early
            )
            self._lengths[e] = 0
        return obs, rewards, dones, infos


def supersuit_vec_env(
    num_copies: int, seed: int | None = None, fix: bool = True, **env_kwargs: Any
) -> VecEnv:
    """The PettingZoo tutorial's path: ``pettingzoo_env_to_vec_env_v1`` + ``concat_vec_envs_v1``.

    Needs ``supersuit`` (``pip install supersuit==3.11.0``) and an env whose agents share one
    observation and action space (e.g. leader agents only). ``fix=False`` returns SuperSuit's
    env as is (no ``seed``, no ``TimeLimit.truncated``); ``fix=True`` wraps it in
    :class:`SuperSuitFix`.
    """
    import supersuit as ss

    from .formation_maneuver import FormationManeuverEnv

    env = FormationManeuverEnv(**env_kwargs)
    venv = ss.concat_vec_envs_v1(
        ss.pettingzoo_env_to_vec_env_v1(env), num_copies, num_cpus=0, base_class="stable_baselines3"
    )
    if not fix:
        return venv
    out = SuperSuitFix(venv, env.max_cycles, env.config.terminate_on_collision)
    if seed is not None:
        out.seed(seed)
    return out

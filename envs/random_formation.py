r"""Random formations redrawn at every reset: a PettingZoo env and an SB3 ``VecEnv``.

A scenario file with a ``[formation.random]`` table (docs/scenario-format.md, section "Random
formations") is a family of scenarios. Built on such a file, ``formation_maneuver_v0``'s
``parallel_env`` and the vector envs' ``make_sb3_vec_env`` draw a new formation and maneuver
at every reset with :func:`cplx_marl.sampler.sample_scenario`, seeded by the episode seed
(same seed, same formation and trajectory), and run the ordinary env on that draw (its
config is the env's with ``scenario="file.toml#seed=S&n=N&m=M"``, the draw's name, see
:func:`cplx_marl.sampler.random_draw`). The engine is unchanged.

Rules
-----
* Follower agents must use ``observation_layout="general"`` (the same observation size on
  every planar formation); any other layout is a ``ConfigError`` naming
  ``observation_layout``. Leader observations (velocity mode) have one size anyway; the
  commander's depends on the number of leaders, so it needs a fixed ``leaders_range``.
* A draw in which some follower is read by more than ``max_readers`` followers (the general
  layout's message slots) is redrawn from the next seed of a fixed chain
  (``SeedSequence([seed, k])``); the count is reported as ``formation_reader_redraws``.
* Follower action scale: with ``follower_speed_per_size`` in the file, each draw gets
  ``max_follower_speed = follower_speed_per_size * R`` (R = the draw's nominal size, the
  length unit of the general observation), so an action means the same relative speed on
  small and large formations; an explicit ``max_follower_speed`` is then an error. Without
  it, the config's ``max_follower_speed`` (or its per-draw default) applies to every draw.
* Number of agents. PettingZoo env: ``possible_agents`` are those of the largest draw
  (``n_range`` high, ``leaders_range`` high for leaders, low for followers) and ``agents``
  the drawn formation's subset; ``state()`` is the draw's state zero-padded at the end to the
  largest draw's size. SB3 ``VecEnv``: formation slot b keeps one n and m for all its draws
  (n spread evenly over ``n_range``, m cycling through ``leaders_range``), so the number of
  sub-envs (formation, agent pairs) is fixed.
* The other group (leaders while followers train) must not be agents in the vector env:
  the baselines that would drive it are bound to one formation.

Infos: every step (and reset) info carries ``formation_seed`` (the draw's seed),
``formation_n``, ``formation_m``, ``formation_redraws`` (formations the sampler rejected for
this draw) and ``formation_reader_redraws``; the vector env puts them in the info of the
step that ends an episode (the ended episode's draw).
"""

from __future__ import annotations

import functools
import os
import time
from collections.abc import Mapping
from typing import Any

import numpy as np
from gymnasium import spaces
from pettingzoo import ParallelEnv
from stable_baselines3.common.vec_env import VecEnv

from cplx_marl.sampler import (
    RandomFormations,
    load_random_formations,
    random_draw,
    random_draw_name,
)
from cplx_marl.scenario import DRAW_MARK, list_scenarios

from .batched import FormationBatch
from .config import ConfigError, FormationManeuverConfig, check_num_formations, check_seed
from .follower_general import nominal_size
from .formation_maneuver import ActionError, FormationManeuverEnv, real_action
from .spec import ResolvedConfig, resolve
from .step_infos import INFO_MODES, step_infos

#: Draws tried for a formation whose followers fit ``max_readers`` before giving up.
MAX_READER_REDRAWS = 100
#: Episode seeds drawn by the envs' own generators lie in [0, SEED_BOUND).
SEED_BOUND = 2**31 - 1
INFO_KEYS = (
    "formation_seed",
    "formation_n",
    "formation_m",
    "formation_redraws",
    "formation_reader_redraws",
)


def random_formations_of(config: FormationManeuverConfig) -> RandomFormations | None:
    """The random formations of ``config.scenario``, or None for a fixed scenario."""
    name = config.scenario
    if DRAW_MARK in name or name in list_scenarios() or not os.path.isfile(name):
        return None  # one scenario, or no such file (resolve() reports it as usual)
    return load_random_formations(name)  # a bad [formation.random] key raises here


def check_random_config(config: FormationManeuverConfig, rf: RandomFormations) -> None:
    """The rules of the module docstring; ``ConfigError`` naming the argument."""
    if config.followers == "agents" and config.observation_layout != "general":
        raise ConfigError(
            f"observation_layout must be 'general' with random formations "
            f"({rf.source}): the follower observation then has one size on every draw; "
            f"got observation_layout={config.observation_layout!r}"
        )
    if rf.follower_speed_per_size is not None and config.max_follower_speed is not None:
        raise ConfigError(
            f"max_follower_speed: {rf.source} sets follower_speed_per_size "
            f"({rf.follower_speed_per_size:g} 1/s), which gives each draw its own "
            f"max_follower_speed; remove one of them (got max_follower_speed="
            f"{config.max_follower_speed:g})"
        )
    lo, hi = rf.spec.leaders_range
    if config.leaders == "agents" and config.leader_action == "maneuver" and lo != hi:
        raise ConfigError(
            f"leader_action: the commander's observation has one entry per leader, so "
            f"random formations need a fixed leaders_range, got {[lo, hi]} in {rf.source}"
        )


class FormationDraws:
    """Draws of one formation slot: the env config of a seed's formation (module rules).

    ``n`` / ``m`` fix the slot's number of agents / leaders (None: the spec's ranges).
    """

    def __init__(
        self,
        config: FormationManeuverConfig,
        rf: RandomFormations,
        n: int | None = None,
        m: int | None = None,
    ) -> None:
        check_random_config(config, rf)
        self.config, self.rf, self.n, self.m = config, rf, n, m

    def draw(self, seed: int) -> tuple[ResolvedConfig, dict[str, int]]:
        """The resolved config of the draw for ``seed`` and its info entries."""
        seed = check_seed(seed)
        K = self.config.max_readers
        agents = self.config.followers == "agents"
        for k in range(MAX_READER_REDRAWS + 1):
            s = seed if k == 0 else int(np.random.SeedSequence([seed, k]).generate_state(1)[0])
            d = random_draw(self.rf.source, s, self.n, self.m)
            if not agents or _most_readers(d.scenario.formation) <= K:
                break
        else:
            raise ConfigError(
                f"max_readers: no draw of {self.rf.source} from seed {seed} in "
                f"{MAX_READER_REDRAWS + 1} tries has every follower read by at most "
                f"{K} followers; raise max_readers"
            )
        changes: dict[str, Any] = {"scenario": random_draw_name(self.rf.source, s, self.n, self.m)}
        if self.rf.follower_speed_per_size is not None:
            size = nominal_size(d.scenario.formation)
            changes["max_follower_speed"] = self.rf.follower_speed_per_size * size
        rc = resolve(self.config.replace(**changes))
        info = {
            "formation_seed": s,
            "formation_n": d.scenario.n,
            "formation_m": d.scenario.m,
            "formation_redraws": d.redraws,
            "formation_reader_redraws": k,
        }
        return rc, info


def _most_readers(formation) -> int:
    """The largest number of followers reading one follower (eq. disj's messages)."""
    m = formation.m
    counts = np.bincount(
        [int(j) for nb in formation.neighbors for j in nb if int(j) >= m], minlength=1
    )
    return int(counts.max())


# ---------------------------------------------------------------------- PettingZoo
class _CurrentDraw:
    """``env.resolved`` of a random env: every attribute is the current draw's, looked up
    when used, so code that keeps ``follower_errors`` across resets measures each draw."""

    def __init__(self, env: RandomFormationEnv) -> None:
        self._env = env

    def __getattr__(self, name: str) -> Any:
        if name == "follower_errors":
            return lambda x: self._env.inner.resolved.follower_errors(x)
        return getattr(self._env.inner.resolved, name)


class RandomFormationEnv(ParallelEnv):
    """``formation_maneuver_v0`` on a new random formation at every reset (module docstring).

    ``reset(seed=s)`` draws formation s and resets it with seed s; ``reset()`` takes the next
    seed of the env's generator (seeded by the last given seed).
    """

    metadata = FormationManeuverEnv.metadata

    def __init__(self, config: FormationManeuverConfig, rf: RandomFormations | None = None):
        rf = random_formations_of(config) if rf is None else rf
        if rf is None:
            raise ConfigError(f"scenario: {config.scenario!r} has no [formation.random] table")
        self.config, self.rf = config, rf
        self.render_mode = config.render_mode
        n_hi, (m_lo, m_hi) = rf.spec.n_range[1], rf.spec.leaders_range
        self._draws = FormationDraws(config, rf)
        # the largest draw: every agent name and the largest state
        rc, self._info = FormationDraws(config, rf, n_hi, m_lo).draw(0)
        self.inner = FormationManeuverEnv(config=rc.config)
        names = list(rc.possible_agents)
        if "leader_0" in names and m_hi > m_lo:
            names = [f"leader_{i}" for i in range(m_hi)] + list(rc.follower_agents)
        self.possible_agents = names
        box = functools.partial(spaces.Box, dtype=np.float32)
        self._obs_spaces = {k: box(-np.inf, np.inf, (rc.obs_model.size(k),)) for k in rc.kinds}
        self._act_spaces = {k: box(-1.0, 1.0, (rc.action_sizes[k],)) for k in rc.kinds}
        self.state_space = box(-np.inf, np.inf, (rc.obs_model.size("state"),))
        self.resolved = _CurrentDraw(self)
        self._rng = np.random.default_rng()
        self.agents: list[str] = []
        self.formation_draws = 0

    def __getattr__(self, name: str) -> Any:
        # x, v, t, dt, task, engine, reference_targets ...: the current draw's env
        if name.startswith("_") or name == "inner":
            raise AttributeError(name)
        return getattr(self.inner, name)

    def observation_space(self, agent: str) -> spaces.Box:
        return self._obs_spaces[self._kind(agent)]

    def action_space(self, agent: str) -> spaces.Box:
        return self._act_spaces[self._kind(agent)]

    def _kind(self, agent: str) -> str:
        if agent not in self.possible_agents:
            raise ActionError(
                f"unknown agent {agent!r}; this environment's agents are "
                f"{', '.join(self.possible_agents)}"
            )
        return agent.split("_")[0]

    def reset(self, seed: int | None = None, options: dict | None = None):
        if seed is not None:
            self._rng = np.random.default_rng(check_seed(seed))
        else:
            seed = int(self._rng.integers(0, SEED_BOUND))
        rc, self._info = self._draws.draw(seed)
        self.inner.close()  # the previous draw's renderer, if any
        self.inner = FormationManeuverEnv(config=rc.config)
        self.formation_draws += 1
        obs, infos = self.inner.reset(seed=seed, options=options)
        self.agents = self.inner.agents
        return obs, {a: {**i, **self._info} for a, i in infos.items()}

    def step(self, actions: dict[str, Any]):
        obs, rew, term, trunc, infos = self.inner.step(actions)
        self.agents = self.inner.agents
        return obs, rew, term, trunc, {a: {**i, **self._info} for a, i in infos.items()}

    def state(self) -> np.ndarray:
        s = self.inner.state()
        out = np.zeros(self.state_space.shape, dtype=np.float32)
        out[: s.size] = s
        return out

    def render(self):
        return self.inner.render()

    def close(self) -> None:
        self.inner.close()


# ---------------------------------------------------------------------- SB3 VecEnv
def slot_sizes(rf: RandomFormations, num_formations: int) -> list[tuple[int, int]]:
    """``(n, m)`` of each formation slot: n evenly over ``n_range``, m cycling the leaders."""
    (n_lo, n_hi), (m_lo, m_hi) = rf.spec.n_range, rf.spec.leaders_range
    B = num_formations
    ns = [n_lo if B == 1 else int(round(n_lo + (n_hi - n_lo) * b / (B - 1))) for b in range(B)]
    return [(n, m_lo + b % (m_hi - m_lo + 1)) for b, n in enumerate(ns)]


class RandomFormationVecEnv(VecEnv):
    """SB3 ``VecEnv`` over the (formation, agent) pairs of one group, each formation slot
    redrawn at its own episode end (module docstring).

    Sub-envs are laid out slot after slot (slot b's agents in agent order). Auto-reset as
    :class:`~cplx_marl.envs.vector.FormationVecEnv`: ``terminal_observation``,
    ``TimeLimit.truncated`` and ``episode`` in the infos of the ending step, whose
    observation is the first one of the new draw. ``seed(s)``: slot b's first episode has
    seed ``s + b``, the next ones come from ``default_rng(s + b)``.
    """

    def __init__(
        self,
        config: FormationManeuverConfig,
        rf: RandomFormations,
        num_formations: int,
        group: str,
        infos: str = "full",
    ) -> None:
        if infos not in INFO_MODES:
            raise ConfigError(f"infos must be one of {INFO_MODES}, got {infos!r}")
        self.group, self.full_infos, self.render_mode = group, infos == "full", None
        B = check_num_formations(num_formations)
        self.slots = [FormationDraws(config, rf, n, m) for n, m in slot_sizes(rf, B)]
        self.engines: list[FormationBatch] = []
        self.draw_infos: list[dict[str, int]] = []
        for b, slot in enumerate(self.slots):
            rc, info = slot.draw(b)  # provisional draws (seed b): spaces and checks
            other = [k for k in rc.kinds if k != group]
            if group not in rc.kinds or other:
                raise ConfigError(
                    f"group {group!r} must be the only agents with random formations "
                    f"(agent kinds here: {', '.join(rc.kinds) or 'none'}): the baselines "
                    "for another group are bound to one formation"
                )
            self.engines.append(FormationBatch(rc, 1))
            self.draw_infos.append(info)
        self.ks = [e.counts[group] for e in self.engines]
        self.offsets = np.concatenate([[0], np.cumsum(self.ks)])
        eng = self.engines[0]
        obs_space = spaces.Box(-np.inf, np.inf, (eng.obs_model.size(group),), np.float32)
        act_space = spaces.Box(-1.0, 1.0, (eng.action_sizes[group],), np.float32)
        super().__init__(int(self.offsets[-1]), obs_space, act_space)
        self._seeds: list[int | None] = [None] * len(self.slots)
        self._rngs = [np.random.default_rng() for _ in self.slots]
        self._returns = [np.zeros(k) for k in self.ks]
        self._lengths = np.zeros(len(self.slots), dtype=np.int64)
        self._obs: list[np.ndarray] = []
        self._actions: np.ndarray | None = None
        self.t0 = time.time()

    # ------------------------------------------------------------ seeding and reset
    def seed(self, seed: int | None = None) -> list[int | None]:
        seed = check_seed(seed)
        if seed is None:
            seed = int(np.random.randint(0, np.iinfo(np.uint32).max, dtype=np.uint32))
        self._seeds = [seed + b for b in range(len(self.slots))]
        return [s for s, k in zip(self._seeds, self.ks, strict=True) for _ in range(k)]

    def _new_episode(self, b: int, seed: int | None = None) -> np.ndarray:
        """Draw slot b's next formation and reset it; its observations ``(k_b, size)``."""
        if seed is not None:
            self._rngs[b] = np.random.default_rng(seed)
        else:
            seed = int(self._rngs[b].integers(0, SEED_BOUND))
        rc, self.draw_infos[b] = self.slots[b].draw(seed)
        self.engines[b] = FormationBatch(rc, 1)
        self._returns[b][:] = 0.0
        self._lengths[b] = 0
        return self.engines[b].reset(None, [seed])[self.group][0]

    def reset(self) -> np.ndarray:
        self._obs = [self._new_episode(b, s) for b, s in enumerate(self._seeds)]
        self._seeds = [None] * len(self.slots)
        self.reset_infos = [{} for _ in range(self.num_envs)]
        self.t0 = time.time()
        return np.concatenate(self._obs).astype(np.float32)

    # ------------------------------------------------------------ step
    def step_async(self, actions: np.ndarray) -> None:
        if not self._obs:
            raise ActionError(
                "RandomFormationVecEnv: step() called before reset(): call reset() first"
            )
        a = real_action(actions, "RandomFormationVecEnv: actions")
        want = (self.num_envs, *self.action_space.shape)
        if a.shape == (self.num_envs,) and want[1:] == (1,):
            a = a[:, None]
        if a.shape != want:
            raise ActionError(
                f"RandomFormationVecEnv: actions have shape {a.shape}, expected {want} "
                "(num_envs, action_dim)"
            )
        if not np.isfinite(a).all():
            row = int(np.argwhere(~np.isfinite(a))[0][0])
            raise ActionError(
                f"RandomFormationVecEnv: action of sub-env {row} is not finite: {a[row].tolist()}"
            )
        self._actions = a

    def step_wait(self):
        obs, rewards, dones, infos = [], [], [], []
        for b, eng in enumerate(self.engines):
            lo, hi, k = self.offsets[b], self.offsets[b + 1], self.ks[b]
            res = eng.step({self.group: self._actions[lo:hi].reshape(1, k, -1)})
            o = eng.observe()[self.group][0]
            r = res.rewards[self.group][0]
            self._returns[b] += r
            self._lengths[b] += 1
            inf = step_infos(res, self.group, k, self.full_infos)
            ended = bool(res.terminated[0] or res.truncated[0])
            if ended:
                t = round(time.time() - self.t0, 6)
                for i in range(k):
                    inf[i].update(self.draw_infos[b])
                    inf[i]["terminal_observation"] = o[i].astype(np.float32)
                    inf[i]["TimeLimit.truncated"] = bool(res.truncated[0])
                    inf[i]["episode"] = {
                        "r": round(float(self._returns[b][i]), 6),
                        "l": int(self._lengths[b]),
                        "t": t,
                    }
                o = self._new_episode(b)
            obs.append(o)
            rewards.append(r)
            dones.append(np.full(k, ended))
            infos += inf
        self._obs = obs
        return (
            np.concatenate(obs).astype(np.float32),
            np.concatenate(rewards).astype(np.float32),
            np.concatenate(dones),
            infos,
        )

    # ------------------------------------------------------------ VecEnv plumbing
    def close(self) -> None:
        pass

    def get_images(self):
        return [None] * self.num_envs

    def _slot(self, i: int) -> int:
        return int(np.searchsorted(self.offsets, i, side="right") - 1)

    def get_attr(self, attr_name: str, indices=None) -> list[Any]:
        """The attribute of each index's formation engine (the current draw)."""
        idx = list(self._get_indices(indices))
        if attr_name == "render_mode":
            return [self.render_mode] * len(idx)
        return [getattr(self.engines[self._slot(i)], attr_name) for i in idx]

    def set_attr(self, attr_name: str, value: Any, indices=None) -> None:
        raise ConfigError(
            f"set_attr: {attr_name!r} cannot be set on random formations (every draw "
            "rebuilds its engine from the config); build a new env with that argument"
        )

    def env_method(self, method_name: str, *method_args, indices=None, **method_kwargs):
        idx = list(self._get_indices(indices))
        return [
            getattr(self.engines[self._slot(i)], method_name)(*method_args, **method_kwargs)
            for i in idx
        ]

    def env_is_wrapped(self, wrapper_class, indices=None) -> list[bool]:
        return [False] * len(list(self._get_indices(indices)))


def random_vec_env(
    config: FormationManeuverConfig,
    rf: RandomFormations,
    num_formations: int,
    group: str,
    seed: int | None = None,
    other_policies: Mapping[str, Any] | None = None,
    infos: str = "full",
) -> RandomFormationVecEnv:
    """:class:`RandomFormationVecEnv` as ``make_sb3_vec_env`` builds it."""
    if other_policies:
        raise ConfigError(
            "other_policies: random formations train one group alone (the other group's "
            "policies would be bound to one formation)"
        )
    venv = RandomFormationVecEnv(config, rf, num_formations, group, infos)
    if seed is not None:
        venv.seed(seed)
    return venv

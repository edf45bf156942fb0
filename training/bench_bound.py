r"""The bound of ``cplx-marl bench``: a minimal PettingZoo ``ParallelEnv`` doing our arithmetic.

:class:`MinimalTrackEnv` is what a hand-written env for one configuration of
``formation_maneuver_v0`` costs per step: ``track``, every leader and follower an agent
(``followers="agents"``), velocity actions, B = 1. It keeps the PettingZoo contract (per-agent
dicts of observations, rewards, terminations, truncations and infos, with the same info keys
and values as ours) and the same arithmetic per step as ours -- clip, ``x += dt v``, velocities,
all pairwise distances and the collision flags, the followers' errors |e_F| of eq. (eff1)
through their linear map, the leaders' tracking errors against the tabulated p_L*(t), the
reward terms, both observation blocks -- on the engine's own precomputed tables, and nothing
else: no validation of actions, no generality over tasks, dimensions, leader or follower
modes, no auto-reset, no engine state beyond ``x``, ``v`` and the step count.

It is a bound, not an env to use: it trusts its input. ``tests/test_fast_path.py`` checks it
returns what :class:`~cplx_marl.envs.formation_maneuver.FormationManeuverEnv` returns, so the
bench's "ours / bound" ratio compares the same work.
"""

# ruff: noqa: N806  (the paper's symbols E, L as in the engine)

from __future__ import annotations

from typing import Any

import numpy as np
from gymnasium import spaces
from pettingzoo import ParallelEnv


class MinimalTrackEnv(ParallelEnv):
    """``formation_maneuver_v0(followers="agents", **kwargs)`` (task ``track``) by hand.

    ``kwargs`` are further :class:`~cplx_marl.envs.config.FormationManeuverConfig` settings
    (scenario, dt, speeds, reward weights, ...); only their tables are read, once.
    """

    metadata = {"name": "minimal_track_bound", "is_parallelizable": True}

    def __init__(self, **kwargs: Any) -> None:
        from cplx_marl.envs.batched import FormationBatch
        from cplx_marl.envs.config import FormationManeuverConfig

        cfg = FormationManeuverConfig.from_kwargs(followers="agents", **kwargs)
        if cfg.task != "track" or cfg.leaders != "agents" or cfg.leader_action != "velocity":
            raise ValueError("MinimalTrackEnv: only task='track' with leader and follower agents")
        if cfg.substeps != 1 or cfg.observation_noise > 0 or cfg.terminate_on_collision:
            raise ValueError(
                "MinimalTrackEnv: only substeps=1, no observation noise, no termination"
            )
        eng = FormationBatch(cfg, 1)
        if eng.dim != 2 or eng.follower_errors.map is None:
            raise ValueError("MinimalTrackEnv: only planar formations with dense e_F maps")
        eng.reset(None, [0])  # builds the follower-observation map
        self._task, self._noise = eng.task, cfg.initial_noise
        n, m = eng.n, eng.m
        self.n, self.m, self.dt, self.max_cycles = n, m, eng.dt, eng.max_cycles
        self._L, self._c = eng.obs_model._linear
        self._E = eng.follower_errors.map
        self._inc, self._pi, self._pj = (
            eng.proximity.incidence,
            eng.proximity.i,
            eng.proximity.j,
        )
        self._table = eng.reference._world  # (K, 2, m, d): p_L*, dp_L* on the step grid
        self._step_speed = (
            eng.dt
            * np.array([eng.max_leader_speed] * m + [eng.max_follower_speed] * (n - m))[:, None]
        )
        self._r2 = eng.safety_radius**2
        w = cfg.reward_weights
        self._w_track, self._w_coll, self._w_eff = -w.tracking, -w.collision, -w.effort
        self._nominal = eng.nominal[:m]
        self.possible_agents = list(eng.resolved.possible_agents)
        self.agents: list[str] = []
        self._leaders, self._followers = self.possible_agents[:m], self.possible_agents[m:]
        obs_l, obs_f = eng.obs_model.size("leader"), eng.obs_model.size("follower")
        self.observation_spaces = {
            a: spaces.Box(-np.inf, np.inf, (obs_l if i < m else obs_f,), np.float32)
            for i, a in enumerate(self.possible_agents)
        }
        self.action_spaces = {
            a: spaces.Box(-1.0, 1.0, (2,), np.float32) for a in self.possible_agents
        }
        self._rng = np.random.default_rng()
        self._obs_l_size = obs_l
        self._xv = np.empty(2 * n * 2)

    def observation_space(self, agent: str) -> spaces.Box:
        return self.observation_spaces[agent]

    def action_space(self, agent: str) -> spaces.Box:
        return self.action_spaces[agent]

    def reset(self, seed: int | None = None, options: dict | None = None):
        if seed is not None:
            self._rng = np.random.default_rng(seed)
        self.x = self._task.reset(self._rng, self._noise)
        self.v = np.zeros_like(self.x)
        self.k = 0
        self.agents = self.possible_agents[:]
        d2 = self._pair_d2()
        info = {
            "reward_tracking": 0.0,
            "reward_collision": 0.0,
            "reward_effort": 0.0,
            "t": 0.0,
            "min_pairwise_distance": float(np.sqrt(d2.min())),
            "collision": bool((d2 < self._r2).any()),
        }
        return self._observe(), {a: dict(info) for a in self.agents}

    def _pair_d2(self) -> np.ndarray:
        diff = self.x[self._pi] - self.x[self._pj]
        return np.einsum("pk,pk->p", diff, diff)

    def _observe(self) -> dict[str, np.ndarray]:
        x, m, n = self.x, self.m, self.n
        tgt, dtgt = self._table[min(self.k, len(self._table) - 1)]
        o = np.empty((m, self._obs_l_size), dtype=np.float32)
        o[:, :2] = x[:m]
        o[:, 2:4] = self._nominal
        o[:, 4] = self.k * self.dt
        o[:, 5:7] = tgt - x[:m]
        o[:, 7:9] = dtgt
        xv = self._xv
        xv[: 2 * n] = x.reshape(-1)
        xv[2 * n :] = self.v.reshape(-1)
        f = (xv @ self._L + self._c).astype(np.float32).reshape(n - m, -1)
        out = dict(zip(self._leaders, o, strict=True))
        out.update(zip(self._followers, f, strict=True))
        return out

    def step(self, actions: dict[str, np.ndarray]):
        m = self.m
        a = np.array([actions[name] for name in self.possible_agents], dtype=float)
        np.clip(a, -1.0, 1.0, out=a)
        x_new = self.x + self._step_speed * a
        self.v = (x_new - self.x) / self.dt
        self.x = x = x_new
        self.k += 1
        d2 = self._pair_d2()
        collide = ((d2 < self._r2).astype(float) @ self._inc) > 0
        comp = (x.reshape(-1) @ self._E).reshape(self.n - m, -1)
        err = np.empty(self.n)
        err[m:] = np.sqrt(np.einsum("ic,ic->i", comp, comp))
        dL = x[:m] - self._table[min(self.k, len(self._table) - 1), 0]
        err[:m] = np.sqrt(np.einsum("ik,ik->i", dL, dL))
        r_track = err * self._w_track
        r_coll = np.where(collide, self._w_coll, 0.0)
        r_eff = np.einsum("ij,ij->i", a, a) * self._w_eff + 0.0
        total = r_track + r_coll + r_eff
        diag = {
            "t": self.k * self.dt,
            "min_pairwise_distance": float(np.sqrt(d2.min())),
            "collision": bool(collide.any()),
        }
        names = self.possible_agents
        rewards = dict(zip(names, total.tolist(), strict=True))
        infos = {
            a: {"reward_tracking": rt, "reward_collision": rc, "reward_effort": re, **diag}
            for a, rt, rc, re in zip(
                names, r_track.tolist(), r_coll.tolist(), r_eff.tolist(), strict=True
            )
        }
        trunc = self.k >= self.max_cycles
        terminations = dict.fromkeys(names, False)
        truncations = dict.fromkeys(names, trunc)
        obs = self._observe()
        if trunc:
            self.agents = []
        return obs, rewards, terminations, truncations, infos

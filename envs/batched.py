r"""The batched engine of ``formation_maneuver_v0``: B independent formations, batch axis first.

:class:`FormationBatch` holds the state of B formations (positions ``x`` ``(B, n, d)``, last
velocities, step counters, one random generator per formation, the passage missions and the
commander's parameters) and advances all of them with one vectorised call of the core's
steppers per channel (:class:`~cplx_marl.envs.physics.FormationPhysics`). Observations,
rewards, terminations and truncations come out as arrays ``(B, agents, ...)``.

The PettingZoo env :class:`~cplx_marl.envs.formation_maneuver.FormationManeuverEnv` is the
B = 1 view of this engine and the vector envs of :mod:`cplx_marl.envs.vector` are its
B > 1 views, so the three give the same trajectories by construction (and the tests check
it). Formation b is reset from its own generator: seeding formation b with s gives the
episode the PettingZoo env gives after ``reset(seed=s)``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from types import SimpleNamespace
from typing import Any

import numpy as np

from cplx_marl.formation3d import Formation3D
from cplx_marl.scenario import load_scenario

from .commander import CommanderParams
from .config import REAL_LAPLACIAN_LAWS, ConfigError, FormationManeuverConfig
from .follower_laws import RealLaplacianLaw
from .observations import ObservationModel
from .physics import Channels, FormationPhysics
from .references import PassageReference, TrackReference, default_cycles
from .tasks import (
    FollowerErrors,
    LeaderShapeResidual,
    MissionArrays,
    PassageTask,
    Proximity,
    TrackTask,
    centred_shape,
    nominal_min_distance,
    pairwise_distances,
)

#: Observation blocks that are measurements (``observation_noise`` is added to them).
MEASURED = frozenset({
    "position", "target_minus_position", "to_start", "to_gap_center", "to_goal",
    "neighbor_j_minus_self", "neighbor_k_minus_self", "neighbor_j_velocity",
    "neighbor_k_velocity", "messages", "leader_position_minus_target",
    "neighbors_minus_self", "neighbor_velocities",
})


@dataclass
class StepResult:
    """What one batched step returns; every array has the batch axis first.

    ``rewards[kind]`` and each ``terms[kind][name]`` are ``(B, count)`` for the agent kinds
    of :attr:`FormationBatch.kinds` (``"leader"``, ``"commander"``, ``"follower"``).
    """

    rewards: dict[str, np.ndarray]
    terms: dict[str, dict[str, np.ndarray]]
    terminated: np.ndarray  # (B,) bool
    truncated: np.ndarray  # (B,) bool, never together with terminated
    t: np.ndarray  # (B,)
    min_pairwise_distance: np.ndarray  # (B,)
    collision: np.ndarray  # (B,) bool
    success: np.ndarray | None  # (B,) bool, passage only


class FormationBatch:
    """B formations of ``formation_maneuver_v0`` stepped together (see the module docstring).

    Parameters
    ----------
    config : FormationManeuverConfig
    num_formations : int
        B >= 1.
    """

    #: Number of :meth:`reset` calls so far (0: no episode has started, the state is unset).
    resets = 0

    def __init__(self, config: FormationManeuverConfig, num_formations: int = 1) -> None:
        if isinstance(num_formations, bool) or int(num_formations) != num_formations \
                or num_formations < 1:
            raise ConfigError(f"num_formations must be an integer >= 1, got {num_formations!r}")
        self.config = cfg = config
        self.B = B = int(num_formations)
        sc = load_scenario(cfg.scenario)  # ScenarioError names the file and key
        self.scenario = sc
        self.ch = Channels(sc.formation)
        self.dim, self.n, self.m = self.ch.dim, self.ch.n, self.ch.m
        self.n_f = self.n - self.m
        law = cfg.follower_law or sc.follower_law
        #: The real-Laplacian follower law (issue 6) on its own graph, else None (ff1/ff3).
        self.real_law: RealLaplacianLaw | None = None
        if law in REAL_LAPLACIAN_LAWS:
            self.real_law = RealLaplacianLaw(sc, law, cfg.follower_gain)
            gain = self.real_law.gain
        else:
            gain = cfg.follower_gain if cfg.follower_gain is not None else (
                sc.alpha_1 if law == "ff1" else sc.alpha_2)
        if law == "ff1" and not gain > 0:
            raise ConfigError(f"formation_maneuver_v0: argument 'follower_gain': alpha_1 of "
                              f"eq. (ff1) must be > 0, got {gain:g}")
        self.follower_law, self.follower_gain = law, float(gain)
        self.dt = float(cfg.dt if cfg.dt is not None else sc.dt)
        delta = sc.maneuver.max_leader_speed()
        self.max_leader_speed = (cfg.max_leader_speed if cfg.max_leader_speed is not None
                                 else 1.25 * (delta + math.sqrt(2.0)))
        xi = sc.formation.xi_u if isinstance(sc.formation, Formation3D) else sc.formation.xi
        if self.real_law is not None:  # the method's own leader-to-follower amplification
            xi = self.real_law.formation.xi
        self.max_follower_speed = (cfg.max_follower_speed if cfg.max_follower_speed is not None
                                   else 2.0 * xi * self.m * self.max_leader_speed)
        self.safety_radius = (cfg.safety_radius if cfg.safety_radius is not None
                              else self._default_safety_radius())
        self.agent_radius = 0.5 * self.safety_radius
        if cfg.task == "track":
            self.task: TrackTask | PassageTask = TrackTask(sc, self.ch)
        else:
            self.task = PassageTask(sc, self.ch, gap_width=cfg.gap_width,
                                    start_spread=cfg.start_spread, agent_radius=self.agent_radius,
                                    leader_speed=self.max_leader_speed)
        self.max_cycles = (cfg.max_cycles if cfg.max_cycles is not None
                           else default_cycles(self.task, self.dt))
        analytical = cfg.followers == "analytical"
        self.physics = FormationPhysics(sc.formation, law if analytical else None,
                                        self.follower_gain, cfg.substeps, self.real_law)
        self.substeps = self.physics.substeps
        self.commander = cfg.leaders == "agents" and cfg.leader_action == "maneuver"
        self.shape_actions = self.commander and cfg.max_shape_rate > 0
        self.obs_model = ObservationModel(
            self.ch, cfg.task, commander=self.commander, shape_actions=self.shape_actions,
            follower_info=None if analytical else self.real_law)
        self.nominal = centred_shape(sc.formation)
        self.shape_residual = LeaderShapeResidual(self.ch, self.nominal)
        self.proximity = Proximity(self.n)
        self.follower_errors = (FollowerErrors(self.ch) if self.real_law is None
                                else self.real_law.follower_errors)

        self.kinds: list[str] = []  # agent kinds in agent order, with their counts
        self.counts: dict[str, int] = {}
        if cfg.leaders == "agents":
            kind = "commander" if self.commander else "leader"
            self.kinds.append(kind)
            self.counts[kind] = 1 if self.commander else self.m
        if cfg.followers == "agents":
            self.kinds.append("follower")
            self.counts["follower"] = self.n_f
        d = self.dim
        self.action_sizes = {"leader": d, "follower": d,
                             "commander": d + 2 + (self.m * d if self.shape_actions else 0)}
        self._noise_masks = {kind: np.concatenate([np.full(s, name in MEASURED)
                                                   for name, s in self.obs_model.layout(kind)])
                             for kind in ("leader", "follower", "commander")}

        h = self.dt / self.substeps
        if cfg.task == "track":
            self.tasks = [self.task]
            self.missions = None
            self.reference: TrackReference | PassageReference = TrackReference(
                self.task, self.ch, h, self.max_cycles * self.substeps, self.commander)
        else:
            self.tasks = [self.task] + [self.task.spawn() for _ in range(B - 1)]
            self.missions = MissionArrays(B, d)
            self.reference = PassageReference(self.tasks, self.ch, h)
        self.rngs = [np.random.default_rng() for _ in range(B)]
        self.x = np.zeros((B, self.n, d))
        self.v = np.zeros_like(self.x)
        self.steps = np.zeros(B, dtype=np.int64)
        self.potential = np.zeros(B)
        self.params: CommanderParams | None = None
        self._version = 0  # bumped whenever a step or reset changes the state
        self._now: tuple[int, Any] = (-1, None)
        if self.commander:
            s0, beta0, h0, th0 = self._initial_params(0)
            self.params = CommanderParams(self.ch, s0, beta0, h0, th0, cfg.scale_bounds, B)

    # ------------------------------------------------------------------ construction
    def _default_safety_radius(self) -> float:
        """1/4 of the nominal minimum distance; for ``track`` at most half the smallest
        distance between two targets along the scenario maneuver (it may bring agents closer)."""
        r = 0.25 * nominal_min_distance(self.scenario.formation)
        if self.config.task == "track":
            ts = np.arange(0.0, self.scenario.duration + 1e-12, self.dt)
            p, _ = self.scenario.maneuver.targets(ts)
            x = self.with_law_targets(self.ch.join([p]) if self.dim == 2 else p)
            r = min(r, 0.5 * float(pairwise_distances(x).min()))
        return r

    def _initial_params(self, b: int) -> tuple[np.ndarray, np.ndarray, float, float]:
        """Commander start values ``(s_L0 (m, d), beta0 (d,), h0, theta0)`` of formation b."""
        if self.config.task == "passage":
            return self.nominal[: self.m], self.tasks[b].geometry.start, 1.0, 0.0
        man = self.scenario.maneuver
        if self.dim == 2:
            s = self.ch.join([np.asarray(man.s_L0)])
            beta = np.array([man.beta0.real, man.beta0.imag])
        else:
            s, beta = np.asarray(man.s_L0, float), np.asarray(man.beta0, float)
        return s, beta, man.h0, man.theta0

    def with_law_targets(self, p: np.ndarray) -> np.ndarray:
        """World reference positions ``(..., n, d)`` with the followers' targets of the follower
        law: unchanged for ff1/ff3 (eq. pro), ``X p_L*`` for a real-Laplacian law."""
        return p if self.real_law is None else self.real_law.with_targets(p)

    def reference_world(self, t: float) -> np.ndarray:
        """Formation 0's reference p*(t), world ``(n, d)``, followers by the follower law."""
        return self.with_law_targets(self.task.targets_world(t)[0])

    @property
    def sensing_pairs(self) -> list[tuple[int, int]]:
        """``(i, j)``: follower i measures ``p_j - p_i`` under the follower law's graph."""
        if self.real_law is not None:
            return self.real_law.sensing_pairs
        nb = self.ch.formations[0].neighbors
        return [(self.m + g, int(j)) for g in range(self.n_f) for j in nb[g]]

    @property
    def t(self) -> np.ndarray:
        """Time of each formation, ``(B,)`` seconds."""
        return self.steps * self.dt

    def _leader_targets_now(self) -> tuple[np.ndarray, np.ndarray]:
        """``track``: world leader targets and velocities ``(B, m, d)`` now, once per step."""
        if self._now[0] != self._version:
            self._now = (self._version,
                         self.reference.leader_world(self.steps * self.substeps))
        return self._now[1]

    # ------------------------------------------------------------------ reset
    def reset(self, idx: np.ndarray | None = None,
              seeds: list[int | None] | None = None) -> dict[str, np.ndarray]:
        """Start new episodes in the formations ``idx`` (default all); returns their obs.

        ``seeds[k]`` (an int) re-seeds formation ``idx[k]``'s generator; ``None`` continues
        its stream (the next episode differs). Returns ``{kind: (len(idx), count, size)}``.
        """
        idx = np.arange(self.B) if idx is None else np.asarray(idx, dtype=np.intp)
        noise = self.config.initial_noise
        for k, b in enumerate(idx):
            if seeds is not None and seeds[k] is not None:
                self.rngs[b] = np.random.default_rng(seeds[k])
            self.x[b] = self.tasks[b if self.missions is not None else 0].reset(self.rngs[b],
                                                                                 noise)
            if self.missions is not None:
                self.missions.set(b, self.tasks[b].geometry)
                self.reference.sync(b)
            if self.params is not None:
                _, beta0, h0, th0 = self._initial_params(b)
                self.params.reset(np.array([b]), beta0, h0, th0)
        self.v[idx] = 0.0
        self.steps[idx] = 0
        self._version += 1
        self.resets += 1
        if self.missions is not None:
            self.potential[idx] = self._mission_terms()[0][idx]
        return self.observe(idx)

    # ------------------------------------------------------------------ step
    def step(self, actions: dict[str, np.ndarray]) -> StepResult:
        """Advance every formation by dt; ``actions[kind]`` is ``(B, count, size)`` in [-1, 1].

        The caller validates the actions (finite, right shape); they are clipped here.
        Raises FloatingPointError (and applies nothing) if a state would turn non-finite.
        """
        cfg, dt, B = self.config, self.dt, self.B
        acts = {k: np.minimum(np.maximum(np.asarray(actions[k], dtype=float), -1.0), 1.0)
                for k in self.kinds}
        kw: dict[str, Any] = {}
        base = self.steps * self.substeps
        h = dt / self.substeps
        rates = None
        if cfg.leaders == "scripted":
            ref = self.reference
            kw["leader_targets"] = lambda k: ref.leader_channels(base + k)
        elif self.commander:
            rates = self._rates(acts["commander"][:, 0])
            params = self.params
            kw["leader_targets"] = lambda k: [p for p, _ in params.leader_targets(k * h, rates)]
        else:
            kw["leader_velocity"] = self.max_leader_speed * acts["leader"]
        if "follower" in acts:
            kw["follower_velocity"] = self.max_follower_speed * acts["follower"]
        x_new = self.physics.step(self.x, dt, **kw)
        finite = np.isfinite(x_new)
        if not finite.all():
            b, i = (int(q) for q in np.argwhere(~finite)[0][:2])
            where = f"formation {b}, " if B > 1 else ""
            raise FloatingPointError(
                f"formation_maneuver_v0: the state of {where}agent {i} became non-finite at "
                f"t = {self.t[b] + dt:g} s; the step was not applied")
        if rates is not None:
            self.params.advance(dt, rates)
        self.v = (x_new - self.x) / dt
        self.x = x_new
        self.steps += 1
        self._version += 1
        return self._score(acts)

    def _rates(self, a: np.ndarray) -> tuple:
        cfg, d, B = self.config, self.dim, a.shape[0]
        v_beta = self.max_leader_speed * a[:, :d]
        doff = (cfg.max_shape_rate * a[:, d + 2:].reshape(B, self.m, d) if self.shape_actions
                else np.zeros((B, self.m, d)))
        return v_beta, cfg.max_scale_rate * a[:, d], cfg.max_rotation_rate * a[:, d + 1], doff

    # ------------------------------------------------------------------ rewards
    def centroids(self) -> np.ndarray:
        """Centroids ``(B, d)`` of the formations (``x.mean(axis=1)``), once per state."""
        if self._centroid_at[0] != self._version:
            x, n = self.x, self.n
            if n <= 64:  # the agent-by-agent sum add.reduce does, without its overhead
                c = np.einsum("bnd->bd", x) / n
            else:
                c = x.mean(axis=1)
            self._centroid_at = (self._version, c)
        return self._centroid_at[1]

    _centroid_at: tuple[int, Any] = (-1, None)

    def _mission_terms(self) -> tuple[np.ndarray, np.ndarray]:
        """passage: the potential ``(B,)`` and success ``(B,)`` of the state, once per state."""
        if self._mission_at[0] != self._version:
            self._mission_at = (self._version,
                                self.missions.potential_and_success(self.centroids()))
        return self._mission_at[1]

    _mission_at: tuple[int, Any] = (-1, None)

    def diagnostics(self) -> tuple[np.ndarray, np.ndarray, np.ndarray | None]:
        """Minimum pairwise distance ``(B,)``, per-agent collision flags ``(B, n)``, success."""
        dmin, collide = self.proximity(self.x, self.safety_radius)
        success = None
        if self.missions is not None:
            collide |= self.missions.obstacle_hits(self.x, self.agent_radius)
            success = self._mission_terms()[1]
        return dmin, collide, success

    @property
    def reward_keys(self) -> tuple[str, ...]:
        """The ``reward_<term>`` info keys of every agent, in the order ``_score`` fills them."""
        if self.config.task == "track":
            return ("reward_tracking", "reward_collision", "reward_effort")
        return ("reward_progress", "reward_formation", "reward_success", "reward_collision",
                "reward_effort")

    def _score(self, acts: dict[str, np.ndarray]) -> StepResult:
        cfg, w, m, B = self.config, self.config.reward_weights, self.m, self.B
        dmin, collide, success = self.diagnostics()
        eF = self.follower_errors(self.x)  # (B, n_f)
        shared: dict[str, np.ndarray] = {}
        track = cfg.task == "track"
        if track:
            targets, _ = self._leader_targets_now()
            dL = self.x[:, :m] - targets
            err = {"leader": np.sqrt(np.einsum("bik,bik->bi", dL, dL)), "follower": eF}
            if self.commander:
                err["commander"] = ((err["leader"].sum(axis=1) + eF.sum(axis=1))
                                    / self.n)[:, None]
        else:
            pot = self._mission_terms()[0]
            shared["reward_progress"] = w.progress * (pot - self.potential)[:, None]
            self.potential = pot
            shared["reward_formation"] = (-w.formation) * (
                np.add.reduce(eF, axis=1) / eF.shape[1] + self.shape_residual(self.x))[:, None]
            shared["reward_success"] = np.where(success, w.success, 0.0)[:, None]
        rewards, terms = {}, {}
        for kind in self.kinds:
            count = self.counts[kind]
            weighted = {k: v.repeat(count, axis=1) if count > 1 else v
                        for k, v in shared.items()}
            if track:
                weighted["reward_tracking"] = err[kind] * (-w.tracking)
            if kind == "commander":
                weighted["reward_collision"] = collide.mean(axis=1, keepdims=True) * (
                    -w.collision) + 0.0
            else:
                rows = collide[:, :m] if kind == "leader" else collide[:, m:]
                weighted["reward_collision"] = np.where(rows, -w.collision, 0.0)
            a = acts[kind]
            weighted["reward_effort"] = np.einsum("bij,bij->bi", a, a) * (-w.effort) + 0.0
            values = list(weighted.values())
            total = values[0] + values[1]
            for v in values[2:]:
                total += v
            rewards[kind], terms[kind] = total, weighted
        any_collision = collide.any(axis=1)
        if success is None:
            done = any_collision if cfg.terminate_on_collision else np.zeros(B, dtype=bool)
        else:
            done = success | any_collision if cfg.terminate_on_collision else success.copy()
        trunc = (self.steps >= self.max_cycles) & ~done
        return StepResult(rewards, terms, done, trunc, self.t, dmin, any_collision, success)

    # ------------------------------------------------------------------ observations
    def observe(self, idx: np.ndarray | slice | None = None) -> dict[str, np.ndarray]:
        """Observations ``{kind: (len(idx), count, size)}`` float32 of formations ``idx``.

        With ``observation_noise > 0`` each formation draws its noise from its own generator.
        """
        idx = slice(None) if idx is None else idx
        obs: dict[str, np.ndarray] = {}
        x, t = self.x[idx], self.t[idx]
        missions = None
        if self.missions is not None:
            M = self.missions
            missions = SimpleNamespace(start=M.start[idx], gap_center=M.gap_center[idx],
                                       goal=M.goal[idx], mission=M.mission[idx])
        k = self.steps[idx] * self.substeps
        track = self.config.task == "track"
        if "leader" in self.counts:
            target = None
            if track:
                target = (self._leader_targets_now() if isinstance(idx, slice)
                          and idx == slice(None) else self.reference.leader_world(k))
            obs["leader"] = self.obs_model.leaders(x, t, self.nominal, target, missions)
        if "commander" in self.counts:
            params = self.params.subset(idx)
            tw = self.ch.join([p for p, _ in params.leader_targets()])
            obs["commander"] = self.obs_model.commanders(
                params, x, t, tw, self.reference.parameters(k) if track else None, missions)
        if "follower" in self.counts:
            obs["follower"] = self.obs_model.followers(x, self.v[idx])
        noise = self.config.observation_noise
        if noise > 0:
            rows = np.arange(self.B)[idx]
            sizes = [obs[kind][0].size for kind in obs]
            masks = [np.tile(self._noise_masks[kind], self.counts[kind]) for kind in obs]
            for r, b in enumerate(rows):
                z = self.rngs[b].standard_normal(sum(sizes))
                o = 0
                for kind, size, mask in zip(obs, sizes, masks, strict=True):
                    flat = obs[kind][r].reshape(-1)
                    flat[:] = flat + mask * noise * z[o:o + size]
                    o += size
        return obs

    def state(self, idx: np.ndarray | slice | None = None) -> np.ndarray:
        """Global states ``(len(idx), size)`` float32 (see ``state_space``)."""
        idx = slice(None) if idx is None else idx
        k = self.steps[idx] * self.substeps
        if isinstance(self.reference, PassageReference):
            targets = self.reference.targets_world(np.atleast_1d(k), idx)
        else:
            targets = self.reference.targets_world(k)
        targets = self.with_law_targets(targets)
        missions = None
        if self.missions is not None:
            M = self.missions
            missions = SimpleNamespace(start=M.start[idx], gap_center=M.gap_center[idx],
                                       goal=M.goal[idx], mission=M.mission[idx])
        return self.obs_model.states(self.x[idx], targets, self.v[idx], self.t[idx], missions)

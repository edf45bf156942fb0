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

from dataclasses import dataclass
from types import SimpleNamespace
from typing import Any

import numpy as np

from .actuators import Actuators
from .commander import CommanderParams
from .config import ConfigError, FormationManeuverConfig, check_num_formations, check_seed
from .failures import FollowerFailures
from .perturbations import FollowerLinks
from .physics import FormationPhysics
from .references import PassageReference, TrackReference
from .spec import (  # noqa: F401 - MEASURED, RESOLVED_ATTRIBUTES: public here too
    MEASURED,
    RESOLVED_ATTRIBUTES,
    ResolvedConfig,
    resolve,
    resolved_property,
)
from .tasks import (
    FollowerErrors,
    FollowerResiduals,
    LeaderShapeResidual,
    MissionArrays,
    PassageTask,
    Proximity,
    TrackTask,
)

#: Largest table of leader-observation rows kept for B = 1 (float32 entries, 8 MB).
MAX_LEADER_ROWS = 2_000_000


@dataclass
class StepResult:
    """What one batched step returns; every array has the batch axis first.

    ``rewards[kind]`` and each ``terms[kind][name]`` are ``(B, count)`` for the agent kinds
    of :attr:`FormationBatch.kinds` (``"leader"``, ``"commander"``, ``"follower"``).
    """

    rewards: dict[str, np.ndarray] | None  # None only for JointActions.kind_views = False
    terms: dict[str, dict[str, np.ndarray]] | None
    terminated: np.ndarray  # (B,) bool
    truncated: np.ndarray  # (B,) bool, never together with terminated
    t: np.ndarray  # (B,)
    min_pairwise_distance: np.ndarray  # (B,)
    collision: np.ndarray  # (B,) bool
    success: np.ndarray | None  # (B,) bool, passage only
    #: Without a commander: the rewards ``(B, agents)`` and the terms on the joint agent
    #: axis (agent order) that ``rewards`` and ``terms`` are views of; else None. A subclass
    #: engine that rewrites ``rewards`` or ``terms`` must reset it to None.
    joint: tuple[np.ndarray, dict[str, np.ndarray]] | None = None
    #: ``failures > 0``: the followers that failed in this step ``(B, n_f)`` bool, else None.
    failed: np.ndarray | None = None
    #: ``repair=True``: the formations whose repair failed in this step (truncated) ``(B,)``.
    repair_failed: np.ndarray | None = None

    def diagnostics(self) -> dict[str, np.ndarray]:
        """The per-formation diagnostics every step's infos carry, ``name -> (B,)``: ``t``,
        ``min_pairwise_distance``, ``collision`` and, in ``passage``, ``success``."""
        diag = {
            "t": self.t,
            "min_pairwise_distance": self.min_pairwise_distance,
            "collision": self.collision,
        }
        if self.success is not None:
            diag["success"] = self.success
        return diag


class _PairDistances:
    """:class:`~cplx_marl.envs.tasks.Proximity` of a small formation in fewer, larger calls.

    The pair differences are one product ``D x`` with ``D`` (pairs, n) holding +1 at i and -1
    at j, so each entry is the single rounding of ``x_i - x_j`` (the other terms are exact
    zeros): equal to Proximity's gathered differences. The flags are one boolean product
    with the pair-to-agent incidence (any hit of an agent's pairs), equal to Proximity's
    count > 0. Used up to :attr:`LIMIT` agents, where ``D`` stays small.
    """

    LIMIT = 32

    def __init__(self, proximity: Proximity) -> None:
        i, j = proximity.i, proximity.j
        D = np.zeros((i.size, proximity.n))
        D[np.arange(i.size), i] = 1.0
        D[np.arange(i.size), j] = -1.0
        self.difference = D
        self.incidence = proximity.incidence > 0
        self.pairs = i.size
        self._with_leaders: tuple[int, np.ndarray] | None = None

    def with_leaders(self, m: int) -> np.ndarray:
        """``D`` with m more rows selecting the leaders (1 at leader i): ``[D; S_L] x`` is the
        pair differences and exact copies of the leaders' positions, in one product."""
        if self._with_leaders is None or self._with_leaders[0] != m:
            S = np.zeros((m, self.difference.shape[1]))
            S[np.arange(m), np.arange(m)] = 1.0
            self._with_leaders = (m, np.vstack([self.difference, S]))
        return self._with_leaders[1]

    def __call__(self, x: np.ndarray, radius: float) -> tuple[np.ndarray, np.ndarray]:
        diff = np.matmul(self.difference, x)
        return self.finish(np.einsum("bpk,bpk->bp", diff, diff), radius)

    def finish(self, d2: np.ndarray, radius: float) -> tuple[np.ndarray, np.ndarray]:
        """``(min distance, flags)`` from the squared pair distances ``(B, pairs)``."""
        return np.sqrt(d2.min(axis=1)), np.matmul(d2 < radius * radius, self.incidence)


class JointActions(dict):
    """Actions ``{kind: (B, count, size)}`` that are views of one ``(B, agents, size)`` float
    block, ``joint``, in agent order (no commander: every kind's action is a velocity).

    :meth:`FormationBatch.step` passes its clipped actions to ``_score`` this way. A caller
    of ``step`` may too (the PettingZoo env does, after validating): then ``joint`` must be
    a fresh float array the engine may clip in place, and the views must be of it.
    """

    joint: np.ndarray | None = None
    #: False: the caller reads only ``StepResult.joint``, so the step leaves the kinds'
    #: ``rewards`` and ``terms`` out (None) -- the PettingZoo env, for the base engine
    kind_views = True


class FormationBatch:
    """B formations of ``formation_maneuver_v0`` stepped together (see the module docstring).

    Parameters
    ----------
    config : FormationManeuverConfig
    num_formations : int
        B >= 1.
    allow_failures : bool
        ``failures > 0`` ends one follower's episode while the others go on
        (:mod:`.failures`); only a caller that handles that (the PettingZoo env) sets this,
        any other gets a :class:`ConfigError` naming ``failures``.
    """

    #: Number of :meth:`reset` calls so far (0: no episode has started, the state is unset).
    resets = 0

    def __init__(
        self,
        config: FormationManeuverConfig | ResolvedConfig,
        num_formations: int = 1,
        *,
        allow_failures: bool = False,
    ) -> None:
        B = check_num_formations(num_formations)
        rc = config if isinstance(config, ResolvedConfig) else resolve(config)
        if rc.perturbations.failures and not allow_failures:
            raise ConfigError(
                "formation_maneuver_v0: argument 'failures': a failure ends one follower's "
                "episode while the others go on; only the PettingZoo env (parallel_env) "
                "handles that, not the vector envs and batched wrappers (got failures="
                f"{rc.perturbations.failures})"
            )
        #: Every setting, resolved once (:mod:`cplx_marl.envs.spec`); the properties of this
        #: class named in :data:`~cplx_marl.envs.spec.RESOLVED_ATTRIBUTES` read it.
        self.resolved = rc
        self.config = cfg = rc.config
        self.B = B
        sc = rc.scenario
        # formation b's task: a copy of the resolved planner with its own episode state
        self.task: TrackTask | PassageTask = rc.task if cfg.task == "track" else rc.task.spawn()
        analytical = cfg.followers == "analytical"
        self.physics = FormationPhysics(
            sc.formation,
            rc.follower_law if analytical else None,
            rc.follower_gain,
            rc.substeps,
            rc.real_law,
        )
        self.shape_residual = LeaderShapeResidual(self.ch, self.nominal)
        self.proximity = Proximity(self.n)
        self._pairs = _PairDistances(self.proximity) if self.n <= _PairDistances.LIMIT else None
        self.counts: dict[str, int] = dict(rc.counts)
        self.action_sizes: dict[str, int] = dict(rc.action_sizes)
        self._noise_masks = rc.noise_masks
        d = self.dim
        h = self.dt / self.substeps
        if cfg.task == "track":
            self.tasks = [self.task]
            self.missions = None
            self.reference: TrackReference | PassageReference = TrackReference(
                self.task, self.ch, h, self.max_cycles * self.substeps, self.commander
            )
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
        P = rc.perturbations
        #: Delayed / lossy follower packets (``delay_steps``, ``message_dropout``), else None.
        self.link_state = (
            FollowerLinks(
                rc.obs_model,
                P,
                B,
                self.n,
                d,
                delay_range=rc.config.delay_range,
                dropout_range=rc.config.dropout_range,
            )
            if rc.perturbed_links
            else None
        )
        #: Actuators of the velocity-commanded agents (``max_accel``, ``dynamics``), else None.
        self.actuators = Actuators(P, self.dt, B, self.n, d) if rc.perturbed_actuators else None
        #: Follower failures and graph repair (``failures > 0``, :mod:`.failures`), else None.
        self.failures = FollowerFailures(rc, B) if P.failures else None
        if self.failures is not None:
            self.link_state.failures = self.failures
        self._version = 0  # bumped whenever a step or reset changes the state
        self._now: tuple[int, Any] = (-1, None)
        if self.commander:
            s0, beta0, h0, th0 = self._initial_params(0)
            self.params = CommanderParams(self.ch, s0, beta0, h0, th0, cfg.scale_bounds, B)

    # ------------------------------------------------------------------ construction
    @property
    def kinds(self) -> list[str]:
        """Agent kinds in agent order (``"leader"`` or ``"commander"``, then ``"follower"``)."""
        return list(self.resolved.kinds)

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
        """World reference positions with the follower law's targets (see
        :meth:`~cplx_marl.envs.spec.ResolvedConfig.with_law_targets`)."""
        return self.resolved.with_law_targets(p)

    def reference_world(self, t: float) -> np.ndarray:
        """Formation 0's reference p*(t), world ``(n, d)``, followers by the follower law."""
        return self.with_law_targets(self.task.targets_world(t)[0])

    @property
    def sensing_pairs(self) -> list[tuple[int, int]]:
        """``(i, j)``: follower i measures ``p_j - p_i`` under the follower law's graph."""
        return self.resolved.sensing_pairs

    @property
    def t(self) -> np.ndarray:
        """Time of each formation, ``(B,)`` seconds."""
        return self.steps * self.dt

    def _leader_targets_now(self) -> tuple[np.ndarray, np.ndarray]:
        """``track``: world leader targets and velocities ``(B, m, d)`` now, once per step."""
        if self._now[0] != self._version:
            fast = self._settings()
            tab = fast.leader_table
            i = int(self.steps[0]) * fast.substeps if self.B == 1 else -1
            if tab is not None and 0 <= i < len(tab[0]):  # B = 1: views, no gather
                now = (tab[0][i : i + 1], tab[1][i : i + 1])
            else:
                now = self.reference.leader_world(self.steps * fast.substeps)
            self._now = (self._version, now)
        return self._now[1]

    # ------------------------------------------------------------------ reset
    def reset(
        self, idx: np.ndarray | None = None, seeds: list[int | None] | None = None
    ) -> dict[str, np.ndarray]:
        """Start new episodes in the formations ``idx`` (default all); returns their obs.

        ``seeds[k]`` (an int) re-seeds formation ``idx[k]``'s generator; ``None`` continues
        its stream (the next episode differs). Returns ``{kind: (len(idx), count, size)}``.
        """
        idx = np.arange(self.B) if idx is None else np.asarray(idx, dtype=np.intp)
        noise = self.config.initial_noise
        checked: list[int | None] = []
        for k, b in enumerate(idx):
            seed = None if seeds is None else check_seed(seeds[k])
            checked.append(seed)
            if seed is not None:
                self.rngs[b] = np.random.default_rng(seed)
            self.x[b] = self.tasks[b if self.missions is not None else 0].reset(self.rngs[b], noise)
            if self.missions is not None:
                self.missions.set(b, self.tasks[b].geometry)
                self.reference.sync(b)
            if self.params is not None:
                _, beta0, h0, th0 = self._initial_params(b)
                self.params.reset(np.array([b]), beta0, h0, th0)
        self.v[idx] = 0.0
        self.steps[idx] = 0
        if self.failures is not None:
            self.failures.reset(idx, checked, self._settings().max_cycles)
        if self.link_state is not None:
            self.link_state.reset(idx, self.x[idx], self.v[idx], checked)
        if self.actuators is not None:
            self.actuators.reset(idx)
        self._version += 1
        self.resets += 1
        if self.missions is not None:
            self.potential[idx] = self._mission_terms()[0][idx]
        return self.observe(idx)

    # ------------------------------------------------------------------ step
    def _settings(self) -> SimpleNamespace:
        """What every step reads from :attr:`resolved`, derived once per resolved config.

        Rebuilt whenever ``resolved`` is replaced (the env's ``max_cycles`` setter does that),
        so it never goes stale; the properties of :data:`RESOLVED_ATTRIBUTES` stay the source.
        """
        if self._settings_of is not self.resolved:
            rc, cfg = self.resolved, self.config
            kinds = tuple(rc.kinds)
            counts = [rc.counts[k] for k in kinds]
            offsets = np.cumsum([0, *counts]).tolist()
            m, n = rc.m, rc.n
            joint = not rc.commander
            velocity = joint and cfg.leaders == "agents" and cfg.followers == "agents"
            fe = rc.follower_errors
            dense = (
                type(fe) is FollowerErrors
                and fe.map is not None
                and fe.map.shape[1] == (n - m) * rc.dim
            )
            self._fast = SimpleNamespace(
                kinds=kinds,
                #: rows of each kind on the agent axis of the joint action block
                rows={k: (offsets[q], offsets[q + 1]) for q, k in enumerate(kinds)},
                #: no commander: every kind acts with a velocity of size d, so the clipped
                #: actions of all kinds form one (B, agents, d) block and rewards one
                #: (B, agents) array per term (each kind's arrays are views of it)
                joint=joint,
                #: every agent is velocity-driven: the step is p += h v on that block
                velocity=velocity,
                speed=np.array([[rc.max_leader_speed]] * m + [[rc.max_follower_speed]] * (n - m)),
                #: world agent rows (leaders first) of the joint agent axis
                world=slice(0 if "leader" in kinds else m, n if "follower" in kinds else m),
                world_part=kinds != ("leader", "follower"),
                r2=rc.safety_radius * rc.safety_radius,  # as Proximity squares it
                m=m,
                d=rc.dim,
                #: the dense e_F map (d components per follower) that FollowerErrors uses
                e_map=fe.map if dense else None,
                safety_radius=rc.safety_radius,
                #: track: the reference's leader targets and rates (read-only), as
                #: leader_world returns them, for every substep index it tabulates
                leader_table=(table := self._leader_table()),
                #: track, B = 1: the position-free blocks of the leaders' observations at
                #: every tabulated step (ObservationModel.leader_track_rows), else None
                leader_rows=self._leader_rows(table),
                #: _score computes the diagnostics and errors of track in one norm (the
                #: base class's diagnostics, small formations, a dense e_F map)
                fused=cfg.task == "track"
                and dense
                and self._pairs is not None
                and type(self).diagnostics is FormationBatch.diagnostics
                and self.failures is None,  # failures: repaired e_F per formation
                dt=rc.dt,
                substeps=rc.substeps,
                h=rc.dt / rc.substeps,
                max_cycles=rc.max_cycles,
            )
            self._settings_of = rc
        return self._fast

    _settings_of: Any = None

    def _leader_rows(self, table) -> np.ndarray | None:
        rc = self.resolved
        if table is None or self.B != 1 or "leader" not in rc.counts:
            return None
        steps = (len(table[0]) - 1) // rc.substeps + 1
        if steps * rc.m * rc.obs_model.size("leader") > MAX_LEADER_ROWS:
            return None
        k = np.arange(steps) * rc.substeps
        return rc.obs_model.leader_track_rows(
            np.arange(steps) * rc.dt, (table[0][k], table[1][k]), rc.nominal
        )

    def _leader_table(self) -> tuple[np.ndarray, np.ndarray] | None:
        ref = getattr(self, "reference", None)
        if not isinstance(ref, TrackReference) or ref.last < 0:
            return None
        p, dp = ref.leader_world(np.arange(ref.last + 1))
        p, dp = np.ascontiguousarray(p), np.ascontiguousarray(dp)
        p.setflags(write=False)
        dp.setflags(write=False)
        return p, dp

    def step(self, actions: dict[str, np.ndarray]) -> StepResult:
        """Advance every formation by dt; ``actions[kind]`` is ``(B, count, size)`` in [-1, 1].

        The caller validates the actions (finite, right shape); they are clipped here.
        Raises FloatingPointError (and applies nothing) if a state would turn non-finite.
        """
        fast = self._settings()
        cfg, dt, B = self.config, fast.dt, self.B
        if fast.joint:
            kinds = fast.kinds
            if isinstance(actions, JointActions) and actions.joint is not None:
                a = actions.joint  # a fresh float block of the caller's (see JointActions)
            elif len(kinds) == 1:
                a = np.array(actions[kinds[0]], dtype=float)  # a copy: clipped in place
            else:
                a = np.concatenate(
                    [actions[k] for k in kinds], axis=1, dtype=float, casting="unsafe"
                )
            np.maximum(a, -1.0, out=a)
            np.minimum(a, 1.0, out=a)
            if isinstance(actions, JointActions) and actions.joint is a:
                acts = actions  # its views now show the clipped values
            else:
                acts = JointActions((k, a[:, lo:hi]) for k, (lo, hi) in fast.rows.items())
                acts.joint = a
        else:
            acts = JointActions(
                (k, np.minimum(np.maximum(np.asarray(actions[k], dtype=float), -1.0), 1.0))
                for k in self.kinds
            )
        rates = None
        if fast.velocity:
            # every agent moves at its commanded velocity, held over the substeps
            # (FormationPhysics.step for leader and follower velocities, without its dicts)
            cmd = fast.speed * a
            if self.actuators is not None:
                cmd = self.actuators.apply(cmd, slice(0, self.n))
            hv = fast.h * cmd
            x_new = self.x + hv
            for _ in range(fast.substeps - 1):
                x_new = x_new + hv
        else:
            kw: dict[str, Any] = {}
            base = self.steps * fast.substeps
            h = fast.h
            if cfg.leaders == "scripted":
                ref = self.reference
                kw["leader_targets"] = lambda k: ref.leader_channels(base + k)
            elif self.commander:
                rates = self._rates(acts["commander"][:, 0])
                params = self.params
                kw["leader_targets"] = lambda k: [p for p, _ in params.leader_targets(k * h, rates)]
            else:
                kw["leader_velocity"] = self._actuate(
                    self.max_leader_speed * acts["leader"], slice(0, fast.m)
                )
            if "follower" in acts:
                kw["follower_velocity"] = self._actuate(
                    self.max_follower_speed * acts["follower"], slice(fast.m, self.n)
                )
            x_new = self.physics.step(self.x, dt, **kw)
        if self.failures is not None:  # failed followers stay where they are
            x_new = np.where(self.failures.frozen(self.steps)[..., None], self.x, x_new)
        if not np.logical_and.reduce(np.isfinite(x_new), axis=None):  # .all() without its hop
            finite = np.isfinite(x_new)
            b, i = (int(q) for q in np.argwhere(~finite)[0][:2])
            where = f"formation {b}, " if B > 1 else ""
            if self.actuators is not None:
                self.actuators.discard()
            raise FloatingPointError(
                f"formation_maneuver_v0: the state of {where}agent {i} became non-finite at "
                f"t = {self.t[b] + dt:g} s; the step was not applied"
            )
        if rates is not None:
            self.params.advance(dt, rates)
        self.v = (x_new - self.x) / dt
        self.x = x_new
        self.steps += 1
        if self.actuators is not None:
            self.actuators.commit()
        new = None if self.failures is None else self.failures.commit(self.steps)
        if self.link_state is not None:
            self.link_state.push(self.x, self.v, self.steps)
        self._version += 1
        res = self._score(acts)
        if new is not None:
            res.failed = new
            if self.failures.repair:
                res.repair_failed = self.failures.truncated()
        return res

    def _actuate(self, cmd: np.ndarray, rows: slice) -> np.ndarray:
        """The applied velocities of agents ``rows`` for commanded ones (:mod:`.actuators`)."""
        return cmd if self.actuators is None else self.actuators.apply(cmd, rows)

    def _rates(self, a: np.ndarray) -> tuple:
        cfg, d, B = self.config, self.dim, a.shape[0]
        v_beta = self.max_leader_speed * a[:, :d]
        doff = (
            cfg.max_shape_rate * a[:, d + 2 :].reshape(B, self.m, d)
            if self.shape_actions
            else np.zeros((B, self.m, d))
        )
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
            self._mission_at = (self._version, self._potential_and_success())
        return self._mission_at[1]

    _mission_at: tuple[int, Any] = (-1, None)

    def _potential_and_success(self) -> tuple[np.ndarray, np.ndarray]:
        """The progress potential and success of the current state, uncached (a subclass
        may measure the potential otherwise): the centroid's path via the gap centre."""
        return self.missions.potential_and_success(self.centroids())

    def diagnostics(self) -> tuple[np.ndarray, np.ndarray, np.ndarray | None]:
        """Minimum pairwise distance ``(B,)``, per-agent collision flags ``(B, n)``, success."""
        dmin, collide = (self._pairs or self.proximity)(self.x, self._settings().safety_radius)
        success = None
        if self.missions is not None:
            collide |= self.missions.obstacle_hits(self.x, self.agent_radius)
            success = self._mission_terms()[1]
        return dmin, collide, success

    @property
    def reward_keys(self) -> tuple[str, ...]:
        """The ``reward_<term>`` info keys of every agent, in the order ``_score`` fills them."""
        if self.config.task == "track":
            if self.config.reward_weights.residual > 0:
                return ("reward_tracking", "reward_residual", "reward_collision", "reward_effort")
            return ("reward_tracking", "reward_collision", "reward_effort")
        return (
            "reward_progress",
            "reward_formation",
            "reward_success",
            "reward_collision",
            "reward_effort",
        )

    def _score(self, acts: dict[str, np.ndarray]) -> StepResult:
        cfg, w, B = self.config, self.config.reward_weights, self.B
        fast = self._settings()
        m, x = fast.m, self.x
        shared: dict[str, np.ndarray] = {}
        track = cfg.task == "track"
        err_joint = None
        if track and fast.fused:
            # the pair differences, the leaders' errors p_L - p_L* and the followers' e_F
            # components (their dense map, as FollowerErrors computes them) side by side:
            # one squared norm for every pair and agent (what diagnostics() and
            # FollowerErrors compute, row by row the same)
            targets, _ = self._leader_targets_now()
            pairs = self._pairs
            P = pairs.pairs
            comps = np.concatenate(
                [
                    np.matmul(pairs.with_leaders(m), x),  # pair differences, then x_L
                    (x.reshape(B, -1) @ fast.e_map).reshape(B, -1, fast.d),
                ],
                axis=1,
            )
            lead = comps[:, P : P + m]
            np.subtract(lead, targets, out=lead)  # p_L - p_L*
            sq = np.einsum("bik,bik->bi", comps, comps)
            d2 = sq[:, :P]
            dmin = np.sqrt(d2.min(axis=1))
            collide = np.matmul(d2 < fast.r2, pairs.incidence)
            success = None  # track
            e_all = np.sqrt(sq[:, P:])
            eF = e_all[:, m:]
            err = {"leader": e_all[:, :m], "follower": eF}
            err_joint = e_all[:, fast.world] if fast.world_part else e_all
        else:
            dmin, collide, success = self.diagnostics()
            eF = self.follower_errors(x)  # (B, n_f)
            if self.failures is not None:
                eF = self.failures.errors(x, eF)
        if track and err_joint is None:
            targets, _ = self._leader_targets_now()
            dL = x[:, :m] - targets
            err = {"leader": np.sqrt(np.einsum("bik,bik->bi", dL, dL)), "follower": eF}
        if track and self.commander:
            err["commander"] = ((err["leader"].sum(axis=1) + eF.sum(axis=1)) / self.n)[:, None]
        if not track:
            pot = self._mission_terms()[0]
            shared["reward_progress"] = w.progress * (pot - self.potential)[:, None]
            self.potential = pot
            shared["reward_formation"] = (-w.formation) * (
                np.add.reduce(eF, axis=1) / eF.shape[1] + self.shape_residual(self.x)
            )[:, None]
            shared["reward_success"] = np.where(success, w.success, 0.0)[:, None]
        # track, reward_weights.residual > 0: each follower's constraint residual, a
        # (B, agents) row of the joint axis (0 for leaders) like the other per-agent terms
        resid = None
        if track and w.residual > 0:
            resid = np.zeros((B, sum(self.counts.values())))
            if "follower" in self.counts:
                lo, hi = fast.rows["follower"]
                r = self._follower_residuals(x)
                if self.failures is not None:
                    r = self.failures.residuals(x, r)
                resid[:, lo:hi] = r * (-w.residual)
        joint = getattr(acts, "joint", None)
        flat = None
        if joint is not None and fast.joint:
            if track and err_joint is None:
                kinds = fast.kinds
                err_joint = (
                    err[kinds[0]]
                    if len(kinds) == 1
                    else np.concatenate([err[k] for k in kinds], axis=1)
                )
            rewards, terms, flat = self._score_joint(
                joint, shared, err_joint, collide, acts.kind_views, resid
            )
        else:
            rewards, terms = self._score_kinds(acts, shared, err if track else None, collide, resid)
        any_collision = collide.any(axis=1)
        if success is None:
            done = any_collision if cfg.terminate_on_collision else np.zeros(B, dtype=bool)
        else:
            done = success | any_collision if cfg.terminate_on_collision else success.copy()
        trunc = self.steps >= fast.max_cycles
        if self.failures is not None and self.failures.repair:
            trunc |= self.failures.truncated()  # no repair exists: the episode ends
        if cfg.terminate_on_collision or success is not None:  # else done is all False
            trunc &= ~done
        t = self.steps * fast.dt
        return StepResult(rewards, terms, done, trunc, t, dmin, any_collision, success, flat)

    def _follower_residuals(self, x: np.ndarray) -> np.ndarray:
        """:class:`~cplx_marl.envs.tasks.FollowerResiduals` of ``x``, ``(B, n_f)``."""
        if self._residuals_of is not self.resolved:
            self._residuals = FollowerResiduals(self.resolved.ch)
            self._residuals_of = self.resolved
        return self._residuals(x)

    _residuals_of: Any = None

    def _score_joint(self, a, shared, err, collide, kind_views=True, resid=None):
        """``_score``'s reward terms on the joint agent axis (no commander), one array per
        term whose kinds' blocks are views: the same arithmetic as :meth:`_score_kinds`."""
        w, fast = self.config.reward_weights, self._fast
        count = a.shape[1]
        weighted = {k: v.repeat(count, axis=1) if count > 1 else v for k, v in shared.items()}
        if err is not None:  # track: the tracking errors (B, agents)
            weighted["reward_tracking"] = err * (-w.tracking)
        if resid is not None:
            weighted["reward_residual"] = resid
        rows = collide[:, fast.world] if fast.world_part else collide
        weighted["reward_collision"] = np.where(rows, -w.collision, 0.0)
        weighted["reward_effort"] = np.einsum("bij,bij->bi", a, a) * (-w.effort) + 0.0
        values = list(weighted.values())
        total = values[0] + values[1]
        for v in values[2:]:
            total += v
        if not kind_views:
            return None, None, (total, weighted)
        rewards, terms = {}, {}
        for kind, (lo, hi) in fast.rows.items():
            rewards[kind] = total[:, lo:hi]
            terms[kind] = {k: v[:, lo:hi] for k, v in weighted.items()}
        return rewards, terms, (total, weighted)

    def _score_kinds(self, acts, shared, err, collide, resid=None):
        """``_score``'s reward terms kind by kind (the commander's differ from the others)."""
        w, m = self.config.reward_weights, self.m
        rewards, terms = {}, {}
        for kind in self.kinds:
            count = self.counts[kind]
            weighted = {k: v.repeat(count, axis=1) if count > 1 else v for k, v in shared.items()}
            if err is not None:
                weighted["reward_tracking"] = err[kind] * (-w.tracking)
            if resid is not None:
                lo, hi = self._settings().rows[kind]
                weighted["reward_residual"] = resid[:, lo:hi]
            if kind == "commander":
                weighted["reward_collision"] = (
                    collide.mean(axis=1, keepdims=True) * (-w.collision) + 0.0
                )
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
        return rewards, terms

    # ------------------------------------------------------------------ observations
    def observe(self, idx: np.ndarray | slice | None = None) -> dict[str, np.ndarray]:
        """Observations ``{kind: (len(idx), count, size)}`` float32 of formations ``idx``.

        With ``observation_noise > 0`` each formation draws its noise from its own generator.
        """
        whole = idx is None or (isinstance(idx, slice) and idx == slice(None))
        idx = slice(None) if idx is None else idx
        obs: dict[str, np.ndarray] = {}
        x = self.x if whole else self.x[idx]
        t = None  # the formations' times, when a kind's vectors need them
        missions = None
        if self.missions is not None:
            M = self.missions
            missions = SimpleNamespace(
                start=M.start[idx],
                gap_center=M.gap_center[idx],
                goal=M.goal[idx],
                mission=M.mission[idx],
            )
        track = self.config.task == "track"
        lrows = self._settings().leader_rows
        s = int(self.steps[0]) if lrows is not None and whole else -1
        if 0 <= s < len(lrows if lrows is not None else ()):  # track, B = 1, tabulated step
            obs["leader"] = self.obs_model.leaders_from_row(
                lrows[s : s + 1], x, self._leader_targets_now()[0]
            )
        elif "leader" in self.counts:
            t = self.t[idx]
            target = None
            if track:
                target = (
                    self._leader_targets_now()
                    if whole
                    else self.reference.leader_world(self.steps[idx] * self.substeps)
                )
            obs["leader"] = self.obs_model.leaders(x, t, self.nominal, target, missions)
        if "commander" in self.counts:
            t = self.t[idx] if t is None else t
            k = self.steps[idx] * self.substeps
            params = self.params.subset(idx)
            tw = self.ch.join([p for p, _ in params.leader_targets()])
            obs["commander"] = self.obs_model.commanders(
                params, x, t, tw, self.reference.parameters(k) if track else None, missions
            )
        if "follower" in self.counts:
            if self.link_state is not None:  # what the followers hold (.perturbations)
                ls = self.link_state
                obs["follower"] = self.obs_model.followers_from_links(
                    x, ls.packets[idx], self.v if whole else self.v[idx], ls.age[idx]
                )
                if self.failures is not None and self.failures.repair:
                    self.failures.patch_observation(obs["follower"], idx)
            else:
                obs["follower"] = self.obs_model.followers(x, self.v if whole else self.v[idx])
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
                    flat[:] = flat + mask * noise * z[o : o + size]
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
            missions = SimpleNamespace(
                start=M.start[idx],
                gap_center=M.gap_center[idx],
                goal=M.goal[idx],
                mission=M.mission[idx],
            )
        return self.obs_model.states(self.x[idx], targets, self.v[idx], self.t[idx], missions)


for _name in RESOLVED_ATTRIBUTES:
    setattr(FormationBatch, _name, resolved_property(_name))
del _name

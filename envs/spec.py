r"""The resolved configuration of ``formation_maneuver_v0``: every setting, resolved once.

:class:`~cplx_marl.envs.config.FormationManeuverConfig` holds what the user asked for, with
``None`` for "derived from the scenario". :func:`resolve` loads the scenario and derives
everything else exactly once -- the follower law, its family (complex or real Laplacian),
gain and graph, dt, the maximum speeds, the safety radius, ``max_cycles``, the agent groups
and their action and observation layouts -- into one frozen :class:`ResolvedConfig`. The
batched engine (:class:`~cplx_marl.envs.batched.FormationBatch`), the PettingZoo env, the
vector envs, the analytical baselines, evaluation and training all read that object, so a
fact has one source.

Checks that need the scenario happen here, at construction time, and raise
:class:`~cplx_marl.envs.config.ConfigError` naming the argument:

* ``dt`` larger than the scenario's duration (``track``) or the passage time limit, or so
  small that ``max_cycles`` would exceed :data:`~cplx_marl.envs.config.MAX_CYCLES`;
* lengths, speeds and rates beyond :data:`~cplx_marl.envs.config.MAGNITUDE` times the
  scenario's size (the float32 observations and the rewards would overflow);
* a default ``safety_radius`` that would be 0 (two agents sharing a position nominally or
  along the ``track`` maneuver): collision detection would silently be off.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from cplx_marl.formation3d import Formation3D
from cplx_marl.perturb import Perturbations
from cplx_marl.sampler import load_scenario_or_draw
from cplx_marl.scenario import Scenario

from .config import (
    MAGNITUDE,
    MAX_CYCLES,
    REAL_LAPLACIAN_LAWS,
    ConfigError,
    FormationManeuverConfig,
    _err,
)
from .follower_laws import RealLaplacianLaw
from .observations import ObservationModel
from .physics import Channels
from .references import default_cycles
from .tasks import FollowerErrors, PassageTask, TrackTask, centred_shape

__all__ = [
    "MEASURED",
    "RESOLVED_ATTRIBUTES",
    "ResolvedConfig",
    "closest_approach",
    "resolve",
    "resolved_property",
]

#: Observation blocks that are measurements (``observation_noise`` is added to them).
MEASURED = frozenset(
    {
        "position",
        "target_minus_position",
        "to_start",
        "to_gap_center",
        "to_goal",
        "neighbor_j_minus_self",
        "neighbor_k_minus_self",
        "neighbor_j_velocity",
        "neighbor_k_velocity",
        "messages",
        "leader_position_minus_target",
        "neighbors_minus_self",
        "neighbor_velocities",
        "ff1_term",
        "message_sum",
    }
)

#: Attributes of the batched engine and of the PettingZoo env that read their
#: :class:`ResolvedConfig` (properties made by :func:`resolved_property`: one source per fact;
#: ``env.dt``, ``engine.safety_radius`` ... keep working).
RESOLVED_ATTRIBUTES = (
    "scenario",
    "ch",
    "dim",
    "n",
    "m",
    "n_f",
    "follower_law",
    "follower_family",
    "follower_gain",
    "real_law",
    "dt",
    "substeps",
    "max_cycles",
    "max_leader_speed",
    "max_follower_speed",
    "safety_radius",
    "agent_radius",
    "commander",
    "shape_actions",
    "obs_model",
    "nominal",
    "follower_errors",
)


def resolved_property(name: str) -> property:
    """A read-only property returning ``self.resolved.<name>``."""

    def get(self):
        return getattr(self.resolved, name)

    get.__name__ = name
    return property(get, doc=f"``resolved.{name}`` (:class:`ResolvedConfig`).")


#: Time samples of the first, uniform pass of :func:`closest_approach`.
COARSE_SAMPLES = 200
#: Samples per refinement window of :func:`closest_approach`.
REFINE_SAMPLES = 32
#: Local minima of the coarse pass that are refined.
REFINE_CANDIDATES = 4


@dataclass(frozen=True, eq=False)
class ResolvedConfig:
    """Every setting of one ``formation_maneuver_v0`` configuration, resolved (module doc).

    Build with :func:`resolve`. The objects it holds (the scenario, the channels, the task
    planner, the observation model, the real-Laplacian law) are shared, read-only designs:
    an engine makes its own per-episode copies of the task.
    """

    config: FormationManeuverConfig
    """What the user asked for (validated)."""
    scenario: Scenario
    """The loaded scenario."""
    ch: Channels
    """The formation's channel split (the complex plane; in 3-D also the real axis)."""
    follower_law: str
    """``"ff1"``, ``"ff3"`` or a real-Laplacian law of :data:`REAL_LAPLACIAN_LAWS`."""
    follower_family: str
    """``"complex"`` (eq. ff1 / ff3 on the scenario's graph) or ``"real"`` (the law's own
    graph, :mod:`~cplx_marl.envs.follower_laws`)."""
    follower_gain: float
    """alpha_1 (ff1), alpha_2 (ff3) or k (real-Laplacian laws)."""
    real_law: RealLaplacianLaw | None
    """The real-Laplacian law on its own graph, else None."""
    dt: float
    """Env step (s): the config's, else the scenario's ``simulation.dt``."""
    substeps: int
    max_cycles: int
    """Steps before truncation: the config's, else track duration / dt, passage time limit / dt."""
    max_leader_speed: float
    """Leader speed at action 1: the config's, else 1.25 (delta + sqrt 2) (eq. bd)."""
    max_follower_speed: float
    """Follower-agent speed at action 1: the config's, else 2 xi m max_leader_speed, with the
    law's own xi for a real-Laplacian law."""
    safety_radius: float
    """The config's, else :func:`default_safety_radius`."""
    agent_radius: float
    """Half the safety radius: the clearance kept from the passage walls."""
    task: TrackTask | PassageTask
    """The task's planner. A ``passage`` engine resets copies of it (``spawn``), never this
    object; the ``track`` task holds no episode state and is shared."""
    commander: bool
    """The leaders are driven by one ``commander_0`` agent (maneuver action mode)."""
    shape_actions: bool
    """The commander also sets the leaders' shape offsets (``max_shape_rate > 0``)."""
    obs_model: ObservationModel
    """Observation layouts and vectors of every kind (:mod:`~cplx_marl.envs.observations`)."""
    nominal: np.ndarray
    """The centred nominal shape ``(n, d)`` (eq. ti's s)."""
    follower_errors: Any
    """``|e_F,i|`` of ``(B, n, d)`` positions against *this law's* targets, ``(B, n_f)``:
    eq. (eff1) for ff1/ff3, ``p_F - X p_L`` for a real-Laplacian law."""
    kinds: tuple[str, ...]
    """Agent kinds in agent order (``"leader"`` or ``"commander"``, then ``"follower"``)."""
    counts: dict[str, int]
    """Agents per kind (read-only, like every field)."""
    action_sizes: dict[str, int]
    """Action size per kind (``"leader"``, ``"follower"``, ``"commander"``)."""
    leader_agents: tuple[str, ...]
    """``commander_0``, or ``leader_0 .. leader_{m-1}``, or none (scripted leaders)."""
    follower_agents: tuple[str, ...]
    """``follower_0 .. follower_{n-m-1}``, or none (analytical followers)."""
    noise_masks: dict[str, np.ndarray]
    """Per kind, the observation entries that are measurements (:data:`MEASURED`)."""
    length_scale: float
    """R, the largest distance of a nominal position from the centroid (scenario units)."""
    perturbations: Perturbations
    """The perturbation levels (``delay_steps``, ``message_dropout``, ``max_accel``,
    ``dynamics``, ``velocity_gain`` resolved to the core's default 20 1/s, ``failures``,
    ``failure_window``, ``repair``), as the core's
    :class:`~cplx_marl.perturb.Perturbations` (docs/env-perturbations.md)."""

    @property
    def perturbed_links(self) -> bool:
        """Follower agents see delayed or lossy packets (``delay_steps``, ``message_dropout``)."""
        P = self.perturbations
        # failures: a failed follower's readers hold its last packet, the held-packet model
        return P.delay_steps > 0 or P.message_dropout > 0 or P.failures > 0

    @property
    def perturbed_actuators(self) -> bool:
        """Velocity-commanded agents go through actuator dynamics (``max_accel``, ``dynamics``)."""
        P = self.perturbations
        return math.isfinite(P.max_accel) or P.dynamics != "single_integrator"

    # ------------------------------------------------------------ derived facts
    @property
    def dim(self) -> int:
        return self.ch.dim

    @property
    def n(self) -> int:
        return self.ch.n

    @property
    def m(self) -> int:
        return self.ch.m

    @property
    def n_f(self) -> int:
        return self.ch.n - self.ch.m

    @property
    def task_name(self) -> str:
        """``"track"`` or ``"passage"``."""
        return self.config.task

    @property
    def possible_agents(self) -> list[str]:
        return [*self.leader_agents, *self.follower_agents]

    def agents_of(self, kind: str) -> list[str]:
        """The agent names of one kind, in agent order."""
        return list(
            self.follower_agents
            if kind == "follower"
            else [a for a in self.leader_agents if a.startswith(kind + "_")]
        )

    def observation_layout(self, kind: str) -> list[tuple[str, int]]:
        """``(name, size)`` blocks of a leader, follower, commander or state vector."""
        return self.obs_model.layout(kind)

    def observation_size(self, kind: str) -> int:
        return self.obs_model.size(kind)

    def with_law_targets(self, p: np.ndarray) -> np.ndarray:
        """World reference positions ``(..., n, d)`` with the followers' targets of the follower
        law: unchanged for ff1/ff3 (eq. pro), ``X p_L*`` for a real-Laplacian law."""
        return p if self.real_law is None else self.real_law.with_targets(p)

    @property
    def sensing_pairs(self) -> list[tuple[int, int]]:
        """``(i, j)``: follower i measures ``p_j - p_i`` under the follower law's graph."""
        if self.real_law is not None:
            return self.real_law.sensing_pairs
        nb = self.ch.formations[0].neighbors
        return [(self.m + g, int(j)) for g in range(self.n_f) for j in nb[g]]


# ---------------------------------------------------------------------- resolve
def resolve(config: FormationManeuverConfig) -> ResolvedConfig:
    """Load the scenario and derive every setting of ``config`` (the module docstring)."""
    if not isinstance(config, FormationManeuverConfig):
        raise ConfigError(
            f"formation_maneuver_v0: config must be a FormationManeuverConfig, "
            f"got {type(config).__name__}"
        )
    cfg = config
    sc = load_scenario_or_draw(cfg.scenario)  # ScenarioError names the file and key
    ch = Channels(sc.formation)
    nominal = centred_shape(sc.formation)
    S = float(np.max(np.sqrt(np.einsum("ik,ik->i", nominal, nominal))))

    dt = float(cfg.dt if cfg.dt is not None else sc.dt)
    if cfg.task == "track":
        if dt > sc.duration:
            raise _err(
                "dt",
                f"must be <= the scenario's duration {sc.duration:g} s (an "
                f"episode of one step), got {dt:g}",
            )
        _check_steps(dt, sc.duration)
    if cfg.window_height is not None and ch.dim != 3:
        raise _err(
            "window_height",
            f"is for a 3-D passage (a window in the wall); scenario {sc.name!r} is "
            f"{ch.dim}-D, got window_height={cfg.window_height!r}",
        )
    _check_magnitudes(cfg, S, dt)

    law = cfg.follower_law or sc.follower_law
    real_law = None
    if law in REAL_LAPLACIAN_LAWS:
        real_law = RealLaplacianLaw(sc, law, cfg.follower_gain)
        gain = real_law.gain
    else:
        gain = (
            cfg.follower_gain
            if cfg.follower_gain is not None
            else (sc.alpha_1 if law == "ff1" else sc.alpha_2)
        )
    if law == "ff1" and not gain > 0:
        raise _err("follower_gain", f"alpha_1 of eq. (ff1) must be > 0, got {gain:g}")

    delta = sc.maneuver.max_leader_speed()
    max_leader_speed = (
        cfg.max_leader_speed
        if cfg.max_leader_speed is not None
        else 1.25 * (delta + math.sqrt(2.0))
    )
    xi = sc.formation.xi_u if isinstance(sc.formation, Formation3D) else sc.formation.xi
    if real_law is not None:  # the method's own leader-to-follower amplification
        xi = real_law.formation.xi
    m = ch.m
    max_follower_speed = (
        cfg.max_follower_speed
        if cfg.max_follower_speed is not None
        else 2.0 * xi * m * max_leader_speed
    )
    with_targets = (lambda p: p) if real_law is None else real_law.with_targets
    safety_radius = (
        cfg.safety_radius
        if cfg.safety_radius is not None
        else default_safety_radius(sc, ch, cfg.task, dt, with_targets)
    )
    agent_radius = 0.5 * safety_radius
    if cfg.task == "track":
        task: TrackTask | PassageTask = TrackTask(sc, ch)
    else:
        task = PassageTask(
            sc,
            ch,
            gap_width=cfg.gap_width,
            start_spread=cfg.start_spread,
            goal_offset=cfg.goal_offset,
            agent_radius=agent_radius,
            leader_speed=max_leader_speed,
            window_height=cfg.window_height,
        )
        if dt > task.time_limit:
            raise _err(
                "dt",
                f"must be <= the passage time limit {task.time_limit:g} s (an "
                f"episode of one step), got {dt:g}",
            )
        _check_steps(dt, task.time_limit)
    max_cycles = cfg.max_cycles if cfg.max_cycles is not None else default_cycles(task, dt)

    commander = cfg.leaders == "agents" and cfg.leader_action == "maneuver"
    shape_actions = commander and cfg.max_shape_rate > 0
    analytical = cfg.followers == "analytical"
    general = None
    if cfg.observation_layout == "general" and not analytical:
        if real_law is not None:
            raise _err(
                "observation_layout",
                f"'general' is the complex-Laplacian follower "
                f"layout; follower_law={law!r} observes its own neighbours",
            )
        from .follower_general import FollowerSensing, GeneralFollowerObservation

        sensing = None
        if cfg.follower_sensing:
            sensing = FollowerSensing(
                k=cfg.follower_sensing,
                radius=(
                    cfg.follower_sensing_radius
                    if cfg.follower_sensing_radius is not None
                    else 4.0 * safety_radius
                ),
                safety_radius=float(safety_radius),
                dt=dt,
                max_speed=float(max_follower_speed),
            )
        general = GeneralFollowerObservation(
            sc.formation, cfg.max_readers, sensing, age_dt=dt if cfg.link_age else None
        )
    obs_model = ObservationModel(
        ch,
        cfg.task,
        commander=commander,
        shape_actions=shape_actions,
        follower_info=None if analytical else real_law,
        general=general,
    )
    kinds: list[str] = []
    counts: dict[str, int] = {}
    leader_agents: list[str] = []
    if cfg.leaders == "agents":
        kind = "commander" if commander else "leader"
        kinds.append(kind)
        counts[kind] = 1 if commander else m
        leader_agents = ["commander_0"] if commander else [f"leader_{i}" for i in range(m)]
    n_f = ch.n - m
    follower_agents = [f"follower_{g}" for g in range(n_f)] if not analytical else []
    if not analytical:
        kinds.append("follower")
        counts["follower"] = n_f
    d = ch.dim
    action_sizes = {
        "leader": d,
        "follower": d,
        "commander": d + 2 + (m * d if shape_actions else 0),
    }
    noise_masks = {
        kind: np.concatenate([np.full(s, name in MEASURED) for name, s in obs_model.layout(kind)])
        for kind in ("leader", "follower", "commander")
    }
    _check_failures(cfg, ch.dim, n_f)
    return ResolvedConfig(
        config=cfg,
        scenario=sc,
        ch=ch,
        follower_law=law,
        follower_family="real" if real_law is not None else "complex",
        follower_gain=float(gain),
        real_law=real_law,
        dt=dt,
        substeps=cfg.substeps,
        max_cycles=int(max_cycles),
        max_leader_speed=float(max_leader_speed),
        max_follower_speed=float(max_follower_speed),
        safety_radius=float(safety_radius),
        agent_radius=float(agent_radius),
        task=task,
        commander=commander,
        shape_actions=shape_actions,
        obs_model=obs_model,
        nominal=nominal,
        follower_errors=FollowerErrors(ch) if real_law is None else real_law.follower_errors,
        kinds=tuple(kinds),
        counts=counts,
        action_sizes=action_sizes,
        leader_agents=tuple(leader_agents),
        follower_agents=tuple(follower_agents),
        noise_masks=noise_masks,
        length_scale=S,
        perturbations=_perturbations(cfg, law if real_law is not None else None, dt),
    )


def _perturbations(cfg: FormationManeuverConfig, real: str | None, dt: float) -> Perturbations:
    """The env's perturbation levels as the core's :class:`~cplx_marl.perturb.Perturbations`;
    the checks that need the follower law's family and dt (the rest are the config's)."""
    if real is not None:  # the real-Laplacian law's name
        top = {
            "delay_steps": cfg.delay_range[1],
            "message_dropout": cfg.dropout_range[1],
            "failures": cfg.failures,
        }
        for name, level in top.items():
            if level > 0:
                raise _err(
                    name,
                    f"is defined for the complex-Laplacian follower observation (neighbours "
                    f"j, k and the eq. (disj) messages); follower_law={real!r} "
                    f"observes its own neighbours, which have no delayed or lossy packets here",
                )
    k_v = cfg.velocity_gain if cfg.velocity_gain is not None else Perturbations().velocity_gain
    if cfg.dynamics == "double_integrator" and k_v * dt > 2.0:
        raise _err(
            "velocity_gain",
            f"k_v dt = {k_v:g} x {dt:g} = {k_v * dt:g} > 2 (default k_v = "
            f"{Perturbations().velocity_gain:g}): the velocity loop v += dt k_v (v_cmd - v) "
            f"is unstable; use velocity_gain <= {2.0 / dt:g} 1/s or a smaller dt",
        )
    return Perturbations(
        # a range per episode: the largest level (the links' ring buffer is that deep; the
        # episode's own level is drawn by FollowerLinks)
        delay_steps=cfg.delay_range[1],
        message_dropout=cfg.dropout_range[1],
        max_accel=cfg.max_accel,
        dynamics=cfg.dynamics,
        velocity_gain=k_v,
        failures=cfg.failures,
        failure_window=cfg.failure_window,
        repair=cfg.repair,
    )


def _check_failures(cfg: FormationManeuverConfig, dim: int, n_f: int) -> None:
    """The failure checks that need the scenario: at most n_f failures; repair is planar
    (:func:`cplx_marl.repair.repair`) and re-wires the default follower layout only."""
    if cfg.failures > n_f:
        raise _err("failures", f"{cfg.failures} exceeds the {n_f} followers of the scenario")
    if cfg.repair and dim != 2:
        raise _err("repair", f"the core's graph repair is planar; this scenario is {dim}-D")
    if cfg.repair and cfg.observation_layout != "default":
        raise _err(
            "repair",
            "re-wires the neighbours and weights of the default follower layout; got "
            f"observation_layout={cfg.observation_layout!r}",
        )


def _check_steps(dt: float, horizon: float) -> None:
    """The episode (the track duration, the passage time limit) is at most MAX_CYCLES steps."""
    if horizon / dt > MAX_CYCLES:
        raise _err(
            "dt",
            f"{dt:g} s makes the {horizon:g} s episode {horizon / dt:.3g} steps "
            f"long, more than {MAX_CYCLES:.0e}: use a larger dt",
        )


def _check_magnitudes(cfg: FormationManeuverConfig, size: float, dt: float) -> None:
    """Bounds relative to the scenario's size R (see ``MAGNITUDE`` in :mod:`.config`)."""
    length, speed, rate = MAGNITUDE * size, MAGNITUDE * size / dt, MAGNITUDE / dt
    checks = [
        (name, length, "the scenario's size R")
        for name in (
            "initial_noise",
            "observation_noise",
            "start_spread",
            "gap_width",
            "safety_radius",
            "follower_sensing_radius",
        )
    ]
    checks += [
        (name, speed, "R / dt")
        for name in ("max_leader_speed", "max_follower_speed", "max_shape_rate")
    ]
    checks += [
        (name, rate, "1 / dt") for name in ("max_scale_rate", "max_rotation_rate", "follower_gain")
    ]
    if isinstance(cfg.window_height, float):
        checks.append(("window_height", length, "the scenario's size R"))
    if cfg.goal_offset is not None and max(map(abs, cfg.goal_offset)) > length:
        raise _err(
            "goal_offset",
            f"[{cfg.goal_offset[0]:g}, {cfg.goal_offset[1]:g}] has an end beyond +-{MAGNITUDE:g}"
            f" x the scenario's size R = {length:g} (R = {size:g}): observations and rewards "
            "would overflow",
        )
    for name, bound, unit in checks:
        value = getattr(cfg, name)
        if value is not None and value > bound:
            raise _err(
                name,
                f"{value:g} is beyond {MAGNITUDE:g} x {unit} = {bound:g} "
                f"(R = {size:g}, dt = {dt:g}): observations and rewards would overflow",
            )


# ---------------------------------------------------------------------- safety radius
def default_safety_radius(
    scenario: Scenario, ch: Channels, task: str, dt: float, with_targets=lambda p: p
) -> float:
    """1/4 of the nominal minimum distance; for ``track`` at most half the closest approach of
    two targets along the scenario maneuver (it may bring agents closer), sampled on the
    env's time grid ``k dt`` by :func:`closest_approach`.

    A default of 0 would switch collision detection off silently, so two agents that share a
    nominal position, or whose targets meet during the maneuver (e.g. a shape segment that
    collapses them), are a :class:`~cplx_marl.envs.config.ConfigError` naming the agents
    (and the time): such a scenario has no meaningful default radius, and an explicit
    ``safety_radius`` states what the user wants detected.
    """
    nominal = centred_shape(scenario.formation)
    d0, (i, j) = _closest_pair(nominal)
    if d0 == 0.0:
        raise _err(
            "safety_radius",
            f"no default: agents {i} and {j} share the nominal "
            f"position {nominal[i] + _centroid(scenario)} (the default is 1/4 of the "
            f"nominal minimum distance); give safety_radius explicitly or move one "
            f"of them in the scenario",
        )
    r = 0.25 * d0
    if task == "track":

        def positions(ts: np.ndarray) -> np.ndarray:
            p, _ = scenario.maneuver.targets(ts)
            return with_targets(ch.join([p]) if ch.dim == 2 else p)

        # translations and rotations keep every distance; scale and shape segments change them
        windows = [
            (s.start, s.end)
            for s in getattr(scenario.maneuver, "segments", ())
            if s.kind in ("scale", "shape")
        ]
        dmin, t, (i, j) = closest_approach(positions, scenario.duration, dt, windows)
        if dmin == 0.0:
            raise _err(
                "safety_radius",
                f"no default: the targets of agents {i} and {j} "
                f"coincide at t = {t:g} s of the maneuver (the default is at most half "
                "the closest approach); give safety_radius explicitly or change the "
                "maneuver",
            )
        r = min(r, 0.5 * dmin)
    return r


def _centroid(scenario: Scenario) -> np.ndarray:
    F = scenario.formation
    q = F.q if isinstance(F, Formation3D) else np.stack([F.r.real, F.r.imag], axis=-1)
    return np.asarray(q, dtype=float).mean(axis=0)


def _closest_pair(x: np.ndarray) -> tuple[float, tuple[int, int]]:
    """Smallest distance between two of the points ``(n, d)`` and the pair (i < j)."""
    from scipy.spatial import cKDTree

    dist, idx = cKDTree(x).query(x, k=2)
    # coincident points: the query may return the point itself second; take the other one
    nb = np.where(idx[:, 0] == np.arange(len(x)), idx[:, 1], idx[:, 0])
    i = int(np.argmin(dist[:, 1]))
    j = int(nb[i])
    return float(dist[i, 1]), (min(i, j), max(i, j))


def _min_distances(x: np.ndarray) -> np.ndarray:
    """Minimum pairwise distance of each configuration ``(T, n, d)``, one query per time:
    all pairs at once for small n (in chunks of a few MB), a k-d tree per time beyond."""
    from scipy.spatial import cKDTree

    from .tasks import Proximity

    T, n, d = x.shape
    if n > Proximity.PAIR_LIMIT:
        return np.array([cKDTree(xt).query(xt, k=2)[0][:, 1].min() for xt in x])
    i, j = np.triu_indices(n, 1)
    chunk = max(1, 1_000_000 // max(1, i.size * d))
    out = np.empty(T)
    for s in range(0, T, chunk):
        diff = x[s : s + chunk, i] - x[s : s + chunk, j]
        out[s : s + chunk] = np.sqrt(np.einsum("tpk,tpk->tp", diff, diff).min(axis=1))
    return out


def closest_approach(
    positions, duration: float, dt: float, windows=()
) -> tuple[float, float, tuple[int, int]]:
    """``(distance, time, (i, j))``: the closest approach of two agents over ``t = k dt``.

    ``positions(ts)`` gives world positions ``(len(ts), n, d)`` at the times ``ts``; the
    time grid is ``k dt, 0 <= t <= duration`` (the env's). ``windows`` are ``(start, end)``
    times where the pairwise distances change (the maneuver's scale and shape segments:
    translations and rotations keep them, so elsewhere the extremes sit at the windows'
    ends). The grid is searched with a bounded number of evaluations, whatever dt:

    1. a uniform pass of :data:`COARSE_SAMPLES` grid points over the whole grid, and one of
       as many over each window (its own resolution, so a brief segment is not skipped);
    2. in each of these regions, its best :data:`REFINE_CANDIDATES` local minima (one per
       plateau) are refined by zooming in on the grid between their sampled neighbours
       (:data:`REFINE_SAMPLES` points per zoom) down to single steps.

    Memory is O(n) per sampled time (one proximity query each), not O(T n^2).
    """
    # the grid np.arange(0, duration + 1e-12, dt), without building it
    K = max(0, math.ceil((duration + 1e-12) / dt) - 1)
    memo: dict[int, float] = {}

    def evaluate(ks) -> None:
        new = np.array(sorted(set(int(k) for k in ks) - memo.keys()), dtype=np.int64)
        for s in range(0, len(new), 64):
            part = new[s : s + 64]
            for k, v in zip(
                part.tolist(), _min_distances(positions(part * dt)).tolist(), strict=True
            ):
                memo[k] = v

    def grid(lo: int, hi: int, count: int) -> np.ndarray:
        return np.round(np.linspace(lo, hi, min(hi - lo + 1, count))).astype(np.int64)

    regions = [(0, K)]
    for start, end in sorted(windows):
        lo = max(0, math.floor(start / dt + 1e-9) - 1)
        hi = min(K, math.ceil(end / dt - 1e-9) + 1)
        if lo >= hi:
            continue
        if len(regions) > 1 and lo <= regions[-1][1]:  # overlapping windows: one region
            regions[-1] = (regions[-1][0], max(hi, regions[-1][1]))
        else:
            regions.append((lo, hi))
    for lo, hi in regions:
        evaluate(grid(lo, hi, COARSE_SAMPLES))
    for lo, hi in regions:
        ks = np.array(sorted(k for k in memo if lo <= k <= hi))
        vals = np.array([memo[k] for k in ks])
        left = np.r_[np.inf, vals[:-1]]
        right = np.r_[vals[1:], np.inf]
        minima = np.flatnonzero((vals <= left) & (vals <= right) & (vals != left))
        for c in minima[np.argsort(vals[minima], kind="stable")][:REFINE_CANDIDATES]:
            a = int(ks[c - 1]) if c > 0 else lo
            b = int(ks[c + 1]) if c + 1 < len(ks) else hi
            while b - a > 1:
                evaluate(grid(a, b, REFINE_SAMPLES))
                best = min((k for k in memo if a <= k <= b), key=lambda k: (memo[k], k))
                step = math.ceil((b - a) / (REFINE_SAMPLES - 1))
                if step <= 1:
                    break
                a, b = max(a, best - step), min(b, best + step)
    k_best = min(memo, key=lambda k: (memo[k], k))
    _, pair = _closest_pair(positions(np.array([k_best]) * dt)[0])
    return memo[k_best], float(k_best * dt), pair

r"""The one typed, validated configuration of ``formation_maneuver_v0``.

Every keyword argument of :func:`~cplx_marl.envs.formation_maneuver_v0.parallel_env` is a
field of :class:`FormationManeuverConfig`; :meth:`FormationManeuverConfig.from_kwargs` rejects
unknown keywords and bad values with a :class:`ValueError` (a
:class:`~cplx_marl.errors.FormationError`) that names the argument. Fields left at ``None``
are resolved against the scenario once, by :func:`cplx_marl.envs.spec.resolve`, into the
:class:`~cplx_marl.envs.spec.ResolvedConfig` every part of the env reads; checks that need
the scenario (bounds relative to its size, dt against its duration) happen there.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

from cplx_marl.dynamics import FOLLOWER_LAWS as COMPLEX_LAPLACIAN_LAWS
from cplx_marl.errors import FormationError
from cplx_marl.perturb import DYNAMICS, MAX_DELAY_STEPS

TASKS = ("track", "passage")
LEADER_MODES = ("scripted", "agents")
LEADER_ACTIONS = ("velocity", "maneuver")
FOLLOWER_MODES = ("analytical", "agents")
#: Real-Laplacian follower laws (barycentric and stress; :mod:`cplx_marl.envs.follower_laws`).
REAL_LAPLACIAN_LAWS = ("barycentric_ff", "barycentric", "stress_ff", "stress")
#: The core's complex-Laplacian laws (eqs. ff1, ff3) and the real-Laplacian baselines.
FOLLOWER_LAWS = COMPLEX_LAPLACIAN_LAWS + REAL_LAPLACIAN_LAWS
RENDER_MODES = ("rgb_array", "human")
#: Follower observation layouts (``observation_layout``).
OBSERVATION_LAYOUTS = ("default", "general")

#: The learning groups and the env arguments each one sets (the single source for the vector
#: envs and :mod:`cplx_marl.training`); :data:`GROUP_KEYS` are the ones that define the group.
GROUPS = ("leader", "commander", "follower")
GROUP_ENV = {
    "leader": {"leaders": "agents", "leader_action": "velocity", "followers": "analytical"},
    "commander": {"leaders": "agents", "leader_action": "maneuver", "followers": "analytical"},
    "follower": {"leaders": "scripted", "followers": "agents"},
}
GROUP_KEYS = {
    "leader": ("leaders", "leader_action"),
    "commander": ("leaders", "leader_action"),
    "follower": ("followers",),
}

#: Bound on the size of arguments (checked by :func:`cplx_marl.envs.spec.resolve`, which knows
#: the scenario): lengths (noise stds, start_spread, gap_width, safety_radius) at most
#: MAGNITUDE R, with R the scenario's nominal radius (largest distance of a nominal position
#: from the centroid); speeds at most MAGNITUDE R / dt; rates and gains (1/s) at most
#: MAGNITUDE / dt; reward weights and h_max at most MAGNITUDE. Derivation: an agent moves at
#: most (speed x dt) = MAGNITUDE R per step, so after MAX_CYCLES steps every position,
#: distance and observed offset is below about MAGNITUDE x MAX_CYCLES x R = 1e15 R, observed
#: velocities below 1e6 R / dt, and every reward term (distance, or O(1) for collision,
#: effort and success) times a weight <= 1e6 below 1e21 R: finite in float32 (max 3.4e38)
#: for any scenario of sane size, where 1e200 or 1e308 overflowed.
MAGNITUDE = 1e6
#: Largest ``max_cycles`` (given, or derived from dt).
MAX_CYCLES = 10**9
#: Largest ``substeps`` (a step costs ``substeps`` physics updates).
MAX_SUBSTEPS = 10_000


class ConfigError(FormationError):
    """An invalid environment argument; the message starts with the argument's name."""


def _err(name: str, message: str) -> ConfigError:
    return ConfigError(f"formation_maneuver_v0: argument {name!r}: {message}")


def _choice(name: str, value: Any, allowed: tuple[str, ...]) -> str:
    if value not in allowed:
        raise _err(name, f"must be one of {', '.join(map(repr, allowed))}, got {value!r}")
    return value


def _number(
    name: str, value: Any, *, low: float | None = None, strict: bool = True, optional: bool = False
) -> float | None:
    if value is None and optional:
        return None
    if isinstance(value, bool) or not isinstance(value, int | float):
        try:  # numpy scalars
            import numpy as np

            if isinstance(value, np.integer | np.floating):
                value = float(value)
            else:
                raise TypeError
        except TypeError:
            raise _err(name, f"must be a real number, got {value!r}") from None
    v = float(value)
    if not math.isfinite(v):
        raise _err(name, f"must be finite, got {v}")
    if low is not None and ((v <= low) if strict else (v < low)):
        raise _err(name, f"must be {'>' if strict else '>='} {low:g}, got {v:g}")
    return v


def _integer(
    name: str, value: Any, *, low: int, optional: bool = False, high: int | None = None
) -> int | None:
    if value is None and optional:
        return None
    if isinstance(value, bool) or not isinstance(value, int):
        try:
            import numpy as np

            if not isinstance(value, np.integer):
                raise TypeError
            value = int(value)
        except TypeError:
            raise _err(name, f"must be an integer, got {value!r}") from None
    if value < low:
        raise _err(name, f"must be >= {low}, got {value}")
    if high is not None and value > high:
        raise _err(name, f"must be <= {high}, got {value}")
    return int(value)


def _probability(name: str, value: Any) -> float:
    """A probability in [0, 1) (1 would lose every packet: no information at all)."""
    q = _number(name, value, low=0.0, strict=False)
    if not q < 1.0:
        raise _err(name, f"is a probability in [0, 1), got {q:g}")
    return q


def _level_or_range(name: str, value: Any, check) -> Any:
    """A perturbation level, or a range ``[lo, hi]`` of levels (a list or tuple of two, lo <=
    hi), each checked by ``check(name, level)``; a range comes back as a tuple."""
    if isinstance(value, list | tuple):
        if len(value) != 2:
            raise _err(name, f"a range is [lo, hi], got {list(value)!r}")
        lo, hi = check(name, value[0]), check(name, value[1])
        if lo > hi:
            raise _err(name, f"a range [lo, hi] needs lo <= hi, got [{lo:g}, {hi:g}]")
        return (lo, hi)
    return check(name, value)


def check_seed(seed: Any, name: str = "seed") -> int | None:
    """A reset seed: None, or a non-negative integer (numpy integers too; not a bool).

    The one check of the PettingZoo env, the batched engine and both vector envs.
    """
    if seed is None:
        return None
    if isinstance(seed, bool) or not isinstance(seed, int):
        try:
            import numpy as np

            if not isinstance(seed, np.integer):
                raise TypeError
        except TypeError:
            raise ConfigError(
                f"{name} must be None or a non-negative integer, got {seed!r}"
            ) from None
    if seed < 0:
        raise ConfigError(
            f"{name} must be a non-negative integer (numpy's generators need one), got {int(seed)}"
        )
    return int(seed)


def check_num_formations(value: Any, name: str = "num_formations") -> int:
    """B >= 1, an integer (an integral float such as 4.0 is accepted)."""
    import numpy as np

    ok = not isinstance(value, bool) and isinstance(value, int | float | np.integer | np.floating)
    if ok and isinstance(value, float | np.floating):
        ok = math.isfinite(value) and float(value).is_integer()
    if not ok or value < 1:
        raise ConfigError(f"{name} must be an integer >= 1, got {value!r}")
    return int(value)


@dataclass(frozen=True)
class RewardWeights:
    r"""Weights of the reward terms; each weighted term is also reported in ``infos``.

    The reward of an agent is ``sum_k weight_k * term_k`` with the terms of
    :mod:`cplx_marl.envs.tasks` (all terms are <= 0 except ``progress`` and ``success``).
    """

    tracking: float = 1.0
    """track: distance of a leader to its target p_i*(t) (eq. pro); of a follower, e_F,i (eff1)."""
    residual: float = 0.0
    """track, followers: the follower's constraint residual ``|w_ij (p_j - p_i) + w_ik (p_k -
    p_i)| / |w_ij + w_ik|`` (eq. ff1's position term; zero for every follower exactly when
    e_F = 0), a local signal for decentralised learning. 0 (default): off, and the key
    ``reward_residual`` is not in the infos."""
    progress: float = 1.0
    """passage: decrease of the centroid's path distance to the goal (through the gap)."""
    formation: float = 0.2
    """passage: mean |e_F| (eq. eff1) plus the leaders' distance from a similar copy of s_L."""
    collision: float = 10.0
    """both: 1 per step in which the agent is within ``safety_radius`` of another / an obstacle."""
    effort: float = 0.01
    """both: squared norm of the normalised action."""
    success: float = 10.0
    """passage: one-off bonus when the formation's centroid reaches the goal region."""

    @classmethod
    def from_value(cls, value: Any) -> RewardWeights:
        if value is None:
            return cls()
        if isinstance(value, RewardWeights):
            return value
        if not isinstance(value, Mapping):
            raise _err(
                "reward_weights",
                f"must be a mapping of term -> weight or a "
                f"RewardWeights, got {type(value).__name__}",
            )
        names = [f.name for f in dataclasses.fields(cls)]
        unknown = sorted(set(value) - set(names))
        if unknown:
            raise _err(
                "reward_weights", f"unknown term {unknown[0]!r}; terms are {', '.join(names)}"
            )
        out = {}
        for k, v in value.items():
            w = _number(f"reward_weights[{k!r}]", v, low=0.0, strict=False)
            if w > MAGNITUDE:
                raise _err(
                    f"reward_weights[{k!r}]",
                    f"must be <= {MAGNITUDE:g} (rewards would overflow), got {w:g}",
                )
            out[k] = w
        return cls(**out)


@dataclass(frozen=True)
class FormationManeuverConfig:
    r"""Arguments of ``formation_maneuver_v0``; ``None`` means "derived from the scenario".

    Construct with :meth:`from_kwargs` (validates); the dataclass itself is frozen and
    picklable, so an environment is rebuilt from it in one line.
    """

    scenario: str = "paper_2d"
    """Shipped scenario name or TOML path (:func:`cplx_marl.scenario.load_scenario`)."""
    task: str = "track"
    """``"track"``: follow the scenario's maneuver p*(t), eq. (ti). ``"passage"``: pass a gap."""
    leaders: str = "agents"
    """``"scripted"`` (eq. vi2 on the task's maneuver) or ``"agents"`` (external policies)."""
    leader_action: str = "velocity"
    """With agent leaders: ``"velocity"`` (one agent per leader) or ``"maneuver"`` (one
    ``commander_0`` agent sets rates of beta, h, theta; leaders track them by eq. vi2)."""
    followers: str = "analytical"
    """``"analytical"`` (the core's ff1/ff3 stepper) or ``"agents"`` (external policies)."""
    follower_law: str | None = None
    """Followers' law: ``"ff1"`` (eq. ff1) or ``"ff3"`` (eq. ff3), default the scenario's; or a
    real-Laplacian baseline ``"barycentric_ff"``, ``"barycentric"``, ``"stress_ff"``,
    ``"stress"`` (:mod:`~cplx_marl.envs.follower_laws`; follower agents then observe that
    method's neighbours)."""
    follower_gain: float | None = None
    """alpha_1 (ff1, > 0), alpha_2 (ff3, >= 0) or k (real-Laplacian laws, > 0); default the
    scenario's gain for ff1/ff3, see :class:`~cplx_marl.envs.follower_laws.RealLaplacianLaw`;
    at most :data:`MAGNITUDE` / dt (1/s)."""
    dt: float | None = None
    """Env step in seconds; default the scenario's ``simulation.dt``; track: at most the
    scenario's duration, passage: at most the time limit."""
    substeps: int = 1
    """Physics substeps per env step (actions held constant over the step); at most
    :data:`MAX_SUBSTEPS`."""
    max_cycles: int | None = None
    """Steps before truncation; default track: duration / dt, passage: time limit / dt; at
    most :data:`MAX_CYCLES` (a dt that would derive more is an error naming ``dt``)."""
    max_leader_speed: float | None = None
    """Speed of a leader at action 1 per axis; default 1.25 (delta + sqrt 2) (eq. bd); at
    most :data:`MAGNITUDE` R / dt (R: the scenario's nominal radius)."""
    max_follower_speed: float | None = None
    """Speed of a follower agent at action 1 per axis; default 2 xi m max_leader_speed; at
    most :data:`MAGNITUDE` R / dt."""
    max_scale_rate: float = 0.5
    """maneuver mode: |d ln h / dt| at action 1 (1/s); at most :data:`MAGNITUDE` / dt."""
    max_rotation_rate: float = 0.5
    """maneuver mode: |d theta / dt| at action 1 (rad/s); at most :data:`MAGNITUDE` / dt."""
    max_shape_rate: float = 0.0
    """maneuver mode: speed of each leader's shape offset at action 1; 0 = no shape actions
    (> 0 needs ``leader_action="maneuver"``); at most :data:`MAGNITUDE` R / dt."""
    scale_bounds: tuple[float, float] = (0.2, 3.0)
    """maneuver mode: h is kept in this interval; h_min < 1 < h_max <= :data:`MAGNITUDE`."""
    initial_noise: float = 0.1
    """Std of the Gaussian perturbation of every initial coordinate at reset (scenario units);
    at most :data:`MAGNITUDE` R."""
    start_spread: float | None = None
    """passage only: half-range of the random lateral offsets of start, gap and goal; default
    R / 2; at most :data:`MAGNITUDE` R."""
    goal_offset: tuple[float, float] | None = None
    """passage only: draw the goal's lateral offset from the gap uniform in ``[lo, hi]``
    (scenario units, y_goal = gap_y + offset) instead of the goal's own offset in
    ``[-start_spread, start_spread]``; a curriculum knob for goals to one side. The start,
    gap and window draws are unchanged for a seed. ``lo <= hi``, each at most
    :data:`MAGNITUDE` R in size."""
    observation_noise: float = 0.0
    """Std of Gaussian noise on measured observation entries (positions, relative positions);
    at most :data:`MAGNITUDE` R."""
    # -- perturbations of the information model and the actuators (docs/env-perturbations.md;
    # the semantics of the core's per-agent simulator, cplx_marl.perturb)
    delay_steps: int | tuple[int, int] = 0
    """Follower agents: their neighbour-derived observation entries are this many steps old
    (neighbour relative positions ``p_j(t - k) - p_i(t)``, neighbour velocities ``v_j(t - k)``,
    the eq. (disj) messages computed from the positions at ``t - k``; the own position is
    current). Before k steps exist the initial state is used. 0..``MAX_DELAY_STEPS``, or a
    range ``[lo, hi]`` from which each episode draws k (integers, inclusive; a seeded stream
    of its own); needs ``followers="agents"`` and a complex-Laplacian ``follower_law``."""
    message_dropout: float | tuple[float, float] = 0.0
    """Follower agents: each (follower, link) packet -- a neighbour's position and velocity,
    or one eq. (disj) message -- is lost with this probability per step, independently (the
    env's own seeded stream, apart from the observation noise); the follower then holds the
    last packet of that link. In [0, 1), or a range ``[lo, hi]`` from which each episode draws
    its probability uniformly; needs ``followers="agents"`` and a complex-Laplacian
    ``follower_law``."""
    max_accel: float = math.inf
    """Bound on the acceleration of velocity-commanded agents (leader agents with
    ``leader_action="velocity"``, follower agents): the applied velocity changes by at most
    ``max_accel dt`` per step (single integrator) or ``|a| <= max_accel`` (double
    integrator). > 0; inf (default) = no bound."""
    dynamics: str = "single_integrator"
    """Actuators of the velocity-commanded agents: ``"single_integrator"`` (eq. sys: the
    applied velocity is the command) or ``"double_integrator"`` (``dv/dt = a``, ``a = k_v
    (v_cmd - v)`` clipped to ``max_accel``, semi-implicit Euler at dt; the velocity state
    starts at 0 at every reset)."""
    velocity_gain: float | None = None
    """k_v (1/s) of the double integrator's velocity loop; default 20 (the core's); > 0 with
    ``velocity_gain * dt <= 2`` (the stable range of the explicit velocity loop). Only with
    ``dynamics="double_integrator"``."""
    # -- agent failures (docs/env-perturbations.md; the semantics of cplx_marl.perturb's
    # failures and the core's graph repair, cplx_marl.repair)
    failures: int = 0
    """Follower agents that fail per episode, drawn at reset (without replacement) from a
    stream of their own; 0 (default) = off. From its failure step on a failed follower does
    not move and sends nothing (its readers hold its last packet); it is terminated at that
    step and leaves ``env.agents``. At most the number of followers; needs
    ``followers="agents"`` and a complex-Laplacian ``follower_law``."""
    failure_window: tuple[float, float] = (0.2, 0.6)
    """``(lo, hi)``, 0 <= lo <= hi <= 1: each failure time is drawn uniformly in
    ``[lo, hi] x max_cycles`` steps (then kept in 1..max_cycles). Only with ``failures > 0``."""
    repair: bool = False
    """At each failure, re-wire the followers that read a failed agent among the live ones
    (:func:`cplx_marl.repair.repair`: new neighbours and weights of eq. (weight), targets
    ``-W_ff^-1 W_fl p_L`` of the repaired graph); if no repair exists the episode is
    truncated with ``infos["repair_failed"]``. Only with ``failures > 0``, planar scenarios
    and the default ``observation_layout``."""
    safety_radius: float | None = None
    """Agents closer than this collide; default 1/4 of the nominal minimum pairwise distance
    (track: at most half the closest approach along the maneuver); at most :data:`MAGNITUDE`
    R. A default that would be 0 is an error (:func:`cplx_marl.envs.spec.resolve`)."""
    gap_width: float | None = None
    """passage only: width of the gap; default 0.6 x the formation's narrowest nominal width;
    at most :data:`MAGNITUDE` R."""
    window_height: float | str | None = None
    """passage in 3-D only: height of a window in the wall, which is then closed above and
    below the gap except for it (:class:`~cplx_marl.envs.tasks.PassageGeometry`); ``"auto"``
    = 0.6 x the formation's nominal z extent, or the height the gap's own shrink passes if
    that is more; ``None`` (default): walls infinite along z. A number is > 0 and at most
    :data:`MAGNITUDE` R."""
    terminate_on_collision: bool = False
    """End the episode (terminated) at the first collision."""
    reward_weights: RewardWeights = field(default_factory=RewardWeights)
    """Weights of the reward terms, :class:`RewardWeights` or a mapping; each in
    [0, :data:`MAGNITUDE`]."""
    render_mode: str | None = None
    """``None``, ``"rgb_array"`` or ``"human"``."""
    observation_layout: str = "default"
    """Follower-agent observation: ``"default"`` (the layout tabulated above, whose message
    block has as many slots as the formation's most-read follower has readers) or
    ``"general"`` (:mod:`~cplx_marl.envs.follower_general`: the same size, 16 + 3
    ``max_readers``, on every planar formation, lengths scaled by the nominal size; eqs. ff1,
    disj)."""
    max_readers: int = 4
    """``observation_layout="general"``: K, the number of eq. (disj) message slots; a formation
    with a follower read by more followers is an error naming it. At most 1000."""
    follower_sensing: int = 0
    """``observation_layout="general"``: k, the number of nearest other agents (leaders and
    followers) each follower senses within ``follower_sensing_radius``: their relative
    positions and velocities in masked slots, nearest first
    (:mod:`~cplx_marl.envs.follower_general`, "Sensing"). 0 (default) keeps the layout
    without that block. At most 64."""
    follower_sensing_radius: float | None = None
    """Radius of ``follower_sensing``; default 4 ``safety_radius``; at most :data:`MAGNITUDE`
    R. Only with ``follower_sensing > 0``."""
    link_age: bool = False
    """``observation_layout="general"``: add the ``link_age`` block, the age of the packet
    each follower holds from its neighbours j and k, in seconds (packets carry the time they
    were sent; :mod:`~cplx_marl.envs.follower_general`, "Packet age"). False (default) keeps
    the layout without it."""

    @classmethod
    def from_kwargs(cls, **kwargs: Any) -> FormationManeuverConfig:
        """Validate keyword arguments and build the config; unknown names raise."""
        names = [f.name for f in dataclasses.fields(cls)]
        unknown = sorted(set(kwargs) - set(names))
        if unknown:
            raise ConfigError(
                f"formation_maneuver_v0: unknown argument {unknown[0]!r}; arguments are "
                f"{', '.join(names)}"
            )
        return cls(**kwargs)

    @property
    def delay_range(self) -> tuple[int, int]:
        """``(lo, hi)`` of ``delay_steps`` (``(k, k)`` for a fixed level)."""
        k = self.delay_steps
        return tuple(k) if isinstance(k, tuple) else (k, k)

    @property
    def dropout_range(self) -> tuple[float, float]:
        """``(lo, hi)`` of ``message_dropout`` (``(q, q)`` for a fixed level)."""
        q = self.message_dropout
        return tuple(q) if isinstance(q, tuple) else (q, q)

    def __post_init__(self) -> None:
        s = object.__setattr__
        if not isinstance(self.scenario, str) or not self.scenario:
            try:
                import os

                s(self, "scenario", os.fspath(self.scenario))
            except TypeError:
                raise _err(
                    "scenario", f"must be a scenario name or a TOML path, got {self.scenario!r}"
                ) from None
        _choice("task", self.task, TASKS)
        _choice("leaders", self.leaders, LEADER_MODES)
        _choice("leader_action", self.leader_action, LEADER_ACTIONS)
        _choice("followers", self.followers, FOLLOWER_MODES)
        if self.follower_law is not None:
            _choice("follower_law", self.follower_law, FOLLOWER_LAWS)
        if self.leaders == "scripted" and self.followers == "analytical":
            raise ConfigError(
                "formation_maneuver_v0: leaders='scripted' and followers='analytical' leave no "
                "agent to control: at least one group must be 'agents'. A fully scripted run "
                "is the core simulator's job: `cplx-marl simulate` or cplx_marl.simulate()"
            )
        if self.leader_action == "maneuver" and self.leaders != "agents":
            raise _err(
                "leader_action",
                "'maneuver' needs leaders='agents' (the commander agent is the leaders' policy)",
            )
        s(
            self,
            "follower_gain",
            _number("follower_gain", self.follower_gain, low=0.0, strict=False, optional=True),
        )
        if (
            self.follower_gain is not None
            and self.follower_law == "ff1"
            and self.follower_gain == 0
        ):
            raise _err("follower_gain", "alpha_1 of eq. (ff1) must be > 0, got 0")
        if (
            self.follower_gain is not None
            and self.follower_law in REAL_LAPLACIAN_LAWS
            and self.follower_gain == 0
        ):
            raise _err("follower_gain", f"k of the {self.follower_law!r} law must be > 0, got 0")
        s(self, "dt", _number("dt", self.dt, low=0.0, optional=True))
        s(self, "substeps", _integer("substeps", self.substeps, low=1, high=MAX_SUBSTEPS))
        s(
            self,
            "max_cycles",
            _integer("max_cycles", self.max_cycles, low=1, optional=True, high=MAX_CYCLES),
        )
        for name in (
            "max_leader_speed",
            "max_follower_speed",
            "start_spread",
            "safety_radius",
            "gap_width",
        ):
            s(self, name, _number(name, getattr(self, name), low=0.0, optional=True))
        for name in ("max_scale_rate", "max_rotation_rate"):
            s(self, name, _number(name, getattr(self, name), low=0.0))
        for name in ("max_shape_rate", "initial_noise", "observation_noise"):
            s(self, name, _number(name, getattr(self, name), low=0.0, strict=False))
        self._check_perturbations()
        self._check_failures()
        try:
            lo, hi = self.scale_bounds
        except (TypeError, ValueError):
            raise _err(
                "scale_bounds", f"must be a pair (h_min, h_max), got {self.scale_bounds!r}"
            ) from None
        lo = _number("scale_bounds[0]", lo, low=0.0)
        hi = _number("scale_bounds[1]", hi, low=0.0)
        if not lo < 1.0 < hi:
            raise _err("scale_bounds", f"must satisfy h_min < 1 < h_max, got ({lo}, {hi})")
        if hi > MAGNITUDE:
            raise _err("scale_bounds", f"h_max must be <= {MAGNITUDE:g}, got {hi:g}")
        s(self, "scale_bounds", (lo, hi))
        if self.window_height is not None and self.window_height != "auto":
            if isinstance(self.window_height, str):
                raise _err(
                    "window_height",
                    f"must be None, 'auto' or a height > 0, got {self.window_height!r}",
                )
            s(self, "window_height", _number("window_height", self.window_height, low=0.0))
        if self.task == "track" and self.window_height is not None:
            raise _err(
                "window_height",
                f"is a 'passage' argument; task='track' has no wall (got {self.window_height!r})",
            )
        if self.goal_offset is not None:
            g = self.goal_offset
            if not isinstance(g, list | tuple) or len(g) != 2:
                raise _err("goal_offset", f"must be None or a pair [lo, hi], got {g!r}")
            lo, hi = _number("goal_offset[0]", g[0]), _number("goal_offset[1]", g[1])
            if lo > hi:
                raise _err("goal_offset", f"needs lo <= hi, got [{lo:g}, {hi:g}]")
            s(self, "goal_offset", (lo, hi))
        if self.task == "track":
            for name in ("gap_width", "start_spread", "goal_offset"):
                v = getattr(self, name)
                if v is not None:
                    shown = f"[{v[0]:g}, {v[1]:g}]" if isinstance(v, tuple) else f"{v:g}"
                    raise _err(
                        name, f"is a 'passage' argument; task='track' has no gap (got {shown})"
                    )
        if self.max_shape_rate > 0 and self.leader_action != "maneuver":
            raise _err(
                "max_shape_rate",
                "shape actions are the commander's: they need "
                "leaders='agents' and leader_action='maneuver' (got "
                f"leader_action={self.leader_action!r}, max_shape_rate="
                f"{self.max_shape_rate:g})",
            )
        if not isinstance(self.terminate_on_collision, bool):
            raise _err(
                "terminate_on_collision", f"must be a bool, got {self.terminate_on_collision!r}"
            )
        s(self, "reward_weights", RewardWeights.from_value(self.reward_weights))
        if self.render_mode is not None:
            _choice("render_mode", self.render_mode, RENDER_MODES)
        _choice("observation_layout", self.observation_layout, OBSERVATION_LAYOUTS)
        s(self, "max_readers", _integer("max_readers", self.max_readers, low=1, high=1000))
        s(
            self,
            "follower_sensing",
            _integer("follower_sensing", self.follower_sensing, low=0, high=64),
        )
        s(
            self,
            "follower_sensing_radius",
            _number(
                "follower_sensing_radius", self.follower_sensing_radius, low=0.0, optional=True
            ),
        )
        if not isinstance(self.link_age, bool):
            raise _err("link_age", f"must be a bool, got {self.link_age!r}")
        for name in ("follower_sensing", "link_age"):  # blocks of the general layout only
            if getattr(self, name) and self.observation_layout != "general":
                raise _err(
                    name,
                    "is a block of the general follower layout; set "
                    f"observation_layout='general', got observation_layout="
                    f"{self.observation_layout!r}",
                )
        if self.follower_sensing_radius is not None and not self.follower_sensing:
            raise _err(
                "follower_sensing_radius",
                "has no effect with follower_sensing = 0; set follower_sensing = k > 0 as well",
            )

    def _check_perturbations(self) -> None:
        """Range checks of the perturbation block (the core's ranges, cplx_marl.perturb)."""
        s = object.__setattr__
        k = _level_or_range(
            "delay_steps",
            self.delay_steps,
            lambda name, v: _integer(name, v, low=0, high=MAX_DELAY_STEPS),
        )
        s(self, "delay_steps", k)
        s(
            self,
            "message_dropout",
            _level_or_range("message_dropout", self.message_dropout, _probability),
        )
        q = self.dropout_range[1]
        a = self.max_accel
        if not (isinstance(a, int | float) and not isinstance(a, bool) and a == math.inf):
            a = _number("max_accel", a, low=0.0)  # a finite bound, > 0
        s(self, "max_accel", float(a))
        _choice("dynamics", self.dynamics, DYNAMICS)
        s(
            self,
            "velocity_gain",
            _number("velocity_gain", self.velocity_gain, low=0.0, optional=True),
        )
        if self.velocity_gain is not None and self.dynamics != "double_integrator":
            raise _err(
                "velocity_gain",
                "is the double integrator's gain k_v; it needs dynamics='double_integrator' "
                f"(got dynamics={self.dynamics!r}, velocity_gain={self.velocity_gain:g})",
            )
        links = {"delay_steps": self.delay_range[1] > 0, "message_dropout": q > 0}
        for name, on in links.items():
            if on and self.followers != "agents":
                raise _err(
                    name,
                    "perturbs what follower agents observe; it needs followers='agents' "
                    "(analytical followers step on the true state), got "
                    f"followers={self.followers!r}",
                )
        actuated = self.followers == "agents" or (
            self.leaders == "agents" and self.leader_action == "velocity"
        )
        for name, on in (
            ("max_accel", math.isfinite(self.max_accel)),
            ("dynamics", self.dynamics != "single_integrator"),
        ):
            if on and not actuated:
                raise _err(
                    name,
                    "acts on velocity-commanded agents (leader agents with "
                    "leader_action='velocity', follower agents); this config has none "
                    f"(leaders={self.leaders!r}, leader_action={self.leader_action!r}, "
                    f"followers={self.followers!r})",
                )

    def _check_failures(self) -> None:
        """Range checks of the failure block (the core's ranges, cplx_marl.perturb); the
        bound by the number of followers needs the scenario (cplx_marl.envs.spec)."""
        s = object.__setattr__
        s(self, "failures", _integer("failures", self.failures, low=0))
        try:
            lo, hi = self.failure_window
        except (TypeError, ValueError):
            raise _err(
                "failure_window", f"must be a pair (lo, hi), got {self.failure_window!r}"
            ) from None
        lo = _number("failure_window[0]", lo, low=0.0, strict=False)
        hi = _number("failure_window[1]", hi, low=0.0, strict=False)
        if not 0.0 <= lo <= hi <= 1.0:
            raise _err(
                "failure_window",
                f"needs 0 <= lo <= hi <= 1 (fractions of max_cycles), got ({lo:g}, {hi:g})",
            )
        s(self, "failure_window", (lo, hi))
        if not isinstance(self.repair, bool):
            raise _err("repair", f"must be a bool, got {self.repair!r}")
        if self.failures == 0:
            for name, off in (
                ("failure_window", self.failure_window == (0.2, 0.6)),
                ("repair", not self.repair),
            ):
                if not off:
                    raise _err(
                        name,
                        f"sets up agent failures; it needs failures >= 1 (got failures=0, "
                        f"{name}={getattr(self, name)!r})",
                    )
        elif self.followers != "agents":
            raise _err(
                "failures",
                "fails follower agents; it needs followers='agents' (analytical followers "
                f"are the core's stepper), got followers={self.followers!r}",
            )

    def replace(self, **changes: Any) -> FormationManeuverConfig:
        """A validated copy with some fields changed."""
        return self.from_kwargs(
            **{
                **dataclasses.asdict(self),
                **changes,
                "reward_weights": changes.get("reward_weights", self.reward_weights),
            }
        )

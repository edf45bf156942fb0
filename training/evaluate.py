r"""Evaluate trained runs and baselines on the same fixed seeds; Markdown and JSON tables.

Every policy goes through one loop, :func:`cplx_marl.baselines.run_episode`, on the
PettingZoo env (wrapped in :class:`~cplx_marl.training.policies.ObservationTap`, which
records the per-step infos). Per episode we compute:

==========================  ====================================================================
metric                      definition
==========================  ====================================================================
``success_rate``            passage: the centroid reached the goal region (track: 1 if the
                            follower error settled below ``settle_tol``)
``return_mean/std``         episode return, mean over the learning group's agents
``collisions``              steps with a collision (any agent within ``safety_radius`` of
                            another, or of a wall), per episode
``collision_episodes``      fraction of episodes with at least one collision
``min_distance``            smallest pairwise distance over the episode (min over episodes)
``tracking_error_mean``     mean over steps of mean_i |e_F,i|, the followers' distance from
                            the targets of the env's follower law: -W_ff^{-1} W_fl p_L
                            (eq. eff1) for ff1/ff3, ``X p_L`` for a real-Laplacian law (the
                            e_F of the rewards, ``ResolvedConfig.follower_errors``)
``tracking_error_final``    the same at the last step
``steady_state_error``      mean over the last 30 % of the steps
``time_to_goal``            passage: time of success; track: time after which the error stays
                            below ``settle_tol`` (mean over the episodes that got there)
==========================  ====================================================================

Seeds are ``seed, seed + 1, ..., seed + episodes - 1`` for every policy compared.
"""

from __future__ import annotations

import json
import math
from collections.abc import Sequence
from dataclasses import asdict, dataclass, field
from typing import Any

import numpy as np

from .policies import LoadedRun, ObservationTap, baseline_policies, is_baseline, load_run

#: Columns of the summary table, in order, with their Markdown headers.
COLUMNS = {
    "success_rate": "success",
    "return_mean": "return",
    "return_std": "return std",
    "collisions": "collision steps / ep",
    "collision_episodes": "episodes w/ collision",
    "min_distance": "min distance",
    "tracking_error_mean": "mean e_F",
    "steady_state_error": "steady-state e_F",
    "tracking_error_final": "final e_F",
    "time_to_goal": "time to goal (s)",
}


@dataclass
class EpisodeMetrics:
    """Metrics of one episode (see the module docstring); ``error`` is |e_F| per step."""

    seed: int
    ret: float
    steps: int
    success: bool
    collision_steps: int
    min_distance: float
    time_to_goal: float
    error: np.ndarray = field(repr=False)
    t: np.ndarray = field(repr=False)
    positions: np.ndarray = field(repr=False)


def make_env(env_kwargs: dict[str, Any], shield: bool = False) -> ObservationTap:
    """The PettingZoo env of ``env_kwargs`` under an :class:`ObservationTap`
    (``formation_maneuver_v1`` when they hold a v1 argument, else v0); with ``shield`` the
    follower actions go through :class:`~cplx_marl.baselines.shield.CBFShield` first."""
    from cplx_marl.envs import formation_maneuver_v0
    from cplx_marl.envs.cooperation import split_v1_kwargs

    if split_v1_kwargs(env_kwargs)[1]:
        from cplx_marl.envs import formation_maneuver_v1

        env = formation_maneuver_v1.parallel_env(**env_kwargs)
    else:
        env = formation_maneuver_v0.parallel_env(**env_kwargs)
    if shield:
        from cplx_marl.baselines.shield import CBFShield

        env = CBFShield(env)
    return ObservationTap(env)


def policies_for(source: str | LoadedRun, tap: ObservationTap) -> dict[str, object]:
    """``{agent: policy}`` for a baseline name or a loaded run, on the env under ``tap``."""
    if isinstance(source, LoadedRun):
        return source.policies(tap)
    return baseline_policies(source, tap)


def settle_tolerance(env) -> float:
    """Default settling tolerance of the follower error: 5 % of the nominal minimum distance."""
    from cplx_marl.envs.tasks import pairwise_distances

    return 0.05 * float(pairwise_distances(env.unwrapped.resolved.nominal).min())


def run_episodes(
    tap: ObservationTap,
    policies: dict[str, object],
    seeds: Sequence[int],
    settle_tol: float | None = None,
) -> list[EpisodeMetrics]:
    """Run one episode per seed with ``policies`` and measure it."""
    from cplx_marl.baselines import run_episode

    env = tap.unwrapped
    errors = env.resolved.follower_errors  # the follower law's own targets, as the rewards
    tol = settle_tolerance(env) if settle_tol is None else settle_tol
    learners = [a for a in env.possible_agents if a in policies]
    out = []
    for seed in seeds:
        res = run_episode(tap, policies, seed=int(seed), record=True)
        x = res.positions  # (steps + 1, n, d)
        err = errors(x).mean(axis=1)
        t = np.arange(len(x)) * env.dt
        infos = tap.step_infos
        collisions = int(sum(bool(i.get("collision", False)) for i in infos))
        if env.config.task == "passage":
            hits = [k for k, i in enumerate(infos) if i.get("success", False)]
            ttg = float(t[hits[0] + 1]) if hits else math.nan
            success = bool(hits)
        else:
            above = np.flatnonzero(err > tol)
            success = bool(err[-1] <= tol)
            ttg = (
                float(t[above[-1] + 1])
                if len(above) and success
                else (0.0 if success else math.nan)
            )
        ret = float(np.mean([res.returns[a] for a in learners]))
        out.append(
            EpisodeMetrics(
                int(seed),
                ret,
                res.steps,
                success,
                collisions,
                res.min_pairwise_distance,
                ttg,
                err,
                t,
                x,
            )
        )
    return out


def summarize(episodes: Sequence[EpisodeMetrics]) -> dict[str, float]:
    """The table row of a list of episodes (keys of :data:`COLUMNS`, plus ``episodes``)."""
    rets = np.array([e.ret for e in episodes])
    ttg = np.array([e.time_to_goal for e in episodes])
    tail = [e.error[int(0.7 * len(e.error)) :] for e in episodes]
    return {
        "episodes": len(episodes),
        "success_rate": float(np.mean([e.success for e in episodes])),
        "return_mean": float(rets.mean()),
        "return_std": float(rets.std()),
        "collisions": float(np.mean([e.collision_steps for e in episodes])),
        "collision_episodes": float(np.mean([e.collision_steps > 0 for e in episodes])),
        "min_distance": float(min(e.min_distance for e in episodes)),
        "tracking_error_mean": float(np.mean([e.error.mean() for e in episodes])),
        "steady_state_error": float(np.mean([x.mean() for x in tail])),
        "tracking_error_final": float(np.mean([e.error[-1] for e in episodes])),
        "time_to_goal": float(np.nanmean(ttg)) if np.isfinite(ttg).any() else math.nan,
    }


def evaluate_source(
    source: str | LoadedRun,
    env_kwargs: dict[str, Any],
    episodes: int,
    seed: int = 0,
    settle_tol: float | None = None,
    shield: bool = False,
) -> tuple[dict[str, float], list[EpisodeMetrics]]:
    """Summary row and episodes of one policy source on seeds ``seed .. seed + episodes - 1``
    (``shield``: the followers' actions through the CBF shield, :func:`make_env`)."""
    tap = make_env(env_kwargs, shield)
    eps = run_episodes(tap, policies_for(source, tap), range(seed, seed + episodes), settle_tol)
    tap.close()
    return summarize(eps), eps


def resolve_sources(names: Sequence[str], best: bool = True) -> dict[str, str | LoadedRun]:
    """``{label: baseline name or LoadedRun}`` for command-line policy arguments (SB3 runs,
    RLlib runs or checkpoints, baseline names)."""
    from .rllib_runs import is_rllib_run, load_rllib_run

    def load(name: str):
        if is_baseline(name):
            return name
        return load_rllib_run(name, best) if is_rllib_run(name) else load_run(name, best)

    return {n: load(n) for n in names}


def per_size_speed(env_kwargs: dict[str, Any]) -> float | None:
    """``follower_speed_per_size`` of the env's scenario when it is a random-formation file
    (``[formation.random]``), else None."""
    import tomllib
    from pathlib import Path

    path = Path(str(env_kwargs.get("scenario", "")))
    if path.suffix != ".toml" or not path.is_file():
        return None
    table = tomllib.loads(path.read_text()).get("formation", {}).get("random")
    sps = table.get("follower_speed_per_size") if isinstance(table, dict) else None
    return None if sps is None else float(sps)


def keep_action_scale(
    trained: dict[str, Any], kw: dict[str, Any], overrides: dict[str, Any]
) -> dict[str, Any]:
    """``kw`` with the action scale a run trained across random formations had on every draw.

    Such a run's velocity bound was ``follower_speed_per_size * R`` of each drawn formation
    (R its nominal size, :func:`cplx_marl.envs.follower_general.nominal_size`): its actions
    are that fraction of the bound. Evaluated on one fixed formation (``scenario`` overridden)
    without an explicit ``max_follower_speed``, it gets the bound of that formation, not the
    env's default, so that an action means what it meant in training."""
    sps = per_size_speed(trained)
    if (
        sps is None
        or "scenario" not in overrides
        or "max_follower_speed" in overrides
        or per_size_speed(kw) is not None
    ):
        return kw
    from cplx_marl.envs.follower_general import nominal_size
    from cplx_marl.scenario import load_scenario

    speed = sps * nominal_size(load_scenario(str(kw["scenario"])).formation)
    return {**kw, "max_follower_speed": speed}


def evaluate_many(*args: Any, **kwargs: Any) -> dict[str, dict[str, float]]:
    """Evaluate several runs / baselines on the same env and seeds; ``{label: row}``
    (:func:`evaluate_many_episodes`, same arguments, without the episodes)."""
    return evaluate_many_episodes(*args, **kwargs)[0]


def evaluate_many_episodes(
    names: Sequence[str],
    env_kwargs: dict[str, Any] | None = None,
    episodes: int = 100,
    seed: int = 0,
    env_overrides: dict[str, Any] | None = None,
    best: bool = True,
    shield: bool = False,
) -> tuple[dict[str, dict[str, float]], dict[str, list[EpisodeMetrics]], dict[str, Any]]:
    """Evaluate several runs / baselines on the same env and seeds: ``({label: row},
    {label: episodes}, env arguments evaluated on)``.

    The env comes from ``env_kwargs``, else from the first trained run's config (also when
    ``env_kwargs`` only repeats that run's task and group: they name its env); then
    ``env_overrides`` are applied (e.g. ``observation_noise``). A run trained across random
    formations keeps its action scale on a fixed ``scenario`` (:func:`keep_action_scale`).
    ``shield``: every follower agent's action through the CBF shield (:func:`make_env`).
    """
    sources = resolve_sources(names, best)
    run = next((s for s in sources.values() if isinstance(s, LoadedRun)), None)
    over = env_overrides or {}
    trained = None if run is None else run.config.env_kwargs()
    if env_kwargs is not None and trained is not None:
        if all(trained.get(k) == v for k, v in env_kwargs.items()):
            env_kwargs = None  # task and group are the run's: evaluate on its env
    if env_kwargs is None:
        if trained is None:
            raise ValueError(
                "evaluating only baselines: give the env (task, group, env arguments) as well"
            )
        env_kwargs = keep_action_scale(trained, {**trained, **over}, over)
    kw = {**env_kwargs, **over}
    rows, eps = {}, {}
    for label, src in sources.items():
        rows[label], eps[label] = evaluate_source(src, kw, episodes, seed, shield=shield)
    return rows, eps, kw


def _fmt(key: str, v: float) -> str:
    if v is None or (isinstance(v, float) and math.isnan(v)):
        return "-"
    if key in ("success_rate", "collision_episodes"):
        return f"{100 * v:.0f} %"
    return f"{v:.3g}" if abs(v) < 1000 else f"{v:.0f}"


def to_markdown(rows: dict[str, dict[str, float]], columns: Sequence[str] | None = None) -> str:
    """A Markdown table, one row per policy."""
    cols = list(columns or COLUMNS)
    head = "| policy | " + " | ".join(COLUMNS[c] for c in cols) + " |"
    sep = "|---|" + "---:|" * len(cols)
    body = [
        f"| {name} | " + " | ".join(_fmt(c, r[c]) for c in cols) + " |" for name, r in rows.items()
    ]
    return "\n".join([head, sep, *body])


def to_json(rows: dict[str, dict[str, float]], **meta: Any) -> str:
    """JSON text of the rows (NaN written as null) with optional metadata."""

    def clean(v):
        return None if isinstance(v, float) and math.isnan(v) else v

    return json.dumps(
        {**meta, "rows": {k: {kk: clean(vv) for kk, vv in r.items()} for k, r in rows.items()}},
        indent=2,
    )


def episode_table(episodes: Sequence[EpisodeMetrics]) -> list[dict[str, Any]]:
    """Per-episode records (JSON-friendly), for reports."""
    return [
        {k: v for k, v in asdict(e).items() if k not in ("error", "t", "positions")}
        for e in episodes
    ]

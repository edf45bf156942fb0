"""Build baseline policies for an env, and run episodes with any policies."""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field

import numpy as np

from cplx_marl.envs.config import REAL_LAPLACIAN_LAWS
from cplx_marl.envs.spec import ResolvedConfig

from .commander import CommanderPolicy
from .followers import (
    BarycentricFollowerPolicy,
    FollowerFF1Policy,
    FollowerFF3Policy,
    StressFollowerPolicy,
)
from .leaders import LeaderTrackingPolicy, PassageLeaderPolicy, PlanCache


def make_baseline_policies(
    env,
    *,
    follower_law: str | None = None,
    exact: bool = True,
    boundary_layer: float = 0.0,
    delay_compensation: int = 0,
    age_compensation: bool = False,
    plan_speed: float | None = None,
) -> dict[str, object]:
    """One analytical policy per agent of a ``formation_maneuver_v0`` configuration.

    ``env`` is a ParallelEnv (possibly wrapped), a batched engine, or the
    :class:`~cplx_marl.envs.spec.ResolvedConfig` itself: everything is read from the resolved
    config, so no env needs to be built. Leaders: eq. (vi2) on the observed target
    (``track``) or on the passage plan (``passage``); commander: reference tracking;
    followers: eq. (ff1) or (ff3) (``follower_law``, default the env's) with the env's gain,
    or, in an env with a real-Laplacian ``follower_law``, that law
    (:class:`BarycentricFollowerPolicy`, :class:`StressFollowerPolicy`; the follower
    observation carries only that law's information, so ``follower_law`` must then be the
    env's).

    ``delay_compensation = k`` (ff1 only): the followers predict their neighbours over a known
    packet delay of k steps (:class:`FollowerFF1Policy`, ``delay_steps``);
    ``age_compensation`` (ff1 only, an env with ``link_age``): over each held packet's age.

    ``plan_speed`` (task ``passage``): the scripted leaders' plan moves with this peak
    target speed, as a fraction of ``max_leader_speed`` in (0, 1] (None: the env's own plan,
    :attr:`~cplx_marl.envs.tasks.PassageTask.plan_speed`, half the leader speed). The
    leaders then plan on a copy of the env's task: the env's own plan, time limit and
    rewards are unchanged.

    Stateless policies (leaders in ``track``, followers) are one object shared by the agents
    of a kind, so a vector env evaluates the whole group in one vectorised ``predict``.
    """
    rc = resolved_config(env)
    law = follower_law or rc.follower_law
    om, ch, cfg = rc.obs_model, rc.ch, rc.config
    out: dict[str, object] = {}
    shared = _plan_cache(rc, plan_speed)
    if (
        rc.follower_agents
        and (rc.real_law is not None or law in REAL_LAPLACIAN_LAWS)
        and law != rc.follower_law
    ):
        raise ValueError(
            f"make_baseline_policies: follower_law={law!r} in an env with follower_law="
            f"{rc.follower_law!r}: a follower observes only what its env's law uses, so a "
            f"{law!r} policy needs an env built with follower_law={law!r}"
        )
    group: dict[str, object] = {}  # the shared stateless policy of each kind
    for a in rc.possible_agents:
        kind, _, idx = a.partition("_")
        if kind == "leader":
            if cfg.task == "track":
                if kind not in group:
                    group[kind] = LeaderTrackingPolicy(
                        ch, om.layout("leader"), rc.max_leader_speed, rc.dt, exact
                    )
                out[a] = group[kind]
            else:
                out[a] = PassageLeaderPolicy(
                    shared.planner,
                    int(idx),
                    om.layout("leader"),
                    rc.max_leader_speed,
                    rc.dt,
                    exact,
                    shared,
                )
        elif kind == "commander":
            out[a] = CommanderPolicy(
                ch,
                om.layout("commander"),
                (rc.max_leader_speed, cfg.max_scale_rate, cfg.max_rotation_rate),
                n_shape=rc.action_sizes["commander"] - ch.dim - 2,
                planner=shared.planner if shared is not None else None,
            )
        else:
            if kind not in group:
                group[kind] = _follower_policy(
                    rc, law, boundary_layer, delay_compensation, age_compensation
                )
            out[a] = group[kind]
    return out


def _plan_cache(rc: ResolvedConfig, plan_speed: float | None) -> PlanCache | None:
    """The passage plan the scripted leaders share (None for ``track``): on the env's own
    task, or on a copy of it whose plan moves at ``plan_speed`` (a fraction of the leader
    speed)."""
    if rc.config.task != "passage":
        if plan_speed is not None:
            raise ValueError(
                f"make_baseline_policies: plan_speed is the passage plan's speed; this env's "
                f"task is {rc.config.task!r}, which has no plan (leave plan_speed unset)"
            )
        return None
    if plan_speed is None:
        return PlanCache(rc.task)
    v = plan_speed
    if isinstance(v, bool) or not isinstance(v, int | float) or not 0 < v <= 1:
        raise ValueError(
            f"make_baseline_policies: plan_speed must be a fraction of max_leader_speed in "
            f"(0, 1], got {v!r}"
        )
    planner = rc.task.spawn()
    planner.plan_speed = float(v) * planner.leader_speed
    return PlanCache(planner)


def resolved_config(env) -> ResolvedConfig:
    """The :class:`~cplx_marl.envs.spec.ResolvedConfig` of an env, engine or wrapper (or
    the object itself)."""
    if isinstance(env, ResolvedConfig):
        return env
    for obj in (env, getattr(env, "unwrapped", None), getattr(env, "engine", None)):
        rc = getattr(obj, "resolved", None)
        if isinstance(rc, ResolvedConfig):
            return rc
    raise TypeError(
        f"expected a formation_maneuver_v0 env, engine or ResolvedConfig, got {type(env).__name__}"
    )


def complex_gain(rc: ResolvedConfig, law: str) -> float:
    """The gain of eq. (ff1) or (ff3) for ``law``: the env's if it runs that law, else the
    scenario's alpha_1 / alpha_2."""
    if rc.follower_law == law:
        return rc.follower_gain
    return rc.scenario.alpha_1 if law == "ff1" else rc.scenario.alpha_2


def _follower_policy(
    rc: ResolvedConfig, law: str, boundary_layer: float, delay: int = 0, age: bool = False
):
    om, ch = rc.obs_model, rc.ch
    if law in REAL_LAPLACIAN_LAWS:
        cls = BarycentricFollowerPolicy if law.startswith("barycentric") else StressFollowerPolicy
        return cls(
            om.layout("follower"),
            rc.max_follower_speed,
            rc.follower_gain,
            rc.dt,
            feedforward=rc.real_law.feedforward,
        )
    args = (ch, om.layout("follower"), rc.max_follower_speed, om.max_readers)
    L = om.follower_scale  # the general layout's length unit (1 for the default layout)
    if law == "ff1":
        return FollowerFF1Policy(
            *args,
            alpha_1=complex_gain(rc, "ff1"),
            dt=rc.dt,
            length_scale=L,
            delay_steps=delay,
            age_compensation=age,
        )
    if delay or age:
        raise ValueError(
            f"delay_compensation and age_compensation are defined for eq. (ff1), not {law!r}"
        )
    return FollowerFF3Policy(
        *args, alpha_2=complex_gain(rc, "ff3"), boundary_layer=boundary_layer, length_scale=L
    )


@dataclass
class EpisodeResult:
    """One episode: return per agent, steps, success/collision flags, the positions."""

    returns: dict[str, float]
    steps: int
    success: bool
    collision: bool
    min_pairwise_distance: float
    positions: np.ndarray = field(repr=False)


def run_episode(
    env, policies: Mapping[str, object], seed: int | None = None, record: bool = False
) -> EpisodeResult:
    """Run one episode of a ParallelEnv with ``policies[agent].predict(obs)``."""
    obs, infos = env.reset(seed=seed)
    base = env.unwrapped
    returns = dict.fromkeys(env.possible_agents, 0.0)
    traj = [base.x.copy()] if record else []
    success = collision = False
    dmin = np.inf
    steps = 0
    while env.agents:
        actions = {a: policies[a].predict(obs[a], deterministic=True)[0] for a in env.agents}
        obs, rew, term, trunc, infos = env.step(actions)
        steps += 1
        for a, r in rew.items():
            returns[a] += r
        info = next(iter(infos.values()))
        collision |= bool(info["collision"])
        success |= bool(info.get("success", False))
        dmin = min(dmin, info["min_pairwise_distance"])
        if record:
            traj.append(base.x.copy())
    return EpisodeResult(
        returns, steps, success, collision, float(dmin), np.array(traj) if record else np.empty(0)
    )


def evaluate(
    env, policies: Mapping[str, object], episodes: int, seed: int = 0
) -> list[EpisodeResult]:
    """``episodes`` seeded episodes (seeds ``seed, seed + 1, ...``)."""
    return [run_episode(env, policies, seed=seed + k) for k in range(episodes)]

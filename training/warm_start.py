r"""Warm start of a leader policy from the scripted leaders (behaviour cloning), before PPO.

The passage is an exploration problem for the learned leaders: several training seeds of
the MAPPO recipe never leave a local optimum in which the formation runs into the wall, or
stops before it (models/README.md, study 1c). The scripted leaders (eq. (vi2) on the
keyframed passage plan, :class:`~cplx_marl.baselines.leaders.PassageLeaderPolicy`) pass in
every episode and read only what a leader observes (its position, clock and mission). So
their actions are a demonstration a leader's actor can imitate from its own local
observation, the standard remedy for such a start (behaviour-cloning pretraining followed by
policy-gradient fine-tuning).

:func:`warm_start` runs ``warm_start_rounds`` DAgger rounds on demonstration episodes of a
separate env (seed ``cfg.seed + DEMO_SEED_OFFSET``, so the training env's episodes are those
of a run without it). Each round:

1. rolls out ``warm_start_steps`` steps on ``cfg.num_envs`` formations, driven by the
   scripted leaders in round 1 and by the clone fitted so far in later rounds, recording each
   leader's training observation (for MAPPO the full ``[local | one-hot | state]`` row), the
   scripted action there (the label) and the reward; the scripted law is a feedback law on
   the plan, so every state the clone reaches has a label;
2. feeds the observations and the discounted rewards to the training ``VecNormalize``'s
   running statistics, as its own ``step`` would have, so that PPO starts on the
   normalisation the clone was fitted on;
3. fits, on all rows so far (normalised), the actor's mean action to the label (mean squared
   error) and the critic to the discounted normalised return (so that PPO's first
   advantages are not those of a random critic).

Then the actions' log standard deviation is set to ``warm_start_log_std``. Measured effects
(the clone alone, what PPO does with it): docs/warm-start.md.

The actor still reads only the local observation; nothing of the scripted policy is kept.
"""

from __future__ import annotations

import time
from typing import Any

import numpy as np
from stable_baselines3.common.vec_env import unwrap_vec_normalize

#: The demonstration env's seed is the run's seed plus this.
DEMO_SEED_OFFSET = 1_000_003


def scripted_leaders(raw_venv, plan_speed: float | None = None) -> tuple[list, int, int]:
    """The scripted policy of each leader slot, the group size and the local length;
    ``plan_speed`` (``TrainConfig.teacher_plan_speed``): their plan's peak speed as a
    fraction of the leader speed (None: the env's plan)."""
    from cplx_marl.baselines import make_baseline_policies

    # the FormationVecEnv itself (IPPO) or under MAPPO's CriticStateVecEnv
    inner = getattr(raw_venv, "venv", raw_venv)
    policies = make_baseline_policies(inner.engine, plan_speed=plan_speed)
    k = int(inner.k)
    leaders = [policies[f"leader_{i}"] for i in range(k)]
    local_dim = int(getattr(raw_venv, "local_dim", raw_venv.observation_space.shape[0]))
    return leaders, k, local_dim


def scripted_actions(leaders: list, rows: list[np.ndarray], local_dim: int, obs) -> np.ndarray:
    """The scripted action of every row of ``obs`` (one row per sub-env, the leader slot of
    each row given by ``rows``): each leader's policy reads its local columns."""
    acts = [leaders[i].predict(obs[r, :local_dim])[0] for i, r in enumerate(rows)]
    out = np.empty((len(obs), acts[0].shape[-1]), np.float32)
    for r, act in zip(rows, acts, strict=True):
        out[r] = act
    return out


def collect_demonstrations(
    raw_venv, steps: int, actor=None, plan_speed: float | None = None
) -> dict[str, np.ndarray]:
    """``steps`` steps on ``raw_venv`` (a raw training VecEnv of the leader group, no monitor
    or normalisation), every row labelled with the scripted leader's action: rows ``(steps,
    num_envs, .)`` of observations, labels, rewards and dones, and the episodes' success
    flags. The env is driven by the scripted leaders, or by ``actor`` (raw observations ->
    actions) if given, which is how DAgger visits the states its own policy reaches."""
    leaders, k, local_dim = scripted_leaders(raw_venv, plan_speed)
    n = raw_venv.num_envs
    obs = raw_venv.reset()
    obs_rows = np.empty((steps, n, obs.shape[1]), np.float32)
    labels = np.empty((steps, n, raw_venv.action_space.shape[0]), np.float32)
    rewards = np.empty((steps, n), np.float32)
    dones = np.empty((steps, n), bool)
    rows = [np.arange(i, n, k) for i in range(k)]
    successes: list[bool] = []
    for t in range(steps):
        obs_rows[t] = obs
        labels[t] = scripted_actions(leaders, rows, local_dim, obs)
        act = labels[t] if actor is None else actor(obs)
        obs, rewards[t], dones[t], infos = raw_venv.step(act)
        successes += [
            bool(infos[e].get("success", False)) for e in np.flatnonzero(dones[t][::k]) * k
        ]
    return {
        "obs": obs_rows,
        "actions": labels,
        "rewards": rewards,
        "dones": dones,
        "success": np.array(successes),
    }


def _discounted(rewards: np.ndarray, dones: np.ndarray, gamma: float) -> np.ndarray:
    """Discounted return from each step to its episode's end (0 after the last step)."""
    out = np.zeros_like(rewards)
    acc = np.zeros(rewards.shape[1], rewards.dtype)
    for t in range(len(rewards) - 1, -1, -1):
        acc = rewards[t] + gamma * acc * (~dones[t])
        out[t] = acc
    return out


def _update_normalizer(vn, demo: dict[str, np.ndarray], gamma: float) -> None:
    """Feed the demonstrations to VecNormalize ``vn``'s running statistics as its ``step``
    would (observations; the running discounted return for the reward scale)."""
    steps, n, size = demo["obs"].shape
    if vn.norm_obs:
        vn.obs_rms.update(demo["obs"].reshape(-1, size).astype(np.float64))
    if vn.norm_reward:
        ret = np.zeros(n)
        for t in range(steps):
            ret = ret * gamma + demo["rewards"][t]
            vn.ret_rms.update(ret)
            ret[demo["dones"][t]] = 0.0


def fit_policy(
    policy,
    obs: np.ndarray,
    actions: np.ndarray,
    returns: np.ndarray,
    value_mask: np.ndarray,
    epochs: int,
    seed: int,
) -> dict[str, float]:
    """Fit the actor's mean action to ``actions`` on the (normalised) observation rows
    ``obs`` and the critic to ``returns`` on the rows of ``value_mask``; return the last
    epoch's mean losses."""
    import torch as th

    gen = th.Generator().manual_seed(seed)
    x = th.as_tensor(obs, dtype=th.float32)
    a = th.as_tensor(actions, dtype=th.float32)
    g = th.as_tensor(returns, dtype=th.float32)
    w = th.as_tensor(value_mask, dtype=th.float32)
    opt = th.optim.Adam(policy.parameters(), lr=1e-3)
    batch = 2048  # large batches: the rows are many and strongly correlated in time
    for _ in range(epochs):
        perm = th.randperm(len(x), generator=gen)
        sums, count = np.zeros(2), 0
        for j in range(0, len(x), batch):
            idx = perm[j : j + batch]
            mean = policy.get_distribution(x[idx]).distribution.mean
            bc = ((mean - a[idx]) ** 2).mean()
            err = (policy.predict_values(x[idx]).squeeze(-1) - g[idx]) ** 2
            vf = (err * w[idx]).sum() / w[idx].sum().clamp(min=1.0)
            opt.zero_grad()
            (bc + vf).backward()
            opt.step()
            sums += (bc.item(), vf.item())
            count += 1
    return {"actor_mse": sums[0] / count, "critic_mse": sums[1] / count}


def warm_start(cfg, model, venv) -> dict[str, Any]:
    """Behaviour-clone ``model``'s actor on the scripted leaders (DAgger rounds) and fit its
    critic (module docstring); ``venv`` is the training env (its ``VecNormalize``
    statistics are updated). Returns what was done, for ``warm_start.json``."""
    import torch as th

    from .envs import make_vec_env

    t0 = time.time()
    vn = unwrap_vec_normalize(venv)
    norm = vn.normalize_obs if vn is not None and vn.norm_obs else (lambda o: o)
    raw = make_vec_env(cfg, cfg.num_envs, cfg.seed + DEMO_SEED_OFFSET, infos="full")
    # rows whose return is cut at a round's end by more than 1 % are left out of the
    # critic's fit (gamma ** cut <= 0.01)
    cut = min(cfg.warm_start_steps - 1, int(np.ceil(np.log(0.01) / np.log(cfg.gamma))))
    seen_obs, seen_labels, seen_returns, rounds = [], [], [], []

    def actor(obs: np.ndarray) -> np.ndarray:
        return model.predict(norm(obs), deterministic=True)[0]

    for r in range(cfg.warm_start_rounds):
        demo = collect_demonstrations(
            raw, cfg.warm_start_steps, None if r == 0 else actor, cfg.teacher_plan_speed
        )
        if vn is not None:
            _update_normalizer(vn, demo, cfg.gamma)
        rewards = vn.normalize_reward(demo["rewards"]) if vn is not None else demo["rewards"]
        seen_returns.append(
            _discounted(rewards, demo["dones"], cfg.gamma)[: len(rewards) - cut].ravel()
        )
        seen_obs.append(demo["obs"])
        seen_labels.append(demo["actions"])
        size = demo["obs"].shape[-1]
        # every round refits on all rows so far, normalised with the current statistics
        obs = np.concatenate([norm(x).reshape(-1, size) for x in seen_obs])
        labels = np.concatenate([y.reshape(-1, y.shape[-1]) for y in seen_labels])
        mask = np.concatenate(
            [np.arange(len(x)).repeat(x.shape[1]) < len(x) - cut for x in seen_obs]
        )
        returns = np.zeros(len(obs), np.float32)
        returns[mask] = np.concatenate(seen_returns)
        losses = fit_policy(
            model.policy, obs, labels, returns, mask, cfg.warm_start_epochs, cfg.seed + r
        )
        success = demo["success"]
        rounds.append(
            {
                "driver": "scripted" if r == 0 else "learner",
                "episodes": int(len(success)),
                "success_rate": float(success.mean()) if len(success) else None,
                "rows": int(len(obs)),
                **losses,
            }
        )
    raw.close()
    with th.no_grad():
        model.policy.log_std.fill_(cfg.warm_start_log_std)
    return {
        "source": cfg.warm_start,
        "steps_per_round": cfg.warm_start_steps,
        "epochs": cfg.warm_start_epochs,
        "log_std": cfg.warm_start_log_std,
        "teacher_plan_speed": cfg.teacher_plan_speed,
        "rounds": rounds,
        "wall_time": time.time() - t0,
    }

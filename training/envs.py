r"""Vectorised training environments for a :class:`~cplx_marl.training.config.TrainConfig`.

* ``sharing="shared"``: :func:`cplx_marl.envs.vector.make_sb3_vec_env`, whose sub-envs are the
  (formation, agent) pairs of the learning group, so one SB3 policy is shared by the group's
  agents (parameter sharing) and SB3's algorithms run unchanged.
* ``sharing="joint"``: SB3's ``DummyVecEnv`` over
  :class:`~cplx_marl.envs.wrappers.LeaderGroupEnv` (one policy over the leader group's joint
  observation and action). The commander group is a single agent, so for it both modes
  train the same policy; it falls back to this path when the vector env is unavailable.

Both are wrapped in ``VecMonitor`` (``monitor.csv``: the learning curve) and, if asked, in
``VecNormalize``.
"""

from __future__ import annotations

import functools
from pathlib import Path
from typing import Any

from stable_baselines3.common.vec_env import DummyVecEnv, VecEnv, VecMonitor, VecNormalize

from .config import TrainConfig


def vector_env_available() -> bool:
    """Whether :mod:`cplx_marl.envs.vector` (the batched env) can be imported."""
    try:
        from cplx_marl.envs import vector  # noqa: F401
    except ImportError:
        return False
    return True


def _leader_group_env(env_kwargs: dict[str, Any]):
    from cplx_marl.envs.wrappers import LeaderGroupEnv

    return LeaderGroupEnv(**env_kwargs)


def uses_leader_group_env(cfg: TrainConfig) -> bool:
    """True when ``cfg`` trains on ``LeaderGroupEnv`` (joint leaders, or the commander without
    the vector env)."""
    return cfg.sharing == "joint" or (cfg.group == "commander" and not vector_env_available())


def make_vec_env(
    cfg: TrainConfig,
    num_envs: int,
    seed: int,
    env_overrides: dict[str, Any] | None = None,
    infos: str = "episode",
) -> VecEnv:
    """The raw SB3 ``VecEnv`` of ``num_envs`` formations for ``cfg`` (no monitor/normalise);
    ``infos="full"``: every step's infos (success, collisions, reward terms)."""
    kw = {**cfg.train_env_kwargs(), **(env_overrides or {})}
    if uses_leader_group_env(cfg):
        venv = DummyVecEnv([functools.partial(_leader_group_env, kw) for _ in range(num_envs)])
        venv.seed(seed)
        return venv
    if cfg.algo == "mappo":
        from .mappo import make_mappo_vec_env

        return make_mappo_vec_env(
            cfg.group, num_envs, seed=seed, infos=infos, env_version=cfg.env_version, **kw
        )
    if cfg.env_version == 1:
        from .mappo import make_v1_vec_env

        return make_v1_vec_env(cfg.group, num_envs, seed=seed, infos=infos, **kw)
    # agents of the other group (e.g. scripted leaders beside learned followers) run the
    # analytical baselines while this group trains
    from cplx_marl.baselines.vector import make_sb3_vec_env

    return make_sb3_vec_env(cfg.group, num_envs, seed=seed, infos=infos, **kw)


def make_train_env(
    cfg: TrainConfig, run_dir: Path, vecnormalize: str | Path | None = None
) -> VecEnv:
    """Training env: ``VecMonitor`` (writing ``run_dir/monitor.csv``) and ``VecNormalize``.

    ``vecnormalize`` loads saved normalisation statistics (``--resume``).
    """
    return wrap_train_env(make_vec_env(cfg, cfg.num_envs, cfg.seed), cfg, run_dir, vecnormalize)


def wrap_train_env(
    raw: VecEnv, cfg: TrainConfig, run_dir: Path, vecnormalize: str | Path | None = None
) -> VecEnv:
    """``raw`` in ``VecMonitor`` (``run_dir/monitor.csv``) and ``VecNormalize`` (loaded from
    ``vecnormalize`` on ``--resume``): the wrappers of every training env."""
    venv = VecMonitor(raw, filename=str(Path(run_dir) / "monitor.csv"))
    if vecnormalize is not None:
        venv = VecNormalize.load(str(vecnormalize), venv)
        venv.training = True
    elif cfg.normalize_obs or cfg.normalize_reward:
        venv = VecNormalize(
            venv, norm_obs=cfg.normalize_obs, norm_reward=cfg.normalize_reward, gamma=cfg.gamma
        )
    return venv

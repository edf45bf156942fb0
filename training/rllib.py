r"""The RLlib backend of ``cplx-marl train``: multi-agent PPO on RLlib's current API stack.

:func:`train_rllib` trains the agents of a ``formation_maneuver_v0`` env with RLlib's PPO
(RLModule / Learner / EnvRunner stack) through the adapter
:class:`~cplx_marl.envs.rllib.FormationManeuverRLlibEnv`, with one shared policy or one
policy per agent group. Its config :class:`RLlibConfig` is the SB3 path's
:class:`~cplx_marl.training.config.TrainConfig` plus the RLlib-specific fields, so a TOML
file of ``cplx-marl train`` works for both backends::

    from cplx_marl.training.rllib import RLlibConfig, train_rllib

    result = train_rllib(RLlibConfig(task="track", group="leader", with_followers=True,
                                     policy_mapping="group", total_timesteps=200_000,
                                     num_env_runners=2, num_envs_per_env_runner=8))

Ray: a new local instance by default (``address="local"``); ``address`` (or ``RAY_ADDRESS``)
connects to an existing cluster, and then the project is shipped to the workers in the job's
``runtime_env`` (``py_modules``, see :func:`project_runtime_env`). If Ray is already
initialised, it is used as it is and left running.

A run writes ``{output_dir}/{task}_{group}__rllib_ppo__{seed}__{YYYYmmdd-HHMMSS}/``:
``config.toml/json`` (with ``backend = "rllib"``), ``checkpoint/`` (final; RLlib's
``save_to_path`` layout), ``best_checkpoint/`` (best deterministic evaluation),
``checkpoints/step_{steps}/``, ``progress.csv`` (one row per iteration), ``eval.csv`` and
``result.json``. :func:`load_rllib_run` loads one for ``cplx-marl evaluate``.

Ray, RLlib, torch and PettingZoo are imported inside the functions (and :class:`RLlibRun`,
a :class:`~cplx_marl.training.policies.LoadedRun`, is built on first access), so importing
this module for :class:`RLlibConfig` (the command line's parser) needs the standard library
and numpy only.
"""

from __future__ import annotations

import csv
import json
import os
import time
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np

from .rllib_config import MAPPINGS, RLlibConfig
from .rllib_runs import RLlibPolicy, _rllib_run_class, is_rllib_run, load_rllib_run
from .train_env import check_train_env

__all__ = [
    "MAPPINGS",
    "RLlibConfig",
    "RLlibPolicy",
    "RLlibResult",
    "is_rllib_run",
    "load_rllib_run",
    "train_rllib",
]


@dataclass
class RLlibResult:
    """What a finished run produced (also saved as ``result.json``)."""

    run_dir: str
    checkpoint: str
    best_checkpoint: str | None
    num_timesteps: int
    trained_timesteps: int
    iterations: int
    wall_time: float
    timesteps_per_second: float
    resumed_from: str | None
    ray_address: str


# ---------------------------------------------------------------------------- Ray
def project_runtime_env(
    cfg: RLlibConfig, build_dir: str | Path, ship: bool | None = None
) -> dict[str, Any]:
    """The job's ``runtime_env``: thread limits, the project (``ship``, default
    ``cfg.ship_project``), and ``cfg.runtime_env``.

    The project is built as a wheel from the source tree of the imported package
    (``pip wheel --no-deps``, so the ``package-dir`` mapping of ``envs/``, ``baselines/``
    and ``training/`` into ``cplx_marl`` applies) and unpacked; its ``cplx_marl`` folder is
    listed in ``py_modules``, which Ray uploads and puts on every worker's ``sys.path``.
    (A ``.whl`` in ``py_modules`` would be ``pip install``-ed with all its dependencies on
    every node.) The dependencies (numpy, scipy, gymnasium, pettingzoo, torch, ray) must
    already be on the workers' image or be listed under ``runtime_env["pip"]``.
    """
    import subprocess
    import sys
    import zipfile

    import cplx_marl

    threads = str(cfg.torch_threads)
    env: dict[str, Any] = {
        "env_vars": {
            "OMP_NUM_THREADS": threads,
            "MKL_NUM_THREADS": threads,
            "OPENBLAS_NUM_THREADS": "1",
        }
    }
    root = Path(cplx_marl.__file__).resolve().parent.parent
    if (cfg.ship_project if ship is None else ship) and (root / "pyproject.toml").is_file():
        wheels = Path(build_dir) / "wheel"
        subprocess.run(
            [
                sys.executable,
                "-m",
                "pip",
                "wheel",
                "--quiet",
                "--no-deps",
                "--no-build-isolation",
                "-w",
                str(wheels),
                str(root),
            ],
            check=True,
        )
        with zipfile.ZipFile(next(wheels.glob("cplx_marl-*.whl"))) as whl:
            whl.extractall(Path(build_dir) / "site")
        env["py_modules"] = [str(Path(build_dir) / "site" / "cplx_marl")]
    for key, value in cfg.runtime_env.items():
        env[key] = {**env.get(key, {}), **value} if key == "env_vars" else value
    return env


def connect(cfg: RLlibConfig, build_dir: str | Path) -> tuple[bool, str]:
    """Initialise Ray for ``cfg`` unless it is already; ``(started_here, address)``."""
    import ray

    if ray.is_initialized():
        return False, ray.get_runtime_context().gcs_address
    address = cfg.address or os.environ.get("RAY_ADDRESS") or "local"
    if address == "local":
        ray.init(
            address="local",
            num_cpus=cfg.num_cpus,
            include_dashboard=False,
            runtime_env=project_runtime_env(cfg, build_dir, ship=False),
            log_to_driver=bool(cfg.verbose),
        )
    else:
        ray.init(
            address=address,
            runtime_env=project_runtime_env(cfg, build_dir),
            log_to_driver=bool(cfg.verbose),
        )
    return True, ray.get_runtime_context().gcs_address


# ---------------------------------------------------------------------------- algorithm
def build_algorithm_config(cfg: RLlibConfig):
    """The ``PPOConfig`` of ``cfg`` (new API stack, multi-agent)."""
    from ray.rllib.algorithms.ppo import PPOConfig
    from ray.rllib.core.rl_module.default_model_config import DefaultModelConfig

    from cplx_marl.envs.rllib import FormationManeuverRLlibEnv, mapping_fn, policy_ids

    env_config = cfg.train_env_kwargs()
    return (
        PPOConfig()
        .environment(FormationManeuverRLlibEnv, env_config=env_config)
        .env_runners(
            num_env_runners=cfg.num_env_runners,
            num_envs_per_env_runner=cfg.envs_per_runner,
            rollout_fragment_length=cfg.n_steps,
            num_cpus_per_env_runner=1,
        )
        .learners(num_learners=cfg.num_learners)
        .multi_agent(
            policies=set(policy_ids(env_config, cfg.policy_mapping)),
            policy_mapping_fn=mapping_fn(cfg.policy_mapping),
        )
        .training(
            lr=cfg.learning_rate,
            gamma=cfg.gamma,
            num_epochs=cfg.n_epochs,
            train_batch_size_per_learner=cfg.train_batch_size,
            minibatch_size=min(cfg.batch_size, cfg.train_batch_size),
            entropy_coeff=cfg.ent_coef,
        )
        .rl_module(
            model_config=DefaultModelConfig(
                fcnet_hiddens=list(cfg.net_arch), fcnet_activation="tanh"
            )
        )
        .debugging(seed=cfg.seed, log_level="ERROR" if not cfg.verbose else "INFO")
        .reporting(metrics_num_episodes_for_smoothing=10)
    )


def _steps(result: dict[str, Any]) -> int:
    from ray.rllib.utils.metrics import ENV_RUNNER_RESULTS, NUM_ENV_STEPS_SAMPLED_LIFETIME

    return int(result.get(ENV_RUNNER_RESULTS, {}).get(NUM_ENV_STEPS_SAMPLED_LIFETIME, 0))


def _progress_row(it: int, result: dict[str, Any], wall: float) -> dict[str, Any]:
    from ray.rllib.utils.metrics import ENV_RUNNER_RESULTS, EPISODE_RETURN_MEAN

    runners = result.get(ENV_RUNNER_RESULTS, {})
    ret = runners.get(EPISODE_RETURN_MEAN, float("nan"))
    return {
        "iteration": it,
        "timesteps": _steps(result),
        "episode_return_mean": ret,
        "wall_time": round(wall, 3),
    }


def _append_csv(path: Path, row: dict[str, Any]) -> None:
    new = not path.is_file()
    with open(path, "a", newline="") as fh:
        writer = csv.DictWriter(fh, fieldnames=list(row))
        if new:
            writer.writeheader()
        writer.writerow(row)


def run_name(cfg: RLlibConfig) -> str:
    """``{task}_{group}__rllib_ppo__{seed}__{YYYYmmdd-HHMMSS}`` (or ``cfg.run_name``)."""
    return cfg.run_name or f"{cfg.label}__rllib_ppo__{cfg.seed}__{time.strftime('%Y%m%d-%H%M%S')}"


def _make_run_dir(cfg: RLlibConfig) -> Path:
    base = Path(cfg.output_dir) / run_name(cfg)
    path, k = base, 1
    while path.exists() and cfg.run_name is None:
        path, k = base.with_name(f"{base.name}-{k}"), k + 1
    path.mkdir(parents=True, exist_ok=cfg.run_name is not None)
    return path


def _save_config(cfg: RLlibConfig, run_dir: Path) -> None:
    cfg.save(run_dir)
    data = json.loads((run_dir / "config.json").read_text())
    (run_dir / "config.json").write_text(json.dumps({"backend": "rllib", **data}, indent=2) + "\n")


def train_rllib(cfg: RLlibConfig) -> RLlibResult:
    """Train as configured; return where the checkpoints went and how fast it ran."""
    import tempfile

    import ray
    import torch

    torch.set_num_threads(cfg.torch_threads)
    check_train_env(cfg)
    run_dir = _make_run_dir(cfg)
    _save_config(cfg, run_dir)
    with tempfile.TemporaryDirectory() as build_dir:
        started, address = connect(cfg, build_dir)
        try:
            return _train(cfg, run_dir, address)
        finally:
            if started:
                ray.shutdown()


def _train(cfg: RLlibConfig, run_dir: Path, address: str) -> RLlibResult:
    algo = build_algorithm_config(cfg).build_algo()
    try:
        if cfg.resume:
            algo.restore_from_path(str(Path(cfg.resume).resolve()))
        steps = start = _lifetime_steps(algo)
        t0, it = time.time(), 0
        next_ckpt = _next_multiple(steps, cfg.checkpoint_freq)
        next_eval = _next_multiple(steps, cfg.eval_freq)
        best = -np.inf
        while steps < cfg.total_timesteps:
            result = algo.train()
            it, steps = it + 1, _steps(result)
            _append_csv(run_dir / "progress.csv", _progress_row(it, result, time.time() - t0))
            if cfg.checkpoint_freq and steps >= next_ckpt:
                algo.save_to_path(str((run_dir / "checkpoints" / f"step_{steps}").resolve()))
                next_ckpt = _next_multiple(steps, cfg.checkpoint_freq)
            if cfg.eval_freq and (steps >= next_eval or steps >= cfg.total_timesteps):
                best = _evaluate_now(cfg, algo, run_dir, steps, time.time() - t0, best)
                next_eval = _next_multiple(steps, cfg.eval_freq)
        wall = time.time() - t0
        algo.save_to_path(str((run_dir / "checkpoint").resolve()))
    finally:
        algo.stop()
    best_dir = run_dir / "best_checkpoint"
    trained = steps - start
    result = RLlibResult(
        str(run_dir),
        str(run_dir / "checkpoint"),
        str(best_dir) if best_dir.is_dir() else None,
        steps,
        trained,
        it,
        wall,
        trained / wall if wall > 0 else float("nan"),
        cfg.resume,
        address,
    )
    (run_dir / "result.json").write_text(json.dumps(asdict(result), indent=2) + "\n")
    return result


def _lifetime_steps(algo) -> int:
    from ray.rllib.utils.metrics import ENV_RUNNER_RESULTS, NUM_ENV_STEPS_SAMPLED_LIFETIME

    return int(algo.metrics.peek((ENV_RUNNER_RESULTS, NUM_ENV_STEPS_SAMPLED_LIFETIME), default=0))


def _next_multiple(steps: int, every: int) -> int:
    return (steps // every + 1) * every if every else 0


def _evaluate_now(
    cfg: RLlibConfig, algo, run_dir: Path, steps: int, wall: float, best: float
) -> float:
    """Evaluate the current modules on the fixed seeds (same code as ``cplx-marl evaluate``)."""
    from .evaluate import evaluate_source

    run = _rllib_run_class()(policy=_policies_of(algo, cfg), config=cfg, path=run_dir)
    row, _ = evaluate_source(run, cfg.env_kwargs(), cfg.eval_episodes, cfg.eval_seed)
    _append_csv(
        run_dir / "eval.csv",
        {
            "timesteps": steps,
            "wall_time": round(wall, 3),
            **{k: row[k] for k in ("success_rate", "return_mean", "tracking_error_mean")},
        },
    )
    if row["return_mean"] > best:
        algo.save_to_path(str((run_dir / "best_checkpoint").resolve()))
        return row["return_mean"]
    return best


# ---------------------------------------------------------------------------- evaluation
def _policies_of(algo, cfg: RLlibConfig) -> dict[str, RLlibPolicy]:
    from cplx_marl.envs.rllib import policy_ids

    return {
        pid: RLlibPolicy(algo.get_module(pid))
        for pid in policy_ids(cfg.env_kwargs(), cfg.policy_mapping)
    }


def __getattr__(name: str):
    if name == "RLlibRun":  # a LoadedRun subclass, built when first asked for
        return _rllib_run_class()
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")

r"""Train a leader, commander or follower policy with stable-baselines3: ``main(cfg)``.

``cfg`` may also be a :class:`~cplx_marl.training.joint.JointTrainConfig` (group
``"leader+follower"``): MAPPO leaders and learned followers in one run.

Reads top to bottom like a CleanRL script, but as a function that tests call with tiny
budgets::

    from cplx_marl.training.config import TrainConfig
    from cplx_marl.training.train import main

    result = main(TrainConfig(task="passage", group="commander", total_timesteps=300_000,
                              env={"dt": 0.1, "follower_law": "ff1"}))

A run writes ``{output_dir}/{task}_{group}__{algo}__{seed}__{YYYYmmdd-HHMMSS}/``:

==========================  =========================================================
``config.toml/json``        the resolved :class:`TrainConfig`
``model.zip``               the final SB3 model (``vecnormalize.pkl``: its obs statistics)
``best_model.zip``          best on the fixed evaluation seeds (``best_vecnormalize.pkl``)
``checkpoints/``            ``model_{steps}_steps.zip`` (+ ``model_vecnormalize_...pkl``)
``monitor.csv``             every training episode (return, length, wall time)
``eval.csv``                evaluations on fixed seeds (the learning curve)
``progress.csv``, ``tb/``   SB3's logger: CSV and TensorBoard
``result.json``             timesteps, wall time, timesteps/s
==========================  =========================================================
"""

from __future__ import annotations

import json
import time
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np
from stable_baselines3 import PPO, SAC, TD3
from stable_baselines3.common.callbacks import CallbackList, CheckpointCallback
from stable_baselines3.common.logger import configure
from stable_baselines3.common.noise import NormalActionNoise
from stable_baselines3.common.utils import set_random_seed

from .algorithms import ALGORITHMS
from .callbacks import SeededEvalCallback
from .config import TrainConfig
from .envs import make_train_env
from .policies import model_vecnormalize
from .train_env import check_train_env

#: SB3 algorithm classes by ``TrainConfig.algo``.


@dataclass
class RunResult:
    """What a finished run produced (also saved as ``result.json``)."""

    run_dir: str
    model_path: str
    best_model_path: str | None
    num_timesteps: int
    trained_timesteps: int
    wall_time: float
    timesteps_per_second: float
    resumed_from: str | None


def run_name(cfg: TrainConfig) -> str:
    """``{task}_{group}__{algo}__{seed}__{YYYYmmdd-HHMMSS}`` (or ``cfg.run_name``)."""
    if cfg.run_name:
        return cfg.run_name
    return f"{cfg.label}__{cfg.algo}__{cfg.seed}__{time.strftime('%Y%m%d-%H%M%S')}"


def make_run_dir(cfg: TrainConfig) -> Path:
    """Create the run folder; a numeric suffix keeps two runs started in one second apart."""
    base = Path(cfg.output_dir) / run_name(cfg)
    path, k = base, 1
    while path.exists() and cfg.run_name is None:
        path, k = base.with_name(f"{base.name}-{k}"), k + 1
    path.mkdir(parents=True, exist_ok=cfg.run_name is not None)
    return path


def learning_rate(cfg: TrainConfig):
    """SB3's ``learning_rate``: the number, or with ``lr_schedule="linear"`` the schedule
    ``progress_remaining -> learning_rate * progress_remaining`` (1 at the start, 0 at the
    end of ``total_timesteps``)."""
    if cfg.lr_schedule == "constant":
        return cfg.learning_rate
    lr0 = cfg.learning_rate
    return lambda progress_remaining: lr0 * progress_remaining


def gain_policy_kwargs(cfg: TrainConfig, venv) -> dict:
    """``policy_kwargs`` of :class:`~cplx_marl.training.gain_policy.FF1GainPolicy`; with
    ``gain_init="ff1"`` its gains start at eq. (ff1)'s (``"feedforward"``: its velocity gain
    only) for the train env's first formation
    (alpha_1, dt, max_follower_speed / R are the same for every draw of a random family
    that sets ``follower_speed_per_size``)."""
    from cplx_marl.baselines.evaluate import complex_gain

    from .gain_policy import ff1_gains

    g0 = (0.0, 0.0)
    if cfg.gain_init in ("ff1", "feedforward"):
        inner = venv
        while not hasattr(inner, "engine") and not hasattr(inner, "engines"):
            inner = inner.venv
        eng = inner.engine if hasattr(inner, "engine") else inner.engines[0]
        rc = eng.resolved
        g0 = ff1_gains(complex_gain(rc, "ff1"), rc.dt, rc.max_follower_speed, rc.length_scale)
        if cfg.gain_init == "feedforward":  # eq. (ff1)'s velocity gain, no position gain
            g0 = (g0[0], 0.0)
    sensing = int(cfg.env.get("follower_sensing", 0) or 0)
    return {
        "net_arch": list(cfg.net_arch),
        "g0": g0,
        "log_std_init": cfg.log_std_init,
        "sensing": sensing,
        "age": bool(cfg.env.get("link_age", False)),
        "saturation": cfg.gain_saturation,
    }


def optimizer_policy_kwargs(cfg: TrainConfig) -> dict[str, Any]:
    """``policy_kwargs`` entries for the optimizer: none by default (SB3's Adam), or fused
    Adam with SB3's own defaults kept (PPO's ``eps=1e-5``, which SB3 only sets when
    ``optimizer_kwargs`` is not given)."""
    if not cfg.fused_adam:
        return {}
    kwargs: dict[str, Any] = {"fused": True}
    if cfg.algo in ("ppo", "mappo"):
        kwargs["eps"] = 1e-5
    return {"optimizer_kwargs": kwargs}


def _check_resume(cfg: TrainConfig) -> Path | None:
    """The checkpoint's ``VecNormalize`` file, after checking what a resume cannot change.

    A resumed model keeps its checkpoint's network and optimizer (SB3 rebuilds them from the
    saved ``policy_kwargs``) and observation statistics: a ``fused_adam``, ``net_arch``,
    ``log_std_init``, ``policy_arch``, ``gain_init`` or ``gain_saturation`` that disagrees
    with them, or missing statistics, would be silently ignored, so it is an error, raised
    from the checkpoint's files before a run folder or an env is made."""
    from stable_baselines3.common.save_util import load_from_zip_file

    from .config import _err

    data, _, _ = load_from_zip_file(cfg.resume, load_data=True, device="cpu")
    kw = (data or {}).get("policy_kwargs") or {}
    policy_class = getattr((data or {}).get("policy_class"), "__name__", "")
    saved: dict[str, Any] = {
        "fused_adam": bool((kw.get("optimizer_kwargs") or {}).get("fused", False)),
        "policy_arch": "ff1_gains" if policy_class == "FF1GainPolicy" else "mlp",
    }
    if "net_arch" in kw:
        saved["net_arch"] = list(kw["net_arch"])
    if "log_std_init" in kw:
        saved["log_std_init"] = float(kw["log_std_init"])
    if "g0" in kw:  # FF1GainPolicy: the gains it started from tell its gain_init
        g_v, g_p = (float(v) for v in kw["g0"])
        saved["gain_init"] = "zero" if g_v == g_p == 0 else "feedforward" if g_p == 0 else "ff1"
        saved["gain_saturation"] = kw.get("saturation")
    for name, value in saved.items():
        asked = getattr(cfg, name)
        if asked != value:
            shown = str(value).lower() if isinstance(value, bool) else value
            got = str(asked).lower() if isinstance(asked, bool) else asked
            raise _err(
                name,
                f"the checkpoint {cfg.resume!r} was trained with {name}={shown}; resume it "
                f"with the same setting (got {got})",
            )
    norm_file = model_vecnormalize(cfg.resume)
    if cfg.normalize_obs and norm_file is None:
        raise _err(
            "resume",
            f"the checkpoint {cfg.resume!r} has no VecNormalize file beside it, so the run "
            f"would restart its observation statistics under normalize_obs=true",
        )
    return norm_file


def hyperparameters(cfg: TrainConfig) -> dict[str, Any]:
    """The training hyperparameters of ``cfg`` as SB3 keyword arguments: given to a new
    model, and to SB3's ``load`` on a resume, which keeps the checkpoint's otherwise (the run
    is what its config says: a fine-tune at a lower ``learning_rate`` or ``ent_coef`` is a
    resume with those set)."""
    kw: dict[str, Any] = {"learning_rate": learning_rate(cfg), "gamma": cfg.gamma}
    if cfg.algo in ("ppo", "mappo", "es"):
        kw.update(
            n_steps=cfg.n_steps,
            batch_size=cfg.batch_size,
            n_epochs=cfg.n_epochs,
            ent_coef=cfg.ent_coef,
            gae_lambda=cfg.gae_lambda,
        )
    else:
        kw.update(
            batch_size=cfg.batch_size,
            buffer_size=cfg.buffer_size,
            learning_starts=cfg.learning_starts,
        )
    return kw


def build_model(cfg: TrainConfig, venv, run_dir: Path):
    """A new SB3 model for ``cfg`` on ``venv``."""
    common = dict(
        **hyperparameters(cfg),
        seed=cfg.seed,
        device=cfg.device,
        verbose=cfg.verbose,
        policy_kwargs={"net_arch": list(cfg.net_arch)},
    )
    extra_policy_kwargs = optimizer_policy_kwargs(cfg)
    if cfg.algo in ("ppo", "mappo", "es"):
        policy: Any = "MlpPolicy"
        if cfg.algo == "mappo":
            from .joint import is_joint, joint_policy_kwargs
            from .mappo import MAPPOPolicy, mappo_policy_kwargs

            # a joint run (leaders and followers) is the same MAPPO policy with its id block
            # = kind and slot one-hots (cplx_marl.training.joint)
            kwargs_of = joint_policy_kwargs if is_joint(cfg) else mappo_policy_kwargs
            policy, common["policy_kwargs"] = MAPPOPolicy, kwargs_of(venv, cfg.net_arch)
        elif cfg.policy_arch == "ff1_gains":
            from .gain_policy import FF1GainPolicy

            policy, common["policy_kwargs"] = FF1GainPolicy, gain_policy_kwargs(cfg, venv)
        else:
            common["policy_kwargs"]["log_std_init"] = cfg.log_std_init
        common["policy_kwargs"].update(extra_policy_kwargs)
        return PPO(policy, venv, **common)
    common["policy_kwargs"].update(extra_policy_kwargs)
    if cfg.algo == "sac":
        return SAC("MlpPolicy", venv, **common)
    n_act = venv.action_space.shape[0]
    noise = NormalActionNoise(np.zeros(n_act), 0.1 * np.ones(n_act))
    return TD3("MlpPolicy", venv, action_noise=noise, **common)


def _check_rollout(cfg: TrainConfig, venv) -> None:
    if cfg.algo in ("ppo", "mappo") and (cfg.n_steps * venv.num_envs) % cfg.batch_size:
        from .config import _err

        raise _err(
            "batch_size",
            f"must divide the PPO rollout n_steps * sub-envs = "
            f"{cfg.n_steps} * {venv.num_envs} = {cfg.n_steps * venv.num_envs}, got "
            f"{cfg.batch_size}",
        )


def main(cfg: TrainConfig) -> RunResult:
    """Train one policy as configured; return where everything went and how fast it ran."""
    import torch

    torch.set_num_threads(cfg.torch_threads)
    set_random_seed(cfg.seed)
    norm_file = _check_resume(cfg) if cfg.resume else None
    check_train_env(cfg)
    run_dir = make_run_dir(cfg)
    cfg.save(run_dir)
    from .joint import is_joint, make_joint_train_env

    make_env = make_joint_train_env if is_joint(cfg) else make_train_env
    venv = make_env(cfg, run_dir, vecnormalize=norm_file)
    _check_rollout(cfg, venv)

    if cfg.resume:
        model = ALGORITHMS[cfg.algo].load(
            cfg.resume, env=venv, device=cfg.device, **hyperparameters(cfg)
        )
    else:
        model = build_model(cfg, venv, run_dir)
    model.set_logger(
        configure(str(run_dir), ["csv", "tensorboard"] + (["stdout"] if cfg.verbose else []))
    )
    start_steps = model.num_timesteps
    remaining = max(cfg.total_timesteps - start_steps, 0)

    t0 = time.time()  # the warm start's time counts in the run's wall time
    if cfg.warm_start:
        from .warm_start import warm_start

        done = warm_start(cfg, model, venv)
        (run_dir / "warm_start.json").write_text(json.dumps(done, indent=2) + "\n")
        # the clone itself, loadable like a checkpoint (cplx-marl evaluate RUN/warm_start.zip)
        model.save(run_dir / "warm_start.zip")
        if hasattr(venv, "obs_rms"):
            venv.save(str(run_dir / "warm_start_vecnormalize.pkl"))
    callbacks = []
    if cfg.checkpoint_freq:
        callbacks.append(
            CheckpointCallback(
                max(cfg.checkpoint_freq // venv.num_envs, 1),
                str(run_dir / "checkpoints"),
                name_prefix="model",
                save_vecnormalize=True,
            )
        )
    if cfg.kickstart_timesteps:
        from .kickstart import KickstartCallback

        callbacks.append(KickstartCallback(cfg))
    evaluator = SeededEvalCallback(cfg, run_dir, t0, verbose=cfg.verbose)
    if cfg.eval_freq:
        callbacks.append(evaluator)
        if cfg.warm_start and remaining:
            # the clone before any PPO step: the first point of the learning curve
            evaluator.init_callback(model)
            evaluator.evaluate_now()
    if remaining and cfg.algo == "es":
        from .es import train_es

        evaluator.init_callback(model)
        train_es(cfg, run_dir, model, evaluator if cfg.eval_freq else None, t0)
    elif remaining:
        model.learn(
            remaining,
            callback=CallbackList(callbacks),
            progress_bar=cfg.progress_bar,
            reset_num_timesteps=False,
            tb_log_name="tb",
        )
    wall = time.time() - t0
    model.save(run_dir / "model.zip")
    if hasattr(venv, "obs_rms"):
        venv.save(str(run_dir / "vecnormalize.pkl"))
    if cfg.eval_freq and (
        not evaluator.history or evaluator.history[-1]["timesteps"] != model.num_timesteps
    ):
        evaluator.init_callback(model)
        evaluator.evaluate_now()  # the final model competes for best too
    venv.close()
    trained = model.num_timesteps - start_steps
    best = run_dir / "best_model.zip"
    result = RunResult(
        str(run_dir),
        str(run_dir / "model.zip"),
        str(best) if best.is_file() else None,
        model.num_timesteps,
        trained,
        wall,
        trained / wall if wall > 0 else float("nan"),
        cfg.resume,
    )
    (run_dir / "result.json").write_text(json.dumps(asdict(result), indent=2) + "\n")
    return result

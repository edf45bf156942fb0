r"""BenchMARL tasks of ``formation_maneuver_v0`` on the native batched TorchRL env.

BenchMARL finds an environment's tasks through a :class:`~benchmarl.environments.Task` enum
whose ``associated_class`` builds the TorchRL env. :class:`FormationManeuverTask` is that
enum for our env, as ``VmasTask`` is for VMAS: every task builds
:class:`~cplx_marl.envs.torchrl_batched.FormationTorchRLEnv` through
``make_torchrl_env(num_envs=num_envs, ...)`` with BenchMARL's ``num_envs`` (batch size
``(num_envs,)``, so BenchMARL uses it as it is, without a ``SerialEnv``), continuous actions
in [-1, 1], the env's group map, the global ``"state"`` for centralised critics (MAPPO,
MASAC, MADDPG) and ``max_steps`` episodes.

=====================  =========  =================================  ========================
task                   ``task``   who learns (groups)                the others
=====================  =========  =================================  ========================
``TRACK``              track      ``leader`` (3) and ``follower`` (3)  -
``TRACK_LEADERS``      track      ``leader`` (3)                     analytical followers
``TRACK_FOLLOWERS``    track      ``follower`` (3)                   scripted leaders (vi2)
``PASSAGE``            passage    ``leader`` (3) and ``follower`` (3)  -
``PASSAGE_LEADERS``    passage    ``leader`` (3)                     analytical followers
``PASSAGE_FOLLOWERS``  passage    ``follower`` (3)                   scripted leaders (vi2)
``PASSAGE_COMMANDER``  passage    ``commander`` (1, sets the         analytical followers
                                  maneuver's rates)
=====================  =========  =================================  ========================

(group sizes for the default scenario ``paper_2d``). A task's config is a dict of
``formation_maneuver_v0`` arguments (``scenario``, ``follower_law``, ``obs_noise``, ...)
over the variant's defaults, plus

* ``max_steps`` (int, default 100): the episode length (the env's ``max_cycles``) and
  BenchMARL's evaluation rollout length;
* ``group_map`` (``"default"``, ``"leader_follower"`` or a mapping, as
  :func:`~cplx_marl.envs.torchrl.make_torchrl_env`);
* ``batched`` (bool, default True): False builds the serial ``PettingZooWrapper`` (batch
  size ``()``), which BenchMARL stacks in a ``SerialEnv`` of ``num_envs`` copies: the
  reference path of ``cplx-marl bench --benchmarl``.

::

    from cplx_marl.envs.benchmarl import FormationManeuverTask
    task = FormationManeuverTask.TRACK_FOLLOWERS.get_task()            # the defaults
    task = FormationManeuverTask.PASSAGE_COMMANDER.get_task({"max_steps": 200})

:func:`run_experiment` trains one of MAPPO, IPPO, MASAC, MADDPG (or IDDPG, ISAC) on a task
for a few frames; the command line is ``cplx-marl benchmarl`` (:mod:`cplx_marl.studies.
benchmarl_cmd`) or, the same, ::

    python -m cplx_marl.envs.benchmarl --algorithm mappo --task track_followers --frames 6000

This module imports ``benchmarl`` (the ``[benchmarl]`` extra) at import time; nothing else in
:mod:`cplx_marl.envs` imports it, so the package works without it.
"""

from __future__ import annotations

import argparse
import copy
import json
import sys
import tempfile
import time
from collections.abc import Callable, Mapping
from typing import Any

from benchmarl.environments.common import Task, TaskClass
from benchmarl.experiment.callback import Callback
from torchrl.data import Composite
from torchrl.envs import EnvBase

from .torchrl import make_torchrl_env

__all__ = [
    "ALGORITHMS",
    "TASK_DEFAULTS",
    "FormationManeuverClass",
    "FormationManeuverTask",
    "experiment_config",
    "run_experiment",
]

#: The env arguments of every task (the user's config goes over them).
TASK_DEFAULTS: dict[str, dict[str, Any]] = {
    "TRACK": {"task": "track", "leaders": "agents", "followers": "agents"},
    "TRACK_LEADERS": {"task": "track", "leaders": "agents", "followers": "analytical"},
    "TRACK_FOLLOWERS": {"task": "track", "leaders": "scripted", "followers": "agents"},
    "PASSAGE": {"task": "passage", "leaders": "agents", "followers": "agents"},
    "PASSAGE_LEADERS": {"task": "passage", "leaders": "agents", "followers": "analytical"},
    "PASSAGE_FOLLOWERS": {"task": "passage", "leaders": "scripted", "followers": "agents"},
    "PASSAGE_COMMANDER": {
        "task": "passage",
        "leaders": "agents",
        "leader_action": "maneuver",
        "followers": "analytical",
    },
}
#: Keys of a task config that are not ``formation_maneuver_v0`` arguments.
TASK_KEYS = ("max_steps", "group_map", "batched")
DEFAULT_MAX_STEPS = 100


class FormationManeuverClass(TaskClass):
    """The BenchMARL task class of ``formation_maneuver_v0`` (module docstring)."""

    def _split(self) -> tuple[dict[str, Any], dict[str, Any]]:
        """``(task options, env kwargs)`` of the variant's defaults and the config."""
        config = {**TASK_DEFAULTS.get(self.name, {}), **copy.deepcopy(dict(self.config))}
        opts = {k: config.pop(k) for k in TASK_KEYS if k in config}
        opts.setdefault("max_steps", DEFAULT_MAX_STEPS)
        opts.setdefault("group_map", "default")
        opts.setdefault("batched", True)
        config["max_cycles"] = int(opts["max_steps"])
        return opts, config

    def get_env_fun(
        self, num_envs: int, continuous_actions: bool, seed: int | None, device
    ) -> Callable[[], EnvBase]:
        if not continuous_actions:
            raise ValueError("formation_maneuver_v0 has continuous actions only")
        opts, kwargs = self._split()
        batched = bool(opts["batched"])
        group_map = opts["group_map"]

        def make() -> EnvBase:
            return make_torchrl_env(
                group_map=group_map,
                return_state=True,
                seed=seed,
                device=device,
                num_envs=num_envs if batched else None,
                **kwargs,
            )

        return make

    def supports_continuous_actions(self) -> bool:
        return True

    def supports_discrete_actions(self) -> bool:
        return False

    def max_steps(self, env: EnvBase) -> int:
        return int(self._split()[0]["max_steps"])

    def has_render(self, env: EnvBase) -> bool:
        return False

    def group_map(self, env: EnvBase) -> dict[str, list[str]]:
        return {g: list(agents) for g, agents in env.group_map.items()}

    def _obs_spec(self, env: EnvBase) -> Composite:
        # unbatched: without the env's batch dims (VMAS tasks do the same)
        return env.full_observation_spec_unbatched.clone()

    def observation_spec(self, env: EnvBase) -> Composite:
        spec = self._obs_spec(env)
        for g in self.group_map(env):
            for key in list(spec[g].keys()):
                if key != "observation":
                    del spec[(g, key)]
        if "state" in spec.keys():
            del spec["state"]
        return spec

    def info_spec(self, env: EnvBase) -> Composite | None:
        spec = self._obs_spec(env)
        for g in self.group_map(env):
            del spec[(g, "observation")]
        if "state" in spec.keys():
            del spec["state"]
        return spec

    def state_spec(self, env: EnvBase) -> Composite | None:
        spec = self._obs_spec(env)
        return Composite({"state": spec["state"]}) if "state" in spec.keys() else None

    def action_spec(self, env: EnvBase) -> Composite:
        return env.full_action_spec_unbatched.clone()

    def action_mask_spec(self, env: EnvBase) -> Composite | None:
        return None

    @staticmethod
    def log_info(batch) -> dict[str, float]:
        """Mean ``success`` (passage) and ``collision`` rates of the collected batch."""
        out = {}
        for g in batch.keys():
            if not isinstance(g, str) or (g, "info") not in batch.keys(include_nested=True):
                continue
            info = batch.get((g, "info"))
            for key in ("success", "collision"):
                if key in info.keys():
                    out[f"collection/{g}/info/{key}"] = float(info.get(key).float().mean())
            break  # the flags are per formation: one group is enough
        return out

    @staticmethod
    def env_name() -> str:
        return "formation_maneuver"


class FormationManeuverTask(Task):
    """Tasks of ``formation_maneuver_v0``; ``get_task(config)`` over the variant's defaults."""

    TRACK = None
    TRACK_LEADERS = None
    TRACK_FOLLOWERS = None
    PASSAGE = None
    PASSAGE_LEADERS = None
    PASSAGE_FOLLOWERS = None
    PASSAGE_COMMANDER = None

    @staticmethod
    def associated_class():
        return FormationManeuverClass

    def get_task(self, config: Mapping[str, Any] | None = None) -> TaskClass:
        """The task with ``config`` over its defaults (no YAML: BenchMARL ships none)."""
        return self.associated_class()(name=self.name, config=dict(config or {}))


# ---------------------------------------------------------------------- experiments
#: ``--algorithm`` name -> BenchMARL config class name (continuous-action algorithms).
ALGORITHMS = {
    "mappo": "MappoConfig",
    "ippo": "IppoConfig",
    "masac": "MasacConfig",
    "maddpg": "MaddpgConfig",
    "isac": "IsacConfig",
    "iddpg": "IddpgConfig",
}
ON_POLICY = ("mappo", "ippo")


def algorithm_config(name: str):
    """BenchMARL's default config of algorithm ``name`` (a key of :data:`ALGORITHMS`)."""
    import benchmarl.algorithms as algos

    if name not in ALGORITHMS:
        raise ValueError(f"algorithm must be one of {', '.join(ALGORITHMS)}, got {name!r}")
    return getattr(algos, ALGORITHMS[name]).get_from_yaml()


def experiment_config(
    frames: int,
    num_envs: int = 10,
    frames_per_batch: int = 1000,
    on_policy_iters: int = 4,
    minibatch_size: int = 250,
    off_policy_steps: int = 20,
    save_folder: str | None = None,
):
    """A short BenchMARL ``ExperimentConfig``: CPU, no evaluation, render, JSON or checkpoints.

    ``num_envs`` formations per batch (on- and off-policy), ``frames_per_batch`` frames
    collected per iteration (a multiple of ``num_envs``), ``frames`` in all; on-policy
    ``on_policy_iters`` passes of minibatches of ``minibatch_size``; off-policy
    ``off_policy_steps`` optimizer steps per iteration on batches of 128.
    """
    from benchmarl.experiment import ExperimentConfig

    cfg = ExperimentConfig.get_from_yaml()
    cfg.max_n_frames = int(frames)
    cfg.on_policy_collected_frames_per_batch = int(frames_per_batch)
    cfg.off_policy_collected_frames_per_batch = int(frames_per_batch)
    cfg.on_policy_n_envs_per_worker = int(num_envs)
    cfg.off_policy_n_envs_per_worker = int(num_envs)
    cfg.on_policy_n_minibatch_iters = int(on_policy_iters)
    cfg.on_policy_minibatch_size = int(min(minibatch_size, frames_per_batch))
    cfg.off_policy_n_optimizer_steps = int(off_policy_steps)
    cfg.off_policy_train_batch_size = 128
    cfg.off_policy_memory_size = max(10 * int(frames_per_batch), 10_000)
    cfg.share_policy_params = True
    cfg.evaluation = False
    cfg.render = False
    cfg.loggers = ["csv"]
    cfg.create_json = False
    cfg.checkpoint_at_end = False
    cfg.checkpoint_interval = 0
    cfg.save_folder = save_folder or tempfile.mkdtemp(prefix="benchmarl_")
    return cfg


def _make_experiment(task: TaskClass, algorithm: str, cfg, seed: int, callbacks=()):
    from benchmarl.experiment import Experiment
    from benchmarl.models.mlp import MlpConfig

    return Experiment(
        task=task,
        algorithm_config=algorithm_config(algorithm),
        model_config=MlpConfig.get_from_yaml(),
        critic_model_config=MlpConfig.get_from_yaml(),
        seed=seed,
        config=cfg,
        callbacks=list(callbacks),
    )


class RewardsCallback(Callback):
    """Records each collected batch's mean step reward per group (``history``)."""

    def __init__(self) -> None:
        super().__init__()
        self.history: list[dict[str, float]] = []

    def on_batch_collected(self, batch) -> None:
        self.history.append(
            {g: float(batch.get(("next", g, "reward")).mean()) for g in self.experiment.group_map}
        )


def run_experiment(
    algorithm: str = "mappo",
    task: str = "track_followers",
    frames: int = 6000,
    num_envs: int = 10,
    frames_per_batch: int = 1000,
    seed: int = 0,
    task_config: Mapping[str, Any] | None = None,
    save_folder: str | None = None,
    **config: Any,
) -> dict[str, Any]:
    """Train ``algorithm`` on ``task`` for ``frames`` frames; returns a summary.

    Parameters
    ----------
    algorithm : str
        A key of :data:`ALGORITHMS` (``mappo``, ``ippo``, ``masac``, ``maddpg``, ...).
    task : str
        A :class:`FormationManeuverTask` name, any case (``track_followers``).
    frames, num_envs, frames_per_batch, save_folder, **config
        :func:`experiment_config` arguments.
    task_config : mapping, optional
        The task's config (env arguments, ``max_steps``, ``group_map``, ``batched``).

    Returns
    -------
    dict
        ``algorithm``, ``task``, ``groups``, ``frames``, ``iterations``, ``wall_s``,
        ``mean_reward`` (per iteration and group: the mean step reward of the batch) and
        ``folder`` (BenchMARL's CSV logs).
    """
    import torch

    torch.set_num_threads(1)
    try:
        member = FormationManeuverTask[task.upper()]
    except KeyError:
        raise ValueError(
            f"task must be one of "
            f"{', '.join(t.name.lower() for t in FormationManeuverTask)}, "
            f"got {task!r}"
        ) from None
    if algorithm not in ALGORITHMS:
        raise ValueError(f"algorithm must be one of {', '.join(ALGORITHMS)}, got {algorithm!r}")
    cfg = experiment_config(frames, num_envs, frames_per_batch, save_folder=save_folder, **config)
    rewards = RewardsCallback()
    t0 = time.perf_counter()
    experiment = _make_experiment(member.get_task(task_config), algorithm, cfg, seed, [rewards])
    experiment.run()
    wall = time.perf_counter() - t0
    return {
        "algorithm": algorithm,
        "task": member.name.lower(),
        "groups": {g: len(a) for g, a in experiment.group_map.items()},
        "frames": int(experiment.total_frames),
        "iterations": int(experiment.n_iters_performed),
        "wall_s": round(wall, 2),
        "mean_reward": rewards.history,
        "folder": str(experiment.folder_name),
    }


def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(
        prog="python -m cplx_marl.envs.benchmarl",
        description="Train a BenchMARL algorithm on a formation_maneuver_v0 task (batched "
        "TorchRL env, CPU, one torch thread).",
    )
    ap.add_argument("--algorithm", default="mappo", choices=list(ALGORITHMS))
    ap.add_argument(
        "--task", default="track_followers", choices=[t.name.lower() for t in FormationManeuverTask]
    )
    ap.add_argument("--frames", type=int, default=6000, help="frames (formation steps) in all")
    ap.add_argument("--num-envs", type=int, default=10, help="formations per batch")
    ap.add_argument(
        "--frames-per-batch", type=int, default=1000, help="frames collected per iteration"
    )
    ap.add_argument("--max-steps", type=int, default=DEFAULT_MAX_STEPS, help="episode length")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument(
        "--out", default=None, help="BenchMARL's output folder (default: a temp folder)"
    )
    return ap


def run_from_args(args: argparse.Namespace) -> int:
    """Run the experiment of parsed :func:`build_parser` arguments and print its summary
    as JSON (the first and last mean reward instead of the whole history)."""
    res = run_experiment(
        args.algorithm,
        args.task,
        args.frames,
        args.num_envs,
        args.frames_per_batch,
        args.seed,
        task_config={"max_steps": args.max_steps},
        save_folder=args.out,
    )
    hist = res.pop("mean_reward")
    res["mean_reward_first"], res["mean_reward_last"] = (
        (hist[0], hist[-1]) if hist else (None, None)
    )
    print(json.dumps(res, indent=2))
    return 0


def main(argv: list[str] | None = None) -> int:
    return run_from_args(build_parser().parse_args(argv))


if __name__ == "__main__":
    sys.exit(main())

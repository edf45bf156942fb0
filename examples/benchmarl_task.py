"""A short BenchMARL MAPPO run on ``formation_maneuver_v0`` with BenchMARL's own API.

The task family lives in :mod:`cplx_marl.envs.benchmarl`: ``FormationManeuverTask`` (``TRACK``,
``TRACK_LEADERS``, ``TRACK_FOLLOWERS``, ``PASSAGE``, ``PASSAGE_LEADERS``,
``PASSAGE_FOLLOWERS``, ``PASSAGE_COMMANDER``) builds the native batched TorchRL env with
BenchMARL's ``num_envs``. This file wires one task into a BenchMARL ``Experiment`` by hand,
as a starting point for other algorithms, models or configs; for a ready-made command see
``python -m cplx_marl.envs.benchmarl --help``.

Needs the ``[benchmarl]`` extra::

    pip install -c constraints/torch-cpu.txt -e ".[rl,benchmarl]"
    python examples/benchmarl_task.py --frames 6000
"""

from __future__ import annotations

import argparse
import tempfile


def main(frames: int = 6000, seed: int = 0) -> dict:
    """MAPPO on ``TRACK_FOLLOWERS`` (scripted leaders, 3 follower agents); returns a summary."""
    import torch
    from benchmarl.algorithms import MappoConfig
    from benchmarl.experiment import Experiment, ExperimentConfig
    from benchmarl.models.mlp import MlpConfig

    from cplx_marl.envs.benchmarl import FormationManeuverTask

    torch.set_num_threads(1)
    task = FormationManeuverTask.TRACK_FOLLOWERS.get_task({"max_steps": 100})
    cfg = ExperimentConfig.get_from_yaml()
    cfg.max_n_frames = frames
    cfg.on_policy_collected_frames_per_batch = 1000
    cfg.on_policy_n_envs_per_worker = 10  # the batched env's num_envs (batch size (10,))
    cfg.on_policy_n_minibatch_iters = 4
    cfg.on_policy_minibatch_size = 250
    cfg.evaluation = False
    cfg.render = False
    cfg.loggers = ["csv"]
    cfg.create_json = False
    cfg.save_folder = tempfile.mkdtemp(prefix="benchmarl_")
    experiment = Experiment(
        task=task,
        algorithm_config=MappoConfig.get_from_yaml(),
        model_config=MlpConfig.get_from_yaml(),
        critic_model_config=MlpConfig.get_from_yaml(),
        seed=seed,
        config=cfg,
    )
    experiment.run()
    return {
        "groups": experiment.group_map,
        "frames": experiment.total_frames,
        "folder": str(experiment.folder_name),
    }


if __name__ == "__main__":
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, default=6000, help="env steps to train for")
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args()
    print(main(args.frames, args.seed))

r"""Training callbacks: evaluation on fixed seeds that keeps the best model.

:class:`SeededEvalCallback` plays the role of SB3's ``EvalCallback`` but evaluates through
:func:`cplx_marl.training.evaluate.run_episodes` (the same loop and metrics as
``cplx-marl evaluate``) on the *same* seeds every time, so evaluations are comparable and the
best model is chosen on success rate, then collisions, then return.
"""

from __future__ import annotations

import copy
import csv
import time
from pathlib import Path

from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.vec_env import VecNormalize

from .config import TrainConfig
from .evaluate import evaluate_source
from .policies import LoadedRun, TrainedPolicy

#: Columns of ``eval.csv`` (the learning curve on fixed seeds).
EVAL_FIELDS = (
    "timesteps",
    "wall_time",
    "success_rate",
    "return_mean",
    "collisions",
    "collision_episodes",
    "tracking_error_mean",
    "time_to_goal",
)


class SeededEvalCallback(BaseCallback):
    """Every ``cfg.eval_freq`` timesteps: evaluate, log ``eval/*``, save the best model.

    Writes ``eval.csv`` and, when the score improves, ``best_model.zip`` with
    ``best_vecnormalize.pkl`` in ``run_dir``.
    """

    def __init__(
        self, cfg: TrainConfig, run_dir: Path, start_time: float | None = None, verbose: int = 0
    ) -> None:
        super().__init__(verbose)
        self.cfg, self.run_dir = cfg, Path(run_dir)
        self.start = time.time() if start_time is None else start_time
        self.best_score: tuple | None = None
        self.last_eval = -1
        self.history: list[dict] = []

    def _on_training_start(self) -> None:
        self.last_eval = self.num_timesteps

    def _score(self, row: dict) -> tuple:
        if self.cfg.task == "passage":
            return (row["success_rate"], -row["collision_episodes"], row["return_mean"])
        return (-row["collision_episodes"], row["return_mean"])

    def evaluate_now(self) -> dict:
        """Evaluate the current deterministic policy; returns the summary row."""
        venv = self.model.get_env()
        norm = venv if isinstance(venv, VecNormalize) else None
        rms = copy.deepcopy(norm.obs_rms) if norm is not None and norm.norm_obs else None
        policy = TrainedPolicy(
            self.model, rms, norm.clip_obs if norm else 10.0, norm.epsilon if norm else 1e-8
        )
        run = LoadedRun(policy, self.cfg, self.run_dir)
        row, _ = evaluate_source(
            run, self.cfg.env_kwargs(), self.cfg.eval_episodes, self.cfg.eval_seed
        )
        row = {"timesteps": self.num_timesteps, "wall_time": time.time() - self.start, **row}
        self.history.append(row)
        path = self.run_dir / "eval.csv"
        new = not path.exists()
        with open(path, "a", newline="") as fh:
            if new:
                csv.writer(fh).writerow(EVAL_FIELDS)
            csv.writer(fh).writerow([row[k] for k in EVAL_FIELDS])
        for k in EVAL_FIELDS[2:]:
            self.logger.record(f"eval/{k}", row[k])
        score = self._score(row)
        if self.best_score is None or score > self.best_score:
            self.best_score = score
            self.model.save(self.run_dir / "best_model.zip")
            if norm is not None:
                norm.save(str(self.run_dir / "best_vecnormalize.pkl"))
        if self.verbose:
            print(
                f"eval @ {self.num_timesteps}: success {row['success_rate']:.2f}, return "
                f"{row['return_mean']:.2f}, collisions {row['collisions']:.2f}"
            )
        return row

    def _on_step(self) -> bool:
        if self.cfg.eval_freq and self.num_timesteps - self.last_eval >= self.cfg.eval_freq:
            self.last_eval = self.num_timesteps
            self.evaluate_now()
        return True

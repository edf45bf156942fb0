r"""Kickstarting: the scripted leaders stay a teacher during PPO, with a weight that decays.

A warm start (:mod:`cplx_marl.training.warm_start`) hands PPO a clone of the scripted
leaders, and PPO may then walk away from it: in the 3-D passage a clone that passes in 85 %
of the episodes is at 0 % after the first million timesteps (docs/warm-start.md). The
standard remedy is to keep the teacher in the loss while the student's own returns take
over: kickstarting (a distillation term on the student's own trajectories, its weight
annealed to 0) and DAPG (a behaviour-cloning term with a decaying weight).

:class:`KickstartCallback` does this as an auxiliary phase after every PPO update, the way
phasic policy gradient keeps its auxiliary losses out of PPO's own update (so SB3's
``PPO.train`` runs unchanged, and the PPO ratio of the next update starts at 1):

1. during the rollout, every observation the learner reaches is labelled with the scripted
   leader's action there (read from the raw, unnormalised observation; the scripted law is
   a feedback law on the plan, so each state has a label) -- DAgger's labelling, on the
   learner's current states;
2. after PPO's update on that rollout, ``kickstart_epochs`` passes over it fit the actor's
   mean action to the labels (mean squared error) with its own Adam, whose step size is
   PPO's learning rate times ``1 - t / kickstart_timesteps``: the teacher's pull falls
   linearly to 0 at ``kickstart_timesteps`` and the phase stops there.

The critic and the log standard deviation are not touched: the mean action is the only
thing the term reads. The actor still reads only the local observation.
"""

from __future__ import annotations

import numpy as np
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.vec_env import VecMonitor, VecNormalize, unwrap_vec_normalize

from .warm_start import scripted_actions, scripted_leaders


def _raw_layer(venv):
    """The training env under its ``VecNormalize`` and ``VecMonitor`` layers."""
    while isinstance(venv, VecNormalize | VecMonitor):
        venv = venv.venv
    return venv


class KickstartCallback(BaseCallback):
    """The teacher phase after every PPO update (module docstring); ``cfg`` is the run's
    :class:`~cplx_marl.training.config.TrainConfig`."""

    def __init__(self, cfg, verbose: int = 0) -> None:
        super().__init__(verbose)
        self.until = int(cfg.kickstart_timesteps)
        self.epochs = int(cfg.kickstart_epochs)
        self.batch_size = int(cfg.batch_size)
        self.seed = int(cfg.seed)
        self.plan_speed = cfg.teacher_plan_speed
        self.phases = 0
        self._labels: np.ndarray | None = None
        self._last: tuple[np.ndarray, np.ndarray] | None = None

    def _init_callback(self) -> None:
        import torch as th

        # the raw observation the teacher reads: VecNormalize keeps it; without that layer
        # the policy's own observation is the raw one
        self._vn = unwrap_vec_normalize(self.training_env)
        self.leaders, self.k, self.local_dim = scripted_leaders(
            _raw_layer(self.training_env), self.plan_speed
        )
        n = self.training_env.num_envs
        self._rows = [np.arange(i, n, self.k) for i in range(self.k)]
        self.optimizer = th.optim.Adam(self.model.policy.parameters(), lr=1.0)
        self.gen = th.Generator().manual_seed(self.seed)

    def _active(self) -> bool:
        return self.num_timesteps < self.until

    def _label(self, raw: np.ndarray) -> np.ndarray:
        return scripted_actions(self.leaders, self._rows, self.local_dim, raw)

    def _on_rollout_start(self) -> None:
        if self._last is not None:
            self._phase(*self._last)
            self._last = None
        if self._active():
            buf = self.model.rollout_buffer
            self._labels = np.empty(
                (buf.buffer_size, buf.n_envs, self.model.action_space.shape[0]), np.float32
            )
            raw = self.model._last_obs if self._vn is None else self._vn.get_original_obs()
            self._labels[0] = self._label(raw)

    def _on_step(self) -> bool:
        # called after env.step and before the rollout buffer stores step t's observation,
        # so the raw observation now is row t + 1's
        t = self.locals["n_steps"] + 1
        if self._labels is not None and t < len(self._labels):
            raw = self.locals["new_obs"] if self._vn is None else self._vn.get_original_obs()
            self._labels[t] = self._label(raw)
        return True

    def _on_rollout_end(self) -> None:
        if self._labels is None:
            return
        buf = self.model.rollout_buffer
        size = buf.observations.shape[-1]
        # the observations as the policy saw them (normalised at collection time)
        rows = buf.buffer_size * buf.n_envs
        self._last = (buf.observations.reshape(rows, size).copy(), self._labels.reshape(rows, -1))
        self._labels = None

    def _phase(self, obs: np.ndarray, labels: np.ndarray) -> None:
        """The teacher's fit on the last rollout, after PPO's update on it."""
        import torch as th

        frac = max(1.0 - self.num_timesteps / self.until, 0.0)
        lr = float(self.model.lr_schedule(self.model._current_progress_remaining)) * frac
        if lr <= 0.0:
            return
        for group in self.optimizer.param_groups:
            group["lr"] = lr
        policy = self.model.policy
        policy.set_training_mode(True)
        x = th.as_tensor(obs, dtype=th.float32)
        a = th.as_tensor(labels, dtype=th.float32)
        total, count = 0.0, 0
        for _ in range(self.epochs):
            perm = th.randperm(len(x), generator=self.gen)
            for j in range(0, len(x), self.batch_size):
                idx = perm[j : j + self.batch_size]
                mean = policy.get_distribution(x[idx]).distribution.mean
                loss = ((mean - a[idx]) ** 2).mean()
                self.optimizer.zero_grad()
                loss.backward()
                self.optimizer.step()
                total, count = total + loss.item(), count + 1
        policy.set_training_mode(False)
        self.phases += 1
        self.logger.record("kickstart/actor_mse", total / count)
        self.logger.record("kickstart/lr", lr)

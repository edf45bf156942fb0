"""Kickstarting: the scripted leaders as a teacher during PPO, with a pull decaying to 0.

The labels must be the scripted action on the very observation each rollout row holds (an
off-by-one would teach the wrong state), the phase must pull the actor to the teacher and
stop at ``kickstart_timesteps``, and bad options are errors naming them.
"""

from __future__ import annotations

import numpy as np
import pytest

pytest.importorskip("stable_baselines3")
torch = pytest.importorskip("torch")


from cplx_marl.training.config import TrainConfigError  # noqa: E402
from cplx_marl.training.envs import make_train_env  # noqa: E402
from cplx_marl.training.kickstart import KickstartCallback  # noqa: E402
from cplx_marl.training.train import build_model  # noqa: E402

torch.set_num_threads(1)

#: The shortest warm start (one step, one round): the teacher, with almost no clone.
TEACHER_ONLY = dict(
    warm_start="scripted", warm_start_steps=1, warm_start_rounds=1, warm_start_epochs=1
)


class _Recorder(KickstartCallback):
    """Keeps each rollout's observations and labels as the phase receives them."""

    def _phase(self, obs, labels):
        self.seen = (obs, labels)
        super()._phase(obs, labels)


@pytest.mark.parametrize("normalize_reward", [True, False])  # with and without VecNormalize
def test_each_rollout_row_is_labelled_with_the_scripted_action_on_it(
    tmp_path, tiny_mappo, normalize_reward
):
    cfg = tiny_mappo(
        normalize_obs=False,  # the buffer then holds the raw observations the teacher reads
        normalize_reward=normalize_reward,
        **TEACHER_ONLY,
        kickstart_timesteps=10**6,
        eval_freq=0,
    )
    venv = make_train_env(cfg, tmp_path)
    model = build_model(cfg, venv, tmp_path)
    cb = _Recorder(cfg)
    model.learn(2 * cfg.n_steps * venv.num_envs, callback=cb)  # the phase runs after rollout 1
    obs, labels = cb.seen
    steps = obs.reshape(cfg.n_steps, venv.num_envs, -1)
    expected = np.concatenate([cb._label(o) for o in steps])
    assert labels.shape == (cfg.n_steps * venv.num_envs, venv.action_space.shape[0])
    assert np.array_equal(labels, expected)
    assert np.abs(labels).max() > 0  # the scripted leaders move


class _Measured(KickstartCallback):
    """Records each phase's step size and the actor's distance to the labels before and
    after it."""

    def _init_callback(self):
        super()._init_callback()
        self.lrs, self.before, self.after = [], [], []

    def _mse(self, obs, labels) -> float:
        policy = self.model.policy
        with torch.no_grad():
            mean = policy.get_distribution(torch.as_tensor(obs)).distribution.mean
        return float(((mean - torch.as_tensor(labels)) ** 2).mean())

    def _phase(self, obs, labels):
        before = self._mse(obs, labels)
        phases = self.phases
        super()._phase(obs, labels)
        if self.phases > phases:
            self.before.append(before)
            self.after.append(self._mse(obs, labels))
            self.lrs.append(self.optimizer.param_groups[0]["lr"])


def _taught(tmp_path, tiny_mappo, kickstart_timesteps: int) -> _Measured:
    cfg = tiny_mappo(
        num_envs=4,
        net_arch=[32, 32],
        **TEACHER_ONLY,
        kickstart_timesteps=kickstart_timesteps,
        kickstart_epochs=20,
        eval_freq=0,
        env={"dt": 0.1, "max_cycles": 150, "reward_sharing": "team"},
    )
    venv = make_train_env(cfg, tmp_path)
    model = build_model(cfg, venv, tmp_path)
    cb = _Measured(cfg)
    per_rollout = cfg.n_steps * venv.num_envs
    model.learn(4 * per_rollout, callback=cb)
    cb.per_rollout = per_rollout
    return cb


@pytest.mark.slow
def test_the_teacher_phase_pulls_the_actor_with_a_linearly_falling_step(tmp_path, tiny_mappo):
    cb = _taught(tmp_path, tiny_mappo, 4 * 768)
    assert cb.per_rollout == 768
    # phases after rollouts 1, 2, 3 (the last rollout's would come after training ends)
    lr0 = cb.model.learning_rate
    assert cb.lrs == pytest.approx([lr0 * 0.75, lr0 * 0.5, lr0 * 0.25])
    for before, after in zip(cb.before, cb.after, strict=True):
        assert after < 0.7 * before, (cb.before, cb.after)


def test_the_teacher_phase_stops_at_kickstart_timesteps(tmp_path, tiny_mappo):
    cb = _taught(tmp_path, tiny_mappo, 2 * 768)
    assert cb.lrs == pytest.approx([cb.model.learning_rate * 0.5])  # after rollout 1 only


@pytest.mark.parametrize(
    "kw, name",
    [
        ({"kickstart_timesteps": 1000}, "kickstart_timesteps"),  # no warm start: no teacher
        ({"warm_start": "scripted", "kickstart_timesteps": -1}, "kickstart_timesteps"),
        ({"warm_start": "scripted", "kickstart_epochs": 0}, "kickstart_epochs"),
    ],
)
def test_bad_kickstart_options_are_errors_naming_them(tiny_mappo, kw, name):
    with pytest.raises(TrainConfigError, match=name):
        tiny_mappo(**kw)


@pytest.mark.parametrize("env_version", [0, 1])
def test_kickstart_serves_ippo_on_v0_and_v1(tmp_path, tiny_mappo, env_version):
    """algo 'ppo' (one shared actor and critic on the local observation) takes it too: its
    training env has no critic-state layer, and the phase runs and is logged."""
    from cplx_marl.training.train import main

    cfg = tiny_mappo(
        algo="ppo",
        env_version=env_version,
        run_name=f"k{env_version}",
        total_timesteps=768,
        eval_freq=0,
        env={"dt": 0.1, "max_cycles": 20},  # v0 has no team reward
        warm_start="scripted",
        warm_start_steps=5,
        warm_start_rounds=1,
        kickstart_timesteps=10**6,
    )
    main(cfg)
    text = (tmp_path / f"k{env_version}" / "progress.csv").read_text().splitlines()
    col = text[0].split(",").index("kickstart/lr")
    assert any(line.split(",")[col] for line in text[1:])

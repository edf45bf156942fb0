"""``--resume``: a resumed run trains with its own config's hyperparameters, and an option
that cannot change on a resume (the network, its initialisation, the optimizer) is an error
that names it, raised before the run folder exists.

SB3's ``load`` keeps the checkpoint's ``learning_rate``, ``ent_coef``, ``n_steps`` ... unless
they are handed to it; a fine-tune at a lower learning rate used to run at the old one while
its ``config.json`` said otherwise.
"""

from __future__ import annotations

import pytest

pytest.importorskip("stable_baselines3")
torch = pytest.importorskip("torch")

from stable_baselines3 import PPO  # noqa: E402

from cplx_marl.training.config import TrainConfig, TrainConfigError  # noqa: E402
from cplx_marl.training.train import main  # noqa: E402

torch.set_num_threads(1)


def config(tmp_path, **kw) -> TrainConfig:
    base = dict(
        task="passage",
        group="commander",
        algo="ppo",
        total_timesteps=128,
        num_envs=2,
        n_steps=32,
        batch_size=32,
        n_epochs=1,
        eval_freq=0,
        checkpoint_freq=0,
        progress_bar=False,
        output_dir=str(tmp_path),
        net_arch=[8],
        env={"dt": 0.1, "max_cycles": 10},
    )
    base.update(kw)
    return TrainConfig(**base)


@pytest.fixture
def first(tmp_path):
    main(config(tmp_path, run_name="first", learning_rate=3e-4, ent_coef=0.0))
    return str(tmp_path / "first" / "model.zip")


def test_a_resume_trains_with_its_own_hyperparameters(tmp_path, first):
    changed = dict(
        learning_rate=1e-5,
        ent_coef=0.05,
        n_steps=16,
        batch_size=16,
        n_epochs=3,
        gamma=0.9,
        gae_lambda=0.8,
    )
    main(config(tmp_path, run_name="second", total_timesteps=256, resume=first, **changed))
    model = PPO.load(tmp_path / "second" / "model.zip")
    for name, value in changed.items():
        assert getattr(model, name) == pytest.approx(value), name
    assert model.lr_schedule(1.0) == pytest.approx(1e-5)
    assert model.policy.optimizer.param_groups[0]["lr"] == pytest.approx(1e-5)
    assert model.rollout_buffer.buffer_size == 16


@pytest.mark.parametrize(
    ("option", "value"),
    [("net_arch", [16]), ("log_std_init", -1.0), ("fused_adam", True)],
)
def test_an_option_the_checkpoint_fixes_is_refused_by_name(tmp_path, first, option, value):
    refused = rf"^TrainConfig\.{option}: the checkpoint .* was trained with"
    with pytest.raises(TrainConfigError, match=refused):
        main(config(tmp_path, run_name="refused", resume=first, **{option: value}))
    assert not (tmp_path / "refused").exists()


def test_a_checkpoint_without_its_observation_statistics_is_refused(tmp_path, first):
    (tmp_path / "first" / "vecnormalize.pkl").unlink()
    with pytest.raises(TrainConfigError, match=r"^TrainConfig\.resume: .*no VecNormalize file"):
        main(config(tmp_path, run_name="refused", resume=first))
    assert not (tmp_path / "refused").exists()


def test_the_gain_policy_keeps_its_architecture_and_start_across_a_resume(tmp_path):
    gains = dict(
        task="track",
        group="follower",
        total_timesteps=32,
        num_envs=1,
        n_steps=32,
        batch_size=32,
        env={"dt": 0.05, "observation_layout": "general", "max_readers": 8, "max_cycles": 10},
        policy_arch="ff1_gains",
        gain_init="ff1",
        normalize_obs=False,
    )
    main(config(tmp_path, run_name="gains", **gains))
    ckpt = str(tmp_path / "gains" / "model.zip")
    main(config(tmp_path, run_name="again", resume=ckpt, **{**gains, "total_timesteps": 64}))
    with pytest.raises(TrainConfigError, match=r"^TrainConfig\.gain_init: .*gain_init=ff1"):
        main(config(tmp_path, run_name="zero", resume=ckpt, **{**gains, "gain_init": "zero"}))
    mlp = {**gains, "policy_arch": "mlp", "gain_init": "zero"}
    with pytest.raises(TrainConfigError, match=r"^TrainConfig\.policy_arch: .*ff1_gains"):
        main(config(tmp_path, run_name="mlp", resume=ckpt, **mlp))

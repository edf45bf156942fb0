"""``fused_adam``: SB3's Adam with ``fused=True``, range-checked, kept across a resume.

The optimizer the model really builds is checked (not only the config), a resume that
disagrees with its checkpoint is an error naming the option, and two fused runs of one
seed give the same parameters (determinism is what the studies rely on).
"""

from __future__ import annotations

import pytest

pytest.importorskip("stable_baselines3")
torch = pytest.importorskip("torch")

from stable_baselines3 import PPO  # noqa: E402

from cplx_marl.training.config import TrainConfig, TrainConfigError  # noqa: E402
from cplx_marl.training.train import main, optimizer_policy_kwargs  # noqa: E402

torch.set_num_threads(1)


def _adam_groups(path):
    return PPO.load(path, device="cpu").policy.optimizer.param_groups


def test_default_is_sb3s_own_adam():
    assert optimizer_policy_kwargs(TrainConfig()) == {}


def test_fused_keeps_sb3s_ppo_epsilon():
    got = optimizer_policy_kwargs(TrainConfig(algo="mappo", group="leader", fused_adam=True))
    assert got == {"optimizer_kwargs": {"fused": True, "eps": 1e-5}}


@pytest.mark.parametrize("value", [1, "yes", None])
def test_fused_adam_must_be_a_bool(value):
    with pytest.raises(TrainConfigError, match="fused_adam"):
        TrainConfig(fused_adam=value)


def test_fused_adam_with_es_is_an_error_naming_it():
    with pytest.raises(TrainConfigError, match="fused_adam.*'es'"):
        TrainConfig(
            task="track",
            group="follower",
            algo="es",
            policy_arch="ff1_gains",
            normalize_obs=False,
            env={"observation_layout": "general"},
            fused_adam=True,
        )


@pytest.mark.slow
def test_fused_run_builds_a_fused_optimizer_and_is_deterministic(tmp_path, tiny_mappo):
    main(tiny_mappo(run_name="a", fused_adam=True, eval_freq=0))
    main(tiny_mappo(run_name="b", fused_adam=True, eval_freq=0))
    groups = _adam_groups(tmp_path / "a" / "model.zip")
    assert all(g["fused"] and g["eps"] == 1e-5 for g in groups)
    pa = PPO.load(tmp_path / "a" / "model.zip", device="cpu").policy.state_dict()
    pb = PPO.load(tmp_path / "b" / "model.zip", device="cpu").policy.state_dict()
    assert all(torch.equal(pa[k], pb[k]) for k in pa)
    # a resume continues with the checkpoint's fused optimizer ...
    main(
        tiny_mappo(
            run_name="c",
            eval_freq=0,
            fused_adam=True,
            total_timesteps=768,
            resume=str(tmp_path / "a" / "model.zip"),
        )
    )
    assert all(g["fused"] for g in _adam_groups(tmp_path / "c" / "model.zip"))
    # ... and the other setting would be silently ignored: an error naming the option
    with pytest.raises(TrainConfigError, match="fused_adam.*fused_adam=true"):
        main(
            tiny_mappo(
                run_name="d",
                eval_freq=0,
                total_timesteps=768,
                resume=str(tmp_path / "a" / "model.zip"),
            )
        )

"""Training wiring for the training studies: tiny runs per algorithm, resume, evaluation, errors.

Budgets are a few hundred timesteps on short episodes (``max_cycles``), one torch thread.
"""

from __future__ import annotations

import json
import re

import numpy as np
import pytest

pytest.importorskip("stable_baselines3")
torch = pytest.importorskip("torch")

from cplx_marl.training.config import TrainConfig, TrainConfigError  # noqa: E402
from cplx_marl.training.evaluate import evaluate_many, evaluate_source, to_markdown  # noqa: E402
from cplx_marl.training.policies import load_run  # noqa: E402
from cplx_marl.training.train import main  # noqa: E402

torch.set_num_threads(1)

SHORT = {"dt": 0.1, "max_cycles": 20}


def tiny(tmp_path, **kw) -> TrainConfig:
    """A config that trains in about a second."""
    base = dict(
        task="passage",
        group="commander",
        total_timesteps=256,
        num_envs=2,
        n_steps=64,
        batch_size=64,
        n_epochs=2,
        learning_starts=64,
        buffer_size=1000,
        eval_freq=128,
        eval_episodes=1,
        checkpoint_freq=128,
        progress_bar=False,
        output_dir=str(tmp_path),
        net_arch=[16],
        env=dict(SHORT),
    )
    base.update(kw)
    return TrainConfig(**base)


@pytest.mark.slow
@pytest.mark.parametrize("algo", ["ppo", "sac", "td3"])
def test_tiny_run_saves_a_model_that_loads_and_predicts(tmp_path, algo):
    result = main(tiny(tmp_path, algo=algo))
    run_dir = tmp_path / result.run_dir.split("/")[-1]
    assert run_dir.name.startswith(f"passage_commander__{algo}__0__")
    for name in (
        "model.zip",
        "best_model.zip",
        "vecnormalize.pkl",
        "config.toml",
        "config.json",
        "monitor.csv",
        "eval.csv",
        "result.json",
    ):
        assert (run_dir / name).is_file(), name
    assert list((run_dir / "checkpoints").glob("model_*_steps.zip"))
    assert result.num_timesteps >= 256
    run = load_run(run_dir, best=False)
    obs = np.zeros(run.policy.model.observation_space.shape, np.float32)
    action, _ = run.policy.predict(obs)
    assert action.shape == run.policy.model.action_space.shape
    assert np.all(np.abs(action) <= 1.0)
    assert TrainConfig.from_toml(run_dir / "config.toml") == run.config


@pytest.mark.slow
def test_resume_continues_the_step_count(tmp_path):
    first = main(tiny(tmp_path, total_timesteps=128, eval_freq=0))
    ckpt = sorted((tmp_path / first.run_dir.split("/")[-1] / "checkpoints").glob("*.zip"))[-1]
    steps = int(ckpt.stem.split("_")[1])
    second = main(
        tiny(tmp_path, total_timesteps=384, eval_freq=0, resume=str(ckpt), run_name="resumed")
    )
    assert second.resumed_from == str(ckpt)
    assert second.num_timesteps >= 384
    assert second.trained_timesteps == second.num_timesteps - steps
    assert second.trained_timesteps < 384


def test_a_checkpoint_loads_from_its_run_with_its_own_observation_statistics(tmp_path):
    import pickle

    result = main(tiny(tmp_path, algo="ppo", total_timesteps=384, eval_freq=0))
    run_dir = tmp_path / result.run_dir.split("/")[-1]
    ckpt = sorted((run_dir / "checkpoints").glob("model_*_steps.zip"))[0]
    steps = ckpt.stem.split("_")[1]
    run = load_run(ckpt)
    assert run.path == ckpt and run.config == load_run(run_dir).config
    with open(run_dir / "checkpoints" / f"model_vecnormalize_{steps}_steps.pkl", "rb") as fh:
        own = pickle.load(fh).obs_rms.mean
    with open(run_dir / "vecnormalize.pkl", "rb") as fh:
        final = pickle.load(fh).obs_rms.mean
    np.testing.assert_array_equal(run.policy.obs_rms.mean, own)
    assert not np.array_equal(own, final)
    from cplx_marl.studies.cli import main as cli

    assert cli(["evaluate", str(ckpt), "--episodes", "1"]) == 0


def test_baseline_evaluation_repeats_on_the_same_seeds():
    env = {
        "task": "passage",
        "leaders": "agents",
        "leader_action": "maneuver",
        "followers": "analytical",
        **SHORT,
    }
    a, eps_a = evaluate_source("scripted", env, episodes=2, seed=5)
    b, eps_b = evaluate_source("scripted", env, episodes=2, seed=5)
    assert a == b
    np.testing.assert_array_equal(eps_a[1].positions, eps_b[1].positions)
    c, _ = evaluate_source("scripted", env, episodes=2, seed=6)
    assert c != a
    rows = evaluate_many(
        ["ff1", "ff3"],
        {
            "task": "track",
            "leaders": "scripted",
            "followers": "agents",
            "dt": 0.05,
            "max_cycles": 10,
        },
        episodes=1,
    )
    table = to_markdown(rows)
    assert table.count("\n") == 3 and "| ff1 |" in table


@pytest.mark.parametrize(
    "field, value, words",
    [
        ("algo", "a2c", "TrainConfig.algo: must be one of"),
        ("total_timesteps", 0, "TrainConfig.total_timesteps: must be >= 1"),
        ("gamma", 1.5, "TrainConfig.gamma: must be in"),
        ("learning_rate", float("nan"), "TrainConfig.learning_rate: must be a finite"),
        ("num_envs", 2.5, "TrainConfig.num_envs: must be an integer"),
        ("net_arch", [64, -1], "TrainConfig.net_arch"),
        ("gae_lambda", 1.5, "TrainConfig.gae_lambda: must be a number in [0, 1]"),
        ("gae_lambda", True, "TrainConfig.gae_lambda: must be a number in [0, 1]"),
        ("lr_schedule", "cosine", "TrainConfig.lr_schedule: must be one of"),
        ("resume", "/no/such/checkpoint.zip", "TrainConfig.resume: checkpoint"),
        ("env", {"dt": -1}, "TrainConfig.env: formation_maneuver_v0: argument 'dt'"),
        ("env", {"leaders": "scripted"}, "TrainConfig.env: 'leaders' is set by TrainConfig.group"),
    ],
)
def test_bad_config_values_name_the_field(field, value, words):
    with pytest.raises(TrainConfigError, match="^" + re.escape(words)):
        TrainConfig(**{field: value})
    assert issubclass(TrainConfigError, ValueError)


def test_linear_schedule_decays_the_optimizer_step_size(tmp_path):
    from cplx_marl.training.train import learning_rate

    assert learning_rate(TrainConfig(learning_rate=1e-3)) == 1e-3
    sched = learning_rate(TrainConfig(learning_rate=1e-3, lr_schedule="linear"))
    assert sched(1.0) == pytest.approx(1e-3) and sched(0.25) == pytest.approx(2.5e-4)
    # a run: the optimizer's step size after training is below the initial one, and GAE
    # lambda reaches the algorithm
    from stable_baselines3 import PPO

    res = main(tiny(tmp_path, lr_schedule="linear", learning_rate=1e-3, gae_lambda=0.8))
    model = PPO.load(res.model_path, device="cpu")
    assert model.gae_lambda == 0.8
    lr = model.policy.optimizer.param_groups[0]["lr"]
    assert 0 <= lr < 0.5e-3  # progress_remaining is 0 at the last update


def test_joint_followers_and_bad_batch_size_are_rejected(tmp_path):
    with pytest.raises(TrainConfigError, match="TrainConfig.sharing"):
        TrainConfig(group="follower", task="track", sharing="joint")
    with pytest.raises(TrainConfigError, match="TrainConfig.batch_size: must divide"):
        main(tiny(tmp_path, batch_size=100))


def test_toml_round_trip(tmp_path):
    cfg = TrainConfig(
        task="track",
        group="follower",
        algo="sac",
        seed=3,
        net_arch=[32, 32],
        env={"dt": 0.05, "observation_noise": 0.01, "reward_weights": {"collision": 5.0}},
    )
    path = tmp_path / "cfg.toml"
    path.write_text(cfg.to_toml())
    assert TrainConfig.from_toml(path) == cfg
    cfg.save(tmp_path)
    assert TrainConfig.from_dict(json.loads((tmp_path / "config.json").read_text())) == cfg
    path.write_text("bogus = 1\n" + cfg.to_toml())
    with pytest.raises(TrainConfigError, match="unknown key 'bogus'"):
        TrainConfig.from_toml(path)


def test_cli_builds_the_config_from_flags_and_sets(tmp_path):
    import argparse

    from cplx_marl.training.cli import add_train_parser, config_from_args

    parser = argparse.ArgumentParser()
    add_train_parser(parser.add_subparsers(dest="command"))
    (tmp_path / "c.toml").write_text('task = "track"\ngroup = "follower"\n[env]\ndt = 0.05\n')
    args = parser.parse_args(
        [
            "train",
            "--config",
            str(tmp_path / "c.toml"),
            "--seed",
            "7",
            "--no-progress-bar",
            "--net-arch",
            "32",
            "32",
            "--set",
            "observation_noise=0.1",
            "--set",
            "reward_weights.effort=0",
        ]
    )
    cfg = config_from_args(args)
    assert (cfg.task, cfg.group, cfg.seed, cfg.progress_bar) == ("track", "follower", 7, False)
    assert cfg.net_arch == [32, 32]
    assert cfg.env == {"dt": 0.05, "observation_noise": 0.1, "reward_weights": {"effort": 0}}


def test_the_three_subcommands_wire_into_one_parser(tmp_path, capsys):
    import argparse

    from cplx_marl.training.cli import add_compare_parser, add_evaluate_parser, add_train_parser

    parser = argparse.ArgumentParser(prog="cplx-marl")
    sub = parser.add_subparsers(dest="command", required=True)
    for add in (add_train_parser, add_evaluate_parser, add_compare_parser):
        add(sub)
    out = tmp_path / "table.json"
    args = parser.parse_args(
        [
            "evaluate",
            "scripted",
            "--task",
            "passage",
            "--group",
            "commander",
            "--episodes",
            "1",
            "--set",
            "dt=0.1",
            "--set",
            "max_cycles=5",
            "--json",
            str(out),
        ]
    )
    assert args.func(args) == 0
    assert "| scripted |" in capsys.readouterr().out
    assert json.loads(out.read_text())["rows"]["scripted"]["episodes"] == 1
    assert parser.parse_args(["compare", "--out", "x"]).out == "x"

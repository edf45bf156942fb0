"""``TrainConfig.train_env`` (``--train-set``): env arguments of the training envs only.

The training VecEnv must draw from the training distribution, the training evaluations and
``cplx-marl evaluate`` from ``env`` alone, and a ``train_env`` that would change a space (so
that the trained policy could not run on the evaluation env) is an error naming it.
"""

from __future__ import annotations

import json

import numpy as np
import pytest

from cplx_marl.studies.cli import main
from cplx_marl.training.config import TrainConfig, TrainConfigError
from cplx_marl.training.envs import make_vec_env
from cplx_marl.training.train_env import check_train_env

ENV = dict(dt=0.1, reward_sharing="team", scenario="paper_3d", window_height="auto")
WIDE = {"goal_offset": [-4.5, -4.0]}  # every training goal 4 to 4.5 below the gap


def _cfg(**kw):
    base = dict(task="passage", group="leader", algo="mappo", env_version=1, env=dict(ENV))
    return TrainConfig(**{**base, **kw})


def _goal_offsets(venv) -> np.ndarray:
    m = venv.venv.engine.missions
    return m.goal[:, 1] - m.gap_center[:, 1]


def test_training_vec_env_draws_from_train_env_and_env_kwargs_stay_the_tasks():
    cfg = _cfg(train_env=WIDE)
    assert "goal_offset" not in cfg.env_kwargs()
    assert cfg.train_env_kwargs()["goal_offset"] == [-4.5, -4.0]
    trained = make_vec_env(cfg, 16, seed=0)
    plain = make_vec_env(_cfg(), 16, seed=0)
    try:
        trained.reset(), plain.reset()
        off, ref = _goal_offsets(trained), _goal_offsets(plain)
    finally:
        trained.close(), plain.close()
    assert ((off >= -4.5) & (off <= -4.0)).all()
    assert not ((ref >= -4.5) & (ref <= -4.0)).all()  # the default draw is elsewhere


def test_a_tiny_run_trains_on_train_env_and_evaluates_on_env(monkeypatch, tmp_path, capsys):
    from cplx_marl.training import callbacks

    seen = []
    real = callbacks.evaluate_source

    def spy(run, env_kwargs, *args, **kw):
        seen.append(dict(env_kwargs))
        return real(run, env_kwargs, *args, **kw)

    monkeypatch.setattr(callbacks, "evaluate_source", spy)
    argv = ["train", "--task", "passage", "--group", "leader", "--algo", "mappo",
            "--env-version", "1", "--total-timesteps", "256", "--num-envs", "2",
            "--n-steps", "64", "--batch-size", "64", "--eval-freq", "128",
            "--eval-episodes", "1", "--no-progress-bar", "--output-dir", str(tmp_path),
            "--run-name", "r", "--set", "reward_sharing=team", "--set", "dt=0.1",
            "--train-set", "goal_offset=[-4.5,-4.0]"]  # fmt: skip
    assert main(argv) == 0
    saved = json.loads((tmp_path / "r" / "config.json").read_text())
    assert saved["train_env"] == {"goal_offset": [-4.5, -4.0]}
    assert "goal_offset" not in saved["env"]
    assert seen and all("goal_offset" not in kw for kw in seen)
    assert main(["train", "--task", "passage", "--group", "leader", "--train-set", "x"]) == 2
    assert "--train-set expects key=value, got 'x'" in capsys.readouterr().err


def test_nested_tables_merge_key_by_key():
    cfg = _cfg(
        env={**ENV, "reward_weights": {"formation": 1.0}},
        train_env={"reward_weights": {"success": 30.0}},
    )
    assert cfg.train_env_kwargs()["reward_weights"] == {"formation": 1.0, "success": 30.0}
    assert cfg.env_kwargs()["reward_weights"] == {"formation": 1.0}


@pytest.mark.parametrize(
    ("train_env", "match"),
    [
        ({"goal_offset": 3}, "train_env.*goal_offset"),
        ({"task": "track"}, "train_env.*'task'"),
        ({"render_mode": "rgb_array"}, "train_env.*render_mode"),
        ({"k_nearest": 2}, "train_env.*formation_maneuver_v1 argument"),
    ],
)
def test_bad_train_env_names_it(train_env, match):
    with pytest.raises(TrainConfigError, match=match):
        kw = {} if "k_nearest" not in train_env else {"env_version": 0, "env": {"dt": 0.1}}
        check_train_env(_cfg(train_env=train_env, **kw))


def test_a_train_env_that_changes_a_space_is_an_error_naming_it():
    with pytest.raises(TrainConfigError, match=r"train_env: \(k_nearest\) changes the obs"):
        check_train_env(_cfg(train_env={"k_nearest": 2}))
    check_train_env(_cfg(train_env=WIDE))  # a distribution change keeps the spaces


def test_old_configs_without_train_env_still_load(tmp_path):
    cfg = _cfg()
    data = cfg.to_dict()
    data.pop("train_env")
    assert TrainConfig.from_dict(data).train_env == {}

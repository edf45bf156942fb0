"""The scripted-leader warm start (behaviour cloning with DAgger rounds) before PPO.

The clone must move towards the scripted action on states it has not been fitted on, the
critic must be fitted, the training normalisation must have seen the demonstrations, a run
must record what was done and count it in its wall time, and every bad option is an error
naming it.
"""

from __future__ import annotations

import json

import numpy as np
import pytest

pytest.importorskip("stable_baselines3")
torch = pytest.importorskip("torch")

from stable_baselines3.common.vec_env import unwrap_vec_normalize  # noqa: E402

from cplx_marl.training.config import TrainConfigError  # noqa: E402
from cplx_marl.training.envs import make_train_env, make_vec_env  # noqa: E402
from cplx_marl.training.train import build_model, main  # noqa: E402
from cplx_marl.training.warm_start import (  # noqa: E402
    _discounted,
    collect_demonstrations,
    scripted_leaders,
    warm_start,
)

torch.set_num_threads(1)


def _gap_to_scripted(model, venv, cfg, seed: int, steps: int = 150) -> float:
    """Mean |model action - scripted action| on the scripted leaders' own states of a fresh
    env (seed not used by the warm start)."""
    vn = unwrap_vec_normalize(venv)
    ev = make_vec_env(cfg, cfg.num_envs, seed)
    demo = collect_demonstrations(ev, steps)
    size = demo["obs"].shape[-1]
    obs = vn.normalize_obs(demo["obs"].reshape(-1, size))
    act, _ = model.predict(obs, deterministic=True)
    return float(np.abs(act - demo["actions"].reshape(act.shape)).mean())


@pytest.mark.slow
def test_warm_start_moves_the_actor_to_the_scripted_leaders(tmp_path, tiny_mappo):
    cfg = tiny_mappo(
        num_envs=8,
        net_arch=[32, 32],
        warm_start="scripted",
        warm_start_steps=200,
        warm_start_rounds=2,
        warm_start_epochs=20,
        warm_start_log_std=-1.5,
        env={"dt": 0.1, "max_cycles": 150, "reward_sharing": "team"},
    )
    torch.manual_seed(0)
    venv = make_train_env(cfg, tmp_path)
    model = build_model(cfg, venv, tmp_path)
    vn = unwrap_vec_normalize(venv)
    count0 = vn.obs_rms.count
    before = _gap_to_scripted(model, venv, cfg, seed=777)
    done = warm_start(cfg, model, venv)
    after = _gap_to_scripted(model, venv, cfg, seed=777)
    assert after < 0.5 * before, (before, after)
    assert [r["driver"] for r in done["rounds"]] == ["scripted", "learner"]
    assert done["rounds"][1]["rows"] == 2 * done["rounds"][0]["rows"]  # DAgger aggregates
    assert all(np.isfinite(r["critic_mse"]) for r in done["rounds"])
    assert vn.obs_rms.count == pytest.approx(count0 + 2 * 200 * venv.num_envs)  # rows seen
    assert np.allclose(model.policy.log_std.detach().numpy(), -1.5)


def test_discounted_return_stops_at_each_episodes_end():
    r = np.ones((4, 2), np.float32)
    d = np.array([[False, False], [True, False], [False, False], [False, True]])
    g = _discounted(r, d, 0.5)
    assert np.allclose(g[:, 0], [1.5, 1.0, 1.5, 1.0])
    assert np.allclose(g[:, 1], [1.875, 1.75, 1.5, 1.0])


def test_scripted_demonstrations_pass_the_gap(tiny_mappo):
    """The demonstrations are worth imitating: in the training env's own observations, the
    scripted leaders' episodes all succeed."""
    cfg = tiny_mappo(num_envs=4, env={"dt": 0.1, "reward_sharing": "team"})
    venv = make_vec_env(cfg, 4, seed=11, infos="full")
    _, k, local_dim = scripted_leaders(venv)
    assert (k, local_dim) == (3, venv.local_dim)
    demo = collect_demonstrations(venv, 340)
    assert len(demo["success"]) >= 4 and demo["success"].all()


@pytest.mark.slow
def test_a_warm_started_run_writes_what_it_did(tmp_path, tiny_mappo):
    cfg = tiny_mappo(run_name="w", warm_start="scripted", warm_start_steps=30, warm_start_rounds=2)
    result = main(cfg)
    done = json.loads((tmp_path / "w" / "warm_start.json").read_text())
    assert [r["driver"] for r in done["rounds"]] == ["scripted", "learner"]
    assert result.wall_time >= done["wall_time"]  # the warm start counts in the wall time
    for name in ("warm_start.zip", "warm_start_vecnormalize.pkl"):  # the clone, kept
        assert (tmp_path / "w" / name).is_file()
    # the clone is evaluated before any PPO step: the learning curve's first point
    assert (tmp_path / "w" / "eval.csv").read_text().splitlines()[1].startswith("0,")


@pytest.mark.parametrize(
    "kw, name",
    [
        ({"warm_start": "expert"}, "warm_start"),
        ({"warm_start": "scripted", "task": "track"}, "warm_start"),
        ({"warm_start": "scripted", "group": "follower", "algo": "ppo"}, "warm_start"),
        ({"warm_start": "scripted", "algo": "sac"}, "warm_start"),
        ({"warm_start_steps": 0}, "warm_start_steps"),
        ({"warm_start_rounds": 0}, "warm_start_rounds"),
        ({"warm_start_epochs": 1.5}, "warm_start_epochs"),
        ({"warm_start_log_std": float("nan")}, "warm_start_log_std"),
    ],
)
def test_bad_warm_start_options_are_errors_naming_them(tiny_mappo, kw, name):
    with pytest.raises(TrainConfigError, match=name):
        tiny_mappo(**kw)


def test_warm_start_with_resume_is_an_error(tmp_path, tiny_mappo):
    ckpt = tmp_path / "m.zip"
    ckpt.write_bytes(b"")
    with pytest.raises(TrainConfigError, match="warm_start"):
        tiny_mappo(warm_start="scripted", resume=str(ckpt))


@pytest.mark.parametrize("env_version", [0, 1])
def test_warm_start_serves_ippo_on_v0_and_v1(tmp_path, tiny_mappo, env_version):
    """algo 'ppo' (one shared actor and critic on the local observation) takes it too."""
    cfg = tiny_mappo(
        algo="ppo",
        env_version=env_version,
        run_name=f"p{env_version}",
        eval_freq=0,
        env={"dt": 0.1, "max_cycles": 20},
        warm_start="scripted",
        warm_start_steps=30,
        warm_start_rounds=2,
    )
    main(cfg)
    done = json.loads((tmp_path / f"p{env_version}" / "warm_start.json").read_text())
    assert [r["rows"] for r in done["rounds"]] == [180, 360]  # 30 steps x 2 x 3 leaders

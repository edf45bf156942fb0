"""SB3 and Gymnasium vector envs over the batched engine: equivalence, auto-reset, seeding."""

from __future__ import annotations

import warnings

import numpy as np
import pytest

pytest.importorskip("stable_baselines3")
import torch  # noqa: E402

from cplx_marl.baselines import make_baseline_policies  # noqa: E402
from cplx_marl.baselines.vector import make_gym_vector_env, make_sb3_vec_env  # noqa: E402
from cplx_marl.envs import formation_maneuver_v0 as fm  # noqa: E402
from cplx_marl.envs import vector as env_vector  # noqa: E402
from cplx_marl.envs.config import ConfigError  # noqa: E402
from cplx_marl.envs.wrappers import LeaderGroupEnv  # noqa: E402

torch.set_num_threads(1)


def _zoo_episode(kw, seed, actions, agents):
    """obs/rewards of a PettingZoo env under per-step action arrays ``(k, size)`` for agents."""
    env = fm.parallel_env(**kw)
    pol = make_baseline_policies(env)
    obs, _ = env.reset(seed=seed)
    out_obs, out_rew = [np.stack([obs[a] for a in agents])], []
    for act in actions:
        step = {a: act[i] for i, a in enumerate(agents)}
        step.update({a: pol[a].predict(obs[a])[0] for a in env.agents if a not in agents})
        obs, rew, term, trunc, _ = env.step(step)
        out_obs.append(np.stack([obs[a] for a in agents]))
        out_rew.append(np.array([rew[a] for a in agents]))
        if not env.agents:
            break
    second, _ = env.reset()  # the next episode continues the env's generator
    return out_obs, out_rew, np.stack([second[a] for a in agents]), any(trunc.values())


@pytest.mark.parametrize(
    "group, kw",
    [
        ("leader", dict()),
        ("follower", dict(follower_law="ff1")),
        ("leader", dict(followers="agents", follower_law="ff1", task="passage")),
    ],
    ids=["leader", "follower", "leader+baseline-followers"],
)
def test_sb3_vec_env_matches_pettingzoo_and_autoresets_with_truncation(group, kw):
    B, seed, T = 2, 11, 6
    kw = dict(kw, max_cycles=T)
    venv = make_sb3_vec_env(group, B, seed=seed, **kw)
    k = venv.num_envs // B
    agents = [f"{group}_{i}" for i in range(k)]
    rng = np.random.default_rng(0)
    actions = rng.uniform(-1, 1, (T, venv.num_envs, *venv.action_space.shape))
    obs = [venv.reset()]
    rews, infos = [], None
    for s in range(T):
        o, r, d, infos = venv.step(actions[s])
        obs.append(o)
        rews.append(r)
        assert d.all() == (s == T - 1) and d.any() == (s == T - 1)
    cfg = venv.engine.config
    zkw = {
        f: getattr(cfg, f)
        for f in (
            "scenario",
            "task",
            "leaders",
            "followers",
            "follower_law",
            "max_cycles",
            "leader_action",
        )
    }
    for b in range(B):
        rows = slice(b * k, (b + 1) * k)
        z_obs, z_rew, z_next, z_trunc = _zoo_episode(zkw, seed + b, actions[:, rows], agents)
        assert z_trunc
        np.testing.assert_allclose(obs[0][rows], z_obs[0], atol=1e-6)
        for s in range(T):
            np.testing.assert_allclose(rews[s][rows], z_rew[s], rtol=1e-5, atol=1e-6)
        for s in range(1, T):
            np.testing.assert_allclose(obs[s][rows], z_obs[s], atol=1e-6)
        np.testing.assert_allclose(obs[T][rows], z_next, atol=1e-6)  # auto-reset obs
        for i in range(k):
            info = infos[b * k + i]
            np.testing.assert_allclose(info["terminal_observation"], z_obs[T][i], atol=1e-6)
            assert info["TimeLimit.truncated"] is True
            assert info["episode"]["l"] == T
            assert info["episode"]["r"] == pytest.approx(sum(r[i] for r in z_rew), abs=1e-4)
            assert {"min_pairwise_distance", "collision", "reward_effort"} <= set(info)


def test_success_is_a_termination_not_a_truncation():
    venv = make_sb3_vec_env("commander", 2, seed=3, task="passage", dt=0.05)
    pol = make_baseline_policies(
        fm.parallel_env(task="passage", dt=0.05, leader_action="maneuver")
    )["commander_0"]
    obs = venv.reset()
    done_info = {}
    for _ in range(venv.engine.max_cycles):
        obs, _, dones, infos = venv.step(pol.predict(obs)[0])
        if dones[0]:
            done_info = infos[0]
            break
    assert done_info["success"] is True and done_info["TimeLimit.truncated"] is False
    assert done_info["episode"]["l"] < venv.engine.max_cycles


def test_seed_then_reset_is_deterministic_and_seeds_differ():
    venv = make_sb3_vec_env("leader", 3)
    venv.seed(5)
    a = venv.reset()
    venv.seed(5)
    b = venv.reset()
    venv.seed(6)
    c = venv.reset()
    np.testing.assert_array_equal(a, b)
    assert np.abs(a - c).max() > 1e-3
    assert np.abs(a[:3] - a[3:6]).max() > 1e-3  # formation b gets seed + b


def test_ppo_trains_with_a_seed_and_logs_monitor_episodes():
    from stable_baselines3 import PPO

    venv = make_sb3_vec_env("leader", 4, max_cycles=16)
    runs = []
    for _ in range(2):
        model = PPO("MlpPolicy", venv, n_steps=16, batch_size=96, n_epochs=1, seed=0)
        model.learn(2 * 16 * venv.num_envs)
        runs.append(model.rollout_buffer.observations.copy())
        assert len(model.ep_info_buffer) > 0 and "r" in model.ep_info_buffer[0]
    np.testing.assert_array_equal(runs[0], runs[1])  # SB3's seed() reached the formations


def test_other_policies_are_required_and_must_cover_agents():
    """The envs layer does not import the baselines: there the other group's policies are
    given; cplx_marl.baselines.vector defaults them to the baselines."""
    kw = dict(followers="agents", follower_law="ff1", max_cycles=5)
    env = fm.parallel_env(**kw)
    explicit = env_vector.make_sb3_vec_env(
        "leader", 2, seed=0, other_policies=make_baseline_policies(env), **kw
    )
    default = make_sb3_vec_env("leader", 2, seed=0, **kw)
    a, b = explicit.reset(), default.reset()
    for _ in range(3):
        act = np.full((6, 2), 0.2)
        a, *_ = explicit.step(act)
        b, *_ = default.step(act)
    np.testing.assert_allclose(a, b, atol=1e-12)
    with pytest.raises(ConfigError, match="other_policies: the follower_"):
        env_vector.make_sb3_vec_env("leader", 2, seed=0, **kw)
    with pytest.raises(ConfigError, match="other_policies needs a policy for follower_0"):
        make_sb3_vec_env("leader", 2, other_policies={}, **kw)


@pytest.mark.parametrize(
    "kwargs, match",
    [
        (dict(group="bob"), "group must be one of"),
        (dict(group="follower", followers="analytical"), "needs followers='agents'"),
        (dict(group="commander", leader_action="velocity"), "needs leader_action='maneuver'"),
        (dict(group="leader", speed=2), "unknown argument 'speed'"),
    ],
)
def test_bad_group_or_config(kwargs, match):
    with pytest.raises(ValueError, match=match):
        make_sb3_vec_env(num_formations=2, **kwargs)


def test_non_finite_action_names_the_sub_env():
    venv = make_sb3_vec_env("leader", 2, seed=0)
    venv.reset()
    act = np.zeros((6, 2))
    act[4, 1] = np.nan
    with pytest.raises(ValueError, match=r"sub-env 4 \(formation 1, leader_1\) is not finite"):
        venv.step(act)


def test_gym_vector_env_matches_leader_group_env_and_autoresets():
    B, T, seed = 2, 4, 21
    venv = make_gym_vector_env(B, seed=seed, max_cycles=T, leader_action="maneuver")
    obs, _ = venv.reset()
    assert venv.single_action_space.shape == (4,)
    rng = np.random.default_rng(2)
    acts = rng.uniform(-1, 1, (T, *venv.action_space.shape))
    singles = [LeaderGroupEnv(max_cycles=T, leader_action="maneuver") for _ in range(B)]
    ref = [s.reset(seed=seed + b)[0] for b, s in enumerate(singles)]
    np.testing.assert_allclose(obs, np.stack(ref), atol=1e-6)
    for s in range(T):
        obs, rew, term, trunc, info = venv.step(acts[s])
        out = [e.step(acts[s, b]) for b, e in enumerate(singles)]
        np.testing.assert_allclose(rew, [o[1] for o in out], rtol=1e-6)
        assert trunc.tolist() == [o[3] for o in out] and not term.any()
    np.testing.assert_allclose(info["final_obs"], np.stack([o[0] for o in out]), atol=1e-6)
    assert info["_episode"].all() and (info["episode"]["l"] == T).all()
    np.testing.assert_allclose(obs, np.stack([e.reset()[0] for e in singles]), atol=1e-6)


def test_supersuit_path_fails_as_documented_and_our_fix_works():
    pytest.importorskip("supersuit")
    from stable_baselines3 import PPO

    from cplx_marl.envs.vector import supersuit_vec_env

    raw = supersuit_vec_env(2, fix=False, max_cycles=4)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        with pytest.raises(AttributeError, match="has no attribute 'seed'"):
            PPO("MlpPolicy", raw, n_steps=8, seed=0).learn(16)
    raw.reset()
    for _ in range(4):
        _, _, dones, infos = raw.step(np.zeros((raw.num_envs, 2)))
    # no TimeLimit.truncated: https://github.com/Farama-Foundation/PettingZoo/issues/1126
    assert dones.all() and "TimeLimit.truncated" not in infos[0]
    fixed = supersuit_vec_env(2, seed=0, max_cycles=4)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        PPO("MlpPolicy", fixed, n_steps=8, batch_size=24, seed=0).learn(48)
    fixed.seed(0)
    first = fixed.reset()
    ours = make_sb3_vec_env("leader", 2, seed=0, max_cycles=4).reset()
    np.testing.assert_allclose(first[:3], ours[:3], atol=1e-6)  # copy 0 = formation 0
    for _ in range(4):
        _, _, dones, infos = fixed.step(np.zeros((fixed.num_envs, 2)))
    assert dones.all() and all(i["TimeLimit.truncated"] is True for i in infos)


def test_gym_vector_env_partial_reset_and_per_env_seeds():
    venv = make_gym_vector_env(3, max_cycles=10)
    first, _ = venv.reset(seed=[4, 5, 6])
    moved, *_ = venv.step(np.full(venv.action_space.shape, 0.5))
    again, _ = venv.reset(seed=[4, 5, 6], options={"reset_mask": np.array([False, True, False])})
    np.testing.assert_array_equal(again[1], first[1])  # formation 1 restarted from seed 5
    np.testing.assert_array_equal(again[[0, 2]], moved[[0, 2]])  # the others kept going
    assert venv.engine.steps.tolist() == [1, 0, 1]

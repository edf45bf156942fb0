"""MAPPO leaders and learned followers trained together (``--group leader+follower``).

Tiny budgets, one torch thread: a joint run saves, loads and drives every agent from its
local observation; the actor ignores the global part and the critic reads it; the joint
VecEnv's columns (padding, ids, state) and rewards are the engine's and the PettingZoo
env's; bad options are one-line errors naming them.
"""

from __future__ import annotations

import numpy as np
import pytest

pytest.importorskip("stable_baselines3")
torch = pytest.importorskip("torch")

from cplx_marl.envs import formation_maneuver_v1  # noqa: E402
from cplx_marl.envs.config import ConfigError  # noqa: E402
from cplx_marl.envs.joint_vector import (  # noqa: E402
    JointFormationVecEnv,
    make_joint_vec_env,
    pad_columns,
)
from cplx_marl.studies.cli import main as cli_main  # noqa: E402
from cplx_marl.training.config import TrainConfigError  # noqa: E402
from cplx_marl.training.joint import (  # noqa: E402
    JointActor,
    JointAgentPolicy,
    JointTrainConfig,
    joint_policy_kwargs,
)
from cplx_marl.training.mappo import MAPPOPolicy  # noqa: E402
from cplx_marl.training.policies import (  # noqa: E402
    ModelEnvMismatchError,
    ObservationTap,
    load_run,
)
from cplx_marl.training.train import main  # noqa: E402

torch.set_num_threads(1)

ENV = {
    "task": "passage",
    "dt": 0.1,
    "max_leader_speed": 4.0,
    "terminate_on_collision": True,
    "reward_sharing": "team",
}


def tiny(tmp_path, **kw) -> JointTrainConfig:
    base = dict(
        task="passage",
        total_timesteps=768,
        num_envs=2,
        n_steps=32,
        batch_size=64,
        n_epochs=2,
        eval_freq=384,
        eval_episodes=1,
        checkpoint_freq=0,
        progress_bar=False,
        output_dir=str(tmp_path),
        net_arch=[16],
        env={"dt": 0.1, "max_cycles": 20, "reward_sharing": "team"},
    )
    base.update(kw)
    return JointTrainConfig(**base)


# ---------------------------------------------------------------------- a joint run
@pytest.mark.slow
def test_tiny_joint_run_saves_loads_and_predicts_for_every_agent(tmp_path):
    result = main(tiny(tmp_path, run_name="j"))
    run = load_run(tmp_path / "j", best=False)
    assert isinstance(run.config, JointTrainConfig)
    assert isinstance(run.policy.model.policy, MAPPOPolicy)
    env = formation_maneuver_v1.parallel_env(**run.config.env_kwargs())
    obs, _ = env.reset(seed=5)
    pols = run.policies(type("Tap", (), {"unwrapped": env})())
    agents = ["follower_0", "follower_1", "follower_2", "leader_0", "leader_1", "leader_2"]
    assert sorted(pols) == agents
    steps = 0
    while env.agents:  # every agent acts from its own local observation only
        actions = {a: pols[a].predict(obs[a])[0] for a in env.agents}
        assert all(a.shape == (2,) and np.all(np.abs(a) <= 1) for a in actions.values())
        obs, *_ = env.step(actions)
        steps += 1
    assert steps >= 1 and result.num_timesteps >= 768
    # under an ObservationTap one batched predict per step gives the same actions
    tap = ObservationTap(formation_maneuver_v1.parallel_env(**run.config.env_kwargs()))
    batched = run.policies(tap)
    assert all(p.step is not None for p in batched.values())
    obs, _ = tap.reset(seed=6)
    while tap.env.agents:
        actions = {a: batched[a].predict(obs[a])[0] for a in tap.env.agents}
        for a, act in actions.items():
            np.testing.assert_allclose(act, pols[a].predict(obs[a])[0], atol=1e-6)
        obs, *_ = tap.step(actions)
    # the same run on an env with other v1 blocks does not fit: a one-line mismatch error
    other = formation_maneuver_v1.parallel_env(**{**run.config.env_kwargs(), "k_nearest": 2})
    with pytest.raises(ModelEnvMismatchError, match="leader_0 has observations of shape"):
        run.policies(type("Tap", (), {"unwrapped": other})())
    # and the command line evaluates it (both groups from the one model)
    assert cli_main(["evaluate", str(tmp_path / "j"), "--episodes", "2", "--seed", "1000"]) == 0


@pytest.fixture(scope="module")
def model():
    from stable_baselines3 import PPO

    venv = make_joint_vec_env(2, seed=0, **ENV)
    m = PPO(
        MAPPOPolicy,
        venv,
        n_steps=8,
        batch_size=16,
        seed=0,
        policy_kwargs=joint_policy_kwargs(venv, [16, 16]),
    )
    return m, venv


def test_actor_action_does_not_depend_on_the_global_part(model):
    m, venv = model
    obs = venv.reset()
    start = venv.local_dim + venv.id_dim
    act, _ = m.predict(obs, deterministic=True)
    changed = obs.copy()
    changed[:, start:] = np.random.default_rng(0).normal(size=changed[:, start:].shape) * 50
    np.testing.assert_array_equal(m.predict(changed, deterministic=True)[0], act)
    # the deployed path: the local observation (unpadded) and the agent's name only
    sizes = venv.local_sizes
    actor = JointActor(m, venv.counts, sizes)
    for j in range(venv.k):
        kind = "leader" if j < venv.m else "follower"
        i = j if j < venv.m else j - venv.m
        pol = JointAgentPolicy(actor, kind, i, 2)
        for b in range(venv.engine.B):
            row = b * venv.k + j
            got = pol.predict(obs[row, : sizes[kind]])[0]
            np.testing.assert_allclose(got, act[row], atol=1e-6)


def test_actor_tells_agents_apart_by_their_id_columns(model):
    m, venv = model
    obs = venv.reset()
    L = venv.local_dim
    swapped = obs.copy()
    swapped[:, L : L + venv.id_dim] = swapped[::-1, L : L + venv.id_dim]
    # same local columns, other ids: the shared actor's output moves
    assert np.abs(m.predict(swapped, deterministic=True)[0] - m.predict(obs, True)[0]).max() > 0


def test_critic_reads_the_global_state(model):
    m, venv = model
    obs = torch.as_tensor(venv.reset())
    start = venv.local_dim + venv.id_dim
    v = m.policy.predict_values(obs).detach().numpy()
    changed = obs.clone()
    changed[:, start:] += 3.0
    v2 = m.policy.predict_values(changed).detach().numpy()
    assert np.abs(v - v2).max() > 1e-4  # a critic that saw only [local | ids] would not move
    changed = obs.clone()
    changed[:, : venv.local_dim] += 3.0
    np.testing.assert_array_equal(m.policy.predict_values(changed).detach().numpy(), v)


# ---------------------------------------------------------------------- the VecEnv
def test_columns_are_padded_local_obs_ids_and_the_engines_global_state():
    venv = make_joint_vec_env(3, seed=1, **ENV, max_cycles=5)
    obs = venv.reset().reshape(3, venv.k, -1)
    eng = venv.engine
    L, m = venv.local_dim, venv.m
    lo, fo = eng.observe()["leader"], eng.observe()["follower"]
    assert (venv.local_sizes["leader"], venv.local_sizes["follower"]) == (lo.shape[2], fo.shape[2])
    assert L == max(lo.shape[2], fo.shape[2]) and fo.shape[2] < L  # followers are padded
    np.testing.assert_array_equal(obs[:, :m, : lo.shape[2]], lo)
    np.testing.assert_array_equal(obs[:, m:, : fo.shape[2]], fo)
    assert (obs[:, m:, fo.shape[2] : L] == 0).all()  # the padding is zeros
    kinds = obs[:, :, L : L + 2]
    np.testing.assert_array_equal(kinds[:, :m], np.broadcast_to([1, 0], (3, m, 2)))
    np.testing.assert_array_equal(kinds[:, m:], np.broadcast_to([0, 1], (3, venv.k - m, 2)))
    np.testing.assert_array_equal(
        obs[:, :, L + 2 : L + venv.id_dim], np.tile(np.eye(venv.k), (3, 1, 1))
    )
    np.testing.assert_array_equal(
        obs[:, :, L + venv.id_dim :], np.repeat(eng.critic_state()[:, None], venv.k, axis=1)
    )
    t_col = L + venv.id_dim + 2 * eng.n * eng.dim
    for _ in range(5):  # time-out after 5 steps: terminal obs carry the pre-reset state
        nxt, _, dones, infos = venv.step(np.zeros((venv.num_envs, 2)))
    assert dones.all()
    last = infos[0]["terminal_observation"]
    assert last.shape == nxt[0].shape
    assert last[t_col] == pytest.approx(0.5)  # t = 5 dt, not 0
    assert nxt[0, t_col] == 0.0  # the fresh episode
    assert infos[venv.k - 1]["episode"]["l"] == 5


def test_rewards_and_local_obs_replay_the_pettingzoo_env():
    """Formation b of the VecEnv seeded with s is the PettingZoo v1 env reset with s + b."""
    venv = make_joint_vec_env(2, seed=7, **ENV)
    env = formation_maneuver_v1.parallel_env(**ENV, leaders="agents", followers="agents")
    pz, _ = env.reset(seed=8)  # formation 1
    names = [f"leader_{i}" for i in range(3)] + [f"follower_{i}" for i in range(3)]
    obs = venv.reset()
    rng = np.random.default_rng(0)
    for _ in range(3):
        for j, a in enumerate(names):
            n = pz[a].shape[0]
            np.testing.assert_allclose(obs[venv.k + j, :n], pz[a], atol=1e-6)
        acts = rng.uniform(-1, 1, size=(venv.num_envs, 2)).astype(np.float32)
        obs, rew, dones, _ = venv.step(acts)
        pz, prew, *_ = env.step({a: acts[venv.k + j] for j, a in enumerate(names)})
        np.testing.assert_allclose(rew[venv.k :], [prew[a] for a in names], rtol=1e-5, atol=1e-6)
        if dones.any():
            break


def test_training_and_env_agree_on_the_group_name_and_kinds():
    from cplx_marl.envs import joint_vector
    from cplx_marl.training import joint

    assert (joint.JOINT_GROUP, joint.KINDS) == (joint_vector.JOINT_GROUP, joint_vector.KINDS)


def test_pad_columns_pads_with_zeros_and_refuses_to_cut():
    a = np.arange(6.0).reshape(2, 3)
    np.testing.assert_array_equal(pad_columns(a, 5), [[0, 1, 2, 0, 0], [3, 4, 5, 0, 0]])
    assert pad_columns(a, 3) is a
    with pytest.raises(ValueError, match="do not fit"):
        pad_columns(a, 2)


def test_agent_policy_slices_a_smaller_action_and_actor_checks_sizes(model):
    m, venv = model
    actor = JointActor(m, venv.counts, venv.local_sizes)
    obs = np.zeros(venv.local_sizes["follower"], dtype=np.float32)
    full_act = actor.predict(obs, "follower", 1)[0]
    one = JointAgentPolicy(actor, "follower", 1, 1).predict(obs)[0]
    np.testing.assert_array_equal(one, full_act[:1])
    with pytest.raises(ValueError, match="follower observation has 47 entries"):
        actor.predict(np.zeros(47), "follower", 0)
    with pytest.raises(ValueError, match="follower index must be in 0..2"):
        actor.predict(obs, "follower", 3)


def test_bad_actions_are_refused_naming_the_agent():
    from cplx_marl.envs.formation_maneuver import ActionError

    venv = make_joint_vec_env(2, seed=0, **ENV)
    venv.reset()
    with pytest.raises(ActionError, match=r"shape \(12, 3\)"):
        venv.step(np.zeros((12, 3)))
    bad = np.zeros((12, 2))
    bad[10, 0] = np.nan
    with pytest.raises(ActionError, match="formation 1, follower_1"):
        venv.step(bad)


# ---------------------------------------------------------------------- bad options
def test_bad_options_are_errors_naming_them(tmp_path):
    with pytest.raises(TrainConfigError, match=r"TrainConfig\.algo.*needs algo 'mappo'"):
        tiny(tmp_path, algo="ppo")
    with pytest.raises(TrainConfigError, match=r"TrainConfig\.env_version.*needs env_version 1"):
        tiny(tmp_path, env_version=0)
    with pytest.raises(TrainConfigError, match=r"TrainConfig\.env.*'followers'"):
        tiny(tmp_path, env={"followers": "analytical", "reward_sharing": "team"})
    with pytest.raises(TrainConfigError, match=r"TrainConfig\.env"):
        tiny(tmp_path, env={"dt": -1.0, "reward_sharing": "team"})  # the env's own checks run
    with pytest.raises(ConfigError, match="followers='analytical'"):
        make_joint_vec_env(1, task="passage", followers="analytical")


def test_a_group_of_one_agent_is_an_error_naming_group(tmp_path):
    from cplx_marl.sampler import RandomSpec, sample_scenario

    path = tmp_path / "one_follower.toml"
    path.write_text(
        sample_scenario(RandomSpec(n_range=(4, 4), leaders_range=(3, 3)), 3).scenario.to_toml()
    )
    with pytest.raises(TrainConfigError, match=r"TrainConfig\.group.*1 follower per formation"):
        tiny(tmp_path, task="track", env={"scenario": str(path), "reward_sharing": "team"})
    with pytest.raises(ConfigError, match="1 follower per formation"):
        config, coop = _joint_config(scenario=str(path))
        JointFormationVecEnv(config, 1, coop)


def _joint_config(**kw):
    from cplx_marl.envs.joint_vector import joint_config

    return joint_config(task="track", reward_sharing="team", **kw)


@pytest.mark.parametrize(
    "extra, needle",
    [
        (["--algo", "ppo", "--env-version", "1"], "TrainConfig.algo"),
        (["--algo", "mappo", "--env-version", "0"], "TrainConfig.env_version"),
        (["--algo", "mappo", "--env-version", "1", "--backend", "rllib"], "--backend sb3"),
    ],
)
def test_cli_errors_are_one_line_with_exit_code_2(tmp_path, capsys, extra, needle):
    argv = ["train", "--task", "passage", "--group", "leader+follower", *extra]
    argv += ["--output-dir", str(tmp_path), "--set", "reward_sharing=team"]
    assert cli_main(argv) == 2
    err = capsys.readouterr().err.strip()
    assert needle in err and "\n" not in err


def test_a_toml_config_of_a_joint_run_is_read_as_one(tmp_path):
    from cplx_marl.training.cli import config_from_args

    cfg = tiny(tmp_path)
    path = tmp_path / "joint.toml"
    path.write_text(cfg.to_toml())
    import argparse

    args = argparse.Namespace(config=str(path), env_set=["dt=0.2"], backend="sb3", group=None)
    back = config_from_args(args)
    assert isinstance(back, JointTrainConfig) and back.env["dt"] == 0.2
    assert back.env_kwargs()["followers"] == "agents"

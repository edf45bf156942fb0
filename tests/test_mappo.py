"""MAPPO (centralised critic, decentralised actors) and ``formation_maneuver_v1``.

Tiny budgets, one torch thread: a MAPPO run saves, loads and predicts from local observations;
the actor ignores the global part; the critic reads it; bad options and v1 arguments fail
with errors that name them; the v1 blocks and reward sharing are what their docs say.
"""

from __future__ import annotations

import numpy as np
import pytest

pytest.importorskip("stable_baselines3")
torch = pytest.importorskip("torch")

from cplx_marl.envs import formation_maneuver_v0, formation_maneuver_v1  # noqa: E402
from cplx_marl.envs.config import ConfigError  # noqa: E402
from cplx_marl.envs.cooperation import (  # noqa: E402
    CooperationConfig,
    comm_adjacency,
    leader_blocks,
    nearest_agents_block,
    other_leaders_block,
    reward_sharing_weight,
    share_collision,
    wall_block,
)
from cplx_marl.training.config import TrainConfigError  # noqa: E402
from cplx_marl.training.mappo import (  # noqa: E402
    MAPPOActor,
    MAPPOPolicy,
    make_mappo_vec_env,
)
from cplx_marl.training.policies import load_run  # noqa: E402
from cplx_marl.training.train import main  # noqa: E402

torch.set_num_threads(1)

LEADERS = {
    "task": "passage",
    "leaders": "agents",
    "leader_action": "velocity",
    "dt": 0.1,
    "max_leader_speed": 4.0,
}


# ---------------------------------------------------------------------- MAPPO runs
@pytest.mark.slow
def test_tiny_mappo_run_saves_loads_and_predicts_from_local_obs(tmp_path, tiny_mappo):
    result = main(tiny_mappo(run_name="m"))
    run = load_run(tmp_path / "m", best=False)
    assert isinstance(run.policy.model.policy, MAPPOPolicy)
    env = formation_maneuver_v1.parallel_env(**run.config.env_kwargs())
    obs, _ = env.reset(seed=5)
    pols = run.policies(type("Tap", (), {"unwrapped": env})())
    assert sorted(pols) == ["leader_0", "leader_1", "leader_2"]
    while env.agents:  # the deployed policy reads only each leader's local observation
        actions = {a: pols[a].predict(obs[a])[0] for a in env.agents}
        assert all(a.shape == (2,) and np.all(np.abs(a) <= 1) for a in actions.values())
        obs, *_ = env.step(actions)
    assert result.num_timesteps >= 384


@pytest.fixture(scope="module")
def model():
    from stable_baselines3 import PPO

    from cplx_marl.training.mappo import mappo_policy_kwargs

    venv = make_mappo_vec_env("leader", 2, seed=0, **LEADERS, reward_sharing="team")
    m = PPO(
        MAPPOPolicy,
        venv,
        n_steps=8,
        batch_size=16,
        seed=0,
        policy_kwargs=mappo_policy_kwargs(venv, [16, 16]),
    )
    return m, venv


def test_actor_action_does_not_depend_on_the_global_part(model):
    m, venv = model
    obs = venv.reset()
    L, k = venv.local_dim, venv.k
    act, _ = m.predict(obs, deterministic=True)
    changed = obs.copy()
    changed[:, L + k :] = np.random.default_rng(0).normal(size=changed[:, L + k :].shape) * 50
    act2, _ = m.predict(changed, deterministic=True)
    np.testing.assert_array_equal(act, act2)
    actor = MAPPOActor(m)  # the deployed path: local obs + index, zeros for the state
    np.testing.assert_allclose(
        actor.predict(obs[:, :L], np.tile(np.arange(k), 2))[0], act, atol=1e-6
    )


def test_critic_reads_the_global_state(model):
    m, venv = model
    obs = torch.as_tensor(venv.reset())
    L, k = venv.local_dim, venv.k
    v = m.policy.predict_values(obs).detach().numpy()
    changed = obs.clone()
    changed[:, L + k :] += 3.0
    v2 = m.policy.predict_values(changed).detach().numpy()
    assert np.abs(v - v2).max() > 1e-4  # a critic that saw only [local | index] would not move
    changed = obs.clone()
    changed[:, :L] += 3.0
    np.testing.assert_array_equal(m.policy.predict_values(changed).detach().numpy(), v)


def test_vec_env_state_columns_are_the_engines_global_state():
    venv = make_mappo_vec_env("leader", 3, seed=1, **LEADERS, reward_sharing="team", max_cycles=5)
    obs = venv.reset()
    eng = venv.venv.engine
    L, k = venv.local_dim, venv.k
    np.testing.assert_array_equal(obs[:, L + k :], np.repeat(eng.critic_state(), k, axis=0))
    np.testing.assert_array_equal(obs[:, L : L + k], np.tile(np.eye(k), (3, 1)))
    for _ in range(5):  # time-out after 5 steps: terminal obs carry the pre-reset state
        before = eng.critic_state().copy()
        obs, _, dones, infos = venv.step(np.zeros((venv.num_envs, 2)))
    assert dones.all()
    last = infos[0]["terminal_observation"]
    assert last.shape == obs[0].shape
    assert last[L + k + 2 * eng.n * eng.dim] == pytest.approx(0.5)  # t = 5 dt, not 0
    assert not np.allclose(last[L + k :], before[0])  # one step later than `before`
    assert obs[0, L + k + 2 * eng.n * eng.dim] == 0.0  # the fresh episode


# ---------------------------------------------------------------------- bad options
def test_mappo_on_a_one_agent_group_or_joint_is_an_error_naming_algo(tiny_mappo):
    with pytest.raises(TrainConfigError, match=r"TrainConfig\.algo.*several agents"):
        tiny_mappo(group="commander")
    with pytest.raises(TrainConfigError, match=r"TrainConfig\.algo.*sharing='joint'"):
        tiny_mappo(sharing="joint")
    with pytest.raises(ValueError, match="algo 'mappo'"):
        make_mappo_vec_env("commander", 1, task="passage")


def test_v1_arguments_need_env_version_1(tiny_mappo):
    with pytest.raises(TrainConfigError, match=r"TrainConfig\.env.*reward_sharing.*env_version"):
        tiny_mappo(env_version=0)
    with pytest.raises(TrainConfigError, match=r"TrainConfig\.env_version"):
        tiny_mappo(env_version=2)


@pytest.mark.parametrize(
    ("kw", "name"),
    [
        ({"reward_sharing": "selfish"}, "reward_sharing"),
        ({"reward_sharing": 1.5}, "reward_sharing"),
        ({"reward_sharing": -0.1}, "reward_sharing"),
        ({"reward_sharing": True}, "reward_sharing"),
        ({"sensing_radius": 0.0}, "sensing_radius"),
        ({"sensing_radius": -1}, "sensing_radius"),
        ({"sensing_radius": float("nan")}, "sensing_radius"),
        ({"sensing_radius": "far"}, "sensing_radius"),
        ({"k_nearest": -1}, "k_nearest"),
        ({"k_nearest": 2.5}, "k_nearest"),
        ({"comm_graph": "star"}, "comm_graph"),
        ({"comm_graph": [[0, 0]]}, "comm_graph"),
        ({"comm_graph": [[0, 7]]}, "comm_graph"),
        ({"comm_graph": 3}, "comm_graph"),
    ],
)
def test_every_v1_argument_is_range_checked_by_name(kw, name):
    with pytest.raises(ConfigError, match=f"argument '{name}'"):
        formation_maneuver_v1.parallel_env(**LEADERS, **kw)


def test_v1_argument_errors_reach_train_config(tiny_mappo):
    with pytest.raises(TrainConfigError, match=r"TrainConfig\.env.*'k_nearest'"):
        tiny_mappo(env={"k_nearest": -2})


# ---------------------------------------------------------------------- v1 env
def test_v1_leader_obs_is_v0s_followed_by_the_cooperation_blocks():
    e0 = formation_maneuver_v0.parallel_env(**LEADERS)
    e1 = formation_maneuver_v1.parallel_env(**LEADERS, k_nearest=2)
    o0, _ = e0.reset(seed=3)
    o1, _ = e1.reset(seed=3)
    n0 = o0["leader_0"].size
    names = [n for n, _ in e1.engine.leader_layout()]
    assert names[-3:] == ["other_leaders", "nearest_agents", "wall_geometry"]
    for _ in range(3):
        for a in e0.agents:
            np.testing.assert_array_equal(o1[a][:n0], o0[a])
            assert o1[a].shape == e1.observation_space(a).shape
        act = {a: np.array([0.5, -0.2]) for a in e0.agents}
        o0, *_ = e0.step(act)
        o1, *_ = e1.step(act)
    assert e1.metadata["name"] == "formation_maneuver_v1"
    assert e0.observation_space("leader_0").shape == (n0,)  # v0 unchanged


def test_other_leaders_block_follows_the_comm_graph():
    x = np.arange(12, dtype=float).reshape(1, 4, 3)[:, :, :2] * 1.0
    v = np.ones_like(x)
    A = comm_adjacency([[0, 1]], 3)
    out = other_leaders_block(x, v, 3, A).reshape(1, 3, 2, 5)
    np.testing.assert_array_equal(out[0, 0, 0], [*(x[0, 1] - x[0, 0]), 0, 0, 1])
    assert not out[0, 0, 1].any()  # 0 - 2: no edge
    assert not out[0, 2].any()  # leader 2 talks to nobody
    np.testing.assert_array_equal(comm_adjacency("ring", 3), ~np.eye(3, dtype=bool))
    assert not comm_adjacency("none", 3).any()


def test_nearest_agents_block_sorts_masks_and_pads():
    x = np.array([[[0.0, 0.0], [3.0, 0.0], [0.0, 1.0], [0.0, 10.0]]])
    v = np.zeros_like(x)
    v[0, 2] = [1.0, 2.0]
    out = nearest_agents_block(x, v, 1, 4, radius=5.0).reshape(4, 5)
    np.testing.assert_array_equal(out[0], [0, 1, 1, 2, 1])  # nearest first, relative velocity
    np.testing.assert_array_equal(out[1], [3, 0, 0, 0, 1])
    assert not out[2:].any()  # out of range (10 > 5) and padding (only 3 others)


def test_wall_block_points_at_the_walls_and_the_gap_mouth():
    rects = np.array([[[10.0, 12.0, 1.0, 5.0], [10.0, 12.0, -5.0, -1.0]]])
    out = wall_block(np.array([[[11.0, 3.0]]]), rects).reshape(4, 2)
    np.testing.assert_array_equal(out, [[0, 0], [0, -4], [-1, -2], [-1, -4]])


def test_reward_sharing_mixes_the_collision_terms_and_infos_stay_decomposed():
    assert reward_sharing_weight("individual") == 0.0
    assert reward_sharing_weight("team") == 1.0
    own, team = share_collision(np.array([[0.0, -10.0]]), np.array([True]), 10.0, 0.25)
    np.testing.assert_allclose(own, [[0.0, -7.5]])
    np.testing.assert_allclose(team, [[-2.5, -2.5]])
    kw = {**LEADERS, "gap_width": 2.4}
    for sharing in ("individual", "team", 0.5):
        env = formation_maneuver_v1.parallel_env(**kw, reward_sharing=sharing)
        env.reset(seed=0)
        hit = False
        while env.agents:  # straight into the wall
            _, rew, _, _, infos = env.step({a: np.array([1.0, 0.4]) for a in env.agents})
            for a, r in rew.items():
                terms = [val for key, val in infos[a].items() if key.startswith("reward_")]
                assert sum(terms) == pytest.approx(r)
            hit |= any(i["collision"] for i in infos.values())
        assert hit
    assert CooperationConfig(reward_sharing=0.5).team_weight == 0.5


def test_team_reward_penalises_every_leader_when_one_agent_collides():
    env = formation_maneuver_v1.parallel_env(
        **LEADERS, reward_sharing="team", terminate_on_collision=True
    )
    env.reset(seed=0)
    while env.agents:
        _, rew, _, _, infos = env.step({a: np.array([1.0, 0.4]) for a in env.agents})
    assert infos["leader_0"]["collision"]
    assert all(i["reward_team_collision"] == -10.0 for i in infos.values())
    assert all(i["reward_collision"] == 0.0 for i in infos.values())


@pytest.mark.parametrize("k", [0, 2, 7])
def test_fused_leader_blocks_equal_the_pure_blocks(k):
    rng = np.random.default_rng(k)
    x, v = rng.normal(size=(4, 6, 2)) * 3, rng.normal(size=(4, 6, 2))
    rects = np.sort(rng.normal(size=(4, 2, 4)), axis=-1)
    A = comm_adjacency([[0, 2]], 3)
    want = np.concatenate(
        [
            other_leaders_block(x, v, 3, A),
            nearest_agents_block(x, v, 3, k, 4.0),
            wall_block(x[:, :3], rects),
        ],
        axis=-1,
    )
    np.testing.assert_array_equal(leader_blocks(x, v, 3, A, k, 4.0, rects), want)

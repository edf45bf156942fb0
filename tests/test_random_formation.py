"""Random formations redrawn at every reset (cplx_marl.envs.random_formation).

The PettingZoo env and the SB3 vector env built on a ``[formation.random]`` file: seeded
draws, fixed spaces, PettingZoo's API test, SB3 auto-reset, the per-draw follower speed, and
the errors of bad files and configs.
"""

from __future__ import annotations

import warnings

import numpy as np
import pytest

pytest.importorskip("pettingzoo")
pytest.importorskip("stable_baselines3")

from pettingzoo.test import parallel_api_test  # noqa: E402

from cplx_marl.envs import formation_maneuver_v0  # noqa: E402
from cplx_marl.envs import random_formation as rfm  # noqa: E402
from cplx_marl.envs.config import ConfigError  # noqa: E402
from cplx_marl.envs.vector import make_sb3_vec_env  # noqa: E402
from cplx_marl.errors import ScenarioError  # noqa: E402
from cplx_marl.sampler import (  # noqa: E402
    RandomSpec,
    load_scenario_or_draw,
    random_draw_name,
    sample_scenario,
)
from cplx_marl.scenario import load_scenario  # noqa: E402

FOLLOWERS = dict(
    leaders="scripted", followers="agents", observation_layout="general", max_readers=8, dt=0.1
)


def _write(tmp_path, body: str, name: str = "rand.toml") -> str:
    path = tmp_path / name
    path.write_text(f'name = "rand"\n[formation.random]\n{body}\n')
    return str(path)


@pytest.fixture
def ranged(tmp_path) -> str:
    return _write(tmp_path, "n_range = [6, 9]\nfollower_speed_per_size = 3.0", "ranged.toml")


@pytest.fixture
def fixed(tmp_path) -> str:
    return _write(tmp_path, "n_range = [7, 7]", "fixed.toml")


def _nominal(env) -> np.ndarray:
    return np.asarray(env.resolved.scenario.formation.r)


def _rollout(env, seed: int, steps: int = 15) -> list[np.ndarray]:
    obs, _ = env.reset(seed=seed)
    rng = np.random.default_rng(123)
    out = [np.concatenate([obs[a] for a in env.agents])]
    for _ in range(steps):
        acts = {a: rng.uniform(-1, 1, 2).astype(np.float32) for a in env.agents}
        obs, *_ = env.step(acts)
        out.append(np.concatenate([obs[a] for a in env.agents]))
    return out


def test_same_seed_gives_the_same_formation_and_trajectory(ranged) -> None:
    a = formation_maneuver_v0.parallel_env(scenario=ranged, **FOLLOWERS)
    b = formation_maneuver_v0.parallel_env(scenario=ranged, **FOLLOWERS)
    assert isinstance(a, rfm.RandomFormationEnv)
    ta, tb = _rollout(a, 11), _rollout(b, 11)
    np.testing.assert_array_equal(_nominal(a), _nominal(b))
    for x, y in zip(ta, tb, strict=True):
        np.testing.assert_array_equal(x, y)
    np.testing.assert_array_equal(a.x, b.x)
    # reset() without a seed continues a seeded stream: the same next formation
    a.reset()
    b.reset()
    np.testing.assert_array_equal(_nominal(a), _nominal(b))


def test_the_draw_is_the_samplers_for_the_episode_seed(ranged) -> None:
    env = formation_maneuver_v0.parallel_env(scenario=ranged, **FOLLOWERS)
    _, infos = env.reset(seed=4)
    want = sample_scenario(RandomSpec(n_range=(6, 9)), 4, name="rand").scenario
    np.testing.assert_array_equal(_nominal(env), want.formation.r)
    info = infos[env.agents[0]]
    assert info["formation_seed"] == 4 and info["formation_n"] == want.n
    assert len(env.agents) == want.n - want.m


def test_two_seeds_differ_with_the_same_observation_size(ranged) -> None:
    env = formation_maneuver_v0.parallel_env(scenario=ranged, **FOLLOWERS)
    shapes, nominals, counts = set(), [], set()
    for seed in range(6):
        obs, _ = env.reset(seed=seed)
        shapes |= {o.shape for o in obs.values()}
        nominals.append(_nominal(env))
        counts.add(len(env.agents))
        assert set(env.agents) <= set(env.possible_agents)
        assert env.state().shape == env.state_space.shape
    assert shapes == {env.observation_space("follower_0").shape} == {(16 + 3 * 8,)}
    assert len(counts) > 1  # n is redrawn too: agents are a subset of possible_agents
    assert not np.array_equal(nominals[0][:6], nominals[1][:6])
    assert len(env.possible_agents) == 9 - 3


def test_parallel_api_test_passes(ranged) -> None:
    env = formation_maneuver_v0.parallel_env(scenario=ranged, **FOLLOWERS)
    with warnings.catch_warnings():
        # the drawn formation has fewer agents than the largest draw, by design
        warnings.filterwarnings("ignore", message="No agents present but not all")
        parallel_api_test(env, num_cycles=120)


def test_follower_speed_scales_with_the_drawn_size(ranged) -> None:
    env = formation_maneuver_v0.parallel_env(scenario=ranged, **FOLLOWERS)
    ratios = set()
    for seed in range(3):
        env.reset(seed=seed)
        r = _nominal(env)
        size = np.max(np.abs(r - r.mean()))
        ratios.add(round(env.resolved.max_follower_speed / size, 12))
    assert ratios == {3.0}


def test_vec_env_shapes_auto_reset_and_redraw(ranged) -> None:
    venv = make_sb3_vec_env("follower", 3, seed=0, scenario=ranged, **FOLLOWERS)
    assert isinstance(venv, rfm.RandomFormationVecEnv)
    sizes = rfm.slot_sizes(venv.slots[0].rf, 3)
    assert [n for n, _ in sizes] == [6, 8, 9] or [n for n, _ in sizes] == [6, 7, 9]
    assert venv.num_envs == sum(n - m for n, m in sizes)
    obs = venv.reset()
    assert obs.shape == (venv.num_envs, 40) and obs.dtype == np.float32
    first = [e.resolved.scenario.formation.r.copy() for e in venv.engines]
    steps = int(round(10.0 / 0.1))
    for t in range(steps):
        obs, rew, done, infos = venv.step(np.zeros((venv.num_envs, 2), np.float32))
        assert obs.shape == (venv.num_envs, 40) and rew.shape == (venv.num_envs,)
        assert done.dtype == np.bool_ and len(infos) == venv.num_envs
        assert np.isfinite(obs).all() and np.isfinite(rew).all()
        if t < steps - 1:
            assert not done.any()
    assert done.all()
    for info, o in zip(infos, obs, strict=True):
        assert info["TimeLimit.truncated"] is True
        assert info["episode"]["l"] == steps
        assert info["terminal_observation"].shape == (40,)
        assert not np.array_equal(info["terminal_observation"], o)  # the new draw's
        assert set(rfm.INFO_KEYS) <= set(info)
    for b, e in enumerate(venv.engines):
        assert e.resolved.scenario.n == sizes[b][0]  # a slot keeps its n ...
        assert not np.array_equal(e.resolved.scenario.formation.r, first[b])  # ... redrawn


def test_vec_env_is_seeded_and_matches_the_pettingzoo_env(fixed) -> None:
    def run(seed):
        venv = make_sb3_vec_env("follower", 2, seed=seed, scenario=fixed, **FOLLOWERS)
        out = [venv.reset()]
        rng = np.random.default_rng(0)
        for _ in range(5):
            out.append(venv.step(rng.uniform(-1, 1, (venv.num_envs, 2)))[0])
        return out

    for x, y in zip(run(7), run(7), strict=True):
        np.testing.assert_array_equal(x, y)
    venv = make_sb3_vec_env("follower", 2, seed=7, scenario=fixed, **FOLLOWERS)
    obs = venv.reset()
    env = formation_maneuver_v0.parallel_env(scenario=fixed, **FOLLOWERS)
    for b in range(2):  # slot b's first episode is the PettingZoo env's reset(seed=7 + b)
        o, _ = env.reset(seed=7 + b)
        k = venv.ks[b]
        want = np.stack([o[a] for a in env.agents])
        np.testing.assert_array_equal(obs[venv.offsets[b] : venv.offsets[b] + k], want)


def test_vec_env_trains_with_sb3_ppo(ranged) -> None:
    from stable_baselines3 import PPO
    from stable_baselines3.common.vec_env import VecMonitor, VecNormalize

    venv = VecNormalize(
        VecMonitor(make_sb3_vec_env("follower", 2, seed=1, scenario=ranged, **FOLLOWERS))
    )
    model = PPO("MlpPolicy", venv, n_steps=8, batch_size=venv.num_envs * 2, n_epochs=1, seed=0)
    model.learn(total_timesteps=venv.num_envs * 16)
    assert model.num_timesteps >= venv.num_envs * 16


def test_a_non_general_layout_is_an_error_naming_it(ranged) -> None:
    kw = {**FOLLOWERS, "observation_layout": "default"}
    with pytest.raises(ConfigError, match="observation_layout"):
        formation_maneuver_v0.parallel_env(scenario=ranged, **kw)
    with pytest.raises(ConfigError, match="observation_layout"):
        make_sb3_vec_env("follower", 2, scenario=ranged, **kw)


def test_explicit_follower_speed_with_speed_per_size_is_an_error(ranged) -> None:
    with pytest.raises(ConfigError, match="max_follower_speed"):
        formation_maneuver_v0.parallel_env(scenario=ranged, max_follower_speed=5.0, **FOLLOWERS)


def test_leader_agents_beside_learning_followers_are_refused(ranged) -> None:
    kw = {**FOLLOWERS, "leaders": "agents"}
    with pytest.raises(ConfigError, match="only agents"):
        make_sb3_vec_env("follower", 2, scenario=ranged, **kw)


@pytest.mark.parametrize(
    "body, key",
    [
        ("n_range = [6]", "n_range"),
        ("n_range = [9, 6]", "n_range"),
        ("n_range = [3, 6]", "n_range"),
        ("leaders_range = [1, 3]", "leaders_range"),
        ("packing = 0.9", "packing"),
        ("min_spacing = 0", "min_spacing"),
        ("scale_range = [-1, 2]", "scale_range"),
        ("maneuver_end = 12.0", "duration"),
        ("max_redraws = -1", "max_redraws"),
        ("n_rnage = [6, 9]", "n_rnage"),
        ("follower_speed_per_size = 0", "follower_speed_per_size"),
        ("follower_speed_per_size = true", "follower_speed_per_size"),
    ],
)
def test_bad_random_values_raise_errors_naming_the_key(tmp_path, body, key) -> None:
    path = _write(tmp_path, body)
    with pytest.raises(ScenarioError, match=key) as err:
        formation_maneuver_v0.parallel_env(scenario=path, **FOLLOWERS)
    assert "formation.random" in str(err.value)


def test_other_formation_keys_beside_random_are_errors(tmp_path) -> None:
    path = tmp_path / "mixed.toml"
    path.write_text("[formation]\ndim = 2\n[formation.random]\nn_range = [6, 9]\n")
    with pytest.raises(ScenarioError, match="formation.dim"):
        formation_maneuver_v0.parallel_env(scenario=str(path), **FOLLOWERS)


def test_a_random_file_loads_only_as_a_named_draw(ranged) -> None:
    with pytest.raises(ScenarioError, match="seed=S"):
        load_scenario(ranged)
    with pytest.raises(ScenarioError, match="load_scenario_or_draw"):
        load_scenario(random_draw_name(ranged, 5, n=8))
    sc = load_scenario_or_draw(random_draw_name(ranged, 5, n=8))
    want = sample_scenario(RandomSpec(n_range=(8, 8)), 5).scenario
    np.testing.assert_array_equal(sc.formation.r, want.formation.r)
    assert load_scenario_or_draw("paper_2d").n == 6
    with pytest.raises(ScenarioError, match="n_range"):
        load_scenario_or_draw(random_draw_name(ranged, 5, n=12))
    with pytest.raises(ScenarioError, match="seed"):
        load_scenario_or_draw(ranged + "#n=8")


def test_a_draw_with_too_many_readers_is_redrawn(tmp_path, monkeypatch) -> None:
    path = _write(tmp_path, "n_range = [12, 12]")
    env = formation_maneuver_v0.parallel_env(scenario=path, **{**FOLLOWERS, "max_readers": 2})
    redrawn = 0
    for seed in range(6):
        _, infos = env.reset(seed=seed)
        redrawn += infos[env.agents[0]]["formation_reader_redraws"]
        assert rfm._most_readers(env.resolved.scenario.formation) <= 2
    assert redrawn > 0  # some draws at n = 12 have a follower with 3 or more readers
    monkeypatch.setattr(rfm, "MAX_READER_REDRAWS", 0)
    with pytest.raises(ConfigError, match="max_readers"):
        for seed in range(50):
            env.reset(seed=seed)

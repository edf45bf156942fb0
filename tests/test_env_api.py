"""PettingZoo / Gymnasium / SB3 API conformance of formation_maneuver_v0, every combination."""

from __future__ import annotations

import functools
import pickle
import types
import warnings

import numpy as np
import pytest

pettingzoo = pytest.importorskip("pettingzoo")
from pettingzoo.test import (  # noqa: E402
    api_test,
    max_cycles_test,
    parallel_api_test,
    parallel_seed_test,
    render_test,
)

import cplx_marl.envs  # noqa: E402,F401  (registers the env)
from cplx_marl.envs import formation_maneuver_v0 as fm  # noqa: E402

#: Warnings PettingZoo's testers emit for deliberate choices: unbounded Box observations (as
#: MPE), different observation sizes for leaders and followers, headless "human" rendering.
EXPECTED = (
    "infinity",
    "different observation space sizes",
    "different shapes",
    "no interactive display",
)

COMBOS = [
    dict(leaders="agents", followers="analytical"),
    dict(leaders="scripted", followers="agents"),
    dict(leaders="agents", followers="agents"),
    dict(leaders="agents", leader_action="maneuver", followers="analytical"),
]
CASES = [dict(task=task, **c) for task in ("track", "passage") for c in COMBOS]
CASES_3D = [
    dict(scenario="paper_3d", task="track", leaders="agents", followers="agents"),
    dict(scenario="paper_3d", task="passage", leader_action="maneuver"),
]


def _ids(case):
    return "-".join(str(v) for v in case.values())


@pytest.fixture(autouse=True)
def _expected_warnings():
    with warnings.catch_warnings():
        for text in EXPECTED:
            warnings.filterwarnings("ignore", message=f".*{text}.*")
        yield


@pytest.mark.parametrize("case", CASES + CASES_3D, ids=_ids)
def test_pettingzoo_api_suite(case):
    kw = dict(case, max_cycles=25)
    parallel_api_test(fm.parallel_env(**kw), num_cycles=25)
    parallel_seed_test(functools.partial(fm.parallel_env, **kw), num_cycles=10)
    api_test(fm.env(**kw), num_cycles=10)
    env = fm.parallel_env(**kw)
    assert set(env.possible_agents) and all(
        env.observation_space(a).dtype == np.float32 for a in env.possible_agents
    )


@pytest.mark.parametrize("case", CASES + CASES_3D[:1], ids=_ids)
def test_render_and_max_cycles(case):
    render_test(functools.partial(fm.env, **case))
    mod = types.SimpleNamespace(
        parallel_env=functools.partial(fm.parallel_env, **case),
        env=functools.partial(fm.env, **case),
    )
    max_cycles_test(mod)


@pytest.mark.parametrize("case", CASES + CASES_3D, ids=_ids)
def test_pickle_round_trip_continues_identically(case):
    env = fm.parallel_env(**case)
    env.reset(seed=3)
    rng = np.random.default_rng(0)
    acts = [
        {a: rng.uniform(-1, 1, env.action_space(a).shape) for a in env.agents} for _ in range(4)
    ]
    env.step(acts[0])
    clone = pickle.loads(pickle.dumps(env))
    assert clone.config == env.config
    for act in acts[1:]:
        o1, r1, *_ = env.step(act)
        o2, r2, *_ = clone.step(act)
        assert r1 == r2
        for a in o1:
            np.testing.assert_array_equal(o1[a], o2[a])
    np.testing.assert_array_equal(env.state(), clone.state())


def test_registry_make_parallel_and_aec():
    par = pettingzoo.make("parallel", "cplx_marl/formation_maneuver-v0", task="passage")
    assert isinstance(par, fm.FormationManeuverEnv) and par.config.task == "passage"
    aec = pettingzoo.make("aec", "cplx_marl/formation_maneuver-v0", followers="agents")
    assert isinstance(aec, pettingzoo.AECEnv)
    aec.reset(seed=0)
    assert aec.agent_selection == "leader_0"
    assert "follower_2" in aec.possible_agents


def test_state_space_contains_state():
    for case in CASES[:2] + CASES_3D[:1]:
        env = fm.parallel_env(**case)
        env.reset(seed=0)
        s = env.state()
        assert s.dtype == np.float32 and env.state_space.contains(s)
        assert s.shape == env.state_space.shape


@pytest.mark.parametrize(
    "kw",
    [dict(), dict(task="passage"), dict(leader_action="maneuver"), dict(scenario="paper_3d")],
    ids=_ids,
)
def test_gymnasium_and_sb3_check_env_on_leader_group(kw):
    pytest.importorskip("stable_baselines3")
    import torch

    torch.set_num_threads(1)
    from gymnasium.utils.env_checker import check_env as gym_check
    from stable_baselines3.common.env_checker import check_env as sb3_check

    from cplx_marl.envs.wrappers import LeaderGroupEnv

    env = LeaderGroupEnv(**kw)
    gym_check(env, skip_render_check=True)
    sb3_check(LeaderGroupEnv(**kw), warn=False)
    d = env.env.dim
    want = d + 2 if kw.get("leader_action") == "maneuver" else env.env.m * d
    assert env.action_space.shape == (want,)


def test_leader_group_wrapper_needs_follower_policies():
    from cplx_marl.envs.wrappers import LeaderGroupEnv

    with pytest.raises(ValueError, match="follower_policies needs a policy for follower_0"):
        LeaderGroupEnv(followers="agents")
    with pytest.raises(ValueError, match="leaders must be 'agents'"):
        LeaderGroupEnv(leaders="scripted", followers="agents")


@pytest.mark.parametrize("task", ["track", "passage"])
def test_reset_infos_have_the_step_info_keys(task: str) -> None:
    """Wrappers (TorchRL's PettingZooWrapper) build their info spec from the reset infos."""
    env = fm.parallel_env(task=task, followers="agents")
    _, infos0 = env.reset(seed=0)
    _, _, _, _, infos1 = env.step({a: env.action_space(a).sample() * 0 for a in env.agents})
    for a in env.possible_agents:
        assert list(infos0[a]) == list(infos1[a])
        assert all(infos0[a][k] == 0.0 for k in infos0[a] if k.startswith("reward_"))

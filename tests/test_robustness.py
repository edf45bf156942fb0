"""Misuse of the env's views fails where it happens, with a message naming what is wrong.

The AEC env, the vector envs and the single-agent wrapper check each action, the reset
arguments and the call order at entry, and stay usable after refusing bad input.
"""

from __future__ import annotations

import copy
import pickle

import numpy as np
import pytest

from cplx_marl.envs import formation_maneuver_v0 as fm
from cplx_marl.envs.formation_maneuver import ActionError
from cplx_marl.envs.vector import make_gym_vector_env, make_sb3_vec_env
from cplx_marl.envs.wrappers import LeaderGroupEnv
from cplx_marl.errors import FormationError, ScenarioError
from cplx_marl.scenario import load_scenario


# ---------------------------------------------------------------------- AEC env
def test_aec_rejects_a_bad_action_at_its_own_step_and_stays_usable():
    env = fm.env(max_cycles=5)
    env.reset(seed=0)
    assert env.agent_selection == "leader_0"
    with pytest.raises(ActionError, match=r"action of agent 'leader_0' is not finite"):
        env.step(np.array([np.nan, 0.0]))
    assert env.agent_selection == "leader_0"  # nothing stored, still leader_0's turn
    for _ in range(3):  # a full cycle of valid actions now works
        env.step(np.zeros(2))
    assert env.agent_selection == "leader_0"
    assert env.unwrapped.steps == 1
    with pytest.raises(ActionError, match=r"agent 'leader_0' has shape \(3,\)"):
        env.step(np.zeros(3))
    with pytest.raises(ActionError, match=r"agent 'leader_0' is complex"):
        env.step(np.array([1 + 1j, 0]))
    env.step(np.zeros(2))
    env.step(np.zeros(2))
    with pytest.raises(ActionError, match=r"agent 'leader_2' is not numeric"):
        env.step("go")
    env.step(np.zeros(2))
    assert env.unwrapped.steps == 2


def test_aec_runs_to_the_end_with_none_for_done_agents():
    env = fm.env(max_cycles=2)
    env.reset(seed=0)
    for _agent in env.agent_iter(20):
        _, _, term, trunc, _ = env.last()
        env.step(None if term or trunc else np.zeros(2))
    assert env.unwrapped.agents == []


# ---------------------------------------------------------------------- step before reset
def test_pettingzoo_env_step_before_reset_says_so():
    env = fm.parallel_env()
    with pytest.raises(ActionError, match=r"step\(\) called before reset\(\)"):
        env.step({a: np.zeros(2) for a in env.possible_agents})


def test_sb3_vec_env_step_before_reset_raises():
    venv = make_sb3_vec_env("leader", 2, seed=0)
    with pytest.raises(ActionError, match=r"step\(\) called before reset\(\): call reset"):
        venv.step(np.zeros((venv.num_envs, 2)))
    venv.reset()
    venv.step(np.zeros((venv.num_envs, 2)))


def test_gym_vector_env_step_before_reset_raises():
    venv = make_gym_vector_env(2, seed=0)
    with pytest.raises(ActionError, match=r"step\(\) called before reset\(\): call reset"):
        venv.step(np.zeros(venv.action_space.shape))
    venv.reset()
    venv.step(np.zeros(venv.action_space.shape))


# ---------------------------------------------------------------------- action shapes
def test_sb3_vec_env_refuses_a_transposed_action_array():
    venv = make_sb3_vec_env("leader", 2, seed=0)  # 6 sub-envs, action_dim 2
    venv.reset()
    a = np.zeros((venv.num_envs, 2))
    with pytest.raises(ActionError, match=r"actions have shape \(2, 6\), expected \(6, 2\)"):
        venv.step(a.T)
    with pytest.raises(ActionError, match=r"actions have shape \(12,\), expected \(6, 2\)"):
        venv.step(a.reshape(-1))
    venv.step(a)


def test_sb3_vec_env_takes_a_flat_action_array_only_for_one_dimensional_actions():
    venv = make_sb3_vec_env("leader", 2, seed=0)
    venv.reset()
    with pytest.raises(ActionError, match=r"expected \(6, 2\)"):
        venv.step(np.zeros(6))
    # action_dim == 1 nowhere in this env's groups; the rule itself:
    venv.action_space = type(venv.action_space)(-1.0, 1.0, (1,), np.float32)
    venv.step_async(np.zeros(venv.num_envs))
    assert venv._actions.shape == (venv.num_envs, 1)


# ---------------------------------------------------------------------- complex / odd dtypes
BAD_DTYPE_ACTIONS = [
    (np.array([0.5 + 0.5j, 0.0]), "is complex"),
    (np.array([0.5, 0.0], dtype=object), "is not numeric"),
    (np.array(["0.5", "0"]), "is not numeric"),
    (np.array([True, False]), "is not numeric"),
]


@pytest.mark.parametrize("bad, match", BAD_DTYPE_ACTIONS)
def test_pettingzoo_env_refuses_complex_and_non_numeric_actions(bad, match):
    env = fm.parallel_env()
    env.reset(seed=0)
    acts = {a: np.zeros(2) for a in env.agents}
    acts["leader_1"] = bad
    with pytest.raises(ActionError, match=rf"action of agent 'leader_1' {match}"):
        env.step(acts)
    env.step({a: np.zeros(2) for a in env.agents})


def test_pettingzoo_env_complex_action_all_agents_names_the_first():
    env = fm.parallel_env()
    env.reset(seed=0)
    with pytest.raises(ActionError, match=r"agent 'leader_0' is complex"):
        env.step({a: np.zeros(2, dtype=complex) for a in env.agents})


@pytest.mark.parametrize("bad, match", BAD_DTYPE_ACTIONS)
def test_leader_group_env_refuses_complex_and_non_numeric_actions(bad, match):
    env = LeaderGroupEnv()
    env.reset(seed=0)
    joint = np.concatenate([bad, bad, bad])
    with pytest.raises(ActionError, match=rf"joint action of the leader group {match}"):
        env.step(joint)
    env.step(np.zeros(6))


@pytest.mark.parametrize("bad, match", BAD_DTYPE_ACTIONS)
def test_vector_envs_refuse_complex_and_non_numeric_actions(bad, match):
    venv = make_sb3_vec_env("leader", 1, seed=0)
    venv.reset()
    with pytest.raises(ActionError, match=rf"actions {match}"):
        venv.step(np.stack([bad] * venv.num_envs))
    gvenv = make_gym_vector_env(1, seed=0)
    gvenv.reset()
    with pytest.raises(ActionError, match=rf"actions {match}"):
        gvenv.step(np.concatenate([bad] * 3)[None])


# ---------------------------------------------------------------------- make_gym_vector_env seed
def test_gym_vector_env_seed_is_state_pickles_before_reset_and_copies_independently():
    venv = make_gym_vector_env(2, seed=5, max_cycles=4)
    clone = pickle.loads(pickle.dumps(venv))  # before the first reset
    twin = copy.deepcopy(venv)
    obs, _ = venv.reset()
    np.testing.assert_array_equal(clone.reset()[0], obs)
    np.testing.assert_array_equal(twin.reset()[0], obs)
    a = np.full(venv.action_space.shape, 0.3)
    x = venv.engine.x.copy()
    twin.step(a)  # the twin's reset and step leave the original alone
    np.testing.assert_array_equal(venv.engine.x, x)
    ref = make_gym_vector_env(2, max_cycles=4).reset(seed=5)[0]
    np.testing.assert_array_equal(obs, ref)
    venv.step(a)
    later, _ = venv.reset()  # later resets continue the generators, the seed is not reused
    assert not np.array_equal(later, obs)


# ---------------------------------------------------------------------- reset_mask
@pytest.mark.parametrize(
    "mask, match",
    [
        (np.array([True, False]), r"reset_mask: must have shape \(3,\) \(num_envs\), got \(2,\)"),
        (np.array([True, False, True, False]), r"reset_mask: must have shape \(3,\)"),
        (np.array([1, 0, 1]), r"reset_mask: must be a bool array, got dtype int"),
        (np.array([[True, False, True]]), r"reset_mask: must have shape \(3,\)"),
        (np.zeros(3, dtype=bool), r"reset_mask: must contain at least one True"),
    ],
)
def test_gym_vector_env_reset_mask_is_checked(mask, match):
    venv = make_gym_vector_env(3, seed=0)
    venv.reset()
    with pytest.raises(FormationError, match=match):
        venv.reset(options={"reset_mask": mask})
    venv.reset(options={"reset_mask": np.array([False, True, False])})


def test_gym_vector_env_reset_mask_before_first_reset_is_refused():
    venv = make_gym_vector_env(3, seed=0)
    with pytest.raises(FormationError, match=r"reset_mask: given before the first reset"):
        venv.reset(options={"reset_mask": np.ones(3, dtype=bool)})
    venv.reset()


# ---------------------------------------------------------------------- scenario file name
def test_utf16_scenario_error_starts_with_the_file_name(tmp_path):
    src = load_scenario("paper_2d").to_toml()
    path = tmp_path / "wide.toml"
    path.write_text(src, encoding="utf-16")
    with pytest.raises(ScenarioError, match=r"^wide\.toml: not a UTF-8 text file") as info:
        load_scenario(path)
    assert str(path) in str(info.value)  # the full path is still given, after the reason

"""Bad input to formation_maneuver_v0 fails early with a message naming agent and problem."""

from __future__ import annotations

import numpy as np
import pytest

from cplx_marl.envs import formation_maneuver_v0 as fm
from cplx_marl.errors import FormationError


@pytest.fixture
def env():
    e = fm.parallel_env(followers="agents")
    e.reset(seed=0)
    return e


def _zeros(env):
    return {a: np.zeros(env.action_space(a).shape) for a in env.agents}


@pytest.mark.parametrize(
    "bad, match",
    [
        (np.array([np.nan, 0.0]), r"action of agent 'leader_1' is not finite: \[nan, 0.0\]"),
        (np.array([np.inf, 0.0]), r"action of agent 'leader_1' is not finite"),
        (np.zeros(3), r"action of agent 'leader_1' has shape \(3,\), expected \(2,\)"),
        ("fast", r"action of agent 'leader_1' is not numeric"),
        (None, r"missing action for live agent 'leader_1'"),
    ],
)
def test_bad_action_names_agent_and_leaves_state(env, bad, match):
    before = env.x.copy()
    acts = _zeros(env)
    acts["leader_1"] = bad
    with pytest.raises(ValueError, match=match):
        env.step(acts)
    np.testing.assert_array_equal(env.x, before)
    assert np.all(np.isfinite(env.state()))
    env.step(_zeros(env))  # still usable
    assert env.steps == 1


def test_missing_and_unknown_agents(env):
    acts = _zeros(env)
    del acts["follower_2"]
    with pytest.raises(ValueError, match="missing action for live agent 'follower_2'"):
        env.step(acts)
    acts = {**_zeros(env), "leader_7": np.zeros(2)}
    with pytest.raises(
        ValueError,
        match="unknown agent 'leader_7'; this environment's agents are leader_0, leader_1",
    ):
        env.step(acts)
    with pytest.raises(ValueError, match="unknown agent 'bob'"):
        env.action_space("bob")


def test_out_of_box_actions_are_clipped_not_rejected(env):
    acts = _zeros(env)
    acts["leader_0"] = np.array([5.0, -5.0])
    x0 = env.x[0].copy()
    env.step(acts)
    np.testing.assert_allclose(env.x[0] - x0, env.dt * env.max_leader_speed * np.array([1, -1]))


def test_step_after_episode_end_raises():
    env = fm.parallel_env(max_cycles=2)
    env.reset(seed=0)
    for _ in range(2):
        env.step(_zeros(env))
    assert env.agents == []
    with pytest.raises(ValueError, match="finished episode"):
        env.step({})


@pytest.mark.parametrize(
    "kwargs, match",
    [
        (
            dict(leaders="scripted", followers="analytical"),
            "at least one group must be 'agents'.*core simulator's job.*cplx-marl simulate",
        ),
        (dict(task="orbit"), "argument 'task': must be one of 'track', 'passage', got 'orbit'"),
        (dict(dt=-0.1), "argument 'dt': must be > 0, got -0.1"),
        (dict(dt=float("nan")), "argument 'dt': must be finite"),
        (dict(follower_law="ff1", follower_gain=0.0), "argument 'follower_gain'.*alpha_1"),
        (dict(follower_gain=-2.0), "argument 'follower_gain': must be >= 0"),
        (dict(max_cycles=0), "argument 'max_cycles': must be >= 1"),
        (dict(max_cycles=2.5), "argument 'max_cycles': must be an integer"),
        (
            dict(leaders="scripted", followers="agents", leader_action="maneuver"),
            "argument 'leader_action'",
        ),
        (dict(reward_weights={"speed": 1.0}), "unknown term 'speed'"),
        (dict(reward_weights={"collision": -1.0}), r"reward_weights\['collision'\].*>= 0"),
        (dict(scale_bounds=(2.0, 3.0)), "h_min < 1 < h_max"),
        (dict(render_mode="ansi"), "argument 'render_mode'"),
        (dict(speed=3), "unknown argument 'speed'; arguments are scenario, task"),
        (dict(scenario="no_such_scenario"), "no such scenario file"),
        (dict(task="passage", gap_width=0.5), "gap_width=0.5 is too narrow"),
    ],
)
def test_invalid_config(kwargs, match):
    with pytest.raises(FormationError, match=match):
        fm.parallel_env(**kwargs)


def test_ff1_gain_from_scenario_checked_after_resolution(tmp_path):
    from cplx_marl.scenario import load_scenario

    text = (
        load_scenario("paper_2d").to_toml().replace('follower_law = "ff3"', 'follower_law = "ff1"')
    )
    path = tmp_path / "ok.toml"
    path.write_text(text)
    env = fm.parallel_env(scenario=str(path))
    assert env.follower_law == "ff1" and env.follower_gain > 0


def test_non_localizable_scenario_is_rejected(tmp_path):
    from cplx_marl.scenario import load_scenario

    text = load_scenario("paper_2d").to_toml()
    # follower 5 reads two coinciding agents' positions -> W_ff singular (Assumption lle2)
    text = text.replace("[5, 3, 4]", "[5, 3, 3]")
    path = tmp_path / "bad.toml"
    path.write_text(text)
    with pytest.raises(FormationError, match="bad.toml: formation"):
        fm.parallel_env(scenario=str(path))

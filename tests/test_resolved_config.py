"""One resolved config (cplx_marl.envs.spec) read by the engine, the env, the vector envs and the
baselines; its defaults for the shipped scenarios are those the env always had."""

from __future__ import annotations

import numpy as np
import pytest

from cplx_marl.baselines import make_baseline_policies
from cplx_marl.envs import formation_maneuver_v0 as fm
from cplx_marl.envs.config import GROUP_ENV, FormationManeuverConfig
from cplx_marl.envs.spec import RESOLVED_ATTRIBUTES, ResolvedConfig, resolve

# (safety_radius, max_cycles, max_leader_speed, max_follower_speed), recorded before the
# settings were resolved in one place; the same for every group (leader, commander, follower).
DEFAULTS = {
    ("paper_2d", "track"): (0.27076729027880014, 1000, 10.346552980223432, 133.78822163480723),
    ("paper_2d", "passage"): (0.75, 2765, 10.346552980223432, 133.78822163480723),
    ("paper_3d", "track"): (0.7500012246015297, 1000, 10.249434310031141, 132.53240878608364),
    ("paper_3d", "passage"): (0.7504165509901817, 2790, 10.249434310031141, 132.53240878608364),
}


@pytest.mark.parametrize("group", sorted(GROUP_ENV))
@pytest.mark.parametrize("scenario, task", sorted(DEFAULTS))
def test_shipped_defaults_are_unchanged(scenario, task, group):
    env = fm.parallel_env(scenario=scenario, task=task, **GROUP_ENV[group])
    got = (env.safety_radius, env.max_cycles, env.max_leader_speed, env.max_follower_speed)
    # to rounding: the last bit of a nominal distance differs between machines' libm / BLAS
    assert got == pytest.approx(DEFAULTS[scenario, task], rel=1e-13, abs=0)
    assert got[1] == DEFAULTS[scenario, task][1]
    assert env.engine.safety_radius == env.safety_radius  # one source
    assert env.agent_radius == 0.5 * env.safety_radius


def test_env_and_engine_attributes_read_the_resolved_config():
    env = fm.parallel_env(followers="agents", follower_law="barycentric_ff")
    rc = env.resolved
    assert isinstance(rc, ResolvedConfig) and env.engine.resolved is rc
    for name in RESOLVED_ATTRIBUTES:
        assert getattr(env, name) is getattr(rc, name), name
        assert getattr(env.engine, name) is getattr(rc, name), name
    assert rc.follower_family == "real" and rc.real_law is not None
    assert env.possible_agents == rc.possible_agents
    assert {a: env.observation_space(a).shape[0] for a in env.possible_agents} == {
        a: rc.observation_size(a.split("_")[0]) for a in rc.possible_agents
    }
    with pytest.raises(AttributeError):
        env.safety_radius = 1.0  # read-only: the resolved config is the one source


@pytest.mark.parametrize(
    "kw",
    [
        dict(task="track"),
        dict(task="passage"),
        dict(task="track", leader_action="maneuver"),
        dict(task="track", leaders="scripted", followers="agents", follower_law="ff1"),
        dict(task="track", leaders="scripted", followers="agents", follower_law="stress_ff"),
    ],
)
def test_baselines_from_the_resolved_config_act_as_from_the_env(kw):
    env = fm.parallel_env(**kw)
    from_env = make_baseline_policies(env)
    from_rc = make_baseline_policies(resolve(FormationManeuverConfig.from_kwargs(**kw)))
    assert sorted(from_env) == sorted(from_rc)
    obs, _ = env.reset(seed=1)
    for _ in range(3):
        acts = {a: from_env[a].predict(obs[a])[0] for a in env.agents}
        for a in env.agents:
            np.testing.assert_array_equal(from_rc[a].predict(obs[a])[0], acts[a])
        obs, *_ = env.step(acts)


def test_vector_env_builds_no_second_env_for_its_baselines(monkeypatch):
    from cplx_marl.baselines import make_baseline_policies
    from cplx_marl.envs import formation_maneuver
    from cplx_marl.envs.vector import group_config, make_sb3_vec_env

    def boom(*args, **kwargs):
        raise AssertionError("a second PettingZoo env was built")

    monkeypatch.setattr(formation_maneuver.FormationManeuverEnv, "__init__", boom)
    kw = dict(followers="agents", max_cycles=4)
    policies = make_baseline_policies(resolve(group_config("leader", **kw)))
    venv = make_sb3_vec_env("leader", 2, seed=0, other_policies=policies, **kw)
    venv.reset()
    venv.step(np.zeros((venv.num_envs, 2)))


def test_resolve_rejects_a_non_config():
    with pytest.raises(ValueError, match="config must be a FormationManeuverConfig"):
        resolve({"task": "track"})

"""The batched engine steps B formations exactly as B PettingZoo envs would, one by one."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from cplx_marl.envs import formation_maneuver_v0 as fm
from cplx_marl.envs.batched import FormationBatch
from cplx_marl.envs.config import ConfigError, FormationManeuverConfig

CASES = [
    dict(followers="agents", follower_law="ff1"),
    dict(task="passage", followers="agents"),
    dict(leader_action="maneuver"),
    dict(task="passage", leader_action="maneuver", max_shape_rate=0.2, scenario="paper_3d"),
    dict(task="passage", leaders="scripted", followers="agents", observation_noise=0.05),
    dict(scenario="paper_3d", followers="agents", observation_noise=0.05),
    dict(follower_law="ff1", substeps=2),
]


def _ids(case):
    return "-".join(f"{v}" for v in case.values())


def _zoo_rollout(kw, seed, actions):
    """Observations, rewards and states of one PettingZoo env under given action arrays."""
    env = fm.parallel_env(**kw)
    obs, _ = env.reset(seed=seed)
    out = [(obs, None, env.state())]
    for step in actions:
        acts = {a: step[a] for a in env.possible_agents}
        obs, rew, *_ = env.step(acts)
        out.append((obs, rew, env.state()))
    return env, out


@pytest.mark.parametrize("case", CASES, ids=_ids)
def test_batch_equals_pettingzoo_envs_formation_by_formation(case):
    kw = dict(case, max_cycles=12)
    B, seed = 3, 40
    eng = FormationBatch(FormationManeuverConfig.from_kwargs(**kw), B)
    env = fm.parallel_env(**kw)
    rng = np.random.default_rng(1)
    actions = [
        [
            {a: rng.uniform(-1.2, 1.2, env.action_space(a).shape) for a in env.possible_agents}
            for _ in range(10)
        ]
        for _ in range(B)
    ]
    groups = [(k, [a for a in env.possible_agents if a.startswith(k)]) for k in eng.kinds]
    batch_obs = [eng.reset(None, [seed + b for b in range(B)])]
    batch_rew, batch_state = [None], [eng.state()]
    for s in range(10):
        acts = {
            k: np.stack([np.stack([actions[b][s][a] for a in names]) for b in range(B)])
            for k, names in groups
        }
        res = eng.step(acts)
        batch_obs.append(eng.observe())
        batch_rew.append(res.rewards)
        batch_state.append(eng.state())
    for b in range(B):
        _, ref = _zoo_rollout(kw, seed + b, actions[b])
        for s, (obs, rew, state) in enumerate(ref):
            np.testing.assert_allclose(batch_state[s][b], state, rtol=1e-6, atol=1e-6)
            for kind, names in groups:
                for i, a in enumerate(names):
                    np.testing.assert_allclose(
                        batch_obs[s][kind][b, i], obs[a], rtol=1e-6, atol=1e-6
                    )
                    if rew is not None:
                        assert batch_rew[s][kind][b, i] == pytest.approx(rew[a], abs=1e-9)


def test_formations_reset_independently_and_reseed():
    eng = FormationBatch(FormationManeuverConfig.from_kwargs(followers="agents"), 4)
    eng.reset(None, [1, 2, 3, 4])
    x0 = eng.x.copy()
    assert np.abs(x0[0] - x0[1]).max() > 1e-3  # different seeds, different starts
    acts = {k: np.full((4, eng.counts[k], eng.action_sizes[k]), 0.5) for k in eng.kinds}
    for _ in range(3):
        eng.step(acts)
    moved = eng.x.copy()
    eng.reset(np.array([2]), [3])  # formation 2 only, same seed as before
    np.testing.assert_array_equal(eng.x[2], x0[2])
    np.testing.assert_array_equal(eng.x[[0, 1, 3]], moved[[0, 1, 3]])
    assert eng.steps.tolist() == [3, 3, 0, 3]
    eng.reset(np.array([2]), [None])  # continue formation 2's stream: a new episode
    assert np.abs(eng.x[2] - x0[2]).max() > 1e-3


def test_truncation_at_max_cycles_and_success_termination_are_per_formation():
    eng = FormationBatch(FormationManeuverConfig.from_kwargs(max_cycles=3), 2)
    eng.reset(None, [0, 1])
    acts = {"leader": np.zeros((2, 3, 2))}
    eng.step(acts)
    eng.reset(np.array([1]), [None])
    eng.step(acts)
    res = eng.step(acts)
    assert res.truncated.tolist() == [True, False] and not res.terminated.any()


def test_non_finite_state_names_formation_and_is_not_applied():
    eng = FormationBatch(FormationManeuverConfig.from_kwargs(followers="agents"), 2)
    # the config rejects such speeds; bypass it to exercise the step's own guard
    eng.resolved = dataclasses.replace(eng.resolved, max_follower_speed=1e308)
    eng.reset(None, [0, 1])
    before = eng.x.copy()
    acts = {k: np.zeros((2, eng.counts[k], 2)) for k in eng.kinds}
    acts["follower"][1, 0] = 1.0
    eng.x[1, 3] = 1.79e308  # one more step (+ 1e306) overflows
    with (
        np.errstate(over="ignore"),
        pytest.raises(FloatingPointError, match="formation 1, agent 3 became non-finite"),
    ):
        eng.step(acts)
    assert eng.steps.tolist() == [0, 0]
    np.testing.assert_array_equal(eng.x[0], before[0])


def test_bad_batch_size():
    with pytest.raises(ConfigError, match="num_formations must be an integer >= 1"):
        FormationBatch(FormationManeuverConfig(), 0)

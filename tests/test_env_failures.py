"""Follower failures and graph repair in formation_maneuver_v0 (``failures``,
``failure_window``, ``repair``; docs/env-perturbations.md, envs/failures.py)."""

from __future__ import annotations

import numpy as np
import pytest
from pettingzoo.test import parallel_api_test

from cplx_marl.baselines import make_baseline_policies
from cplx_marl.envs import formation_maneuver_v0
from cplx_marl.envs.config import ConfigError
from cplx_marl.envs.formation_maneuver import ActionError
from cplx_marl.repair import repair as core_repair

FOLLOWERS = {"leaders": "scripted", "followers": "agents", "follower_law": "ff1"}


def make(**kw):
    return formation_maneuver_v0.parallel_env(**{**FOLLOWERS, **kw})


def run(env, seed, policies=None, steps=None):
    """Run with the ff1 baseline (or zero actions); returns per-step records."""
    obs, _ = env.reset(seed=seed)
    pol = make_baseline_policies(env) if policies is None else policies
    out = []
    while env.agents and (steps is None or len(out) < steps):
        acts = {a: pol[a].predict(obs[a], deterministic=True)[0] for a in env.agents}
        obs, rew, term, trunc, infos = env.step(acts)
        out.append(
            {
                "x": env.x.copy(),
                "v": env.v.copy(),
                "obs": obs,
                "rew": rew,
                "term": term,
                "trunc": trunc,
                "infos": infos,
                "agents": list(env.agents),
            }
        )
    return out


def fail_steps(env) -> dict[str, int]:
    """``{follower agent: failure step}`` of the current episode."""
    f = env.engine.failures
    m = env.m
    return {
        env.follower_agents[i - m]: int(f.fail_step[0, i])
        for i in range(m, env.n)
        if f.fail_step[0, i] < 10**15
    }


def seed_with_readers(env, want_read: bool = True) -> int:
    """A seed whose failed follower is read by another follower (paper_2d: agent 5 reads
    agents 3 and 4)."""
    nb = env.scenario.formation.neighbors
    for seed in range(50):
        env.reset(seed=seed)
        (a,) = fail_steps(env)
        i = env.m + env.follower_agents.index(a)
        if (i in nb) == want_read:
            return seed
    raise AssertionError("no seed found")


# ---------------------------------------------------------------------- off = identical
@pytest.mark.parametrize("extra", [{}, {"message_dropout": 0.3, "observation_noise": 0.05}])
def test_failures_zero_is_bit_identical(extra):
    a, b = make(**extra), make(failures=0, **extra)
    ra, rb = run(a, 4, steps=80), run(b, 4, steps=80)
    for p, q in zip(ra, rb, strict=True):
        assert np.array_equal(p["x"], q["x"])
        for k in p["obs"]:
            assert np.array_equal(p["obs"][k], q["obs"][k])
        assert p["rew"] == q["rew"]
        assert p["infos"] == q["infos"]
    assert b.engine.failures is None


def test_failures_leave_other_draws_unchanged_until_the_failure():
    """The failure stream is separate: initial state, noise and losses are the same as
    without failures up to the failure step."""
    kw = {"message_dropout": 0.3, "observation_noise": 0.05}
    a, b = make(**kw), make(failures=1, **kw)
    rb = run(b, 7)
    k = min(fail_steps(b).values())
    ra = run(a, 7, steps=k - 1)
    for p, q in zip(ra, rb[: k - 1], strict=True):
        assert np.array_equal(p["x"], q["x"])
        for name in p["obs"]:
            assert np.array_equal(p["obs"][name], q["obs"][name])
    assert not np.array_equal(rb[k - 1]["x"], run(a, 7, steps=k)[-1]["x"])


# ---------------------------------------------------------------------- failure semantics
def test_failed_follower_stops_terminates_once_and_leaves():
    env = make(failures=1)
    recs = run(env, 3)
    ((agent, k),) = fail_steps(env).items()
    i = env.m + env.follower_agents.index(agent)
    assert 1 <= k <= env.max_cycles
    frozen = recs[k - 2]["x"][i]  # the state after step k - 1
    for r in recs[k - 1 :]:
        assert np.array_equal(r["x"][i], frozen)
    # it moved before
    assert not np.array_equal(recs[k - 3]["x"][i], frozen)
    terms = [r["term"].get(agent) for r in recs]
    assert terms.count(True) == 1 and terms[k - 1] is True
    assert agent in recs[k - 1]["obs"] and agent in recs[k - 1]["rew"]
    assert recs[k - 1]["infos"][agent]["failed"] is True
    for r in recs[k - 1 :]:
        assert agent not in r["agents"]
    for r in recs[k:]:
        assert agent not in r["obs"] and agent not in r["rew"] and agent not in r["infos"]
    # the others go on to the end, and keep moving
    others = [a for a in env.possible_agents if a != agent]
    assert len(recs) == env.max_cycles
    assert set(recs[-1]["obs"]) == set(others)
    assert all(recs[-1]["trunc"][a] for a in others)
    j = env.m + env.follower_agents.index(others[0])
    assert not np.array_equal(recs[k]["x"][j], recs[-1]["x"][j])


def test_failure_draws_are_seeded_and_in_the_window():
    env = make(failures=2, failure_window=(0.3, 0.5))
    draws = {}
    for seed in range(6):
        env.reset(seed=seed)
        draws[seed] = fail_steps(env)
        env.reset(seed=seed)
        assert fail_steps(env) == draws[seed]
        assert len(draws[seed]) == 2
        T = env.max_cycles
        for k in draws[seed].values():
            assert round(0.3 * T) + 1 <= k <= round(0.5 * T) + 1
    assert len({tuple(sorted(d.items())) for d in draws.values()}) > 1
    env.reset(seed=None)  # continues the stream: a new draw, still valid
    assert len(fail_steps(env)) == 2


def test_action_for_a_failed_agent_is_an_error_naming_it():
    env = make(failures=1, failure_window=(0.0, 0.0))
    obs, _ = env.reset(seed=0)
    ((agent, k),) = fail_steps(env).items()
    assert k == 2
    zero = np.zeros(2, dtype=np.float32)
    for _ in range(k):
        obs, *_ = env.step(dict.fromkeys(env.agents, zero))
    assert agent not in env.agents
    with pytest.raises(ActionError, match=agent):
        env.step({**dict.fromkeys(env.agents, zero), agent: zero})
    env.step(dict.fromkeys(env.agents, zero))  # the live ones alone: fine


def test_readers_hold_the_failed_agents_last_packet():
    env = make(failures=1)
    seed = seed_with_readers(env)
    recs = run(env, seed)
    ((agent, k),) = fail_steps(env).items()
    i = env.m + env.follower_agents.index(agent)
    nb = env.scenario.formation.neighbors
    block = env.obs_model.layout("follower")
    assert block[0][0] == "neighbor_j_minus_self"
    d = env.dim
    for g, (j, kk) in enumerate(nb):
        if i not in (j, kk):
            continue
        reader = env.follower_agents[g]
        slot = 0 if j == i else 1
        frozen, last_v = recs[k - 2]["x"][i], recs[k - 2]["v"][i]
        assert np.abs(last_v).max() > 1e-3  # it was moving: a fresh packet would say 0
        vel = 2 * d + 4 + slot * d  # the neighbour-velocity block of this link
        for r in (recs[k], recs[k + 50], recs[-1]):
            own = r["x"][env.m + g]
            got = r["obs"][reader][slot * d : (slot + 1) * d]
            np.testing.assert_allclose(got, (frozen - own).astype(np.float32), rtol=1e-6)
            assert np.array_equal(r["v"][i], np.zeros(d))  # it does not move
            np.testing.assert_allclose(
                r["obs"][reader][vel : vel + d], last_v.astype(np.float32), rtol=1e-6
            )
        # before the failure the block followed the moving neighbour
        before = recs[k - 3]
        np.testing.assert_allclose(
            before["obs"][reader][slot * d : (slot + 1) * d],
            before["x"][i] - before["x"][env.m + g],
            rtol=1e-5,
        )


# ---------------------------------------------------------------------- repair
def live_errors(env, recs, agents):
    w = env.config.reward_weights.tracking
    return np.array([[-r["infos"][a]["reward_tracking"] / w for a in agents] for r in recs])


def test_repair_converges_to_the_repaired_targets():
    plain, fixed = (
        make(failures=1, failure_window=(0.2, 0.3)),
        make(failures=1, failure_window=(0.2, 0.3), repair=True),
    )
    seed = seed_with_readers(fixed)
    r0, r1 = run(plain, seed), run(fixed, seed)
    ((agent, k),) = fail_steps(fixed).items()
    live = [a for a in fixed.possible_agents if a != agent]
    e0, e1 = live_errors(plain, r0, live), live_errors(fixed, r1, live)
    # with repair every live follower converges (the leaders' maneuver ends before the end)
    assert e1[-1].max() < 1e-3
    # without it the readers of the frozen agent do not: their targets moved on
    assert e0[-1].max() > 100 * e1[-1].max()
    assert not r1[-1]["infos"][live[0]]["repair_failed"]
    # e_F of the rewards is the core's repaired formation's e_F on the live agents
    rep = fixed.engine.failures.repairs[0]
    assert rep.failed == (fixed.m + fixed.follower_agents.index(agent),)
    again = core_repair(fixed.scenario.formation, rep.failed)
    assert np.array_equal(again.live, rep.live) and again.rewired == rep.rewired
    x = r1[-1]["x"]
    p = x[rep.live, 0] + 1j * x[rep.live, 1]
    want = np.abs(rep.formation.follower_error(p))
    live_rows = [fixed.follower_agents[i - fixed.m] for i in rep.live[fixed.m :]]
    np.testing.assert_allclose(live_errors(fixed, r1[-1:], live_rows)[0], want, rtol=1e-12)


def test_rewired_followers_observe_new_neighbours_and_weights():
    env = make(failures=1, repair=True)
    seed = seed_with_readers(env)
    recs = run(env, seed)
    ((agent, k),) = fail_steps(env).items()
    rep = env.engine.failures.repairs[0]
    assert rep.rewired
    F, live, m, d = rep.formation, rep.live, env.m, env.dim
    for orig, (nj, nk) in rep.rewired.items():
        q = int(np.flatnonzero(live == orig)[0]) - F.m
        reader = env.follower_agents[orig - m]
        for r in (recs[k], recs[-1]):
            o, x = r["obs"][reader], r["x"]
            np.testing.assert_allclose(o[:d], x[nj] - x[orig], rtol=1e-5, atol=1e-6)
            np.testing.assert_allclose(o[d : 2 * d], x[nk] - x[orig], rtol=1e-5, atol=1e-6)
            w = F.weights[q]
            np.testing.assert_allclose(
                o[2 * d : 2 * d + 4], [w[0].real, w[0].imag, w[1].real, w[1].imag], rtol=1e-6
            )
        nominal = env.scenario.formation.neighbors[orig - m]
        assert set(nominal) != {nj, nk}


def test_no_repair_truncates_with_repair_failed():
    # every follower fails: after the last one no follower is left to repair (the core raises)
    env = formation_maneuver_v0.parallel_env(
        leaders="agents", followers="agents", failures=3, failure_window=(0.1, 0.3), repair=True
    )
    obs, _ = env.reset(seed=1)
    last = max(fail_steps(env).values())
    steps = 0
    while env.agents:
        obs, rew, term, trunc, infos = env.step(
            {a: np.zeros(2, dtype=np.float32) for a in env.agents}
        )
        steps += 1
    assert steps == last < env.max_cycles
    assert all(trunc.values())
    assert all(i["repair_failed"] for i in infos.values())
    assert "no follower is alive" in env.engine.failures.repair_failed[0]


# ---------------------------------------------------------------------- API
@pytest.mark.parametrize("repair", [False, True])
def test_parallel_api_with_failures(repair):
    env = make(failures=2, failure_window=(0.05, 0.4), repair=repair)
    parallel_api_test(env, num_cycles=200)


def test_vector_env_refuses_failures():
    from cplx_marl.envs.vector import make_sb3_vec_env

    with pytest.raises(ConfigError, match="'failures'"):
        make_sb3_vec_env("follower", num_formations=2, failures=1)


# ---------------------------------------------------------------------- bad values
@pytest.mark.parametrize(
    ("kw", "name"),
    [
        ({"failures": -1}, "failures"),
        ({"failures": 1.5}, "failures"),
        ({"failures": True}, "failures"),
        ({"failures": 4}, "failures"),  # paper_2d has 3 followers
        ({"failures": 1, "failure_window": (0.7, 0.2)}, "failure_window"),
        ({"failures": 1, "failure_window": (-0.1, 0.5)}, "failure_window"),
        ({"failures": 1, "failure_window": (0.1, 1.5)}, "failure_window"),
        ({"failures": 1, "failure_window": "ab"}, "failure_window"),
        ({"failures": 1, "failure_window": (0.1, float("nan"))}, "failure_window"),
        ({"failures": 1, "repair": "yes"}, "repair"),
        ({"repair": True}, "repair"),
        ({"failure_window": (0.1, 0.2)}, "failure_window"),
        ({"failures": 1, "follower_law": "barycentric"}, "failures"),
        ({"failures": 1, "repair": True, "observation_layout": "general"}, "repair"),
        ({"failures": 1, "repair": True, "scenario": "paper_3d"}, "repair"),
    ],
)
def test_bad_values_name_the_argument(kw, name):
    with pytest.raises(ConfigError, match=f"'{name}"):
        make(**kw)


def test_failures_need_follower_agents():
    with pytest.raises(ConfigError, match="'failures'"):
        formation_maneuver_v0.parallel_env(followers="analytical", failures=1)

"""The general follower layout's ``link_age`` block, the ``ff1-age`` baseline and the packet-age
term of the structured follower policy."""

from __future__ import annotations

import numpy as np
import pytest

from cplx_marl.baselines import run_episode
from cplx_marl.baselines.evaluate import make_baseline_policies
from cplx_marl.envs import formation_maneuver_v0
from cplx_marl.envs.config import ConfigError
from cplx_marl.errors import FormationError

ENV = {
    "task": "track",
    "leaders": "scripted",
    "followers": "agents",
    "dt": 0.05,
    "observation_layout": "general",
    "max_readers": 8,
    "max_cycles": 40,
}


def _env(**kw):
    return formation_maneuver_v0.parallel_env(**{**ENV, **kw})


def _age_block(env) -> slice:
    o = 0
    for name, size in env.unwrapped.resolved.obs_model.layout("follower"):
        if name == "link_age":
            return slice(o, o + size)
        o += size
    raise AssertionError("no link_age block")


def _rollout(env, seed: int, steps: int) -> list[np.ndarray]:
    """Follower observations ``(n_f, size)`` after reset and each step of seeded actions."""
    rng = np.random.default_rng(seed)
    obs, _ = env.reset(seed=seed)
    agents = sorted(a for a in env.agents if a.startswith("follower"))
    out = [np.stack([obs[a] for a in agents])]
    for _ in range(steps):
        acts = {a: rng.uniform(-0.3, 0.3, size=2).astype(np.float32) for a in env.agents}
        obs, *_ = env.step(acts)
        out.append(np.stack([obs[a] for a in agents]))
    return out


def test_the_age_is_the_delay_and_grows_while_a_packet_is_held() -> None:
    dt, k = 0.05, 2
    env = _env(delay_steps=k, link_age=True)
    ages = [o[:, _age_block(env)] for o in _rollout(env, 1, 6)]
    for t, a in enumerate(ages):  # a fresh packet is min(t, k) steps old
        np.testing.assert_allclose(a, min(t, k) * dt, atol=1e-7)
    env = _env(delay_steps=1, message_dropout=0.5, link_age=True)
    obs = _rollout(env, 2, 12)
    blocks = dict(env.unwrapped.resolved.obs_model.layout("follower"))
    assert blocks["link_age"] == 2
    age = _age_block(env)
    vel = {0: slice(8, 10), 1: slice(10, 12)}  # neighbor_j_velocity, neighbor_k_velocity
    held = fresh = 0
    for t in range(2, len(obs)):
        for link in (0, 1):
            now, before = obs[t][:, age][:, link], obs[t - 1][:, age][:, link]
            is_fresh = np.isclose(now, dt)  # delay 1: a packet that arrives is one step old
            is_held = np.isclose(now, before + dt)
            assert np.all(is_fresh | is_held)
            # a held packet is the same packet: the neighbour's velocity in it is unchanged
            np.testing.assert_array_equal(
                obs[t][is_held][:, vel[link]], obs[t - 1][is_held][:, vel[link]]
            )
            held, fresh = held + is_held.sum(), fresh + is_fresh.sum()
    assert held > 20 and fresh > 20  # both cases were exercised
    # without a delay or loss the block is 0
    env = _env(link_age=True)
    assert all(np.all(o[:, _age_block(env)] == 0) for o in _rollout(env, 3, 3))


def test_the_block_changes_nothing_else() -> None:
    # (with observation noise the draws would shift by the block's entries: same law, other
    # realisation)
    kw = {"delay_steps": 1, "message_dropout": 0.4}
    a, b = _env(**kw), _env(link_age=True, **kw)
    agent = "follower_0"
    assert b.observation_space(agent).shape[0] == a.observation_space(agent).shape[0] + 2
    age = _age_block(b)
    for oa, ob in zip(_rollout(a, 5, 8), _rollout(b, 5, 8), strict=True):
        np.testing.assert_array_equal(np.delete(ob, np.r_[age], axis=1), oa)


@pytest.mark.parametrize(
    "kw, words",
    [
        ({"link_age": "yes"}, "'link_age': must be a bool"),
        ({"link_age": True, "observation_layout": "default"}, "'link_age': is a block of the"),
    ],
)
def test_bad_link_age_names_the_argument(kw, words) -> None:
    with pytest.raises(ConfigError, match=words):
        _env(**kw)


def _positions(env, policies, seed: int) -> np.ndarray:
    return run_episode(env, policies, seed=seed, record=True).positions


def test_ff1_age_is_ff1_dc_under_a_delay_and_ff1_without_perturbation() -> None:
    env = _env(delay_steps=3, link_age=True)
    age = make_baseline_policies(env, follower_law="ff1", age_compensation=True)
    dc = make_baseline_policies(env, follower_law="ff1", delay_compensation=3)
    # (the ages are float32 in the observation: equal to float32 precision)
    np.testing.assert_allclose(_positions(env, age, 0), _positions(env, dc, 0), atol=1e-6)
    env = _env(link_age=True)
    age = make_baseline_policies(env, follower_law="ff1", age_compensation=True)
    ff1 = make_baseline_policies(env, follower_law="ff1")
    np.testing.assert_allclose(_positions(env, age, 1), _positions(env, ff1, 1), atol=1e-9)
    # under message loss the ages differ per link and the two laws part
    env = _env(message_dropout=0.5, link_age=True)
    age = make_baseline_policies(env, follower_law="ff1", age_compensation=True)
    ff1 = make_baseline_policies(env, follower_law="ff1")
    assert np.abs(_positions(env, age, 2) - _positions(env, ff1, 2)).max() > 1e-3


def test_ff1_age_needs_the_block() -> None:
    from cplx_marl.training.policies import _baselines_of

    env = _env(delay_steps=2)
    with pytest.raises(FormationError, match="'link_age' must be true"):
        _baselines_of("ff1-age", env.unwrapped.resolved)
    with pytest.raises(ValueError, match="link_age block"):
        make_baseline_policies(env, follower_law="ff1", age_compensation=True)


def test_the_policy_age_term_at_g_a_equal_g_p_is_ff1_age() -> None:
    """``GainExtractor`` with ff1's gains and ``g_a = g_p`` acts as the ``ff1-age`` law."""
    torch = pytest.importorskip("torch")
    pytest.importorskip("stable_baselines3")
    from cplx_marl.training.gain_policy import GainExtractor, ff1_gains

    env = _env(delay_steps=1, message_dropout=0.5, link_age=True)
    rows = np.concatenate(_rollout(env, 4, 10)[2:])
    rc = env.unwrapped.resolved
    g_v, g_p = ff1_gains(rc.scenario.alpha_1, rc.dt, rc.max_follower_speed, rc.length_scale)
    ex = GainExtractor(rows.shape[1], [8], g0=(g_v, g_p), feature_scale=10.0, age=True)
    base = make_baseline_policies(env, follower_law="ff1", age_compensation=True)["follower_0"]
    want = base.predict(rows)[0]
    with torch.no_grad():
        ex.g0[4] = g_p
        got = ex.forward_actor(torch.as_tensor(rows)).numpy()
        np.testing.assert_allclose(got, want, atol=2e-5)
        # at g_a = 0 it is the two-term law, which differs where packets are old
        ex.g0[4] = 0.0
        plain = ex.forward_actor(torch.as_tensor(rows)).numpy()
    assert np.abs(plain - want).max() > 1e-3

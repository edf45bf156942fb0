"""formation_maneuver_v0 behaves as the paper's closed loop: seeding, rewards, observations."""

from __future__ import annotations

import numpy as np
import pytest

from cplx_marl.dynamics import ff3_messages, ff3_own_term, ff3_velocity_per_agent
from cplx_marl.envs import formation_maneuver_v0 as fm


def _rollout(env, seed, steps=20):
    obs, _ = env.reset(seed=seed)
    rng = np.random.default_rng(123)
    out = [env.state()]
    for _ in range(steps):
        acts = {a: rng.uniform(-1, 1, env.action_space(a).shape) for a in env.agents}
        env.step(acts)
        out.append(env.state())
    return np.array(out)


@pytest.mark.parametrize(
    "kw",
    [
        dict(),
        dict(task="passage", followers="agents"),
        dict(scenario="paper_3d", observation_noise=0.05),
    ],
)
def test_same_seed_same_trajectory_different_seed_different_start(kw):
    a = _rollout(fm.parallel_env(**kw), seed=7)
    b = _rollout(fm.parallel_env(**kw), seed=7)
    c = _rollout(fm.parallel_env(**kw), seed=8)
    np.testing.assert_array_equal(a, b)
    assert np.abs(a[0] - c[0]).max() > 1e-3


def test_reward_is_sum_of_reported_terms_and_infos_complete():
    env = fm.parallel_env(task="passage", followers="agents")
    env.reset(seed=0)
    acts = {a: np.full(env.action_space(a).shape, 0.3) for a in env.agents}
    _, rew, _, _, infos = env.step(acts)
    for a in env.possible_agents:
        terms = {k: v for k, v in infos[a].items() if k.startswith("reward_")}
        assert set(terms) == {
            "reward_progress",
            "reward_formation",
            "reward_success",
            "reward_collision",
            "reward_effort",
        }
        assert rew[a] == pytest.approx(sum(terms.values()))
        assert terms["reward_effort"] == pytest.approx(-0.01 * 2 * 0.3**2)
        assert isinstance(infos[a]["collision"], bool)
        assert infos[a]["min_pairwise_distance"] > 0


def test_collision_flag_and_penalty():
    env = fm.parallel_env(initial_noise=0.0, safety_radius=100.0)
    env.reset(seed=0)
    _, rew, _, _, infos = env.step({a: np.zeros(2) for a in env.agents})
    assert infos["leader_0"]["collision"] is True
    assert infos["leader_0"]["reward_collision"] == -10.0


def test_follower_messages_sum_to_minus_zeta_as_in_core():
    """gamma_ijk + received gamma_gil = -zeta_F, from the obs (docs/paper-notes.md#ff3-messages)."""
    env = fm.parallel_env(leaders="scripted", followers="agents", initial_noise=0.5)
    obs, _ = env.reset(seed=2)
    F = env.scenario.formation
    p = env.x[:, 0] + 1j * env.x[:, 1]
    core = ff3_velocity_per_agent(F, p, 0.0)  # alpha_2 = 0: u itself
    lay = dict(env.obs_model.layout("follower"))
    assert lay["messages"] == 2 * env.obs_model.max_readers
    for g in range(F.n_f):
        o = obs[f"follower_{g}"].astype(float)
        dj, dk = o[0] + 1j * o[1], o[2] + 1j * o[3]
        wj, wk = o[4] + 1j * o[5], o[6] + 1j * o[7]
        R = env.obs_model.max_readers
        msg = o[12 : 12 + 2 * R].reshape(R, 2)
        u = np.conj(wj + wk) * (wj * dj + wk * dk) + np.sum(msg[:, 0] + 1j * msg[:, 1])
        assert u == pytest.approx(core[g], abs=1e-5)
    np.testing.assert_allclose(
        np.sum(ff3_messages(F, p), axis=1) + np.conj(F.weights.sum(1)) * -F.residual(p),
        -F.zeta(p),
        atol=1e-12,
    )
    np.testing.assert_allclose(
        ff3_own_term(F, p) + ff3_messages(F, p).sum(axis=1), -F.zeta(p), atol=1e-12
    )


@pytest.mark.parametrize("scenario", ["paper_2d", "paper_3d"])
def test_follower_message_slots_are_the_cores(scenario):
    """The observation's message block is the core's ff3_messages, slot for slot (per channel)."""
    env = fm.parallel_env(
        scenario=scenario, leaders="scripted", followers="agents", initial_noise=0.7
    )
    obs, _ = env.reset(seed=4)
    om = env.obs_model
    R, per = om.max_readers, 2 if env.dim == 2 else 3
    blocks = {}
    o = 0
    for name, size in om.layout("follower"):
        blocks[name] = slice(o, o + size)
        o += size
    chans = env.ch.split(env.x)
    core = [ff3_messages(F, p) for F, p in zip(env.ch.formations, chans, strict=True)]
    for g in range(env.n_f):
        ob = obs[f"follower_{g}"].astype(float)
        msg = ob[blocks["messages"]].reshape(R, per)
        np.testing.assert_allclose(msg[:, 0] + 1j * msg[:, 1], core[0][g], atol=1e-5)
        if env.dim == 3:
            np.testing.assert_allclose(msg[:, 2], core[1][g], atol=1e-5)
        np.testing.assert_array_equal(ob[blocks["message_mask"]], om.tables[0].mask[g])


def test_analytical_ff3_followers_do_not_chatter_at_env_dt():
    """Backward-Euler ff3 (core): once sliding, e_F stays at rounding level at dt = 0.05."""
    from cplx_marl.baselines import make_baseline_policies

    env = fm.parallel_env(dt=0.05, follower_law="ff3")
    pol = make_baseline_policies(env)
    obs, _ = env.reset(seed=0)
    errs = []
    while env.agents:
        obs, *_, infos = env.step({a: pol[a].predict(obs[a])[0] for a in env.agents})
        p = env.x[:, 0] + 1j * env.x[:, 1]
        errs.append(np.abs(env.scenario.formation.follower_error(p)).max())
    errs = np.array(errs)
    first = int(np.argmax(errs < 1e-9))
    assert errs[first] < 1e-9 and first < len(errs) // 2
    assert errs[first:].max() < 1e-9  # no chattering band (explicit Euler: ~ alpha_2 dt = 7)


def test_rgb_frame_shows_leaders_and_followers():
    env = fm.parallel_env(task="passage", render_mode="rgb_array")
    env.reset(seed=0)
    frame = env.render()
    assert frame.dtype == np.uint8 and frame.ndim == 3 and frame.shape[2] == 3
    blue = np.all(np.abs(frame.astype(int) - (31, 95, 191)) < 30, axis=-1).sum()
    red = np.all(np.abs(frame.astype(int) - (200, 49, 43)) < 30, axis=-1).sum()
    dark = np.all(frame < 60, axis=-1).sum()  # walls
    assert blue > 20 and red > 20 and dark > 100
    env3 = fm.parallel_env(scenario="paper_3d", render_mode="rgb_array")
    env3.reset(seed=0)
    assert env3.render().shape == frame.shape
    env.close()
    env3.close()


def test_passage_success_terminates_all_agents():
    from cplx_marl.baselines import make_baseline_policies

    env = fm.parallel_env(task="passage", dt=0.05)
    pol = make_baseline_policies(env)
    obs, _ = env.reset(seed=5)
    while env.agents:
        obs, rew, term, trunc, infos = env.step({a: pol[a].predict(obs[a])[0] for a in env.agents})
    assert all(term.values()) and not any(trunc.values())
    assert infos["leader_0"]["success"] and infos["leader_0"]["reward_success"] == 10.0
    assert env.steps < env.max_cycles

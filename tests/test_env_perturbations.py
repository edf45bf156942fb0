"""Perturbations as env arguments: delayed and lossy follower links, actuator dynamics.

The env arguments ``delay_steps``, ``message_dropout``, ``max_accel``, ``dynamics`` and
``velocity_gain`` (docs/env-perturbations.md) have the semantics of the core's per-agent
simulator (cplx_marl.perturb). Checked here: level 0 is the unperturbed env bit for bit; a
positive level changes only what it should (delayed blocks are those of the state k steps
back, held packets are earlier ones, accelerations are bounded, the double integrator is
the hand integration); bad values name the argument; PettingZoo's API test; the vector env
and the random-formation env; the ff1 baseline's trend under delay is the core's.
"""

from __future__ import annotations

import math
import warnings

import numpy as np
import pytest

pytest.importorskip("pettingzoo")

from pettingzoo.test import parallel_api_test  # noqa: E402

from cplx_marl.baselines import make_baseline_policies  # noqa: E402
from cplx_marl.envs import formation_maneuver_v0 as fm  # noqa: E402
from cplx_marl.envs.config import ConfigError  # noqa: E402
from cplx_marl.perturb import MAX_DELAY_STEPS, Perturbations, simulate_perturbed  # noqa: E402

FOLLOWERS = dict(task="track", leaders="scripted", followers="agents")
ALL_AGENTS = dict(task="track", leaders="agents", followers="agents")


def _rollout(kw, steps=25, seed=3, action_seed=0):
    """Obs, rewards, infos and the states (x, v) after reset and each step, under fixed
    random actions (drawn apart from the env)."""
    env = fm.parallel_env(max_cycles=steps, **kw)
    obs, infos = env.reset(seed=seed)
    rng = np.random.default_rng(action_seed)
    out = {"obs": [obs], "rew": [], "infos": [infos], "x": [env.x.copy()], "v": [env.v.copy()]}
    while env.agents:
        acts = {a: rng.uniform(-1, 1, env.action_space(a).shape) for a in env.agents}
        obs, rew, _, _, infos = env.step(acts)
        for key, val in (("obs", obs), ("rew", rew), ("infos", infos)):
            out[key].append(val)
        out["x"].append(env.x.copy())
        out["v"].append(env.v.copy())
    out["env"] = env
    return out


def _assert_identical(a, b):
    assert len(a["obs"]) == len(b["obs"])
    for oa, ob in zip(a["obs"], b["obs"], strict=True):
        assert oa.keys() == ob.keys()
        for k in oa:
            np.testing.assert_array_equal(oa[k], ob[k])
    assert a["rew"] == b["rew"]
    assert a["infos"] == b["infos"]
    np.testing.assert_array_equal(np.array(a["x"]), np.array(b["x"]))


LEVEL_ZERO = [
    dict(delay_steps=0),
    dict(message_dropout=0.0),
    dict(max_accel=math.inf),
    dict(dynamics="single_integrator"),
    dict(delay_steps=0, message_dropout=0.0, max_accel=math.inf),
]
BASES = [
    FOLLOWERS,
    dict(FOLLOWERS, observation_layout="general", observation_noise=0.05),
    dict(ALL_AGENTS, scenario="paper_3d"),
]


@pytest.mark.parametrize("base", BASES, ids=["follower", "general+noise", "3d-all-agents"])
@pytest.mark.parametrize("level0", LEVEL_ZERO, ids=lambda kw: ",".join(kw))
def test_level_zero_is_the_unperturbed_env_bit_for_bit(base, level0):
    _assert_identical(_rollout(base), _rollout({**base, **level0}))


def _blocks(env):
    out, o = {}, 0
    for name, size in env.resolved.observation_layout("follower"):
        out[name] = slice(o, o + size)
        o += size
    return out


def _follower_obs(obs, env):
    return np.stack([obs[a] for a in env.follower_agents])


@pytest.mark.parametrize("k", [1, 3])
@pytest.mark.parametrize("scenario", ["paper_2d", "paper_3d"])
def test_delay_gives_the_neighbour_blocks_of_the_state_k_steps_back(k, scenario):
    run = _rollout(dict(FOLLOWERS, scenario=scenario, delay_steps=k), steps=12)
    env = run["env"]
    om, m, d = env.resolved.obs_model, env.m, env.dim
    b = _blocks(env)
    for t in range(len(run["obs"])):
        got = _follower_obs(run["obs"][t], env)
        src = max(t - k, 0)  # before k steps exist: the initial state (v = 0)
        x_src, v_src = run["x"][src], run["v"][src] if src > 0 else np.zeros_like(run["v"][0])
        undelayed = om.followers(x_src[None], v_src[None])[0]
        for name in ("neighbor_j_velocity", "neighbor_k_velocity", "messages", "weights"):
            np.testing.assert_allclose(got[:, b[name]], undelayed[:, b[name]], atol=2e-5)
        np.testing.assert_array_equal(got[:, b["message_mask"]], undelayed[:, b["message_mask"]])
        # p_j(t - k) - p_i(t): the undelayed block at t - k moved by the own displacement
        own_shift = x_src[m:] - run["x"][t][m:]
        for name in ("neighbor_j_minus_self", "neighbor_k_minus_self"):
            np.testing.assert_allclose(
                got[:, b[name]], undelayed[:, b[name]] + own_shift, rtol=1e-5, atol=2e-5
            )
    assert d in (2, 3)


def test_delay_in_the_general_layout_uses_current_own_position():
    k = 2
    run = _rollout(dict(FOLLOWERS, observation_layout="general", delay_steps=k), steps=10)
    env = run["env"]
    F = env.resolved.scenario.formation
    gen = env.resolved.obs_model.general
    R, m = gen.R, F.m
    b = _blocks(env)
    wj, wk = F.weights[:, 0], F.weights[:, 1]
    j, kk = F.neighbors[:, 0], F.neighbors[:, 1]
    for t in range(len(run["obs"])):
        got = _follower_obs(run["obs"][t], env)
        src = max(t - k, 0)
        x_src = run["x"][src]
        v_src = run["v"][src] if src > 0 else np.zeros_like(x_src)
        p_now = run["x"][t][:, 0] + 1j * run["x"][t][:, 1]
        p_src = x_src[:, 0] + 1j * x_src[:, 1]
        v_c = v_src[:, 0] + 1j * v_src[:, 1]
        dj, dk = p_src[j] - p_now[m:], p_src[kk] - p_now[m:]
        ff1 = (wj * dj + wk * dk) / (wj + wk) / R

        def c(z):
            return np.stack([z.real, z.imag], axis=-1)

        np.testing.assert_allclose(got[:, b["neighbor_j_minus_self"]], c(dj / R), atol=2e-5)
        np.testing.assert_allclose(got[:, b["neighbor_k_minus_self"]], c(dk / R), atol=2e-5)
        np.testing.assert_allclose(got[:, b["neighbor_j_velocity"]], c(v_c[j] / R), atol=2e-5)
        np.testing.assert_allclose(got[:, b["ff1_term"]], c(ff1), atol=2e-5)
        # messages: all from the delayed state; their sum with the own term from (now, delayed)
        undelayed = env.resolved.obs_model.followers(x_src[None], v_src[None])[0]
        np.testing.assert_allclose(got[:, b["messages"]], undelayed[:, b["messages"]], atol=2e-5)
        msg = got[:, b["messages"]].reshape(F.n_f, gen.K, 2).astype(float)
        own = np.conj(wj + wk) * (wj * dj + wk * dk)
        expected_sum = R * own + (msg[..., 0] + 1j * msg[..., 1]).sum(axis=-1)
        np.testing.assert_allclose(got[:, b["message_sum"]], c(expected_sum), atol=1e-4)


def test_dropout_holds_earlier_packets_and_is_reproducible():
    q = 0.4
    kw = dict(FOLLOWERS, message_dropout=q)
    run = _rollout(kw, steps=40)
    env = run["env"]
    om = env.resolved.obs_model
    b = _blocks(env)
    R = om.max_readers
    used = om.tables[0].mask > 0
    held = fresh = 0
    for t in range(1, len(run["obs"])):
        got = _follower_obs(run["obs"][t], env)
        prev = _follower_obs(run["obs"][t - 1], env)
        now = om.followers(run["x"][t][None], run["v"][t][None])[0]
        x_f = run["x"][t][env.m :]
        prev_x_f = run["x"][t - 1][env.m :]
        for link, (rel, vel) in enumerate(
            [
                ("neighbor_j_minus_self", "neighbor_j_velocity"),
                ("neighbor_k_minus_self", "neighbor_k_velocity"),
            ]
        ):
            is_held = np.all(got[:, b[vel]] == prev[:, b[vel]], axis=1)
            is_fresh = np.all(np.isclose(got[:, b[vel]], now[:, b[vel]], atol=1e-5), axis=1)
            assert np.all(is_held | is_fresh), (t, link)
            # a held neighbour position is the earlier one: p_j = rel + p_i (own now)
            for i in np.flatnonzero(is_held & ~is_fresh):
                np.testing.assert_allclose(
                    got[i, b[rel]] + x_f[i], prev[i, b[rel]] + prev_x_f[i], atol=1e-4
                )
            held += int((is_held & ~is_fresh).sum())
            fresh += int((is_fresh & ~is_held).sum())
        msg = got[:, b["messages"]].reshape(-1, R, 2)
        msg_prev = prev[:, b["messages"]].reshape(-1, R, 2)
        msg_now = now[:, b["messages"]].reshape(-1, R, 2)
        ok = np.all(msg == msg_prev, axis=-1) | np.all(np.isclose(msg, msg_now, atol=1e-5), axis=-1)
        assert np.all(ok[used]), t
    # losses happen at about the rate q (binomial: 4 sigma)
    total = held + fresh
    assert total > 200
    assert abs(held / total - q) < 4 * math.sqrt(q * (1 - q) / total) + 0.05
    assert env.engine.link_state.lost[0] > 0
    # reset(seed) replays the losses; another seed loses other packets
    _assert_identical(run, _rollout(kw, steps=40))
    # the reset observation's packets always arrive: that of the env without dropout
    plain = _rollout(dict(FOLLOWERS), steps=1)
    for a in env.follower_agents:
        np.testing.assert_allclose(run["obs"][0][a], plain["obs"][0][a], atol=1e-6)


def test_dropout_does_not_touch_the_env_generator():
    """q > 0 draws from its own stream: the formation's generator (initial state,
    observation noise) ends in the same state as without dropout."""
    base = dict(FOLLOWERS, observation_noise=0.05)
    a = _rollout(base, steps=15)["env"].engine.rngs[0].bit_generator.state
    b = _rollout({**base, "message_dropout": 0.3}, steps=15)["env"].engine.rngs[0]
    assert a == b.bit_generator.state


@pytest.mark.parametrize("kw", [FOLLOWERS, ALL_AGENTS], ids=["followers", "all-agents"])
def test_max_accel_bounds_the_velocity_change_of_every_actuated_agent(kw):
    a_max = 3.0
    run = _rollout({**kw, "max_accel": a_max}, steps=30)
    env = run["env"]
    rows = slice(0, env.n) if kw is ALL_AGENTS else slice(env.m, env.n)
    v = np.array(run["v"])[:, rows]  # v(0) = 0: the agents start at rest
    dv = np.linalg.norm(np.diff(v, axis=0), axis=-1)
    assert np.all(dv <= a_max * env.dt * (1 + 1e-9) + 1e-12)
    assert dv.max() > 0.99 * a_max * env.dt  # the bound binds (random actions)
    free = _rollout(kw, steps=30)
    dv_free = np.linalg.norm(np.diff(np.array(free["v"])[:, rows], axis=0), axis=-1)
    assert dv_free.max() > 10 * a_max * env.dt  # without it the velocity jumps


@pytest.mark.parametrize("kw", [FOLLOWERS, ALL_AGENTS], ids=["followers", "all-agents"])
def test_max_accel_that_never_binds_leaves_positions_unchanged(kw):
    _assert_identical(_rollout(kw), _rollout({**kw, "max_accel": 1e12}))


@pytest.mark.parametrize("a_max", [math.inf, 40.0])
def test_double_integrator_is_the_hand_integration(a_max):
    k_v = 30.0
    kw = dict(FOLLOWERS, dynamics="double_integrator", velocity_gain=k_v, max_accel=a_max)
    env = fm.parallel_env(max_cycles=5, **kw)
    env.reset(seed=1)
    dt, m, speed = env.dt, env.m, env.resolved.max_follower_speed
    rng = np.random.default_rng(5)
    v = np.zeros((env.n_f, env.dim))  # the velocity state starts at rest
    limited = False
    for _ in range(3):
        acts = {a: rng.uniform(-1, 1, env.dim) for a in env.agents}
        cmd = speed * np.stack([acts[a] for a in env.follower_agents])
        x0 = env.x[m:].copy()
        acc = k_v * (cmd - v)
        size = np.linalg.norm(acc, axis=-1, keepdims=True)
        limited |= bool(np.any(size > a_max))
        acc = np.where(size > a_max, acc * a_max / size, acc)
        v = v + dt * acc  # semi-implicit Euler: v first, then p
        env.step(acts)
        np.testing.assert_allclose(env.x[m:], x0 + dt * v, rtol=1e-12, atol=1e-12)
        np.testing.assert_allclose(env.v[m:], v, rtol=1e-9, atol=1e-9)
    assert limited == math.isfinite(a_max)


E = "formation_maneuver_v0: argument '{}'"


@pytest.mark.parametrize(
    "kw, name",
    [
        (dict(delay_steps=True), "delay_steps"),
        (dict(delay_steps=-1), "delay_steps"),
        (dict(delay_steps=1.5), "delay_steps"),
        (dict(delay_steps="2"), "delay_steps"),
        (dict(delay_steps=float("nan")), "delay_steps"),
        (dict(delay_steps=MAX_DELAY_STEPS + 1), "delay_steps"),
        (dict(message_dropout=True), "message_dropout"),
        (dict(message_dropout=-0.1), "message_dropout"),
        (dict(message_dropout=1.0), "message_dropout"),
        (dict(message_dropout=float("nan")), "message_dropout"),
        (dict(message_dropout=math.inf), "message_dropout"),
        (dict(message_dropout="0.1"), "message_dropout"),
        (dict(max_accel=0.0), "max_accel"),
        (dict(max_accel=-1.0), "max_accel"),
        (dict(max_accel=float("nan")), "max_accel"),
        (dict(max_accel=-math.inf), "max_accel"),
        (dict(max_accel=True), "max_accel"),
        (dict(max_accel="1"), "max_accel"),
        (dict(dynamics="triple_integrator"), "dynamics"),
        (dict(dynamics=None), "dynamics"),
        (dict(dynamics=2), "dynamics"),
        (dict(dynamics="double_integrator", velocity_gain=0.0), "velocity_gain"),
        (dict(dynamics="double_integrator", velocity_gain=-2.0), "velocity_gain"),
        (dict(dynamics="double_integrator", velocity_gain=float("nan")), "velocity_gain"),
        (dict(dynamics="double_integrator", velocity_gain=math.inf), "velocity_gain"),
        (dict(dynamics="double_integrator", velocity_gain=True), "velocity_gain"),
        (dict(dynamics="double_integrator", velocity_gain="20"), "velocity_gain"),
        # k_v dt > 2 (paper_2d: dt = 0.01): the explicit velocity loop diverges
        (dict(dynamics="double_integrator", velocity_gain=201.0), "velocity_gain"),
        (dict(dynamics="double_integrator", dt=0.2), "velocity_gain"),
        # an ignored value is an error: k_v without the double integrator
        (dict(velocity_gain=20.0), "velocity_gain"),
    ],
)
def test_bad_values_name_the_argument(kw, name):
    with pytest.raises(ConfigError, match=E.format(name)):
        fm.parallel_env(**{**FOLLOWERS, **kw})


@pytest.mark.parametrize(
    "kw, name",
    [
        # analytical followers step on the true state: no links to delay or lose
        (dict(leaders="agents", followers="analytical", delay_steps=2), "delay_steps"),
        (dict(leaders="agents", followers="analytical", message_dropout=0.1), "message_dropout"),
        # real-Laplacian follower agents observe their own neighbours
        (dict(FOLLOWERS, follower_law="barycentric_ff", delay_steps=1), "delay_steps"),
        (dict(FOLLOWERS, follower_law="stress", message_dropout=0.2), "message_dropout"),
        # commander-driven leaders and analytical followers: no velocity-commanded agent
        (
            dict(leaders="agents", leader_action="maneuver", max_accel=2.0),
            "max_accel",
        ),
        (
            dict(leaders="agents", leader_action="maneuver", dynamics="double_integrator"),
            "dynamics",
        ),
    ],
)
def test_perturbations_that_cannot_apply_name_the_argument(kw, name):
    with pytest.raises(ConfigError, match=E.format(name)):
        fm.parallel_env(**kw)


def test_velocity_gain_bound_is_inclusive_and_leaders_are_actuated_with_analytical_followers():
    fm.parallel_env(**FOLLOWERS, dynamics="double_integrator", velocity_gain=200.0)  # k_v dt = 2
    env = fm.parallel_env(leaders="agents", max_accel=1.0, max_cycles=4)
    env.reset(seed=0)
    for _ in range(3):
        env.step({a: np.ones(env.dim) for a in env.agents})
    v = env.v[: env.m]
    assert np.all(np.linalg.norm(v, axis=-1) <= 3 * 1.0 * env.dt * (1 + 1e-9))


@pytest.mark.parametrize(
    "kw",
    [
        dict(delay_steps=3),
        dict(message_dropout=0.3),
        dict(max_accel=2.0),
        dict(dynamics="double_integrator", velocity_gain=10.0),
        dict(observation_layout="general", delay_steps=2, message_dropout=0.2),
    ],
    ids=["delay", "dropout", "max_accel", "double_integrator", "general"],
)
def test_parallel_api_test_passes_with_the_perturbation_on(kw):
    env = fm.parallel_env(**FOLLOWERS, max_cycles=60, **kw)
    with warnings.catch_warnings():
        warnings.filterwarnings("ignore", category=UserWarning)
        parallel_api_test(env, num_cycles=60)


def _mean_follower_error(delay_steps: int, seed: int = 0, compensate: bool = False) -> float:
    env = fm.parallel_env(**FOLLOWERS, follower_law="ff1", delay_steps=delay_steps)
    k = delay_steps if compensate else 0
    pol = make_baseline_policies(env, delay_compensation=k)
    obs, _ = env.reset(seed=seed)
    errs = []
    while env.agents:
        obs, _, _, _, _ = env.step({a: pol[a].predict(obs[a])[0] for a in env.agents})
        errs.append(env.resolved.follower_errors(env.x[None])[0])
    return float(np.mean(errs))


def test_ff1_baseline_under_delay_reproduces_the_core_trend():
    env0, env2 = _mean_follower_error(0), _mean_follower_error(2)
    sc = fm.parallel_env(**FOLLOWERS).resolved.scenario

    def core(k):
        tr = simulate_perturbed(sc, "ff1", Perturbations(delay_steps=k), seed=0)
        return float(np.nanmean(np.abs(tr.follower_error[1:])))

    core0, core2 = core(0), core(2)
    assert core2 > core0  # the core simulator's trend ...
    assert env2 > env0  # ... and the env's with the per-agent baseline


def test_delay_compensated_ff1_is_ff1_without_delay_and_better_under_one():
    from cplx_marl.baselines.followers import FollowerFF1Policy

    env = fm.parallel_env(**FOLLOWERS, follower_law="ff1", delay_steps=2)
    plain, comp = make_baseline_policies(env), make_baseline_policies(env, delay_compensation=2)
    a = plain["follower_0"]
    assert isinstance(comp["follower_0"], FollowerFF1Policy)
    assert comp["follower_0"].c == pytest.approx(1.0 + a.a * 2 * env.resolved.dt)
    obs, _ = env.reset(seed=1)
    o = np.stack([obs[f] for f in env.agents])
    # no delay to compensate: eq. (ff1) itself, action for action
    pz = make_baseline_policies(env, delay_compensation=0)["follower_0"]
    np.testing.assert_array_equal(pz.act_batch(o), a.act_batch(o))
    assert _mean_follower_error(0, compensate=True) == _mean_follower_error(0)
    # under a delay of 2 steps, predicting the neighbours lowers the mean error
    assert _mean_follower_error(2, compensate=True) < 0.9 * _mean_follower_error(2)  # 0.13 / 0.15


def test_level_ranges_draw_one_level_per_episode_and_replay_the_fixed_level():
    kw = dict(FOLLOWERS, observation_noise=0.02)
    env = fm.parallel_env(**kw, delay_steps=[0, 5], message_dropout=[0.1, 0.5])
    drawn = {}
    for seed in range(8):
        env.reset(seed=seed)
        links = env.engine.link_state
        drawn[seed] = (int(links.delay[0]), float(links.dropout[0]))
        assert 0 <= drawn[seed][0] <= 5 and 0.1 <= drawn[seed][1] <= 0.5
    assert len({k for k, _ in drawn.values()}) > 1  # the level varies across episodes
    env.reset(seed=3)
    assert (int(env.engine.link_state.delay[0]), float(env.engine.link_state.dropout[0])) == (
        drawn[3]
    )  # a seed replays its levels
    # the episode with its drawn levels is the env with those levels fixed, bit for bit
    k, q = drawn[3]
    ranged = _rollout(dict(kw, delay_steps=[0, 5], message_dropout=[0.1, 0.5]))
    fixed = _rollout(dict(kw, delay_steps=k, message_dropout=q))
    _assert_identical(ranged, fixed)
    # a range of one level is that level, and draws nothing from the other streams
    _assert_identical(_rollout(dict(kw, delay_steps=[2, 2])), _rollout(dict(kw, delay_steps=2)))


@pytest.mark.parametrize(
    "kw, name, words",
    [
        (dict(delay_steps=[5, 2]), "delay_steps", "lo <= hi"),
        (dict(delay_steps=[0, 1, 2]), "delay_steps", "a range is"),
        (dict(delay_steps=[-1, 2]), "delay_steps", ">= 0"),
        (dict(message_dropout=[0.2, 1.0]), "message_dropout", "[0, 1)"),
    ],
)
def test_bad_level_ranges_name_the_argument(kw, name, words):
    with pytest.raises(ConfigError, match=f"'{name}'") as exc:
        fm.parallel_env(**FOLLOWERS, **kw)
    assert words in str(exc.value)


def test_delay_compensation_is_for_ff1_only():
    env = fm.parallel_env(**FOLLOWERS, follower_law="ff3", delay_steps=2)
    with pytest.raises(ValueError, match="delay_compensation.*ff1"):
        make_baseline_policies(env, delay_compensation=2)


def test_sb3_vec_env_formation_b_replays_the_pettingzoo_env_under_perturbations():
    pytest.importorskip("stable_baselines3")
    from cplx_marl.envs.vector import make_sb3_vec_env

    kw = dict(delay_steps=2, message_dropout=0.3, max_accel=5.0, max_cycles=6)
    B, seed, T = 2, 7, 9  # more steps than an episode: auto-reset continues the streams
    venv = make_sb3_vec_env("follower", B, seed=seed, leaders="scripted", **kw)
    k = venv.num_envs // B
    rng = np.random.default_rng(0)
    actions = rng.uniform(-1, 1, (T, venv.num_envs, *venv.action_space.shape))
    obs = [venv.reset()]
    for s in range(T):
        obs.append(venv.step(actions[s])[0])
    for b in range(B):
        env = fm.parallel_env(**FOLLOWERS, **kw)
        o, _ = env.reset(seed=seed + b)
        zoo = [_follower_obs(o, env)]
        for s in range(T):
            if not env.agents:
                o, _ = env.reset()
                zoo[-1] = _follower_obs(o, env)  # the vector env shows the reset obs
            acts = dict(zip(env.follower_agents, actions[s, b * k : (b + 1) * k], strict=True))
            o = env.step(acts)[0]
            zoo.append(_follower_obs(o, env))
        for s in range(T + 1):
            np.testing.assert_allclose(obs[s][b * k : (b + 1) * k], zoo[s], atol=1e-6)


def test_random_formation_env_passes_the_perturbations_through(tmp_path):
    path = tmp_path / "rand.toml"
    path.write_text('name = "rand"\n[formation.random]\nn_range = [6, 8]\n')
    kw = dict(
        FOLLOWERS,
        scenario=str(path),
        observation_layout="general",
        max_readers=8,
        dt=0.1,
        max_cycles=8,
    )
    runs = {}
    for name, extra in (("base", {}), ("pert", dict(delay_steps=2, message_dropout=0.3))):
        env = fm.parallel_env(**kw, **extra)
        obs, _ = env.reset(seed=2)
        seq = [np.stack([obs[a] for a in env.agents])]
        while env.agents:
            obs = env.step({a: np.full(2, 0.5) for a in env.agents})[0]
            seq.append(np.stack([obs[a] for a in obs]))
        runs[name] = seq
        if extra:
            assert env.inner.engine.link_state is not None
    # same draw, same start (to the float32 rounding of the tabulated map vs the gather)
    np.testing.assert_allclose(runs["base"][0], runs["pert"][0], atol=1e-6)
    assert not np.allclose(runs["base"][-1], runs["pert"][-1])


def test_evaluate_cli_passes_perturbations_to_the_env(capsys):
    pytest.importorskip("stable_baselines3")
    from cplx_marl.studies.cli import main

    argv = ["evaluate", "ff1", "--task", "track", "--group", "follower", "--episodes", "1"]
    rows = {}
    for k in (0, 2):
        assert main([*argv, "--set", "max_cycles=500", "--set", f"delay_steps={k}"]) == 0
        table = capsys.readouterr().out
        header, _, row = table.strip().splitlines()[:3]
        names = [c.strip() for c in header.strip("|").split("|")]
        rows[k] = dict(zip(names, (c.strip() for c in row.strip("|").split("|")), strict=True))
    assert float(rows[2]["mean e_F"]) > float(rows[0]["mean e_F"])  # the delay reached the env


@pytest.mark.parametrize(
    "setting, name",
    [
        ("delay_steps=-1", "delay_steps"),
        ("delay_steps=1.5", "delay_steps"),
        ("message_dropout=1", "message_dropout"),
        ("max_accel=0", "max_accel"),
        ("dynamics=quad", "dynamics"),
        ("velocity_gain=5", "velocity_gain"),
        ("delay_steps=[4, 1]", "delay_steps"),
        ("message_dropout=[0.1]", "message_dropout"),
        ("ff1-dc: delay_steps=[0, 3]", "delay_steps"),  # a range is no known delay
    ],
)
def test_evaluate_cli_bad_perturbation_is_one_line_with_exit_code_2(setting, name, capsys):
    pytest.importorskip("stable_baselines3")
    from cplx_marl.studies.cli import main

    policy, _, setting = setting.rpartition(": ")
    argv = ["evaluate", policy or "ff1", "--task", "track", "--group", "follower"]
    argv += ["--episodes", "1"]
    assert main([*argv, "--set", setting]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("cplx-marl: error:") and "\n" not in err
    assert f"argument {name!r}" in err

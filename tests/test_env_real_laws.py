"""The real-Laplacian follower laws in formation_maneuver_v0: API, tracking, errors."""

from __future__ import annotations

import pickle
import warnings

import numpy as np
import pytest

pytest.importorskip("pettingzoo")
from pettingzoo.test import parallel_api_test, parallel_seed_test  # noqa: E402

from cplx_marl.baselines import (  # noqa: E402
    BarycentricFollowerPolicy,
    StressFollowerPolicy,
    make_baseline_policies,
    run_episode,
)
from cplx_marl.envs import formation_maneuver_v0 as fm  # noqa: E402
from cplx_marl.envs.batched import FormationBatch  # noqa: E402
from cplx_marl.envs.config import FormationManeuverConfig  # noqa: E402
from cplx_marl.errors import FormationError  # noqa: E402
from cplx_marl.scenario import load_scenario  # noqa: E402

LAWS = ["barycentric_ff", "barycentric", "stress_ff", "stress"]
#: One config per law, covering analytical and agent followers, both tasks and the commander.
API_CASES = {
    "barycentric_ff": dict(follower_law="barycentric_ff"),
    "barycentric": dict(follower_law="barycentric", leaders="scripted", followers="agents"),
    "stress_ff": dict(follower_law="stress_ff", task="passage", followers="agents"),
    "stress": dict(follower_law="stress", task="passage", leader_action="maneuver"),
}


@pytest.fixture(autouse=True)
def _expected_warnings():
    with warnings.catch_warnings():
        for text in ("infinity", "different observation space sizes", "different shapes"):
            warnings.filterwarnings("ignore", message=f".*{text}.*")
        yield


@pytest.fixture(scope="module")
def four_leaders_3d(tmp_path_factory) -> str:
    """paper_3d with agent 3 made a leader: 4 leaders that affinely span R^3."""
    text = load_scenario("paper_3d").to_toml()
    for old, new in [
        ("n_leaders = 3", "n_leaders = 4"),
        ("neighbors = [[3, 1, 2], [4, 0, 1], [5, 3, 4]]", "neighbors = [[4, 0, 1], [5, 3, 4]]"),
        (
            "to = [[2.0, 1.0, 3.0], [-2.0, 3.0, 2.0], [-2.0, -1.0, 0.5]]",
            "to = [[2.0, 1.0, 3.0], [-2.0, 3.0, 2.0], [-2.0, -1.0, 0.5], [-5.0, -1.0, 1.3]]",
        ),
        (
            "shape = [[1.0, 1.0, 3.5], [-2.0, 3.0, 1.1], [-2.0, -1.0, 1.2]]",
            "shape = [[1.0, 1.0, 3.5], [-2.0, 3.0, 1.1], [-2.0, -1.0, 1.2], [-5.0, -1.0, 1.3]]",
        ),
    ]:
        assert old in text
        text = text.replace(old, new)
    path = tmp_path_factory.mktemp("scenarios") / "four_leaders_3d.toml"
    path.write_text(text)
    return str(path)


@pytest.mark.parametrize("law", LAWS)
def test_each_law_passes_the_pettingzoo_api_tests(law):
    kw = dict(API_CASES[law], max_cycles=25)
    env = fm.parallel_env(**kw)
    assert env.follower_law == law and env.real_law is not None
    parallel_api_test(env, num_cycles=25)
    parallel_seed_test(lambda: fm.parallel_env(**kw), num_cycles=10)


@pytest.mark.parametrize("law", LAWS)
def test_pickle_round_trip_continues_identically(law):
    env = fm.parallel_env(**API_CASES[law])
    env.reset(seed=3)
    rng = np.random.default_rng(0)
    acts = [
        {a: rng.uniform(-1, 1, env.action_space(a).shape) for a in env.agents} for _ in range(4)
    ]
    env.step(acts[0])
    clone = pickle.loads(pickle.dumps(env))
    for act in acts[1:]:
        o1, r1, *_ = env.step(act)
        o2, r2, *_ = clone.step(act)
        assert r1 == r2
        for a in o1:
            np.testing.assert_array_equal(o1[a], o2[a])
    np.testing.assert_array_equal(env.state(), clone.state())


def _track(law: str, **kw) -> tuple[np.ndarray, fm.FormationManeuverEnv]:
    """max_i |e_F,i| per step of paper_2d ``track``: leaders by the vi2 baseline, followers
    analytical under ``law``; checks that the follower rewards are -|e_F| against X p_L."""
    env = fm.parallel_env(follower_law=law, **kw)
    pol = make_baseline_policies(env)
    obs, _ = env.reset(seed=0)
    X, m = env.real_law.follower_map, env.m
    errs = []
    while env.agents:
        obs, rew, *_, infos = env.step({a: pol[a].predict(obs[a])[0] for a in env.agents})
        e = np.linalg.norm(env.x[m:] - X @ env.x[:m], axis=1)
        np.testing.assert_allclose(env.engine.follower_errors(env.engine.x)[0], e, atol=1e-9)
        errs.append(e.max())
    return np.array(errs), env


@pytest.mark.parametrize("law", ["barycentric_ff", "stress_ff"])
def test_feedforward_laws_track_the_maneuver_exactly_after_the_transient(law):
    errs, env = _track(law)
    t = (np.arange(errs.size) + 1) * env.dt
    assert errs[0] > 0.1  # the scenario's initial offsets
    assert errs[t >= 5.0].max() < 1e-3  # exp(-alpha_1 t) whatever the leaders do
    # the paper's shape change (5-6 s) is not affine in the nominal shape: the method's targets
    # leave the complex Laplacian's, and e_F is measured against the method's own
    p, _ = env.task.targets_world(6.0)
    assert np.abs(env.engine.with_law_targets(p)[env.m :] - p[env.m :]).max() > 0.5


@pytest.mark.parametrize("law", ["barycentric", "stress"])
def test_relative_laws_lag_moving_leaders_and_converge_once_they_stop(law):
    errs, env = _track(law)
    t = (np.arange(errs.size) + 1) * env.dt
    lag = errs[(t > 6.0) & (t < 6.5)].max()
    assert lag > 0.05  # no velocity feed-forward: a lag while the leaders move
    assert errs[-1] < 0.2 * lag  # settles at rate k Re lambda_min(L_ff) after t = 6 s
    stiff, _ = _track(law, follower_gain=5 * env.follower_gain)  # a stiffer gain lags less
    assert stiff[(t > 6.0) & (t < 6.5)].max() < 0.5 * lag and stiff[-1] < 1e-2


def test_3d_barycentric_with_four_leaders_tracks(four_leaders_3d):
    errs, env = _track("barycentric_ff", scenario=four_leaders_3d)
    assert env.real_law.max_neighbors == 4  # d + 1 in 3-D
    assert errs[-300:].max() < 1e-3


@pytest.mark.parametrize("law", LAWS)
def test_paper_3d_is_rejected_with_the_cores_reason(law):
    with pytest.raises(
        FormationError,
        match=(
            rf"argument 'follower_law': '{law}' cannot be used with scenario 'paper_3d': .*"
            r"3 leaders span at most a plane in R\^3.*affinely span"
        ),
    ):
        fm.parallel_env(scenario="paper_3d", follower_law=law)


@pytest.mark.parametrize(
    "kwargs, match",
    [
        (
            dict(follower_law="stress_ff", follower_gain=0.0),
            "argument 'follower_gain': k of the 'stress_ff' law must be > 0",
        ),
        (dict(follower_law="barycentric", follower_gain=-1.0), "argument 'follower_gain'"),
        (
            dict(follower_law="laplacian"),
            "argument 'follower_law': must be one of 'ff1', 'ff3', "
            "'barycentric_ff', 'barycentric', 'stress_ff', 'stress'",
        ),
        (dict(follower_law="stress", leaders="scripted"), "at least one group must be 'agents'"),
    ],
)
def test_invalid_real_law_config(kwargs, match):
    with pytest.raises(FormationError, match=match):
        fm.parallel_env(**kwargs)


def test_complex_law_configurations_are_unchanged():
    """Spaces and graphs of existing configs do not depend on the new laws (no v1 needed)."""
    env = fm.parallel_env(followers="agents")
    assert env.real_law is None
    assert env.observation_space("follower_0").shape == (15,)
    assert env.observation_space("leader_0").shape == (9,)
    assert env.state_space.shape == (37,)
    pairs = env.engine.sensing_pairs
    assert pairs == [(3, 1), (3, 2), (4, 0), (4, 1), (5, 3), (5, 4)]


@pytest.mark.parametrize("law", LAWS)
def test_follower_observation_carries_what_the_law_uses(law):
    env = fm.parallel_env(
        follower_law=law, leaders="scripted", followers="agents", initial_noise=0.5
    )
    obs, _ = env.reset(seed=1)
    rng = np.random.default_rng(0)
    obs, *_ = env.step({a: rng.uniform(-1, 1, 2) for a in env.agents})
    lay = dict(env.obs_model.layout("follower"))
    K = env.real_law.max_neighbors
    assert ("neighbor_velocities" in lay) == law.endswith("_ff")
    F = env.real_law.formation
    eps = F.residual(env.x)  # L_f p, each follower's residual (world)
    for g in range(env.n_f):
        o = obs[f"follower_{g}"].astype(float)
        rel = o[: 2 * K].reshape(K, 2)
        c = o[2 * K : 3 * K] * o[-K:]
        np.testing.assert_allclose(-(c[:, None] * rel).sum(axis=0), eps[g], atol=1e-4)
        if law.endswith("_ff"):
            nb = env.real_law.neighbors[g]
            vel = o[3 * K : 5 * K].reshape(K, 2)
            np.testing.assert_allclose(vel, env.v[nb] * o[-K:, None], atol=1e-5)


def _gap(law: str, dt: float) -> float:
    """max |analytical followers - follower agents driven by the baseline| over 6 s."""
    kw = dict(follower_law=law, dt=dt, max_cycles=round(6.0 / dt), initial_noise=0.0)
    ana = fm.parallel_env(**kw)
    agt = fm.parallel_env(followers="agents", max_follower_speed=1e3, **kw)
    pols = make_baseline_policies(agt)
    cls = BarycentricFollowerPolicy if law.startswith("bary") else StressFollowerPolicy
    assert isinstance(pols["follower_0"], cls)
    a = run_episode(ana, make_baseline_policies(ana), seed=0, record=True)
    b = run_episode(agt, pols, seed=0, record=True)
    return float(np.abs(a.positions - b.positions).max())


@pytest.mark.parametrize("law", LAWS)
def test_baseline_policies_reproduce_the_analytical_followers(law):
    coarse, fine = _gap(law, 0.02), _gap(law, 0.01)
    assert fine < 0.5
    assert fine < 0.6 * coarse  # first order in dt: the one-step delay of a policy


def test_baseline_law_must_match_the_envs_observation():
    env = fm.parallel_env(follower_law="stress", followers="agents")
    with pytest.raises(ValueError, match="follower_law='ff3'.*follower_law='stress'"):
        make_baseline_policies(env, follower_law="ff3")
    with pytest.raises(ValueError, match="no neighbor_velocities block"):
        StressFollowerPolicy(env.obs_model.layout("follower"), 1.0, 2.0, 0.01, feedforward=True)


@pytest.mark.parametrize("law", ["barycentric_ff", "stress"])
def test_batched_engine_equals_pettingzoo_env(law):
    kw = dict(follower_law=law, followers="agents", max_cycles=8)
    B, seed = 3, 5
    eng = FormationBatch(FormationManeuverConfig.from_kwargs(**kw), B)
    rng = np.random.default_rng(2)
    acts = {k: rng.uniform(-1, 1, (6, B, eng.counts[k], eng.action_sizes[k])) for k in eng.kinds}
    eng.reset(None, [seed + b for b in range(B)])
    states = [eng.state()]
    for s in range(6):
        eng.step({k: a[s] for k, a in acts.items()})
        states.append(eng.state())
    for b in range(B):
        env = fm.parallel_env(**kw)
        env.reset(seed=seed + b)
        ref = [env.state()]
        for s in range(6):
            step = {}
            for kind, names in env._groups:
                step.update({a: acts[kind][s, b, i] for i, a in enumerate(names)})
            env.step(step)
            ref.append(env.state())
        np.testing.assert_allclose(np.array(states)[:, b], np.array(ref), atol=1e-6)


def test_render_draws_the_methods_graph():
    env = fm.parallel_env(follower_law="stress", render_mode="rgb_array")
    env.reset(seed=0)
    frame = env.render()
    assert frame.dtype == np.uint8 and frame.ndim == 3
    assert (
        env.engine.sensing_pairs
        == env.real_law.sensing_pairs
        != [(3, 1), (3, 2), (4, 0), (4, 1), (5, 3), (5, 4)]
    )
    env.close()

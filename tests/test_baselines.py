"""Analytical baselines: SB3 call shape, and the env with them reproduces the core simulator."""

from __future__ import annotations

import numpy as np
import pytest

from cplx_marl.baselines import (
    FollowerFF3Policy,
    LeaderTrackingPolicy,
    evaluate,
    make_baseline_policies,
    run_episode,
)
from cplx_marl.envs import formation_maneuver_v0 as fm
from cplx_marl.scenario import load_scenario
from cplx_marl.simulate import simulate


def _world(sc, positions):
    if sc.dim == 2:
        return np.stack([positions.real, positions.imag], axis=-1)
    return positions


def _max_gap(scenario, dt, **kw):
    """Max over time and agents of |env with baselines - simulate|, same scenario and dt."""
    sc = load_scenario(scenario)
    env = fm.parallel_env(
        scenario=scenario, initial_noise=0.0, dt=dt, max_cycles=round(sc.duration / dt), **kw
    )
    res = run_episode(env, make_baseline_policies(env), seed=0, record=True)
    law = kw.get("follower_law", sc.follower_law)
    ref = _world(sc, simulate(sc, dt=dt, follower_law=law).positions)
    assert res.positions.shape == ref.shape
    return float(np.abs(res.positions - ref).max())


def test_predict_has_sb3_shape():
    env = fm.parallel_env(followers="agents", follower_law="ff1")
    pols = make_baseline_policies(env)
    obs, _ = env.reset(seed=0)
    for a, pol in pols.items():
        act, state = pol.predict(obs[a], state=None, episode_start=None, deterministic=True)
        assert state is None and act.dtype == np.float32
        assert env.action_space(a).contains(act)
        batch, _ = pol.predict(np.stack([obs[a], obs[a]]))
        np.testing.assert_array_equal(batch, np.stack([act, act]))
    assert isinstance(pols["leader_0"], LeaderTrackingPolicy)
    with pytest.raises(ValueError, match="finite 1-D observation"):
        pols["leader_0"].predict(np.full(9, np.nan))


def test_leader_baseline_reproduces_simulator_within_discretisation_error():
    """Leaders by the vi2 baseline + analytical ff3 followers = cplx_marl.simulate (2-D)."""
    coarse, fine = _max_gap("paper_2d", 0.02), _max_gap("paper_2d", 0.01)
    assert coarse < 0.06 and fine < 0.03
    assert fine < 0.6 * coarse  # converges with dt (first order: the target extrapolation)


def test_ff1_follower_baselines_reproduce_simulator():
    gap = _max_gap("paper_2d", 0.01, followers="agents", follower_law="ff1", max_follower_speed=1e3)
    assert gap < 0.15


def test_3d_baselines_reproduce_simulator():
    assert _max_gap("paper_3d", 0.01) < 0.03


def test_ff3_follower_baseline_is_eq_ff3_and_chatters_as_explicit_euler():
    env = fm.parallel_env(
        leaders="scripted",
        followers="agents",
        follower_law="ff3",
        initial_noise=0.0,
        dt=0.002,
        follower_gain=40.0,
        max_follower_speed=1e3,
    )
    pols = make_baseline_policies(env)
    assert isinstance(pols["follower_0"], FollowerFF3Policy)
    obs, _ = env.reset(seed=0)
    F = env.scenario.formation
    errs = []
    while env.agents:
        obs, *_ = env.step({a: pols[a].predict(obs[a])[0] for a in env.agents})
        errs.append(np.abs(F.follower_error(env.x[:, 0] + 1j * env.x[:, 1])).max())
    tail = np.array(errs[len(errs) // 2 :])
    # the explicit sign law keeps e_F in a band of order alpha_2 dt = 0.08
    # (docs/paper-notes.md#explicit-schemes)
    assert tail.max() < 0.5 and tail.max() > 1e-4


@pytest.mark.slow
def test_scripted_passage_baseline_succeeds_without_collisions():
    """30 seeded episodes here (at dt 0.05); benchmarks/bench_env.py runs 100 at the default dt."""
    env = fm.parallel_env(task="passage", dt=0.05)
    results = evaluate(env, make_baseline_policies(env), episodes=30, seed=100)
    ok = [r.success and not r.collision for r in results]
    assert np.mean(ok) >= 0.95
    assert min(r.min_pairwise_distance for r in results) > env.safety_radius


def test_commander_baseline_passes_the_gap_in_3d():
    env = fm.parallel_env(scenario="paper_3d", task="passage", leader_action="maneuver", dt=0.05)
    res = run_episode(env, make_baseline_policies(env), seed=4)
    assert res.success and not res.collision

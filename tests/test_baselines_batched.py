"""Baseline ``predict`` on a batch (b, k) equals predict row by row, for every policy kind."""

from __future__ import annotations

import numpy as np
import pytest

from cplx_marl.baselines import (
    BarycentricFollowerPolicy,
    CommanderPolicy,
    FollowerFF1Policy,
    FollowerFF3Policy,
    LeaderTrackingPolicy,
    PassageLeaderPolicy,
    StressFollowerPolicy,
    make_baseline_policies,
)
from cplx_marl.envs import formation_maneuver_v0 as fm
from cplx_marl.envs.batched import FormationBatch

CASES = [
    (dict(followers="agents", follower_law="ff1"), {LeaderTrackingPolicy, FollowerFF1Policy}),
    (
        dict(followers="agents", follower_law="ff3", scenario="paper_3d", observation_noise=0.1),
        {LeaderTrackingPolicy, FollowerFF3Policy},
    ),
    (
        dict(followers="agents", follower_law="barycentric_ff"),
        {LeaderTrackingPolicy, BarycentricFollowerPolicy},
    ),
    (dict(followers="agents", follower_law="stress"), {LeaderTrackingPolicy, StressFollowerPolicy}),
    (dict(leader_action="maneuver"), {CommanderPolicy}),
    (dict(task="passage", followers="agents"), {PassageLeaderPolicy, FollowerFF3Policy}),
]


def _observations(kw, B=4, steps=3):
    """Observations ``{kind: (B * count, size)}`` of B formations after a few random steps."""
    env = fm.parallel_env(**kw)
    eng = FormationBatch(env.config, B)
    eng.reset(None, list(range(B)))
    rng = np.random.default_rng(0)
    for _ in range(steps):
        eng.step(
            {k: rng.uniform(-1, 1, (B, eng.counts[k], eng.action_sizes[k])) for k in eng.kinds}
        )
    return env, {k: v.reshape(-1, v.shape[-1]) for k, v in eng.observe().items()}


@pytest.mark.parametrize(
    "kw, kinds",
    CASES,
    ids=["ff1", "ff3-3d-noise", "barycentric_ff", "stress", "commander", "passage"],
)
def test_batched_predict_equals_row_by_row(kw, kinds):
    env, obs = _observations(kw)
    pols = make_baseline_policies(env)
    assert {type(p) for p in pols.values()} == kinds
    for a, pol in pols.items():
        rows = obs[a.split("_")[0]]
        batch, state = pol.predict(rows)
        single = np.stack([pol.predict(r)[0] for r in rows])
        assert state is None and batch.dtype == np.float32 and batch.shape == single.shape
        np.testing.assert_array_equal(batch, single)
        assert np.abs(batch).max() <= 1.0


def test_stateless_policies_are_shared_per_kind_and_vectorised():
    """One object per kind: a vector env drives a group in one call, without a row loop."""
    env, obs = _observations(dict(followers="agents", follower_law="stress_ff"), B=64)
    pols = make_baseline_policies(env)
    assert pols["leader_0"] is pols["leader_2"] and pols["follower_0"] is pols["follower_2"]
    pol = pols["follower_0"]
    calls = []
    pol.act = lambda o: calls.append(o) or np.zeros(2)  # the row-by-row path, if it were used
    batch, _ = pol.predict(obs["follower"])
    assert batch.shape == (64 * 3, 2) and not calls


def test_batched_predict_rejects_non_finite_rows():
    env, obs = _observations(dict())
    rows = obs["leader"].copy()
    rows[5, 1] = np.nan
    with pytest.raises(ValueError, match=r"row 5 is not finite"):
        make_baseline_policies(env)["leader_0"].predict(rows)

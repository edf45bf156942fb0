"""The follower residual reward term (reward_weights.residual): local, exact, off by default."""

from __future__ import annotations

import numpy as np
import pytest

pytest.importorskip("gymnasium")

from cplx_marl.envs import formation_maneuver_v0  # noqa: E402
from cplx_marl.envs.physics import Channels  # noqa: E402
from cplx_marl.envs.tasks import FollowerErrors, FollowerResiduals  # noqa: E402
from cplx_marl.sampler import RandomSpec, sample_scenario  # noqa: E402


@pytest.mark.parametrize("seed", [1, 2, 3])
def test_residual_is_the_local_row_of_w_f_p_and_vanishes_with_e_f(seed) -> None:
    F = sample_scenario(RandomSpec(n_range=(12, 12)), seed).scenario.formation
    ch = Channels(F)
    rng = np.random.default_rng(seed)
    p = F.r * 1.3 * np.exp(0.4j) + 2 - 1j  # a similar copy: every follower at its target
    x = np.stack([p.real, p.imag], -1)[None]
    res, err = FollowerResiduals(ch), FollowerErrors(ch)
    assert np.abs(res(x)).max() < 1e-9 and np.abs(err(x)).max() < 1e-9
    q = p + rng.normal(size=F.n) + 1j * rng.normal(size=F.n)
    xq = np.stack([q.real, q.imag], -1)[None]
    got = res(xq)[0]
    j, k = F.neighbors[:, 0], F.neighbors[:, 1]
    w = F.weights
    want = np.abs((w[:, 0] * (q[j] - q[F.m :]) + w[:, 1] * (q[k] - q[F.m :])) / (w[:, 0] + w[:, 1]))
    np.testing.assert_allclose(got, want, rtol=1e-12)
    # a follower whose two neighbours are leaders at their targets: residual = |e_F,i|
    q2 = p.copy()
    lead_only = [i for i in range(F.n_f) if j[i] < F.m and k[i] < F.m]
    q2[F.m :] += rng.normal(size=F.n_f)
    x2 = np.stack([q2.real, q2.imag], -1)[None]
    np.testing.assert_allclose(res(x2)[0, lead_only], err(x2)[0, lead_only], rtol=1e-9)
    assert lead_only  # the check is not empty


def _run(weights, steps=5, **kw):
    env = formation_maneuver_v0.parallel_env(
        task="track", leaders="scripted", followers="agents", dt=0.05, reward_weights=weights, **kw
    )
    obs, _ = env.reset(seed=3)
    rng = np.random.default_rng(0)
    for _ in range(steps):
        obs, rew, *_, infos = env.step({a: rng.uniform(-1, 1, 2) for a in env.agents})
    return rew, infos


def test_reward_residual_is_added_only_when_weighted() -> None:
    r0, i0 = _run({})
    r1, i1 = _run({"residual": 2.0})
    a = "follower_2"
    assert "reward_residual" not in i0[a]
    assert i1[a]["reward_residual"] < 0
    assert r1[a] == pytest.approx(r0[a] + i1[a]["reward_residual"], rel=1e-12)
    assert i1[a]["reward_tracking"] == i0[a]["reward_tracking"]
    with pytest.raises(Exception, match="residual"):
        _run({"residual": -1.0})

"""The graph-agnostic follower observation (envs.follower_general): one size on every formation."""

from __future__ import annotations

import numpy as np
import pytest

pytest.importorskip("gymnasium")

from cplx_marl import load_scenario  # noqa: E402
from cplx_marl.envs.config import ConfigError  # noqa: E402
from cplx_marl.envs.follower_general import (  # noqa: E402
    GeneralFollowerObservation,
    general_follower_layout,
)
from cplx_marl.sampler import RandomSpec, sample_scenario  # noqa: E402


def _world(z: np.ndarray) -> np.ndarray:
    return np.stack([z.real, z.imag], axis=-1)[None]


def test_general_observation_has_one_size_for_n6_and_n50() -> None:
    sizes = set()
    for n in (6, 50):
        F = sample_scenario(RandomSpec(n_range=(n, n)), 2).scenario.formation
        obs = GeneralFollowerObservation(F, max_readers=6)
        o = obs(_world(F.r), np.zeros((1, F.n, 2)))
        assert o.shape == (1, F.n_f, obs.size) and np.all(np.isfinite(o))
        sizes.add(obs.size)
    assert sizes == {16 + 3 * 6}
    assert sum(s for _, s in general_follower_layout(4)) == 28


def test_general_observation_scales_with_the_formation() -> None:
    F = load_scenario("paper_2d").formation
    obs = GeneralFollowerObservation(F)
    rng = np.random.default_rng(0)
    p = F.r + 0.3 * (rng.normal(size=F.n) + 1j * rng.normal(size=F.n))
    o = obs(_world(p), np.zeros((1, F.n, 2)))[0]
    blocks = {}
    i = 0
    for name, size in obs.layout:
        blocks[name] = o[:, i : i + size]
        i += size
    u = blocks["message_sum"][:, 0] + 1j * blocks["message_sum"][:, 1]
    np.testing.assert_allclose(u, -obs.R * F.zeta(p), rtol=1e-5, atol=1e-6)
    on = obs(_world(F.r), np.zeros((1, F.n, 2)))[0]
    np.testing.assert_allclose(on[:, 12:14], 0, atol=1e-6)  # ff1_term vanishes on target
    assert np.array_equal(blocks["message_mask"].sum(axis=1), [1, 1, 0])


def test_more_readers_than_slots_names_the_follower() -> None:
    F = load_scenario("paper_2d").formation
    # paper graph: 5 reads 3 and 4; let 4 also be read by 3? build a star: followers 4, 5
    # read follower 3
    from cplx_marl import Formation

    G = Formation(F.r, {3: (1, 2), 4: (3, 1), 5: (3, 0)}, 3)
    with pytest.raises(ConfigError, match="follower 3 is read by 2 followers"):
        GeneralFollowerObservation(G, max_readers=1)
    with pytest.raises(ConfigError, match="argument 'max_readers'"):
        GeneralFollowerObservation(G, max_readers=0)


def _env(**kw):
    from cplx_marl.envs import formation_maneuver_v0

    return formation_maneuver_v0.parallel_env(leaders="scripted", followers="agents", **kw)


def test_env_general_layout_has_one_size_and_the_baselines_act_alike(tmp_path) -> None:
    from cplx_marl.baselines import make_baseline_policies, run_episode

    path = tmp_path / "random12.toml"
    path.write_text(sample_scenario(RandomSpec(n_range=(12, 12)), 5).scenario.to_toml())
    sizes = set()
    for scenario in ("paper_2d", str(path)):
        env = _env(scenario=scenario, observation_layout="general", max_readers=5)
        sizes |= {env.observation_space(a).shape[0] for a in env.possible_agents}
    assert sizes == {16 + 3 * 5}
    # the per-agent ff1 and ff3-bl on the general layout move exactly as on the default one
    for law, bl in (("ff1", 0.0), ("ff3", 1.0)):
        runs = []
        for layout in ("default", "general"):
            env = _env(scenario="paper_2d", observation_layout=layout)
            pol = make_baseline_policies(env, follower_law=law, boundary_layer=bl)
            runs.append(run_episode(env, pol, seed=1, record=True).positions)
        np.testing.assert_allclose(runs[0], runs[1], rtol=0, atol=1e-3)


def test_env_general_layout_errors_name_the_argument() -> None:
    with pytest.raises(ConfigError, match="argument 'observation_layout'"):
        _env(observation_layout="compact")
    with pytest.raises(ConfigError, match="argument 'max_readers'"):
        _env(observation_layout="general", max_readers=0)
    with pytest.raises(ConfigError, match="argument 'observation_layout'"):
        _env(observation_layout="general", follower_law="stress_ff")

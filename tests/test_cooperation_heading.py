"""The heading term of ``formation_maneuver_v1`` (``heading_weight``, ``reward_heading``).

The heading is checked as math (it recovers the rotation of any similar copy of the leaders'
shape, whatever the translation and scale; it is blind to the followers and to z), the term
against that heading in the env's infos, and the argument is range-checked by name.
"""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from cplx_marl.envs import formation_maneuver_v1
from cplx_marl.envs.config import ConfigError
from cplx_marl.envs.cooperation import (
    V1_ARGUMENTS,
    CooperationConfig,
    leader_heading,
    leader_heading_penalty,
)


def _rotate(shape: np.ndarray, theta: float, scale: float, shift) -> np.ndarray:
    """``beta + h e^{i theta} s`` of eq. (pro) applied to every x-y point; z scaled only."""
    c, s = np.cos(theta), np.sin(theta)
    out = shape * scale
    out[:, 0] = scale * (c * shape[:, 0] - s * shape[:, 1])
    out[:, 1] = scale * (s * shape[:, 0] + c * shape[:, 1])
    return out + np.asarray(shift)


@settings(max_examples=60, deadline=None)
@given(
    seed=st.integers(0, 2**31 - 1),
    theta=st.floats(-3.1, 3.1),
    scale=st.floats(0.05, 20.0),
    m=st.integers(2, 6),
)
def test_heading_recovers_the_rotation_of_any_similar_copy(seed, theta, scale, m):
    rng = np.random.default_rng(seed)
    shape = rng.normal(size=(m + 3, 3)) * 3
    shift = rng.normal(size=3) * 50
    x = _rotate(shape, theta, scale, shift)
    x[m:] = rng.normal(size=(3, 3)) * 100  # followers do not count
    x[:, 2] = rng.normal(size=m + 3)  # nor does z
    assert leader_heading(x, shape, m) == pytest.approx(theta, abs=1e-9)
    want = -0.7 * (1 - np.cos(theta)) / 2
    np.testing.assert_allclose(leader_heading_penalty(x[None], shape, m, 0.7), [want], atol=1e-12)


def test_heading_penalty_range_and_degenerate_fit():
    shape = np.array([[4.5, 0.0], [1.5, 2.0], [1.5, -2.0], [0.0, 0.0]])
    x = np.stack([_rotate(shape, t, 0.4, [3.0, -1.0]) for t in (0.0, np.pi / 2, np.pi)])
    np.testing.assert_allclose(leader_heading_penalty(x, shape, 3, 2.0), [0.0, -1.0, -2.0])
    collapsed = np.zeros((1, 4, 2)) + 5.0  # every leader at one point: no rotation to price
    np.testing.assert_array_equal(leader_heading_penalty(collapsed, shape, 3, 2.0), [0.0])


def test_heading_weight_is_a_v1_argument_off_by_default():
    assert "heading_weight" in V1_ARGUMENTS
    assert CooperationConfig().heading_weight == 0.0
    assert CooperationConfig(heading_weight=1.5).heading_weight == 1.5


@pytest.mark.parametrize("value", [-0.5, float("nan"), float("inf"), "1", True, None])
def test_heading_weight_is_range_checked_by_name(value, passage_leaders):
    with pytest.raises(ConfigError, match="argument 'heading_weight'"):
        formation_maneuver_v1.parallel_env(**passage_leaders, heading_weight=value)


def test_heading_weight_needs_the_passage_task():
    with pytest.raises(ConfigError, match="'heading_weight'.*passage"):
        formation_maneuver_v1.parallel_env(task="track", reward_sharing="team", heading_weight=1)


@pytest.mark.parametrize("scenario", ["paper_2d", "paper_3d"])
def test_heading_reward_matches_the_heading_and_adds_to_the_rewards(scenario, passage_leaders):
    extra = {"window_height": "auto"} if scenario == "paper_3d" else {}
    kw = {**passage_leaders, "scenario": scenario, **extra}
    env0 = formation_maneuver_v1.parallel_env(**kw)
    env1 = formation_maneuver_v1.parallel_env(**kw, heading_weight=2.0)
    env0.reset(seed=3)
    env1.reset(seed=3)
    eng = env1.engine
    seen = []
    for _ in range(30):
        # every leader circles the leaders' centroid at 1.2 rad/s: the formation turns
        xl = eng.x[0, : eng.m]
        rel = xl - xl.mean(axis=0)
        vel = np.zeros_like(rel)
        vel[:, 0], vel[:, 1] = -1.2 * rel[:, 1], 1.2 * rel[:, 0]
        acts = {f"leader_{i}": np.clip(vel[i] / 4.0, -1, 1) for i in range(eng.m)}
        _, r0, _, _, i0 = env0.step(acts)
        _, r1, _, _, i1 = env1.step(acts)
        theta = leader_heading(eng.x[0], eng.nominal, eng.m)
        want = -2.0 * (1 - np.cos(theta)) / 2
        for a in r1:
            assert "reward_heading" not in i0[a]
            assert i1[a]["reward_heading"] == pytest.approx(want, abs=1e-12)
            assert r1[a] == pytest.approx(r0[a] + want)
            terms = [v for k, v in i1[a].items() if k.startswith("reward_")]
            assert sum(terms) == pytest.approx(r1[a])
        seen.append(want)
        if not env1.agents:
            break
    assert seen[0] > -0.05 and min(seen) < -1.9  # near 0 at the start, reversed later

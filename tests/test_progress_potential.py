"""``progress_potential="agents"`` of ``formation_maneuver_v1``: each agent's path through the
usable opening, checked as geometry against paths computed here by hand, and its reward as
a potential difference."""

from __future__ import annotations

import numpy as np
import pytest

from cplx_marl.envs import formation_maneuver_v1
from cplx_marl.envs.config import ConfigError
from cplx_marl.envs.cooperation import CooperativeBatch
from cplx_marl.envs.tasks import MissionArrays, PassageGeometry

# A wall from x = 10 to 12, a gap of width 2 centred at y = 1, the goal at (20, 1).
GEO = PassageGeometry(np.zeros(2), 1.0, 2.0, 10.0, 2.0, 5.0, np.array([20.0, 1.0]), 1.0)
MARGIN = 0.25


def _missions(geo=GEO, dim=2) -> MissionArrays:
    m = MissionArrays(1, dim)
    m.set(0, geo)
    return m


def _phi(points, geo=GEO, dim=2) -> np.ndarray:
    return _missions(geo, dim).agent_potential(np.asarray(points, float)[None], MARGIN)[0]


def test_on_the_gap_centre_line_the_path_is_straight():
    pts = [[0.0, 1.0], [10.0, 1.0], [11.0, 1.0], [15.0, 1.0]]
    np.testing.assert_allclose(_phi(pts), [-20.0, -10.0, -9.0, -5.0])


def test_an_agent_outside_the_usable_opening_goes_round_its_edge():
    # usable opening: y in [1 - (1 - 0.25), 1 + 0.75] = [0.25, 1.75]; from (6, 4) the path
    # runs to the entry corner (10, 1.75), along x to (12, 1.75), then to the goal
    want = np.hypot(4.0, 2.25) + 2.0 + np.hypot(8.0, 0.75)
    np.testing.assert_allclose(_phi([[6.0, 4.0]]), [-want])
    # moving sideways into the opening before the walls raises the potential
    ys = np.linspace(4.0, 1.75, 10)
    phi = _phi(np.stack([np.full(10, 9.0), ys], axis=1))
    assert np.all(np.diff(phi) > 0)


def test_continuous_along_a_path_through_the_opening():
    x = np.linspace(0.0, 20.0, 4001)
    y = 1.5 + 0.2 * np.sin(x)  # inside the usable opening while between the faces
    phi = _phi(np.stack([x, y], axis=1))
    step = np.hypot(np.diff(x), np.diff(y))
    # the path's length changes by at most sqrt(2) per unit moved (1 along x, 1 through the
    # exit point's y): no jump at the faces
    assert np.all(np.abs(np.diff(phi)) <= np.sqrt(2.0) * step + 1e-9)


def test_window_limits_the_opening_in_z():
    geo = PassageGeometry(
        np.zeros(3), 1.0, 2.0, 10.0, 2.0, 5.0, np.array([20.0, 1.0, 0.0]), 1.0, 1.0, 0.0
    )
    # window z in [-0.5, 0.5], usable [-0.25, 0.25]: from (6, 1, 2) the path climbs down to
    # (10, 1, 0.25), crosses to (12, 1, 0.25) and goes to the goal
    want = np.hypot(4.0, 1.75) + 2.0 + np.hypot(8.0, 0.25)
    np.testing.assert_allclose(_phi([[6.0, 1.0, 2.0]], geo, 3), [-want])


def test_the_progress_reward_is_the_change_of_the_mean_agent_potential(passage_leaders):
    env = formation_maneuver_v1.parallel_env(**passage_leaders, progress_potential="agents")
    base = formation_maneuver_v1.parallel_env(**passage_leaders)
    env.reset(seed=2)
    base.reset(seed=2)
    eng = env.unwrapped.engine
    radius = eng.agent_radius
    before = eng.missions.agent_potential(eng.x, radius).mean()
    act = {a: np.array([1.0, 0.3], np.float32) for a in env.agents}
    _, r, _, _, info = env.step(act)
    _, r0, _, _, info0 = base.step(act)
    after = eng.missions.agent_potential(eng.x, radius).mean()
    for a in env.agents:
        assert info[a]["reward_progress"] == pytest.approx(after - before)
        # only the progress term differs from the centroid potential's reward
        assert r[a] - info[a]["reward_progress"] == pytest.approx(
            r0[a] - info0[a]["reward_progress"]
        )
    got, centroid = info["leader_0"]["reward_progress"], info0["leader_0"]["reward_progress"]
    assert got != pytest.approx(centroid)


def test_batched_engine_gives_each_formation_its_own_potential(passage_leaders):
    env = formation_maneuver_v1.parallel_env(**passage_leaders, progress_potential="agents")
    cfg, coop = env.unwrapped.config, env.unwrapped.coop
    eng = CooperativeBatch(cfg, 3, coop)
    eng.reset(None, [0, 1, 2])
    pot0 = eng.missions.agent_potential(eng.x, eng.agent_radius).mean(axis=1)
    zero = {k: np.zeros((3, eng.counts[k], eng.action_sizes[k])) for k in eng.kinds}
    eng.x[1, :, 0] += 1.0  # formation 1 one unit nearer the gap
    eng._version += 1
    res = eng.step(zero)
    got = res.terms["leader"]["reward_progress"][:, 0]
    want = eng.missions.agent_potential(eng.x, eng.agent_radius).mean(axis=1) - pot0
    np.testing.assert_allclose(got, want)
    # the analytical followers move in every formation; formation 1 also gained the unit
    assert got[1] > got[0] + 0.5 and got[1] > got[2] + 0.5


@pytest.mark.parametrize("value", ["formation", None, 1])
def test_progress_potential_is_checked_by_name(value, passage_leaders):
    with pytest.raises(ConfigError, match="argument 'progress_potential'"):
        formation_maneuver_v1.parallel_env(**passage_leaders, progress_potential=value)


def test_agents_potential_needs_the_passage_task():
    with pytest.raises(ConfigError, match="'progress_potential'.*passage"):
        formation_maneuver_v1.parallel_env(
            task="track", reward_sharing="team", progress_potential="agents"
        )

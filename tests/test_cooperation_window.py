"""``formation_maneuver_v1`` leaders and the 3-D passage window (``window_height``).

Without a window the ``wall_geometry`` block of a v1 leader observation must be what it was
(:func:`wall_block`, 0 along z); with one its nearest points must be the nearest points of
the whole 3-D wall and its corners the window's opposite corners; the critic's global state
must carry the window's centre height (the height itself is fixed by the env's arguments).
"""

from __future__ import annotations

import numpy as np
import pytest

from cplx_marl.envs import formation_maneuver_v1
from cplx_marl.envs.cooperation import CooperativeBatch, wall_block
from cplx_marl.envs.tasks import wall_features

LEADERS_3D = dict(
    scenario="paper_3d",
    task="passage",
    leaders="agents",
    leader_action="velocity",
    dt=0.1,
    max_leader_speed=4.0,
    reward_sharing="team",
)


def _env(**kw):
    return formation_maneuver_v1.parallel_env(**{**LEADERS_3D, **kw})


def _wall_slice(env) -> slice:
    """The ``wall_geometry`` columns of a leader observation, from the engine's layout."""
    pos = 0
    for name, size in env.unwrapped.engine.leader_layout():
        if name == "wall_geometry":
            return slice(pos, pos + size)
        pos += size
    raise AssertionError("no wall_geometry block")


def _rollout(env, seed: int, steps: int):
    """(leader observations, leader positions) at reset and after ``steps`` random steps."""
    obs, _ = env.reset(seed=seed)
    rng = np.random.default_rng(seed)
    out = []
    for _ in range(steps + 1):
        eng = env.unwrapped.engine
        xl = eng.x[:, : eng.m].copy()
        out.append((np.stack([obs[f"leader_{i}"] for i in range(eng.m)]), xl))
        if not env.agents:
            break
        acts = {a: rng.uniform(-1, 1, env.action_space(a).shape) for a in env.agents}
        obs, *_ = env.step(acts)
    return out


@pytest.mark.parametrize("scenario", ["paper_2d", "paper_3d"])
def test_without_window_leader_walls_are_wall_block(scenario):
    env = _env(scenario=scenario)
    cols = _wall_slice(env)
    for seed in range(3):
        for o, xl in _rollout(env, seed, 5):
            rects = env.unwrapped.engine.missions.rects
            want = wall_block(xl, rects)[0].astype(np.float32)
            np.testing.assert_array_equal(o[:, cols], want)
            if scenario == "paper_3d":
                assert np.all(o[:, cols].reshape(-1, 4, 3)[..., 2] == 0.0)
    env.close()


def test_batched_engine_rows_carry_their_own_window():
    env = _env(window_height="auto", leader_action="velocity")
    B = 4
    eng = CooperativeBatch(env.unwrapped.config, B, env.unwrapped.coop)
    eng.reset(None, list(range(B)))
    rng = np.random.default_rng(2)
    for _ in range(3):
        eng.step(
            {k: rng.uniform(-1, 1, (B, eng.counts[k], eng.action_sizes[k])) for k in eng.kinds}
        )
    cols = _wall_slice(env)
    xl = eng.x[:, : eng.m]
    whole = eng.observe()["leader"][..., cols]
    np.testing.assert_allclose(whole, wall_features(xl, eng.missions), atol=1e-5)
    rows = np.array([3, 1])  # the engine's reset path: a subset of formations, out of order
    sub = eng.observe(rows)["leader"][..., cols]
    np.testing.assert_array_equal(sub, whole[rows])
    corner_z = whole.reshape(B, eng.m, 4, 3)[:, :, 2:, 2] + xl[..., 2:3]
    np.testing.assert_allclose(
        corner_z, np.broadcast_to(eng.missions.window_z[:, None, ::-1], corner_z.shape), atol=1e-4
    )
    assert len({round(t.geometry.gap_z, 6) for t in eng.tasks}) == B
    env.close()


def test_with_window_leader_walls_are_the_3d_wall():
    env = _env(window_height="auto")
    cols = _wall_slice(env)
    task = env.unwrapped.task
    z_seen = []
    for seed in range(4):
        for o, xl in _rollout(env, seed, 8):
            eng = env.unwrapped.engine
            geo = task.geometry
            z_bot, z_top = geo.window_z()
            z_seen.append(geo.gap_z)
            got = o[:, cols].astype(float)
            assert np.isfinite(o).all()
            np.testing.assert_allclose(got, wall_features(xl, eng.missions)[0], atol=1e-5)
            pts = got.reshape(-1, 4, 3) + xl[0][:, None, :]  # absolute points
            (x0, _, top, _), (_, _, _, bot) = geo.rectangles()
            # the corners: the window's opposite corners on the entry face
            np.testing.assert_allclose(pts[:, 2], np.tile([x0, top, z_top], (3, 1)), atol=1e-4)
            np.testing.assert_allclose(pts[:, 3], np.tile([x0, bot, z_bot], (3, 1)), atol=1e-4)
            # the nearer of the two nearest points is the wall's nearest point in 3-D
            d_near = np.linalg.norm(got.reshape(-1, 4, 3)[:, :2], axis=-1).min(axis=1)
            np.testing.assert_allclose(d_near, geo.obstacle_distance(xl[0]), atol=1e-4)
            # and both points lie on the wall
            for p in pts[:, :2].reshape(-1, 3):
                assert geo.obstacle_distance(p[None])[0] < 1e-4
    assert np.ptp(z_seen) > 0  # the window's height varies, and the block follows it
    env.close()


def test_window_changes_the_wall_block_only_along_z_corners_and_near_points():
    plain, windowed = _env(), _env(window_height="auto")
    o1, _ = plain.reset(seed=1)
    o2, _ = windowed.reset(seed=1)
    cols = _wall_slice(plain)
    assert _wall_slice(windowed) == cols  # same layout and sizes
    a = o1["leader_0"][cols].reshape(4, 3)
    b = o2["leader_0"][cols].reshape(4, 3)
    z = windowed.unwrapped.engine.x[0, 0, 2]
    z_bot, z_top = windowed.unwrapped.task.geometry.window_z()
    np.testing.assert_allclose(b[2:, 2], [z_top - z, z_bot - z], atol=1e-5)
    assert np.all(a[:, 2] == 0.0)
    plain.close()
    windowed.close()


def test_critic_state_carries_the_window_centre():
    env = _env(window_height="auto")
    eng = env.unwrapped.engine
    pos, cols = 0, None
    for name, size in eng.critic_layout():
        if name == "gap_center":
            cols = slice(pos, pos + size)
        pos += size
    assert cols is not None and pos == eng.critic_size()
    zs = []
    for seed in range(5):
        env.reset(seed=seed)
        geo = env.unwrapped.task.geometry
        gap = eng.critic_state()[0, cols]
        np.testing.assert_allclose(gap, geo.gap_center, atol=1e-5)
        assert gap[2] == pytest.approx(geo.gap_z, abs=1e-5)
        zs.append(gap[2])
    assert np.ptp(zs) > 0
    env.close()

"""The 3-D passage through a window (``window_height``): geometry, observations, baselines.

The wall is the slab ``x in [wall_x, wall_x + thickness]`` minus the opening
``|y - gap_y| < gap_width / 2, |z - gap_z| < window_height / 2``. Its distance function is
checked against a brute-force reference (densely sampled wall faces); without a window every
term must equal today's x-y formulas exactly.
"""

from __future__ import annotations

import copy
import math

import numpy as np
import pytest
from scipy.spatial import cKDTree

from cplx_marl.baselines import make_baseline_policies
from cplx_marl.baselines.evaluate import run_episode
from cplx_marl.envs import formation_maneuver_v0 as fm
from cplx_marl.envs.config import FormationManeuverConfig
from cplx_marl.envs.cooperation import wall_block
from cplx_marl.envs.spec import resolve
from cplx_marl.envs.tasks import MissionArrays, PassageGeometry, wall_features
from cplx_marl.errors import FormationError

ENV_3D = dict(
    scenario="paper_3d",
    task="passage",
    dt=0.1,
    terminate_on_collision=True,
    max_leader_speed=4.0,
)


def _geometry(window: float | None = 0.8, gap_z: float = 0.3, d: int = 3) -> PassageGeometry:
    goal = np.zeros(d)
    goal[0] = 5.0
    return PassageGeometry(np.zeros(d), 0.2, 1.0, 0.0, 0.5, 2.0, goal, 0.5, window, gap_z)


def _in_wall(geo: PassageGeometry, q: np.ndarray) -> np.ndarray:
    """Membership in the closed wall, from its definition (slab minus the open window)."""
    (x0, x1, top, y1), (_, _, y0, bot) = geo.rectangles()
    slab = (q[:, 0] >= x0) & (q[:, 0] <= x1) & (q[:, 1] >= y0) & (q[:, 1] <= y1)
    opening = np.abs(q[:, 1] - geo.gap_y) < 0.5 * geo.gap_width
    if geo.window_height is not None:
        opening &= np.abs(q[:, 2] - geo.gap_z) < 0.5 * geo.window_height
    return slab & ~opening


def _face_samples(geo: PassageGeometry, h: float, z_range: tuple[float, float]) -> np.ndarray:
    """Points on every face of the wall's boxes (all in the wall), spacing h, z clipped."""
    pts = []
    for x0, x1, y0, y1, z0, z1 in geo.boxes():
        z0, z1 = max(z0, z_range[0]), min(z1, z_range[1])
        xs, ys, zs = (np.arange(a, b + h / 2, h) for a, b in ((x0, x1), (y0, y1), (z0, z1)))
        for axis, (lo, hi), (u, v) in (
            (0, (x0, x1), (ys, zs)),
            (1, (y0, y1), (xs, zs)),
            (2, (z0, z1), (xs, ys)),
        ):
            U, V = (g.ravel() for g in np.meshgrid(u, v))
            for f in (lo, hi):
                cols = [U, V]
                cols.insert(axis, np.full(U.size, f))
                pts.append(np.stack(cols, axis=1))
    return np.concatenate(pts)


# ---------------------------------------------------------------------- distance
def test_obstacle_distance_matches_brute_force():
    geo = _geometry()
    h = 0.02
    tree = cKDTree(_face_samples(geo, h, (-2.5, 3.0)))
    rng = np.random.default_rng(1)
    q = rng.uniform([-1.0, -1.5, -1.0], [1.5, 1.9, 1.6], size=(4000, 3))
    inside = _in_wall(geo, q)
    assert 0 < inside.sum() < len(q)
    ref, _ = tree.query(q)
    ref[inside] = 0.0
    d = geo.obstacle_distance(q)
    # the nearest point lies on a face; samples are within h / sqrt(2) of any face point
    assert np.abs(d - ref).max() <= h / math.sqrt(2) + 1e-12
    assert np.all(d[inside] == 0.0) and np.all(d[~inside] > 0.0)
    # in the window: at its centre 0.4 from lintel and sill (the walls are 0.5 away in y),
    # 0.3 above its centre 0.1 from the lintel, and 0.2 from the upper wall at y = 0.5
    inner = np.array([[0.25, 0.2, 0.3], [0.25, 0.2, 0.6], [0.0, 0.5, 0.3]])
    np.testing.assert_allclose(geo.obstacle_distance(inner), [0.4, 0.1, 0.2], atol=1e-12)


def test_mission_arrays_match_geometry_row_by_row():
    geos = [_geometry(), _geometry(None), _geometry(1.3, -0.4)]
    M = MissionArrays(len(geos), 3)
    for b, g in enumerate(geos):
        M.set(b, g)
    rng = np.random.default_rng(2)
    x = rng.uniform([-1.0, -1.5, -1.0], [1.5, 1.9, 1.6], size=(3, 500, 3))
    d = M.obstacle_distance(x)
    for b, g in enumerate(geos):
        np.testing.assert_allclose(d[b], g.obstacle_distance(x[b]), rtol=0, atol=1e-12)
    for radius in (0.05, 0.3):
        np.testing.assert_array_equal(M.obstacle_hits(x, radius), d < radius)
    np.testing.assert_array_equal(M.window_z[1], [-np.inf, np.inf])
    np.testing.assert_allclose(M.window_z[2], [-0.4 - 0.65, -0.4 + 0.65])
    assert M.gap_center[0, 2] == 0.3 and M.gap_center[1, 2] == 0.0


def _today_distance(rects: np.ndarray, x: np.ndarray) -> np.ndarray:
    """The x-y wall distance as it was before windows (two rectangles, infinite in z)."""
    best = np.full(x.shape[:-1], np.inf)
    for x0, x1, y0, y1 in rects:
        dx = np.maximum(np.maximum(x0 - x[..., 0], x[..., 0] - x1), 0.0)
        dy = np.maximum(np.maximum(y0 - x[..., 1], x[..., 1] - y1), 0.0)
        best = np.minimum(best, np.hypot(dx, dy))
    return best


@pytest.mark.parametrize("d", [2, 3])
def test_no_window_equals_the_x_y_walls(d):
    geo = _geometry(None, d=d)
    assert len(geo.boxes()) == 2 and geo.window_z() == (-math.inf, math.inf)
    assert d == 2 or geo.gap_center[2] == geo.start[2]
    rng = np.random.default_rng(3)
    x = rng.uniform(-2.0, 2.0, size=(4, 300, d))
    np.testing.assert_array_equal(
        geo.obstacle_distance(x[0]), _today_distance(geo.rectangles(), x[0])
    )
    M = MissionArrays(4, d)
    for b in range(4):
        M.set(b, geo)
    ref = np.stack([_today_distance(geo.rectangles(), xb) for xb in x])
    # today's batched form: hypot(dx, min(dy_top, dy_bot)), equal to the loop above
    np.testing.assert_array_equal(M.obstacle_distance(x), ref)
    assert not M.has_window


# ---------------------------------------------------------------------- wall features
@pytest.mark.parametrize("d", [2, 3])
def test_wall_features_equal_wall_block_without_window(d):
    rng = np.random.default_rng(4)
    M = MissionArrays(3, d)
    for b in range(3):
        g = _geometry(None, d=d)
        M.set(b, PassageGeometry(g.start, float(rng.uniform(-1, 1)), *list(vars(g).values())[2:]))
    xl = rng.uniform(-3.0, 3.0, size=(3, 4, d))
    np.testing.assert_array_equal(wall_features(xl, M), wall_block(xl, M.rects))
    np.testing.assert_array_equal(
        wall_features(xl[1:], M, slice(1, 3)), wall_block(xl[1:], M.rects[1:])
    )


def test_wall_features_with_window():
    geos = [_geometry(), _geometry(None)]
    M = MissionArrays(2, 3)
    for b, g in enumerate(geos):
        M.set(b, g)
    rng = np.random.default_rng(5)
    xl = rng.uniform([-1.0, -1.5, -1.0], [1.5, 1.9, 1.6], size=(2, 400, 3))
    f = wall_features(xl, M).reshape(2, 400, 4, 3)
    # a row without a window is wall_block's, even next to a row with one
    np.testing.assert_array_equal(f[1].reshape(400, 12), wall_block(xl[1:], M.rects[1:])[0])
    geo = geos[0]
    near = f[0, :, :2] + xl[0, :, None]  # the two nearest points, world
    # each is a point of the wall, in its half (upper: y >= gap_y), and the nearer of them
    # is the nearest point of the whole wall
    for k, sign in ((0, 1.0), (1, -1.0)):
        assert np.all(geo.obstacle_distance(near[:, k]) <= 1e-12)
        assert np.all(sign * (near[:, k, 1] - geo.gap_y) >= -1e-12)
    dist = np.linalg.norm(f[0, :, :2], axis=-1)
    np.testing.assert_allclose(dist.min(axis=1), geo.obstacle_distance(xl[0]), atol=1e-12)
    # the corners: the window's opposite corners of the mouth (entry side)
    z_bot, z_top = geo.window_z()
    (x0, _, top, _), (_, _, _, bot) = geo.rectangles()
    np.testing.assert_allclose(f[0, :, 2] + xl[0], np.tile([x0, top, z_top], (400, 1)), atol=1e-12)
    np.testing.assert_allclose(f[0, :, 3] + xl[0], np.tile([x0, bot, z_bot], (400, 1)), atol=1e-12)


# ---------------------------------------------------------------------- the task
def test_window_is_drawn_and_observed():
    env = fm.parallel_env(**ENV_3D, window_height="auto")
    task = env.unwrapped.task
    heights = []
    for seed in range(6):
        obs, _ = env.reset(seed=seed)
        geo = task.geometry
        assert geo.window_height == task.window_height
        assert abs(geo.gap_z) <= task.spread
        heights.append(geo.gap_z)
        blocks = dict(env.unwrapped.resolved.obs_model.layout("leader"))
        names = [n for n, _ in env.unwrapped.resolved.obs_model.layout("leader")]
        o = obs["leader_0"]
        off = {}
        pos = 0
        for n in names:
            off[n] = slice(pos, pos + blocks[n])
            pos += blocks[n]
        gap = o[off["position"]] + o[off["to_gap_center"]]
        np.testing.assert_allclose(gap, geo.gap_center, atol=1e-4)
        assert gap[2] == pytest.approx(geo.gap_z, abs=1e-4)
    assert np.ptp(heights) > 0  # a random centre height
    env.close()


def test_auto_window_fits_the_shrunk_formation():
    rc = resolve(FormationManeuverConfig(**ENV_3D, window_height="auto"))
    t = rc.task
    assert t.window_height >= 0.6 * t.z_extent
    # shrunk by h_gap, the z extent plus both margins fits the window (and the gap in y)
    assert t.h_gap * t.z_extent + 2 * t.margin <= t.window_height + 1e-12
    assert t.h_gap * t.width_gap + 2 * t.margin <= t.gap_width + 1e-12


def _plan_clearance(task, geo) -> float:
    """Least distance from the wall of any agent target of ``task``'s plan through ``geo``."""
    plan = task.plan(geo)
    ts = np.linspace(0.0, plan.end_time + 1.0, 600)
    return min(float(geo.obstacle_distance(plan.targets(t)[0]).min()) for t in ts)


def test_scripted_plan_clears_the_window_and_ignoring_it_does_not():
    rc = resolve(FormationManeuverConfig(**ENV_3D, window_height="auto"))
    task = rc.task
    blind = copy.copy(task)
    blind.window_height = None  # the plan of today's walls: no climb, no extra shrink
    rng = np.random.default_rng(6)
    blind_hits = 0
    for _ in range(4):
        task.reset(rng, 0.0)
        geo = task.geometry
        assert _plan_clearance(task, geo) >= task.margin - 1e-9
        blind_hits += _plan_clearance(blind, geo) < task.agent_radius
    assert blind_hits > 0


@pytest.mark.parametrize(
    "group",
    [
        {"leaders": "agents", "leader_action": "velocity", "followers": "analytical"},
        {"leaders": "agents", "leader_action": "maneuver", "followers": "analytical"},
    ],
    ids=["leader", "commander"],
)
def test_scripted_baseline_passes_the_window(group):
    env = fm.parallel_env(**ENV_3D, **group, window_height="auto")
    policies = make_baseline_policies(env)
    for seed in range(3):
        res = run_episode(env, policies, seed=seed)
        assert res.success and not res.collision, seed
    env.close()


# ---------------------------------------------------------------------- errors
@pytest.mark.parametrize("value", [0, -1.0, "big", float("nan"), True, [1.0]])
def test_bad_window_height_values(value):
    with pytest.raises(FormationError, match="window_height"):
        FormationManeuverConfig(**ENV_3D, window_height=value)


def test_window_height_errors_at_resolution():
    with pytest.raises(FormationError, match="window_height.*too low"):
        resolve(FormationManeuverConfig(**ENV_3D, window_height=0.1))
    with pytest.raises(FormationError, match="window_height.*beyond"):
        resolve(FormationManeuverConfig(**ENV_3D, window_height=1e300))
    with pytest.raises(FormationError, match="window_height.*3-D"):
        resolve(FormationManeuverConfig(**{**ENV_3D, "scenario": "paper_2d"}, window_height=1.0))
    with pytest.raises(FormationError, match="window_height.*passage"):
        FormationManeuverConfig(scenario="paper_3d", task="track", window_height="auto")


# ---------------------------------------------------------------------- rendering
@pytest.mark.parametrize("window", [None, "auto"])
def test_render_draws_the_window(window):
    from matplotlib.patches import Rectangle

    env = fm.parallel_env(**ENV_3D, window_height=window, render_mode="rgb_array")
    env.reset(seed=0)
    frame = env.render()
    assert frame.ndim == 3 and frame.shape[2] == 3
    xy, xz = env.unwrapped._renderer.axes
    rects = [[p for p in ax.patches if isinstance(p, Rectangle)] for ax in (xy, xz)]
    if window is None:  # today: the two walls in x-y, nothing in x-z
        assert (len(rects[0]), len(rects[1])) == (2, 0)
    else:  # plus lintel/sill in x-y; in x-z the section: lintel above, sill below
        geo = env.unwrapped.task.geometry
        z_bot, z_top = geo.window_z()
        assert (len(rects[0]), len(rects[1])) == (3, 2)
        lintel, sill = rects[1]
        assert lintel.get_y() == pytest.approx(z_top)
        assert sill.get_y() + sill.get_height() == pytest.approx(z_bot)
    env.close()


# ---------------------------------------------------------------------- batches
@pytest.mark.parametrize("action", ["velocity", "maneuver"])
def test_batched_baseline_equals_row_by_row_with_window(action):
    from cplx_marl.envs.batched import FormationBatch

    env = fm.parallel_env(**ENV_3D, leader_action=action, window_height="auto")
    B = 4
    eng = FormationBatch(env.config, B)
    eng.reset(None, list(range(B)))
    heights = {round(t.geometry.gap_z, 9) for t in eng.tasks}
    assert len(heights) == B  # each formation draws its own window height
    rng = np.random.default_rng(7)
    for _ in range(3):
        eng.step(
            {k: rng.uniform(-1, 1, (B, eng.counts[k], eng.action_sizes[k])) for k in eng.kinds}
        )
    obs = {k: v.reshape(-1, v.shape[-1]) for k, v in eng.observe().items()}
    for a, pol in make_baseline_policies(env).items():
        rows = obs[a.split("_")[0]]
        batch, _ = pol.predict(rows)
        np.testing.assert_array_equal(batch, np.stack([pol.predict(r)[0] for r in rows]))
    env.close()

"""Construction-time defects of the env configuration, one test (or a few) per defect.

Each test failed before its fix: bad or absurd input now raises a ConfigError (a ValueError)
naming the argument, where it enters, instead of a numpy error, a silent inf/NaN, a hang or a
silently ignored value.
"""

from __future__ import annotations

import time
import tracemalloc

import numpy as np
import pytest

from cplx_marl.envs import formation_maneuver_v0 as fm
from cplx_marl.envs.batched import FormationBatch
from cplx_marl.envs.config import MAGNITUDE, ConfigError, FormationManeuverConfig
from cplx_marl.envs.spec import closest_approach, resolve
from cplx_marl.envs.tasks import pairwise_distances
from cplx_marl.scenario import load_scenario

PAPER_2D = load_scenario("paper_2d").to_toml()
# the paper's maneuver without its shape segment (whose followers are checked against the
# nominal graph, so it must go when the nominal positions change)
NO_SHAPE = PAPER_2D[: PAPER_2D.index('[[maneuver.segment]]\nkind = "shape"')]


def _scenario(tmp_path, text: str, name: str = "s.toml") -> str:
    path = tmp_path / name
    path.write_text(text)
    return str(path)


# ---------------------------------------------------------------- e_F under real laws
@pytest.mark.parametrize("law", ["barycentric_ff", "stress"])
def test_evaluation_error_uses_the_follower_laws_own_targets(law):
    """training.evaluate's e_F is the env's own follower error (the law's targets X p_L)."""
    from cplx_marl.training.evaluate import make_env, policies_for, run_episodes

    kw = dict(
        task="track",
        leaders="agents",
        leader_action="velocity",
        followers="analytical",
        follower_law=law,
        max_cycles=40,
    )
    tap = make_env(kw)
    (ep,) = run_episodes(tap, policies_for("scripted", tap), [0])
    env = tap.unwrapped
    own = env.engine.follower_errors(ep.positions).mean(axis=1)  # the reward's e_F
    np.testing.assert_allclose(ep.error, own, rtol=1e-12, atol=1e-12)


# ---------------------------------------------------------------- memory blow-up
@pytest.fixture(scope="module")
def large_1000(tmp_path_factory):
    from cplx_marl.large import large_scenario, random_layered_formation

    path = tmp_path_factory.mktemp("large") / "large_1000.toml"
    path.write_text(large_scenario(random_layered_formation(1000, seed=0)).to_toml())
    return str(path)


def _build_cost(**kw) -> tuple[float, float, FormationBatch]:
    tracemalloc.start()
    t0 = time.process_time()  # CPU time: a loaded machine does not make it flaky
    try:
        eng = FormationBatch(FormationManeuverConfig.from_kwargs(**kw), 1)
        return time.process_time() - t0, tracemalloc.get_traced_memory()[1], eng
    finally:
        tracemalloc.stop()


def test_memory_blowup_default_safety_radius_of_1000_agents_is_cheap(large_1000):
    """It used to hold every pairwise distance at every step: 1000 agents -> MemoryError."""
    seconds, peak, eng = _build_cost(scenario=large_1000, follower_law="ff1")
    # the memory bound is what failed before (GBs); the CPU bound (under tracemalloc) catches
    # a return of the full time grid without depending on the machine's load
    assert seconds < 15.0 and peak < 300e6, (seconds, peak)
    assert 0 < eng.safety_radius < 1.0


def test_memory_blowup_tiny_dt_is_cheap():
    """dt = 1e-5 on the paper's 10 s maneuver: 1e6 grid times, sampled boundedly."""
    seconds, peak, eng = _build_cost(dt=1e-5, max_cycles=10)
    assert seconds < 5.0 and peak < 100e6, (seconds, peak)
    assert eng.safety_radius == pytest.approx(0.2707455769, rel=1e-9)


@pytest.mark.parametrize(
    "scenario, law, dt",
    [
        ("paper_2d", None, None),
        ("paper_3d", None, None),
        ("paper_2d", "barycentric_ff", None),
        ("paper_2d", None, 0.002),
        ("paper_3d", None, 0.003),
    ],
)
def test_memory_blowup_bounded_search_equals_the_full_time_grid(scenario, law, dt):
    """The bounded search finds the exact minimum of the full grid the old code scanned."""
    rc = resolve(FormationManeuverConfig(scenario=scenario, follower_law=law, dt=dt))
    sc, ch = rc.scenario, rc.ch
    ts = np.arange(0.0, sc.duration + 1e-12, rc.dt)
    p, _ = sc.maneuver.targets(ts)
    x = rc.with_law_targets(ch.join([p]) if ch.dim == 2 else p)
    full = pairwise_distances(x).min(axis=(1, 2))

    def positions(t):
        q, _ = sc.maneuver.targets(t)
        return rc.with_law_targets(ch.join([q]) if ch.dim == 2 else q)

    windows = [
        (seg.start, seg.end) for seg in sc.maneuver.segments if seg.kind in ("scale", "shape")
    ]
    dmin, t, _ = closest_approach(positions, sc.duration, rc.dt, windows)
    assert dmin == full.min()
    assert t == pytest.approx(ts[np.argmin(full)])
    assert rc.safety_radius == min(0.25 * pairwise_distances(rc.nominal).min(), 0.5 * dmin)


def test_memory_blowup_absurd_dt_is_an_error_naming_dt():
    with pytest.raises(ConfigError, match="argument 'dt': 1e-300 s makes the 10 s episode"):
        fm.parallel_env(dt=1e-300)
    with pytest.raises(ConfigError, match="argument 'dt'"):
        fm.parallel_env(dt=1e-300, max_cycles=10)
    with pytest.raises(ConfigError, match="argument 'dt'"):
        fm.parallel_env(task="passage", dt=1e-300)


# ---------------------------------------------------------------- collisions silently off
def test_collision_off_non_neighbours_sharing_a_nominal_position_is_an_error(tmp_path):
    path = _scenario(
        tmp_path, NO_SHAPE.replace("[-5.0, 3.0], [-8.0, 1.0]]", "[-5.0, 3.0], [1.0, 1.0]]")
    )
    for task in ("track", "passage"):
        with pytest.raises(
            ConfigError,
            match=r"argument 'safety_radius': no default: agents "
            r"0 and 5 share the nominal position",
        ):
            fm.parallel_env(scenario=path, task=task)
    assert fm.parallel_env(scenario=path, safety_radius=0.3).safety_radius == 0.3  # explicit


def test_collision_off_collapsing_shape_segment_is_an_error_naming_agents_and_time(tmp_path):
    path = _scenario(
        tmp_path,
        NO_SHAPE
        + """
[[maneuver.segment]]
kind = "shape"
start = 6.0
end = 7.0
to = [[1.0, 1.0], [1.0, 1.0], [-2.0, -1.0]]
""",
    )
    with pytest.raises(
        ConfigError,
        match=r"argument 'safety_radius': no default: the targets "
        r"of agents 0 and 1 coincide at t = 7 s",
    ):
        fm.parallel_env(scenario=path)
    assert fm.parallel_env(scenario=path, safety_radius=0.2).safety_radius == 0.2


# ---------------------------------------------------------------- huge but finite arguments
@pytest.mark.parametrize(
    "kw, name",
    [
        (dict(max_leader_speed=1e200), "max_leader_speed"),
        (dict(max_follower_speed=1e300, followers="agents"), "max_follower_speed"),
        (dict(initial_noise=1e200), "initial_noise"),
        (dict(observation_noise=1e308), "observation_noise"),
        (dict(task="passage", gap_width=1e250), "gap_width"),
        (dict(task="passage", start_spread=1e308), "start_spread"),
        (dict(leader_action="maneuver", max_shape_rate=1e300), "max_shape_rate"),
        (dict(leader_action="maneuver", max_rotation_rate=1e300), "max_rotation_rate"),
        (dict(leader_action="maneuver", max_scale_rate=1e300), "max_scale_rate"),
        (dict(safety_radius=1e300), "safety_radius"),
        (dict(follower_law="stress", follower_gain=1e200), "follower_gain"),  # was: inf state
        (dict(scale_bounds=(0.5, 1e300)), "scale_bounds"),
        (dict(reward_weights={"tracking": 1e308}), r"reward_weights\['tracking'\]"),
        (dict(substeps=10**9), "substeps"),
        (dict(max_cycles=10**12), "max_cycles"),
    ],
)
def test_huge_finite_arguments_are_errors_naming_them(kw, name):
    with pytest.raises(ConfigError, match=f"argument ['\"]?{name}"):
        fm.parallel_env(**kw)


@pytest.mark.parametrize("task", ["track", "passage"])
def test_huge_finite_arguments_at_the_bounds_keep_observations_and_rewards_finite(task):
    R = float(np.max(np.linalg.norm(resolve(FormationManeuverConfig()).nominal, axis=1)))
    dt = 0.01
    kw = dict(
        task=task,
        dt=dt,
        max_cycles=30,
        followers="agents",
        max_leader_speed=MAGNITUDE * R / dt,
        max_follower_speed=MAGNITUDE * R / dt,
        initial_noise=MAGNITUDE * R,
        observation_noise=MAGNITUDE * R,
        reward_weights=dict.fromkeys(
            ["tracking", "progress", "formation", "collision", "effort", "success"], MAGNITUDE
        ),
    )
    if task == "passage":
        kw.update(start_spread=MAGNITUDE * R)
    env = fm.parallel_env(**kw)
    obs, _ = env.reset(seed=0)
    while env.agents:
        obs, rew, *_ = env.step({a: np.ones(env.action_space(a).shape) for a in env.agents})
        assert all(np.isfinite(o).all() and o.dtype == np.float32 for o in obs.values())
        assert all(np.isfinite(np.float32(r)) for r in rew.values())
    assert np.isfinite(env.state()).all()


# ---------------------------------------------------------------- silently ignored arguments
@pytest.mark.parametrize(
    "kw, name",
    [
        (dict(task="track", gap_width=1.0), "gap_width"),
        (dict(task="track", start_spread=1.0), "start_spread"),
        (dict(max_shape_rate=0.5), "max_shape_rate"),  # velocity mode
        (dict(leaders="scripted", followers="agents", max_shape_rate=0.5), "max_shape_rate"),
        (dict(dt=100.0), "dt"),  # 10 s scenario: a one-step episode
        (dict(task="passage", dt=100.0), "dt"),  # beyond the passage time limit
    ],
)
def test_ignored_arguments_are_errors_naming_them(kw, name):
    with pytest.raises(ConfigError, match=f"argument '{name}'"):
        fm.parallel_env(**kw)


def test_ignored_arguments_still_accepted_where_they_act():
    assert fm.parallel_env(task="passage", gap_width=3.0).task.gap_width == 3.0
    env = fm.parallel_env(leader_action="maneuver", max_shape_rate=0.5)
    assert env.shape_actions
    assert fm.parallel_env(dt=10.0).max_cycles == 1  # dt = duration is allowed


# ---------------------------------------------------------------- seeds and sizes
@pytest.mark.parametrize("seed", [-1, 1.5, True, "3", 2.0])
def test_bad_seed_is_an_error_naming_seed(seed):
    env = fm.parallel_env()
    with pytest.raises(ConfigError, match="seed must be"):
        env.reset(seed=seed)
    eng = FormationBatch(FormationManeuverConfig(), 2)
    with pytest.raises(ConfigError, match="seed must be"):
        eng.reset(None, [0, seed])


def test_numpy_integer_seed_is_a_seed():
    a, b = fm.parallel_env(), fm.parallel_env()
    oa, _ = a.reset(seed=np.int64(5))
    ob, _ = b.reset(seed=5)
    np.testing.assert_array_equal(oa["leader_0"], ob["leader_0"])


@pytest.mark.parametrize("seed", [-1, 1.5, True])
def test_bad_seed_of_the_vector_envs_names_seed(seed):
    from cplx_marl.envs.vector import make_gym_vector_env, make_sb3_vec_env

    venv = make_gym_vector_env(2, max_cycles=5)
    with pytest.raises(ConfigError, match="seed must be"):
        venv.reset(seed=seed)
    with pytest.raises(ConfigError, match=r"seed\[1\] must be"):
        venv.reset(seed=[0, seed])
    sb3 = make_sb3_vec_env("leader", 2, max_cycles=5)
    with pytest.raises(ConfigError, match="seed must be"):
        sb3.seed(seed)


@pytest.mark.parametrize("size", [float("nan"), float("inf"), "3", 2.5, True, 0, -2])
def test_bad_num_formations_is_an_error_naming_it(size):
    from cplx_marl.envs.vector import make_gym_vector_env, make_sb3_vec_env

    with pytest.raises(ConfigError, match="num_formations must be an integer >= 1"):
        FormationBatch(FormationManeuverConfig(), size)
    with pytest.raises(ConfigError, match="num_formations must be an integer >= 1"):
        make_sb3_vec_env("leader", size)
    with pytest.raises(ConfigError, match="num_envs must be an integer >= 1"):
        make_gym_vector_env(size)


def test_integral_num_formations_still_accepted():
    assert FormationBatch(FormationManeuverConfig(), np.int64(3)).B == 3
    assert FormationBatch(FormationManeuverConfig(), 2.0).B == 2


def test_resolved_settings_are_not_set_behind_the_config():
    """set_attr on a resolved setting is a clear error (it would bypass validation)."""
    from cplx_marl.envs.vector import make_sb3_vec_env

    venv = make_sb3_vec_env("leader", 2, max_cycles=5)
    assert venv.get_attr("safety_radius") == [venv.engine.safety_radius] * venv.num_envs
    with pytest.raises(ConfigError, match="'safety_radius' is resolved once"):
        venv.set_attr("safety_radius", 1.0)


def test_memory_blowup_bounded_search_catches_a_brief_pass_by(tmp_path):
    """Leaders 0 and 1 pass each other within 0.2 s of a 1000 s scenario (10^5 steps): the
    closest approach is mid-segment, between coarse samples, and is still found exactly."""
    text = (
        NO_SHAPE.replace("duration = 10.0", "duration = 1000.0")
        + """
[[maneuver.segment]]
kind = "shape"
start = 500.0
end = 500.2
to = [[-2.0, 3.1], [1.0, 0.9], [-2.0, -1.0]]
"""
    )
    path = _scenario(tmp_path, text)
    rc = resolve(FormationManeuverConfig(scenario=path, max_cycles=10))
    sc = rc.scenario
    ts = np.arange(0.0, sc.duration + 1e-12, rc.dt)
    p, _ = sc.maneuver.targets(ts)
    full = pairwise_distances(rc.ch.join([p])).min(axis=(1, 2))
    assert 500.0 < ts[np.argmin(full)] < 500.2 and full.min() < 0.2
    assert rc.safety_radius == 0.5 * full.min()


def test_memory_blowup_tiny_dt_with_default_episode_length_is_cheap():
    """dt = 1e-5 and the default max_cycles (1e6 steps): the track reference is not tabulated
    beyond a bounded size (it was 390 MB); the targets are then evaluated per step."""
    seconds, peak, eng = _build_cost(dt=1e-5)
    assert eng.max_cycles == 1_000_000
    assert peak < 100e6, peak
    eng.reset(None, [0])
    acts = {k: np.zeros((1, eng.counts[k], eng.action_sizes[k])) for k in eng.kinds}
    eng.step(acts)
    assert np.isfinite(eng.x).all()

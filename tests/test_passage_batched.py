"""The passage plans of B formations evaluated together equal the per-formation plans.

:class:`~cplx_marl.envs.references.PlanStack` (the engine's scripted leaders, ``state()``
and the leader baseline on a batch) must give what each formation's own
:class:`~cplx_marl.maneuver.Maneuver` gives, and a batch of formations must follow the
trajectories of the same formations stepped one by one.
"""

from __future__ import annotations

import numpy as np
import pytest

from cplx_marl.baselines import make_baseline_policies
from cplx_marl.baselines.vector import make_sb3_vec_env
from cplx_marl.envs import formation_maneuver_v0 as fm
from cplx_marl.envs.batched import FormationBatch
from cplx_marl.envs.config import FormationManeuverConfig
from cplx_marl.envs.references import PlanStack
from cplx_marl.maneuver import Maneuver, Segment

SCENARIOS = ["paper_2d", "paper_3d"]


def _engine(scenario: str, B: int, **kw) -> FormationBatch:
    kw.setdefault("leaders", "scripted")
    cfg = FormationManeuverConfig.from_kwargs(
        task="passage", scenario=scenario, followers="agents", **kw
    )
    eng = FormationBatch(cfg, B)
    eng.reset(None, list(range(B)))
    return eng


@pytest.mark.parametrize("scenario", SCENARIOS)
def test_plan_stack_equals_each_formations_maneuver(scenario):
    eng = _engine(scenario, 5)
    plans = [task._plan for task in eng.tasks]
    stack = PlanStack(eng.ch, plans)
    rng = np.random.default_rng(0)
    for _ in range(20):
        t = rng.uniform(-1.0, 1.2 * max(p.end_time for p in plans), 5)
        world_p, world_v = stack.leader_world(t)
        chans = stack.leader_split(t)
        positions = stack.leader_positions(t)
        targets = stack.targets_world(t)
        for b, plan in enumerate(plans):
            p, v = plan.leader_targets(t[b])
            if eng.dim == 2:
                p, v = eng.ch.join([p]), eng.ch.join([v])
                ref_split = [plan.leader_targets(t[b])]
            else:
                ref_split = list(plan.leader_targets_split(t[b]))
            np.testing.assert_allclose(world_p[b], p, rtol=0, atol=1e-12)
            np.testing.assert_allclose(world_v[b], v, rtol=0, atol=1e-12)
            for c, (rp, rv) in enumerate(ref_split):
                np.testing.assert_allclose(chans[c][0][b], rp, rtol=0, atol=1e-12)
                np.testing.assert_allclose(chans[c][1][b], rv, rtol=0, atol=1e-12)
                np.testing.assert_allclose(positions[c][b], rp, rtol=0, atol=1e-12)
            np.testing.assert_allclose(
                targets[b], eng.tasks[b].targets_world(t[b])[0], rtol=0, atol=1e-12
            )


def test_plan_stack_with_rotation_and_shape_segments_and_row_subsets(paper_2d):
    def maneuver(k: int) -> Maneuver:
        segs = [
            Segment("translation", 0.5, 2.0 + k, 3 + 1j * k),
            Segment("rotation", 1.0, 3.0, 0.4 * k),
            Segment("scale", 0.0, 1.5, 1.0 + k),
            Segment("shape", 2.0, 4.0, paper_2d.r[:3] * (1 + 0.1 * k)),
        ]
        return Maneuver(paper_2d, segs, beta0=1j * k, h0=1.0 + 0.5 * k, theta0=0.1 * k)

    mans = [maneuver(k) for k in range(4)]
    stack = PlanStack(
        type(
            "Ch",
            (),
            {
                "dim": 2,
                "m": 3,
                "formation": paper_2d,
                "join": staticmethod(lambda c: np.stack([c[0].real, c[0].imag], axis=-1)),
            },
        )(),
        mans,
    )
    t = np.array([0.7, 1.9, 2.5, 5.0])
    ((p, dp),) = stack.leader_split(t)
    rows = np.array([3, 1])
    ((p_sub, dp_sub),) = stack.leader_split(t[rows], rows)
    for b, man in enumerate(mans):
        rp, rdp = man.leader_targets(t[b])
        np.testing.assert_allclose(p[b], rp, rtol=0, atol=1e-12)
        np.testing.assert_allclose(dp[b], rdp, rtol=0, atol=1e-12)
    np.testing.assert_array_equal(p_sub, p[rows])
    np.testing.assert_array_equal(dp_sub, dp[rows])
    stack.set(0, mans[2])
    np.testing.assert_allclose(
        stack.leader_split(t)[0][0][0], mans[2].leader_targets(t[0])[0], rtol=0, atol=1e-12
    )
    with pytest.raises(ValueError, match="segments"):
        stack.set(1, Maneuver(paper_2d, [Segment("scale", 0.0, 1.0, 2.0)]))


@pytest.mark.parametrize("scenario", SCENARIOS)
def test_state_of_any_rows_equals_the_full_state_and_the_tasks_targets(scenario):
    eng = _engine(scenario, 4)
    rng = np.random.default_rng(1)
    for _ in range(5):
        eng.step({"follower": rng.uniform(-1, 1, (4, eng.counts["follower"], eng.dim))})
    eng.reset(np.array([2]))
    full = eng.state()
    np.testing.assert_array_equal(eng.state(np.array([3, 0])), full[[3, 0]])
    np.testing.assert_array_equal(eng.state(slice(1, 3)), full[1:3])
    targets = eng.reference.targets_world(eng.steps * eng.substeps)
    for b, task in enumerate(eng.tasks):
        np.testing.assert_allclose(
            targets[b], task.targets_world(float(eng.t[b]))[0], rtol=0, atol=1e-12
        )


@pytest.mark.parametrize("scenario", SCENARIOS)
def test_batched_scripted_passage_equals_pettingzoo_envs_one_by_one(scenario):
    B, T = 3, 30
    eng = _engine(scenario, B, leaders="scripted")
    envs = [
        fm.parallel_env(task="passage", scenario=scenario, followers="agents", leaders="scripted")
        for _ in range(B)
    ]
    for b, env in enumerate(envs):
        env.reset(seed=b)
    rng = np.random.default_rng(2)
    for step in range(T):
        a = rng.uniform(-1, 1, (B, eng.counts["follower"], eng.dim))
        res = eng.step({"follower": a})
        for b, env in enumerate(envs):
            _, rew, *_ = env.step({f: a[b, g] for g, f in enumerate(env.agents)})
            np.testing.assert_allclose(eng.x[b], env.x, rtol=0, atol=1e-12)
            np.testing.assert_allclose(
                res.rewards["follower"][b], list(rew.values()), rtol=0, atol=1e-12
            )
            np.testing.assert_allclose(eng.state()[b], env.state(), rtol=0, atol=1e-6)
        if step == 10:  # a mid-episode reset of one formation takes its new plan
            eng.reset(np.array([1]), [7])
            envs[1].reset(seed=7)


@pytest.mark.parametrize("scenario", SCENARIOS)
def test_vector_env_with_baseline_leaders_equals_pettingzoo_envs(scenario):
    """The leader baseline on a batch (one plan per formation, evaluated together) drives
    each formation as it drives that formation's own PettingZoo env."""
    B, T = 3, 25
    venv = make_sb3_vec_env(
        "follower", B, seed=0, task="passage", scenario=scenario, leaders="agents"
    )
    venv.reset()
    envs = [
        fm.parallel_env(task="passage", scenario=scenario, followers="agents") for _ in range(B)
    ]
    obs = [env.reset(seed=b)[0] for b, env in enumerate(envs)]
    pols = [make_baseline_policies(env) for env in envs]
    rng = np.random.default_rng(3)
    k = venv.k
    for _ in range(T):
        a = rng.uniform(-1, 1, (venv.num_envs, venv.action_space.shape[0]))
        venv.step(a)
        for b, env in enumerate(envs):
            acts = {x: pols[b][x].predict(obs[b][x])[0] for x in env.leader_agents}
            acts.update({f: a[b * k + g] for g, f in enumerate(env.follower_agents)})
            obs[b], *_ = env.step(acts)
            np.testing.assert_allclose(venv.engine.x[b], env.x, rtol=0, atol=1e-12)


@pytest.mark.parametrize("scenario", SCENARIOS)
def test_commander_baseline_batch_equals_row_by_row_in_passage(scenario):
    env = fm.parallel_env(task="passage", leader_action="maneuver", scenario=scenario)
    pol = make_baseline_policies(env)["commander_0"]
    eng = FormationBatch(env.config, 5)
    eng.reset(None, list(range(5)))
    rng = np.random.default_rng(4)
    for _ in range(20):
        eng.step({"commander": rng.uniform(-1, 1, (5, 1, eng.action_sizes["commander"]))})
    rows = eng.observe()["commander"][:, 0]
    batch, state = pol.predict(rows)
    single = np.stack([pol.predict(r)[0] for r in rows])
    assert state is None and batch.dtype == np.float32 and batch.shape == (5, eng.dim + 2)
    np.testing.assert_array_equal(batch, single)


@pytest.mark.parametrize("scenario", SCENARIOS)
def test_vector_env_with_baseline_commander_equals_pettingzoo_envs(scenario):
    B, T = 3, 20
    kw = dict(task="passage", scenario=scenario, leader_action="maneuver", followers="agents")
    venv = make_sb3_vec_env("follower", B, seed=0, **kw)
    venv.reset()
    envs = [fm.parallel_env(**kw) for _ in range(B)]
    obs = [env.reset(seed=b)[0] for b, env in enumerate(envs)]
    pols = [make_baseline_policies(env) for env in envs]
    rng = np.random.default_rng(5)
    k = venv.k
    for _ in range(T):
        a = rng.uniform(-1, 1, (venv.num_envs, venv.action_space.shape[0]))
        venv.step(a)
        for b, env in enumerate(envs):
            acts = {"commander_0": pols[b]["commander_0"].predict(obs[b]["commander_0"])[0]}
            acts.update({f: a[b * k + g] for g, f in enumerate(env.follower_agents)})
            obs[b], *_ = env.step(acts)
            np.testing.assert_allclose(venv.engine.x[b], env.x, rtol=0, atol=1e-12)


def test_mission_arrays_terms_equal_each_geometry():
    eng = _engine("paper_2d", 6)
    M = eng.missions
    rng = np.random.default_rng(6)
    geo0 = eng.tasks[0].geometry
    lo, hi = geo0.wall_x - 3.0, geo0.wall_x + geo0.wall_thickness + 3.0
    for _ in range(10):
        x = np.stack([rng.uniform(lo, hi, (6, eng.n)), rng.uniform(-8, 8, (6, eng.n))], axis=-1)
        dist = M.obstacle_distance(x)
        c = x.mean(axis=1)
        pot = M.potential(c)
        succ = M.success(c)
        for b, task in enumerate(eng.tasks):
            geo = task.geometry
            np.testing.assert_array_equal(dist[b], geo.obstacle_distance(x[b]))
            assert pot[b] == pytest.approx(geo.potential(c[b]), abs=1e-12)
            assert succ[b] == task.success(x[b])
        for r in (0.0, 0.05, 0.5, 2.0, 10.0):
            np.testing.assert_array_equal(M.obstacle_hits(x, r), dist < r)
        far = x.copy()
        far[..., 0] -= 100.0  # nowhere near the walls: the shortcut
        np.testing.assert_array_equal(M.obstacle_hits(far, 0.5), M.obstacle_distance(far) < 0.5)


def test_centroids_equal_mean_and_follow_the_state():
    eng = _engine("paper_3d", 4)
    np.testing.assert_array_equal(eng.centroids(), eng.x.mean(axis=1))
    eng.step({"follower": np.ones((4, eng.counts["follower"], eng.dim))})
    np.testing.assert_array_equal(eng.centroids(), eng.x.mean(axis=1))

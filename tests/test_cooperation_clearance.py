"""The clearance shaping term of ``formation_maneuver_v1`` (``clearance_weight``, ``_distance``).

The term is checked as math against distances computed here from the positions (pairwise
distances, distances to the wall rectangles), the arguments are range-checked by name, and
the reward stays the sum of its ``reward_*`` infos.
"""

from __future__ import annotations

import numpy as np
import pytest

from cplx_marl.envs import formation_maneuver_v1
from cplx_marl.envs.config import ConfigError
from cplx_marl.envs.cooperation import V1_ARGUMENTS, CooperationConfig, clearance_penalty


def _wall_distance(p: np.ndarray, rects: np.ndarray) -> np.ndarray:
    """Distance of points ``(n, 2)`` to the nearest rectangle ``(k, 4)`` (x0, x1, y0, y1)."""
    out = np.full(len(p), np.inf)
    for x0, x1, y0, y1 in rects:
        dx = np.maximum(np.maximum(x0 - p[:, 0], p[:, 0] - x1), 0.0)
        dy = np.maximum(np.maximum(y0 - p[:, 1], p[:, 1] - y1), 0.0)
        out = np.minimum(out, np.hypot(dx, dy))
    return out


def test_clearance_arguments_are_v1_arguments():
    names = {"clearance_weight", "clearance_distance", "clearance_region"}
    assert names | {"wall_clearance_weight", "wall_clearance_distance"} <= set(V1_ARGUMENTS)
    c = CooperationConfig(clearance_weight=2, clearance_distance=0.5)
    assert (c.clearance_weight, c.clearance_distance) == (2, 0.5)
    w = CooperationConfig(wall_clearance_weight=3, wall_clearance_distance=0.2)
    assert (w.wall_clearance_weight, w.wall_clearance_distance) == (3, 0.2)
    assert CooperationConfig().wall_clearance_weight == 0.0  # off by default


@pytest.mark.parametrize(
    ("kw", "name"),
    [
        ({"clearance_weight": -0.1}, "clearance_weight"),
        ({"clearance_weight": float("nan")}, "clearance_weight"),
        ({"clearance_weight": float("inf")}, "clearance_weight"),
        ({"clearance_weight": "big"}, "clearance_weight"),
        ({"clearance_weight": True}, "clearance_weight"),
        ({"clearance_distance": 0.0}, "clearance_distance"),
        ({"clearance_distance": -1}, "clearance_distance"),
        ({"clearance_distance": float("inf")}, "clearance_distance"),
        ({"clearance_distance": None}, "clearance_distance"),
        ({"clearance_region": "before_gap"}, "clearance_region"),
        ({"clearance_region": None}, "clearance_region"),
        ({"wall_clearance_weight": -1.0}, "wall_clearance_weight"),
        ({"wall_clearance_weight": float("nan")}, "wall_clearance_weight"),
        ({"wall_clearance_weight": "1"}, "wall_clearance_weight"),
        ({"wall_clearance_weight": float("inf")}, "wall_clearance_weight"),
        ({"wall_clearance_weight": True}, "wall_clearance_weight"),
        ({"wall_clearance_weight": None}, "wall_clearance_weight"),
        ({"wall_clearance_distance": 0}, "wall_clearance_distance"),
        ({"wall_clearance_distance": float("inf")}, "wall_clearance_distance"),
        ({"wall_clearance_distance": False}, "wall_clearance_distance"),
    ],
)
def test_clearance_arguments_are_range_checked_by_name(kw, name, passage_leaders):
    with pytest.raises(ConfigError, match=f"argument '{name}'"):
        formation_maneuver_v1.parallel_env(**passage_leaders, **kw)


def test_clearance_penalty_is_a_linear_ramp_on_the_smaller_margin():
    dmin = np.array([2.0, 0.85, 2.0, 0.70, 0.80])
    walls = np.array([[5.0, 5.0], [5.0, 5.0], [0.375 + 0.05, 3.0], [5.0, 5.0], [0.375, 9.0]])
    got = clearance_penalty(dmin, walls, 0.75, 0.375, 2.0, 0.2)
    # margins: 1.25 (none), 0.10 (pairs), 0.05 (wall), -0.05 (inside), 0.0 (wall contact)
    np.testing.assert_allclose(got, [0.0, -1.0, -1.5, -2.0, -2.0])
    # without walls only the pairwise margin counts
    np.testing.assert_allclose(clearance_penalty(dmin[2:3], None, 0.75, 0.375, 2.0, 0.2), [0.0])


@pytest.mark.parametrize(
    ("key", "args", "pairs"),
    [
        ("reward_clearance", {"clearance_weight": 1.5, "clearance_distance": 0.4}, True),
        (
            "reward_wall_clearance",
            {"wall_clearance_weight": 2.0, "wall_clearance_distance": 0.3},
            False,
        ),
    ],
)
def test_clearance_reward_matches_the_distances_and_infos_sum_to_the_reward(
    key, args, pairs, passage_leaders
):
    # reward_clearance ramps on min(pair margin, wall margin), reward_wall_clearance on the
    # wall margin alone; each the only shaping term on, the other's key absent
    (weight, distance) = args.values()
    env = formation_maneuver_v1.parallel_env(**passage_leaders, gap_width=2.4, **args)
    env.reset(seed=0)
    eng = env.engine
    other = "reward_wall_clearance" if pairs else "reward_clearance"
    seen = []
    while env.agents:  # straight towards the wall: the margin shrinks, then a collision
        _, rew, _, _, infos = env.step({a: np.array([1.0, 0.4]) for a in env.agents})
        x = eng.x[0]
        c = _wall_distance(x, eng.missions.rects[0]).min() - 0.375
        if pairs:
            D = np.linalg.norm(x[:, None] - x[None], axis=-1)[np.triu_indices(eng.n, 1)]
            c = min(D.min() - eng.safety_radius, c)
        want = -weight * min(max(1.0 - c / distance, 0.0), 1.0)
        for a, r in rew.items():
            assert infos[a][key] == pytest.approx(want, abs=1e-12)
            assert other not in infos[a]
            terms = [val for k, val in infos[a].items() if k.startswith("reward_")]
            assert sum(terms) == pytest.approx(r)
        seen.append(want)
    assert eng.agent_radius == 0.375
    assert seen[0] == 0.0 and min(seen) == -weight  # far at first, full weight at contact


def test_clearance_off_by_default_leaves_the_rewards_unchanged(passage_leaders):
    env0 = formation_maneuver_v1.parallel_env(**passage_leaders)
    env1 = formation_maneuver_v1.parallel_env(**passage_leaders, clearance_weight=1.0)
    env0.reset(seed=4)
    env1.reset(seed=4)
    shaped = False
    while env0.agents:
        act = {a: np.array([1.0, 0.4]) for a in env0.agents}
        _, r0, _, _, i0 = env0.step(act)
        _, r1, _, _, i1 = env1.step(act)
        assert "reward_clearance" not in i0["leader_0"]
        for a in r0:
            assert r1[a] == pytest.approx(r0[a] + i1[a]["reward_clearance"])
            shaped |= i1[a]["reward_clearance"] < 0
    assert shaped


def test_clearance_after_gap_counts_only_once_every_agent_is_past_the_walls(passage_leaders):
    from cplx_marl.baselines import make_baseline_policies

    kw = {**passage_leaders, "clearance_weight": 1.0, "clearance_distance": 2.0}
    everywhere = formation_maneuver_v1.parallel_env(**kw)
    after = formation_maneuver_v1.parallel_env(**kw, clearance_region="after_gap")
    pol = make_baseline_policies(everywhere)  # the scripted passage: through the gap
    obs0, _ = everywhere.reset(seed=3)
    after.reset(seed=3)
    eng = after.engine
    x_far = eng.missions.rects[0, 0, 1]  # the walls' far face
    counted = zeroed = 0
    while everywhere.agents:
        act = {a: pol[a].predict(obs0[a], deterministic=True)[0] for a in everywhere.agents}
        obs0, _, _, _, i0 = everywhere.step(act)
        _, _, _, _, i1 = after.step(act)
        past = bool((eng.x[0][:, 0] > x_far).all())
        want = i0["leader_0"]["reward_clearance"] if past else 0.0
        assert i1["leader_0"]["reward_clearance"] == want
        counted += past and want < 0
        zeroed += (not past) and i0["leader_0"]["reward_clearance"] < 0
    assert counted and zeroed  # both branches were exercised


def test_clearance_after_gap_is_gated_per_formation_in_the_batched_engine(passage_leaders):
    from cplx_marl.envs.cooperation import CooperativeBatch

    kw = {**passage_leaders, "clearance_weight": 1.0, "clearance_distance": 50.0}  # always shaped
    env = formation_maneuver_v1.parallel_env(**kw, clearance_region="after_gap")
    cfg, coop = env.unwrapped.config, env.unwrapped.coop
    B = 3
    eng = CooperativeBatch(cfg, B, coop)
    eng.reset(None, list(range(B)))
    x_far = eng.missions.rects[:, 0, 1]  # (B,): each formation's own walls
    eng.x[1, :, 0] += x_far[1] + 5.0 - eng.x[1, :, 0].min()  # formation 1: wholly past them
    zero = {k: np.zeros((B, eng.counts[k], eng.action_sizes[k])) for k in eng.kinds}
    res = eng.step(zero)
    got = res.terms["leader"]["reward_clearance"][:, 0]
    walls = eng.missions.obstacle_distance(eng.x)
    want = clearance_penalty(res.min_pairwise_distance, walls, eng.safety_radius, 0.375, 1.0, 50.0)
    assert got[1] == pytest.approx(want[1]) and got[1] < 0
    assert got[0] == 0.0 and got[2] == 0.0


def test_clearance_after_gap_needs_the_passage_walls():
    with pytest.raises(ConfigError, match="'clearance_region'.*passage"):
        formation_maneuver_v1.parallel_env(
            task="track", reward_sharing="team", clearance_weight=1.0, clearance_region="after_gap"
        )


def _v1_train_config(tmp_path, task: str, group: str, algo: str, **env):
    """A ``TrainConfig`` of a v1 run with the team reward and ``env`` (the check under test)."""
    from cplx_marl.training.config import TrainConfig

    return TrainConfig(
        task=task,
        group=group,
        algo=algo,
        env_version=1,
        output_dir=str(tmp_path),
        env={"reward_sharing": "team", **env},
    )


def test_clearance_argument_errors_reach_train_config(tmp_path):
    from cplx_marl.training.config import TrainConfigError

    with pytest.raises(TrainConfigError, match=r"TrainConfig\.env.*'clearance_distance'"):
        _v1_train_config(tmp_path, "passage", "leader", "mappo", clearance_distance=-0.5)


def test_wall_clearance_ignores_the_pairwise_margin_and_adds_to_the_clearance_term(passage_leaders):
    from cplx_marl.envs.cooperation import CooperativeBatch

    kw = {
        **passage_leaders,
        "clearance_weight": 1.0,
        "clearance_distance": 50.0,
        "wall_clearance_weight": 1.0,
        "wall_clearance_distance": 0.5,
    }
    env = formation_maneuver_v1.parallel_env(**kw)
    cfg, coop = env.unwrapped.config, env.unwrapped.coop
    B = 2
    eng = CooperativeBatch(cfg, B, coop)
    eng.reset(None, [0, 1])
    eng.x[0, 1] = eng.x[0, 0] + [0.1, 0.0]  # formation 0: two agents touching, walls far
    eng.x[1, :, 0] -= eng.x[1, :, 0].max() - (eng.missions.rects[1, 0, 0] - 0.375 - 0.25)
    zero = {k: np.zeros((B, eng.counts[k], eng.action_sizes[k])) for k in eng.kinds}
    res = eng.step(zero)
    terms = res.terms["leader"]
    walls = eng.missions.obstacle_distance(eng.x).min(axis=1) - 0.375
    want = -np.clip(1.0 - walls / 0.5, 0.0, 1.0)
    np.testing.assert_allclose(terms["reward_wall_clearance"][:, 0], want, atol=1e-12)
    assert want[0] == 0.0 and -1.0 < want[1] < 0.0  # formation 1: one agent 0.25 off the wall
    assert terms["reward_clearance"][0, 0] < 0  # the pair counts there, not in the wall term
    keys = eng.reward_keys
    assert keys.index("reward_clearance") + 1 == keys.index("reward_wall_clearance")
    # both terms are in the reward, as every other term: the terms still sum to it
    total = sum(terms[k] for k in keys if k in terms)
    np.testing.assert_allclose(total, res.rewards["leader"], atol=1e-12)


def test_wall_clearance_needs_the_passage_walls(tmp_path):
    from cplx_marl.training.config import TrainConfigError

    with pytest.raises(ConfigError, match="'wall_clearance_weight'.*passage"):
        formation_maneuver_v1.parallel_env(
            task="track", reward_sharing="team", wall_clearance_weight=1.0
        )
    formation_maneuver_v1.parallel_env(task="track", wall_clearance_distance=0.2)  # off: fine
    # a training run is refused by its config, before a run folder exists
    for bad in ({"wall_clearance_weight": 1.0}, {"clearance_region": "after_gap"}):
        with pytest.raises(TrainConfigError, match=f"TrainConfig\\.env.*'{next(iter(bad))}'"):
            _v1_train_config(tmp_path, "track", "follower", "ppo", **bad)
    assert not any(tmp_path.iterdir())

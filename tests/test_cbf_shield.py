"""The CBF shield wrapper (baselines.shield): follower actions filtered on what they sense."""

from __future__ import annotations

import numpy as np
import pytest

pytest.importorskip("daqp")
pytest.importorskip("gymnasium")

from baselines.shield import CBFShield  # noqa: E402
from cplx_marl.baselines import make_baseline_policies, run_episode  # noqa: E402
from cplx_marl.envs import formation_maneuver_v0  # noqa: E402
from cplx_marl.errors import FormationError  # noqa: E402

TRACK = {"task": "track", "leaders": "scripted", "followers": "agents", "dt": 0.05}


class _Towards:
    """A follower that runs at another agent (a head-on course), half a safety radius per
    step: a pair closes in by one radius per step, so no step jumps across a collision."""

    def __init__(self, env, me: int, target: int) -> None:
        self.env, self.me, self.target = env, me, target
        rc = env.unwrapped.resolved
        self.speed = 0.5 * rc.safety_radius / rc.dt / rc.max_follower_speed

    def predict(self, obs, state=None, episode_start=None, deterministic=True):
        x = self.env.unwrapped.x
        d = x[self.target] - x[self.me]
        return (self.speed * d / np.linalg.norm(d)).astype(np.float32), None


def _head_on(shield: bool):
    env = formation_maneuver_v0.parallel_env(**TRACK, scenario="paper_2d", max_cycles=60)
    if shield:
        env = CBFShield(env)
    m = env.unwrapped.resolved.ch.m
    pols = {
        "follower_0": _Towards(env, m, m + 2),
        "follower_1": _Towards(env, m + 1, m),
        "follower_2": _Towards(env, m + 2, m),
    }
    return env, run_episode(env, pols, seed=0)


def test_shield_keeps_the_safety_radius_where_the_policy_collides() -> None:
    env, plain = _head_on(False)
    r_s = env.unwrapped.resolved.safety_radius
    assert plain.collision and plain.min_pairwise_distance < 0.5 * r_s
    env, shielded = _head_on(True)
    assert not shielded.collision
    assert shielded.min_pairwise_distance >= r_s
    assert env.changed > 0 and env.seen == 3 * shielded.steps


def test_shield_passes_actions_that_are_safe_unchanged() -> None:
    """ff1 on the unseen n = 6 formation keeps its agents apart: the shielded episode is the
    plain one, bit for bit."""
    kw = {**TRACK, "scenario": "models/unseen_random_n6.toml", "observation_layout": "general"}
    plain = formation_maneuver_v0.parallel_env(**kw)
    shielded = CBFShield(formation_maneuver_v0.parallel_env(**kw))
    a = run_episode(plain, make_baseline_policies(plain, follower_law="ff1"), seed=4, record=True)
    b = run_episode(
        shielded, make_baseline_policies(shielded, follower_law="ff1"), seed=4, record=True
    )
    assert shielded.changed == 0 and shielded.seen > 0
    np.testing.assert_array_equal(a.positions, b.positions)


@pytest.mark.parametrize(
    ("kw", "name"),
    [
        ({"distance": 0.0}, "distance"),
        ({"distance": float("nan")}, "distance"),
        ({"gamma": -1.0}, "gamma"),
        ({"gamma": 40.0}, "gamma"),  # gamma dt = 2 at dt = 0.05
        ({"radius": 1.0}, "radius"),
    ],
)
def test_bad_shield_arguments_name_the_argument(kw, name) -> None:
    env = formation_maneuver_v0.parallel_env(**TRACK, scenario="paper_2d")
    with pytest.raises(FormationError, match=f"'{name}'"):
        CBFShield(env, **kw)


def test_shield_refuses_envs_it_cannot_filter() -> None:
    with pytest.raises(FormationError, match="planar"):
        CBFShield(formation_maneuver_v0.parallel_env(**TRACK, scenario="paper_3d"))
    leaders = formation_maneuver_v0.parallel_env(task="track", scenario="paper_2d")
    with pytest.raises(FormationError, match="no follower agents"):
        CBFShield(leaders)


def test_cli_evaluate_with_the_shield(capsys, tmp_path) -> None:
    from cplx_marl.studies.cli import main

    out = tmp_path / "rows.json"
    args = ["evaluate", "ff1", "--task", "track", "--group", "follower", "--episodes", "2"]
    assert main([*args, "--cbf-shield", "--json", str(out)]) == 0
    assert '"cbf_shield": true' in out.read_text()
    code = main(["evaluate", "scripted", "--task", "track", "--group", "leader", "--cbf-shield"])
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2 and len(err) == 1 and "no follower agents" in err[0]

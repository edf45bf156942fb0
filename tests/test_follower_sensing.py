"""The general follower layout's sensing block (env argument ``follower_sensing``)."""

from __future__ import annotations

import numpy as np
import pytest

pytest.importorskip("gymnasium")

from cplx_marl.envs import formation_maneuver_v0  # noqa: E402
from cplx_marl.envs.config import ConfigError  # noqa: E402
from cplx_marl.envs.follower_general import SENSED_SIZE  # noqa: E402

GENERAL = {
    "task": "track",
    "leaders": "scripted",
    "followers": "agents",
    "dt": 0.05,
    "observation_layout": "general",
    "max_readers": 8,
}


def _blocks(env, obs: np.ndarray) -> dict[str, np.ndarray]:
    out, i = {}, 0
    for name, size in env.unwrapped.obs_model.layout("follower"):
        out[name] = obs[..., i : i + size]
        i += size
    assert i == obs.shape[-1]
    return out


def _step(env, obs, steps: int, speed: float = 0.4):
    """A few steps with actions that move the followers towards the formation's centre,
    so that relative velocities are not zero."""
    for _ in range(steps):
        x = env.unwrapped.x
        c = x.mean(axis=0)
        acts = {}
        for a in env.agents:
            i = env.unwrapped.resolved.ch.m + int(a.rsplit("_", 1)[1])
            d = c - x[i]
            acts[a] = (speed * d / (np.abs(d).max() + 1e-9)).astype(np.float32)
        obs, *_ = env.step(acts)
    return obs


def _expected(env, k: int, radius: float) -> np.ndarray:
    """The sensing blocks of every follower, computed here from the env's state."""
    b = env.unwrapped
    rc = b.resolved
    r_s, dt, vmax, m = rc.safety_radius, rc.dt, rc.max_follower_speed, rc.ch.m
    rows = []
    for i in range(m, rc.ch.n):
        dist = np.linalg.norm(b.x - b.x[i], axis=1)
        dist[i] = np.inf
        order = [j for j in np.argsort(dist, kind="stable") if dist[j] <= radius][:k]
        slots = np.zeros((k, SENSED_SIZE))
        for s, j in enumerate(order):
            slots[s, :2] = (b.x[j] - b.x[i]) / r_s
            slots[s, 2:4] = (b.v[j] - b.v[i]) * dt / r_s
            slots[s, 4] = 1.0
        rows.append(np.concatenate([slots.ravel(), b.v[i] * dt / r_s, [r_s / (dt * vmax)]]))
    return np.array(rows)


def test_sensing_block_holds_the_nearest_agents_in_safety_radii() -> None:
    env = formation_maneuver_v0.parallel_env(
        **GENERAL, scenario="models/unseen_random_n12.toml", follower_sensing=3
    )
    obs, _ = env.reset(seed=0)
    obs = _step(env, obs, 6)
    rc = env.unwrapped.resolved
    got = np.stack([obs[a] for a in env.possible_agents])
    blocks = _blocks(env, got)
    assert blocks["nearby"].shape[1] == 3 * SENSED_SIZE
    want = _expected(env, 3, 4.0 * rc.safety_radius)
    tail = np.concatenate([blocks["nearby"], blocks["own_velocity"], blocks["sensing_scale"]], 1)
    np.testing.assert_allclose(tail, want, rtol=1e-5, atol=1e-6)
    assert want[:, 4::SENSED_SIZE][:, :3].sum() > 0  # some slot is used: not a check on zeros
    assert np.any(np.abs(blocks["nearby"][:, 2:4]) > 1e-4)  # and relative velocities move


def test_sensing_leaves_the_link_blocks_as_they_were() -> None:
    kw = {**GENERAL, "scenario": "models/unseen_random_n12.toml"}
    plain = formation_maneuver_v0.parallel_env(**kw)
    sensed = formation_maneuver_v0.parallel_env(**kw, follower_sensing=2)
    o1, _ = plain.reset(seed=3)
    o2, _ = sensed.reset(seed=3)
    o1, o2 = _step(plain, o1, 4), _step(sensed, o2, 4)
    for a in plain.possible_agents:
        n = o1[a].shape[0]
        assert o2[a].shape[0] == n + 2 * SENSED_SIZE + 3
        np.testing.assert_array_equal(o2[a][:n], o1[a])
    assert sensed.observation_space(a).shape == (n + 2 * SENSED_SIZE + 3,)


def test_sensing_has_one_size_on_every_random_formation() -> None:
    env = formation_maneuver_v0.parallel_env(
        **GENERAL, scenario="models/random_formations.toml", follower_sensing=4
    )
    sizes, counts = set(), set()
    for seed in range(4):
        obs, _ = env.reset(seed=seed)
        counts.add(len(env.agents))
        sizes |= {o.shape for o in obs.values()}
        assert all(env.observation_space(a).contains(o) for a, o in obs.items())
    assert len(sizes) == 1 and len(counts) > 1


def test_sensing_is_direct_under_a_link_delay() -> None:
    """Delays hold the neighbours' packets, not what the follower's own sensor measures."""
    env = formation_maneuver_v0.parallel_env(
        **GENERAL, scenario="models/unseen_random_n12.toml", follower_sensing=3, delay_steps=3
    )
    obs, _ = env.reset(seed=1)
    obs = _step(env, obs, 5)
    got = np.stack([obs[a] for a in env.possible_agents])
    rc = env.unwrapped.resolved
    want = _expected(env, 3, 4.0 * rc.safety_radius)
    np.testing.assert_allclose(got[:, -want.shape[1] :], want, rtol=1e-5, atol=1e-6)


@pytest.mark.parametrize(
    ("kw", "name"),
    [
        ({"follower_sensing": 2, "observation_layout": "default"}, "follower_sensing"),
        ({"follower_sensing": -1}, "follower_sensing"),
        ({"follower_sensing": 65}, "follower_sensing"),
        ({"follower_sensing": 1.5}, "follower_sensing"),
        ({"follower_sensing": 2, "follower_sensing_radius": -1.0}, "follower_sensing_radius"),
        (
            {"follower_sensing": 2, "follower_sensing_radius": float("nan")},
            "follower_sensing_radius",
        ),
        ({"follower_sensing_radius": 1.0}, "follower_sensing_radius"),
        ({"follower_sensing": 2, "follower_sensing_radius": 1e9}, "follower_sensing_radius"),
    ],
)
def test_bad_sensing_arguments_name_the_argument(kw, name) -> None:
    args = {**GENERAL, "scenario": "paper_2d", **kw}
    with pytest.raises(ConfigError, match=f"'{name}'"):
        formation_maneuver_v0.parallel_env(**args)


def test_bad_sensing_argument_from_the_cli_is_one_line(capsys) -> None:
    from cplx_marl.studies.cli import main

    code = main(
        [
            "evaluate",
            "ff1",
            "--task",
            "track",
            "--group",
            "follower",
            "--episodes",
            "1",
            "--set",
            "follower_sensing=3",
        ]
    )
    err = capsys.readouterr().err.strip()
    assert code == 2 and "follower_sensing" in err and len(err.splitlines()) == 1

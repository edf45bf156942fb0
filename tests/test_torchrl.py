"""TorchRL: ``PettingZooWrapper`` over ``formation_maneuver_v0`` passes ``check_env_specs``.

Needs the ``[torchrl]`` extra; the main venv skips this module. CI runs it in
``.venv-rllib`` (see the Makefile's ``test-rllib``).
"""

from __future__ import annotations

import numpy as np
import pytest

pytest.importorskip("torchrl", reason="needs the [torchrl] extra (pip install torchrl)")

from torchrl.envs.utils import check_env_specs  # noqa: E402

from cplx_marl.envs import formation_maneuver_v0  # noqa: E402
from cplx_marl.envs.torchrl import (  # noqa: E402
    leader_follower_group_map,
    make_torchrl_env,
)

LEADERS = ["leader_0", "leader_1", "leader_2"]
FOLLOWERS = ["follower_0", "follower_1", "follower_2"]


def test_default_group_map_passes_check_env_specs():
    env = make_torchrl_env(task="track", followers="agents", seed=0)
    assert env.group_map == {"leader": LEADERS, "follower": FOLLOWERS}
    check_env_specs(env, seed=0)
    assert env.observation_spec["leader", "observation"].shape == (3, 9)
    assert env.observation_spec["follower", "observation"].shape == (3, 15)


def test_leader_follower_group_map_passes_check_env_specs():
    env = make_torchrl_env(
        group_map="leader_follower",
        task="passage",
        leader_action="maneuver",
        followers="agents",
        seed=0,
    )
    assert env.group_map == {"leaders": ["commander_0"], "followers": FOLLOWERS}
    check_env_specs(env, seed=0)
    assert env.full_action_spec["leaders", "action"].shape == (1, 4)


def test_explicit_group_map_passes_through():
    groups = {"west": ["leader_0", "leader_1"], "east": ["leader_2"]}
    env = make_torchrl_env(group_map=groups, task="track", seed=0)
    assert env.group_map == groups
    check_env_specs(env, seed=0)
    with pytest.raises(ValueError, match="group_map must be one of"):
        make_torchrl_env(group_map="per_agent", task="track")


def test_rollout_of_50_steps_resets_at_max_cycles():
    env = make_torchrl_env(task="track", followers="agents", max_cycles=20, seed=0)
    td = env.rollout(50, break_when_any_done=False)
    assert td.batch_size == (50,)
    assert td["leader", "observation"].shape == (50, 3, 9)
    assert td["state"].shape == (50, env.observation_spec["state"].shape[0])
    done = td["next", "done"].squeeze(-1).numpy()
    assert np.flatnonzero(done).tolist() == [19, 39]
    t = td["next", "leader", "info", "t"][:, 0].numpy()
    dt = formation_maneuver_v0.parallel_env(task="track").dt
    np.testing.assert_allclose(t[:20], dt * np.arange(1, 21), rtol=1e-5)
    assert np.isfinite(td["next", "follower", "reward"].numpy()).all()


def test_plain_wrapper_works_on_the_env():
    """TorchRL's own PettingZooWrapper over the bare env (no adapter) passes its spec check."""
    from torchrl.envs import PettingZooWrapper

    wrapped = PettingZooWrapper(
        env=formation_maneuver_v0.parallel_env(task="track"),
        categorical_actions=False,
        return_state=True,
    )
    check_env_specs(wrapped)
    env = formation_maneuver_v0.parallel_env(task="track")
    _, infos = env.reset(seed=0)
    *_, step_infos = env.step({a: np.zeros(2, np.float32) for a in env.agents})
    assert set(infos["leader_0"]) == set(step_infos["leader_0"])
    assert infos["leader_0"]["reward_tracking"] == 0.0


def test_leader_follower_group_map_rejects_unknown_agents():
    assert leader_follower_group_map(LEADERS) == {"leaders": LEADERS}
    with pytest.raises(ValueError, match="not a formation_maneuver_v0 agent"):
        leader_follower_group_map(["agent_0"])

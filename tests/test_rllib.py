"""RLlib backend: the MultiAgentEnv adapter, PPO iterations on a local Ray, a Ray cluster.

Needs the ``[rllib]`` extra (``ray[rllib]``, which pins gymnasium 1.2); the main venv skips
this module. CI runs it in ``.venv-rllib`` (see the Makefile's ``test-rllib``).
"""

from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pytest

ray = pytest.importorskip("ray", reason="needs the [rllib] extra (pip install 'ray[rllib]')")
pytest.importorskip("ray.rllib", reason="needs the [rllib] extra (pip install 'ray[rllib]')")

from cplx_marl.envs.rllib import (  # noqa: E402
    FormationManeuverRLlibEnv,
    group_policy,
    policy_ids,
    shared_policy,
)
from cplx_marl.training.config import TrainConfigError  # noqa: E402
from cplx_marl.training.rllib import (  # noqa: E402
    RLlibConfig,
    is_rllib_run,
    load_rllib_run,
    train_rllib,
)

LEADERS = ["leader_0", "leader_1", "leader_2"]
FOLLOWERS = ["follower_0", "follower_1", "follower_2"]


def tiny(tmp_path, **changes) -> RLlibConfig:
    """A config whose one PPO iteration takes about a second (2 formations x 25 steps)."""
    base = dict(
        task="track",
        group="leader",
        total_timesteps=50,
        n_steps=25,
        num_envs=2,
        batch_size=25,
        n_epochs=1,
        net_arch=[16],
        eval_freq=0,
        checkpoint_freq=0,
        output_dir=str(tmp_path),
        run_name="run",
        env={"max_cycles": 30},
    )
    return RLlibConfig(**{**base, **changes})


@pytest.fixture
def local_ray():
    """A local Ray instance for one test (stopped afterwards)."""
    ray.init(address="local", num_cpus=2, include_dashboard=False, log_to_driver=False)
    yield
    ray.shutdown()


# ------------------------------------------------------------------------ adapter
def test_adapter_spaces_and_agent_order():
    env = FormationManeuverRLlibEnv({"task": "track", "followers": "agents", "max_cycles": 3})
    assert env.possible_agents == LEADERS + FOLLOWERS
    assert list(env.observation_spaces) == env.possible_agents == list(env.action_spaces)
    assert {env.observation_spaces[a].shape for a in LEADERS} == {(9,)}
    assert {env.observation_spaces[a].shape for a in FOLLOWERS} == {(15,)}
    assert {env.action_spaces[a].shape for a in env.possible_agents} == {(2,)}
    obs, _ = env.reset(seed=0)
    assert list(obs) == env.possible_agents
    for _ in range(3):
        obs, rew, term, trunc, _ = env.step({a: np.zeros(2, np.float32) for a in env.agents})
        assert list(obs) == env.possible_agents and "__all__" in term and "__all__" in trunc
        assert all(env.observation_spaces[a].contains(o) for a, o in obs.items())
    assert trunc["__all__"] and not term["__all__"] and env.agents == []


def test_adapter_passes_rllib_env_check():
    from ray.rllib.utils.pre_checks.env import check_multiagent_environments

    check_multiagent_environments(
        FormationManeuverRLlibEnv({"task": "passage", "leader_action": "maneuver"})
    )


def test_policy_mappings():
    mixed = {"task": "track", "followers": "agents"}
    assert policy_ids({"task": "track"}, "shared") == ["shared"]
    assert policy_ids(mixed, "group") == ["leader", "follower"]
    assert policy_ids({"task": "track", "leader_action": "maneuver"}, "group") == ["commander"]
    assert shared_policy("follower_2") == "shared" and group_policy("follower_2") == "follower"
    with pytest.raises(ValueError, match="'shared' needs equal spaces"):
        policy_ids(mixed, "shared")
    with pytest.raises(ValueError, match="policy mapping must be one of"):
        policy_ids(mixed, "per_agent")


def test_importing_the_adapter_starts_and_registers_nothing():
    code = (
        "import sys, json; import cplx_marl.training.rllib; "
        "light = [m for m in ('ray', 'torch', 'pettingzoo') if m in sys.modules]; "
        "import ray, gymnasium; n = len(gymnasium.registry); import cplx_marl.envs.rllib; "
        "print(json.dumps([light, ray.is_initialized(), len(gymnasium.registry) - n]))"
    )
    out = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, check=True
    ).stdout
    assert json.loads(out.strip().splitlines()[-1]) == [[], False, 0]


def test_config_rejects_what_rllib_cannot_do(tmp_path):
    with pytest.raises(TrainConfigError, match=r"^TrainConfig\.algo"):
        tiny(tmp_path, algo="sac")
    with pytest.raises(TrainConfigError, match=r"^TrainConfig\.policy_mapping"):
        tiny(tmp_path, with_followers=True, policy_mapping="shared")
    with pytest.raises(TrainConfigError, match=r"^TrainConfig\.normalize_obs"):
        tiny(tmp_path, normalize_obs=True)
    with pytest.raises(TrainConfigError, match=r"^TrainConfig\.resume"):
        tiny(tmp_path, resume=str(tmp_path))
    cfg = tiny(tmp_path, with_followers=True, policy_mapping="group")
    assert cfg.env_kwargs()["followers"] == "agents"


# ------------------------------------------------------------------------ training
def test_one_iteration_shared_policy_and_evaluate(local_ray, tmp_path):
    from cplx_marl.training.evaluate import COLUMNS, evaluate_source

    res = train_rllib(tiny(tmp_path, eval_freq=50, eval_episodes=1))
    assert res.iterations == 1 and res.num_timesteps == 50
    run = tmp_path / "run"
    assert json.loads((run / "config.json").read_text())["backend"] == "rllib"
    assert is_rllib_run(run) and is_rllib_run(run / "checkpoint")
    assert (run / "eval.csv").read_text().count("\n") == 2
    loaded = load_rllib_run(run)
    assert set(loaded.policy) == {"shared"}
    action, _ = loaded.policy["shared"].predict(np.zeros(9, np.float32))
    assert action.shape == (2,) and np.all(np.abs(action) <= 1)
    row, episodes = evaluate_source(loaded, loaded.config.env_kwargs(), 1)
    assert set(COLUMNS) <= set(row) and episodes[0].steps == 30


def test_one_iteration_group_policies_and_resume(local_ray, tmp_path):
    cfg = tiny(tmp_path, with_followers=True, policy_mapping="group", checkpoint_freq=50)
    first = train_rllib(cfg)
    run = tmp_path / "run"
    modules = run / "checkpoint" / "learner_group" / "learner" / "rl_module"
    assert {p.name for p in modules.iterdir() if p.is_dir()} == {"leader", "follower"}
    assert (run / "checkpoints" / "step_50" / "rllib_checkpoint.json").is_file()
    loaded = load_rllib_run(run / "checkpoint")
    assert loaded.policy["follower"].predict(np.zeros(15, np.float32))[0].shape == (2,)
    again = train_rllib(
        tiny(
            tmp_path,
            with_followers=True,
            policy_mapping="group",
            total_timesteps=100,
            run_name="resumed",
            resume=first.checkpoint,
        )
    )
    assert (first.num_timesteps, again.num_timesteps, again.trained_timesteps) == (50, 100, 50)


def test_cluster_address(tmp_path):
    """Connect to a two-node ``Cluster`` by address: the project is shipped in the job's
    ``runtime_env`` (workers import it from there) and one remote EnvRunner samples."""
    from ray.cluster_utils import Cluster

    from cplx_marl.training.rllib import connect

    @ray.remote
    def shipped_copies() -> list[str]:
        """Entries of the worker's sys.path that hold the shipped package."""
        import sys
        from pathlib import Path

        return [
            p
            for p in sys.path
            if "py_modules_files" in p and (Path(p) / "cplx_marl" / "envs" / "rllib.py").is_file()
        ]

    assert not ray.is_initialized()
    cluster = Cluster(
        initialize_head=True, head_node_args={"num_cpus": 1, "include_dashboard": False}
    )
    cluster.add_node(num_cpus=1)
    address = cluster.address
    cfg = tiny(tmp_path, address=address, num_env_runners=1, num_envs=1, n_steps=50)
    try:
        started, connected = connect(cfg, tmp_path / "build")
        shipped = ray.get(shipped_copies.remote())
        res = train_rllib(cfg)  # uses the connection and leaves it open
    finally:
        ray.shutdown()
        cluster.shutdown()
    assert started and connected == address == res.ray_address
    # on this machine the driver's sys.path (the checkout) also reaches the workers, so we
    # check that the shipped copy is on their path, not which copy wins
    assert len(shipped) == 1
    assert res.num_timesteps == 50 and res.iterations == 1

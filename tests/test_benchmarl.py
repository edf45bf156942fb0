"""BenchMARL tasks on the native batched TorchRL env (``cplx_marl.envs.benchmarl``).

Needs the ``[benchmarl]`` extra (benchmarl 1.5.2, torchrl 0.11); skipped without it.
"""

from __future__ import annotations

import pytest

pytest.importorskip("benchmarl")
torch = pytest.importorskip("torch")

from torchrl.envs import SerialEnv  # noqa: E402

from cplx_marl.envs.benchmarl import (  # noqa: E402
    FormationManeuverTask,
    _make_experiment,
    experiment_config,
    run_experiment,
)
from cplx_marl.envs.torchrl_batched import FormationTorchRLEnv  # noqa: E402

torch.set_num_threads(1)

GROUPS = {
    "TRACK": {"leader": 3, "follower": 3},
    "TRACK_LEADERS": {"leader": 3},
    "TRACK_FOLLOWERS": {"follower": 3},
    "PASSAGE": {"leader": 3, "follower": 3},
    "PASSAGE_LEADERS": {"leader": 3},
    "PASSAGE_FOLLOWERS": {"follower": 3},
    "PASSAGE_COMMANDER": {"commander": 1},
}


def test_every_task_is_listed():
    assert [t.name for t in FormationManeuverTask] == list(GROUPS)


@pytest.mark.parametrize("name", list(GROUPS))
def test_task_builds_the_batched_env_with_unbatched_specs(name):
    task = FormationManeuverTask[name].get_task({"max_steps": 7})
    env = task.get_env_fun(num_envs=4, continuous_actions=True, seed=0, device="cpu")()
    assert isinstance(env, FormationTorchRLEnv)
    assert env.batch_size == (4,)
    groups = task.group_map(env)
    assert {g: len(a) for g, a in groups.items()} == GROUPS[name]
    assert task.max_steps(env) == 7 == env.engine.max_cycles
    assert task.supports_continuous_actions() and not task.supports_discrete_actions()
    obs, act = task.observation_spec(env), task.action_spec(env)
    state, info = task.state_spec(env), task.info_spec(env)
    for g, agents in groups.items():
        assert obs[g, "observation"].shape[0] == len(agents)  # no batch dim
        assert list(obs[g].keys()) == ["observation"]
        assert act[g, "action"].shape[0] == len(agents)
        assert "success" in info[g, "info"].keys() or name.startswith("TRACK")
    assert state["state"].shape == env.observation_spec["state"].shape[1:]
    td = env.rollout(9, break_when_any_done=False)
    assert td.batch_size == (4, 9)
    assert td["next", "done"][:, 6].all()  # max_steps = 7: truncated at step 7


def test_discrete_actions_are_refused():
    task = FormationManeuverTask.TRACK.get_task()
    with pytest.raises(ValueError, match="continuous"):
        task.get_env_fun(num_envs=2, continuous_actions=False, seed=0, device="cpu")


def test_serial_variant_is_stacked_by_benchmarl_in_a_serial_env():
    task = FormationManeuverTask.TRACK_FOLLOWERS.get_task({"batched": False, "max_steps": 20})
    cfg = experiment_config(frames=40, num_envs=2, frames_per_batch=40, on_policy_iters=1)
    exp = _make_experiment(task, "mappo", cfg, seed=0)
    assert exp.test_env.batch_size == ()
    base = exp.env_func()
    assert isinstance(base.base_env, SerialEnv) and base.batch_size == (2,)


def test_batched_task_is_used_by_benchmarl_without_a_serial_env():
    task = FormationManeuverTask.TRACK.get_task({"max_steps": 20})
    cfg = experiment_config(frames=40, num_envs=2, frames_per_batch=40, on_policy_iters=1)
    exp = _make_experiment(task, "mappo", cfg, seed=0)
    env = exp.env_func()
    assert isinstance(env.base_env, FormationTorchRLEnv) and env.batch_size == (2,)
    assert exp.state_spec is not None and set(exp.group_map) == {"leader", "follower"}


@pytest.mark.slow
def test_short_mappo_run_trains_on_the_batched_env(tmp_path):
    res = run_experiment(
        "mappo",
        "track_followers",
        frames=800,
        num_envs=8,
        frames_per_batch=400,
        seed=0,
        task_config={"max_steps": 50},
        save_folder=str(tmp_path),
        on_policy_iters=2,
        minibatch_size=200,
    )
    assert res["frames"] == 800 and res["iterations"] == 2
    assert res["groups"] == {"follower": 3}
    assert len(res["mean_reward"]) == 2
    assert all(torch.isfinite(torch.tensor(r["follower"])) for r in res["mean_reward"])


def test_cli_names_match_the_task_family():
    from cplx_marl.envs.benchmarl import ALGORITHMS
    from cplx_marl.studies import benchmarl_cmd

    assert benchmarl_cmd.TASKS == tuple(t.name.lower() for t in FormationManeuverTask)
    assert benchmarl_cmd.ALGORITHMS == tuple(ALGORITHMS)


def test_cli_command_trains(tmp_path, capsys):
    import json

    from cplx_marl.studies import cli

    assert (
        cli.main(
            [
                "benchmarl",
                "--algorithm",
                "ippo",
                "--task",
                "passage_commander",
                "--frames",
                "200",
                "--num-envs",
                "4",
                "--frames-per-batch",
                "100",
                "--max-steps",
                "25",
                "--out",
                str(tmp_path),
            ]
        )
        == 0
    )
    out = capsys.readouterr().out
    res = json.loads(out[out.index("{\n") :])
    assert res["frames"] == 200 and res["groups"] == {"commander": 1}

"""A faster scripted teacher: the passage plan at a chosen fraction of the leader speed.

The teacher's plan must be faster where asked (its episodes end sooner and still pass),
the env's own plan, time limit and rewards must stay as they were, the warm start and the
kickstart phase must label with the fast plan, and bad values are errors naming them.
"""

from __future__ import annotations

import numpy as np
import pytest

from cplx_marl.baselines import make_baseline_policies, run_episode
from cplx_marl.envs import formation_maneuver_v1

ENV = dict(task="passage", dt=0.1, max_leader_speed=4, terminate_on_collision=True)
#: The same settings as a training config's ``env`` table (its task is TrainConfig.task).
TRAIN_ENV = {"reward_sharing": "team", **{k: v for k, v in ENV.items() if k != "task"}}


def _steps(env, policies, seeds) -> list[int]:
    out = []
    for s in seeds:
        r = run_episode(env, policies, seed=s)
        assert r.success and not r.collision, s
        out.append(r.steps)
    return out


def test_a_faster_plan_passes_sooner_and_leaves_the_env_as_it_was():
    env = formation_maneuver_v1.parallel_env(**ENV)
    env.reset(seed=0)
    task = env.unwrapped.resolved.task
    speed, limit = task.plan_speed, task.time_limit
    slow = _steps(env, make_baseline_policies(env), range(1000, 1003))
    fast_policies = make_baseline_policies(env, plan_speed=1.0)
    fast = _steps(env, fast_policies, range(1000, 1003))
    # the plan's segments scale with 1 / speed: twice the speed, about half the steps
    # (plus the fixed 1-s start and the settling at the goal)
    assert all(f < 0.6 * s for f, s in zip(fast, slow, strict=True)), (fast, slow)
    planner = fast_policies["leader_0"].cache.planner
    assert planner is not task and planner.plan_speed == pytest.approx(task.leader_speed)
    assert (task.plan_speed, task.time_limit) == (speed, limit)  # the env's own plan


@pytest.mark.parametrize("bad", [0.0, -0.5, 1.5, float("nan"), True])
def test_a_bad_plan_speed_is_an_error_naming_it(bad):
    env = formation_maneuver_v1.parallel_env(**ENV)
    with pytest.raises(ValueError, match="plan_speed"):
        make_baseline_policies(env, plan_speed=bad)


def test_a_plan_speed_without_a_plan_is_an_error_naming_it():
    env = formation_maneuver_v1.parallel_env(task="track")
    with pytest.raises(ValueError, match="plan_speed"):
        make_baseline_policies(env, plan_speed=1.0)


pytest.importorskip("stable_baselines3")
torch = pytest.importorskip("torch")

from cplx_marl.training.config import TrainConfigError  # noqa: E402
from cplx_marl.training.envs import make_train_env, make_vec_env  # noqa: E402
from cplx_marl.training.kickstart import KickstartCallback  # noqa: E402
from cplx_marl.training.train import build_model  # noqa: E402
from cplx_marl.training.warm_start import collect_demonstrations, warm_start  # noqa: E402

torch.set_num_threads(1)


def _first_done(demo) -> int:
    return int(np.flatnonzero(demo["dones"].any(axis=1))[0])


def test_the_warm_start_demonstrates_the_fast_plan(tiny_mappo):
    cfg = tiny_mappo(num_envs=2, env=TRAIN_ENV)
    # 200 steps (20 s): the fast plan passes in about 16 s, the default one in about 30
    fast = collect_demonstrations(make_vec_env(cfg, 2, seed=11, infos="full"), 200, None, 1.0)
    slow = collect_demonstrations(make_vec_env(cfg, 2, seed=11, infos="full"), 200)
    assert len(fast["success"]) >= 2 and fast["success"].all()
    assert len(slow["success"]) == 0 and not slow["dones"].any()
    assert _first_done(fast) < 180


@pytest.mark.parametrize("speed, episodes", [(None, 0), (1.0, 2)])
def test_a_warm_start_runs_its_demonstrations_on_the_teachers_plan(
    tmp_path, tiny_mappo, speed, episodes
):
    cfg = tiny_mappo(
        env=TRAIN_ENV,
        warm_start="scripted",
        warm_start_steps=180,  # 18 s: the fast plan's episodes end, the default one's do not
        warm_start_rounds=1,
        warm_start_epochs=1,
        teacher_plan_speed=speed,
    )
    venv = make_train_env(cfg, tmp_path)
    done = warm_start(cfg, build_model(cfg, venv, tmp_path), venv)
    assert done["teacher_plan_speed"] == speed
    assert done["rounds"][0]["episodes"] == episodes


def test_the_kickstart_teacher_labels_with_the_fast_plan(tmp_path, tiny_mappo):
    kw = dict(
        normalize_obs=False,
        warm_start="scripted",
        warm_start_steps=1,
        warm_start_rounds=1,
        warm_start_epochs=1,
        kickstart_timesteps=10**6,
        eval_freq=0,
    )
    kw["env"] = {"max_cycles": 20, **TRAIN_ENV}
    cfg = tiny_mappo(**kw, teacher_plan_speed=1.0)
    venv = make_train_env(cfg, tmp_path)
    model = build_model(cfg, venv, tmp_path)
    fast, slow = KickstartCallback(cfg), KickstartCallback(tiny_mappo(**kw))
    for cb in (fast, slow):
        cb.init_callback(model)
    assert fast.leaders[0].cache.planner.plan_speed == pytest.approx(4.0 * 1.0)
    obs = venv.reset()
    for _ in range(15):  # past the plan's 1-s start, while the leaders accelerate
        obs = venv.step(fast._label(obs))[0]
    assert np.abs(fast._label(obs)).max() > 1.2 * np.abs(slow._label(obs)).max()


@pytest.mark.parametrize(
    "kw",
    [
        {"teacher_plan_speed": 0.5},  # no warm start: no teacher
        {"warm_start": "scripted", "teacher_plan_speed": 0.0},
        {"warm_start": "scripted", "teacher_plan_speed": 1.01},
        {"warm_start": "scripted", "teacher_plan_speed": "fast"},
    ],
)
def test_bad_teacher_plan_speeds_are_errors_naming_it(tiny_mappo, kw):
    with pytest.raises(TrainConfigError, match="teacher_plan_speed"):
        tiny_mappo(**kw)

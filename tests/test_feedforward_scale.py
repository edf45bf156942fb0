"""The feed-forward scale study (cplx_marl.studies.feedforward_scale) against the baselines.

Its ff1 with ``c = 1`` is the ff1 baseline and its ``c = 1 + a k dt`` under a delay of k
steps is the ``ff1-dc`` baseline, episode for episode (same env, same seeds).
"""

from __future__ import annotations

import math

import numpy as np
import pytest

pytest.importorskip("pettingzoo")

from cplx_marl.baselines import make_baseline_policies  # noqa: E402
from cplx_marl.envs import formation_maneuver_v0  # noqa: E402
from cplx_marl.studies import feedforward_scale as study  # noqa: E402

ENV = {**study.ENV, "scenario": "paper_2d", "max_follower_speed": 15.0, "max_cycles": 60}


def _baseline_error(k: int, compensate: bool) -> float:
    env = formation_maneuver_v0.parallel_env(**ENV, delay_steps=k)
    pol = make_baseline_policies(env, follower_law="ff1", delay_compensation=k if compensate else 0)
    obs, _ = env.reset(seed=0)
    err = []
    while env.agents:
        obs, _, _, _, _ = env.step({a: pol[a].predict(obs[a])[0] for a in env.agents})
        err.append(env.resolved.follower_errors(env.x[None])[0].mean())
    return float(np.mean(err))


def test_scale_one_is_ff1_and_the_predicted_scale_is_ff1_dc() -> None:
    e1, _ = study.run(1.0, {"delay_steps": 2}, 1, ENV)
    assert e1 == pytest.approx(_baseline_error(2, False), rel=1e-12)
    a = -math.expm1(-2.0 * ENV["dt"]) / ENV["dt"]  # alpha_1 = 2 on paper_2d
    edc, _ = study.run(1.0 + a * 2 * ENV["dt"], {"delay_steps": 2}, 1, ENV)
    assert edc == pytest.approx(_baseline_error(2, True), rel=1e-12)
    assert edc < e1


def test_bad_episode_count_is_a_usage_error(capsys) -> None:
    with pytest.raises(SystemExit) as exc:
        study.main(["--episodes", "0"])
    assert exc.value.code == 2 and "--episodes must be >= 1" in capsys.readouterr().err

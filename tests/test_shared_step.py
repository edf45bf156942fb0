"""A shared policy's actions of one env step come from one batched predict (SharedStep)."""

from __future__ import annotations

import numpy as np
import pytest

pytest.importorskip("stable_baselines3")

from cplx_marl.training.config import TrainConfig  # noqa: E402
from cplx_marl.training.evaluate import make_env  # noqa: E402
from cplx_marl.training.policies import SharedMember, load_run  # noqa: E402
from cplx_marl.training.train import main  # noqa: E402


def test_batched_actions_are_each_agents_own(tmp_path) -> None:
    env = {"dt": 0.05, "max_cycles": 8}
    main(
        TrainConfig(
            task="track", group="follower", total_timesteps=64, num_envs=1, n_steps=64,
            batch_size=64, n_epochs=1, eval_freq=0, checkpoint_freq=0, seed=0,
            progress_bar=False, output_dir=str(tmp_path), run_name="r", env=env,
        )
    )  # fmt: skip
    run = load_run(tmp_path / "r")
    tap = make_env({**run.config.env_kwargs(), "leaders": "scripted", "followers": "agents"})
    pols = run.policies(tap)
    assert len(pols) > 1 and all(isinstance(p, SharedMember) for p in pols.values())
    calls = []
    inner = run.policy.model.predict

    def counting(obs, **kw):
        calls.append(np.shape(obs))
        return inner(obs, **kw)

    run.policy.model.predict = counting
    obs, _ = tap.reset(seed=0)
    for _ in range(3):
        acts = {a: pols[a].predict(obs[a])[0] for a in tap.agents}
        assert len(calls) == 1 and calls[0][0] == len(tap.agents)  # one batch per step
        calls.clear()
        for a in tap.agents:  # the batch row is what the policy gives that agent alone
            alone = run.policy.predict(obs[a])[0]
            np.testing.assert_allclose(acts[a], alone, rtol=0, atol=1e-6)
        calls.clear()
        obs, *_ = tap.step(acts)
    # an observation that is not the tap's is computed on its own
    a = tap.agents[0]
    other = obs[a] + 1.0
    np.testing.assert_allclose(
        pols[a].predict(other)[0], run.policy.predict(other)[0], rtol=0, atol=1e-6
    )

"""Shared fixtures: the paper's formation (eq. sj1) and graph, from :mod:`cplx_marl.paper`."""

from __future__ import annotations

import os

import numpy as np
import pytest
from hypothesis import settings

from cplx_marl.paper import PAPER_EPS, PAPER_GRAPH, PAPER_R, paper_formation, paper_formation_3d

# CI runs the property tests on a fixed set of examples, so a green run stays green; locally
# hypothesis explores new examples each run (and replays failures from its database).
settings.register_profile("ci", derandomize=True, deadline=None, print_blob=True)
_default_profile = "ci" if os.environ.get("CI") else "default"
settings.load_profile(os.environ.get("HYPOTHESIS_PROFILE", _default_profile))

__all__ = ["PAPER_EPS", "PAPER_GRAPH", "PAPER_R"]  # the paper's example, from the core


@pytest.fixture
def paper_r() -> np.ndarray:
    return PAPER_R.copy()


@pytest.fixture
def paper_graph() -> dict[int, tuple[int, int]]:
    return dict(PAPER_GRAPH)


@pytest.fixture
def paper_2d():
    return paper_formation()


@pytest.fixture
def paper_3d():
    return paper_formation_3d()


@pytest.fixture
def passage_leaders() -> dict:
    """Env arguments of the learned passage leaders (velocity actions, team rewards), as the
    MAPPO studies set them."""
    return {
        "task": "passage",
        "leaders": "agents",
        "leader_action": "velocity",
        "dt": 0.1,
        "max_leader_speed": 4.0,
        "reward_sharing": "team",
    }


@pytest.fixture
def tiny_mappo(tmp_path):
    """A factory of tiny MAPPO ``TrainConfig`` objects (passage leaders, v1, team reward,
    a few hundred timesteps, output in ``tmp_path``); keyword arguments override fields."""
    from cplx_marl.training.config import TrainConfig

    def make(**kw):
        base = dict(
            task="passage",
            group="leader",
            algo="mappo",
            env_version=1,
            total_timesteps=384,
            num_envs=2,
            n_steps=64,
            batch_size=64,
            n_epochs=2,
            eval_freq=192,
            eval_episodes=1,
            checkpoint_freq=0,
            progress_bar=False,
            output_dir=str(tmp_path),
            net_arch=[16],
            env={"dt": 0.1, "max_cycles": 20, "reward_sharing": "team"},
        )
        base.update(kw)
        return TrainConfig(**base)

    return make

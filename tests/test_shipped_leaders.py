"""The shipped MAPPO leaders (models/passage_leaders_mappo, _ent01 and _fast) on passage episodes
they never saw: training evaluated on seeds 100000.., the study reports seeds 1000..1099 and
2000..2099; here seeds 3000.. under both analytical follower laws."""

from __future__ import annotations

from pathlib import Path

import pytest

pytest.importorskip("stable_baselines3")

from cplx_marl.training.evaluate import evaluate_many  # noqa: E402

MODELS = Path(__file__).resolve().parents[1] / "models"
SHIPPED = MODELS / "passage_leaders_mappo"
RUN = MODELS / "passage_leaders_mappo_ent01"


@pytest.mark.parametrize("law", ["ff3", "ff1"])
def test_the_named_mappo_leaders_pass_without_collision(law) -> None:
    # 100 % success and no collision over the study's 200 held-out episodes per law (seeds
    # 1000..1099 and 2000..2099): all 10 here were measured to pass; at least 9, none colliding
    row = evaluate_many([str(SHIPPED)], episodes=10, seed=3000, env_overrides={"follower_law": law})
    summary = row[str(SHIPPED)]
    assert summary["collision_episodes"] == 0
    assert summary["success_rate"] >= 0.9


@pytest.mark.parametrize("law", ["ff3", "ff1"])
def test_the_shipped_mappo_leaders_pass_without_collision(law) -> None:
    # 95-96 % success and no collision over the study's 200 held-out episodes per law: at
    # least 8 of 10 here (a 1 % tail at that rate) and no collision
    row = evaluate_many([str(RUN)], episodes=10, seed=3000, env_overrides={"follower_law": law})
    summary = row[str(RUN)]
    assert summary["collision_episodes"] == 0
    assert summary["success_rate"] >= 0.8


FAST = RUN.parent / "passage_leaders_mappo_fast"


@pytest.mark.parametrize("law", ["ff3", "ff1"])
def test_the_fast_mappo_leaders_pass_these_seeds(law) -> None:
    # 98 % / 97 % success with 2 % / 3 % collision episodes over the study's 100 held-out
    # episodes: all 10 of these seeds pass; at least 8, with at most one collision episode
    row = evaluate_many([str(FAST)], episodes=10, seed=3000, env_overrides={"follower_law": law})
    summary = row[str(FAST)]
    assert summary["collision_episodes"] <= 0.1
    assert summary["success_rate"] >= 0.8

"""The shipped MAPPO leaders (models/passage_leaders_mappo, _round7, _ent01, _fast,
_kickstart and the 3-D models/passage_leaders_mappo_3d) on passage episodes they never saw:
training evaluated on seeds 100000.., the study reports seeds 1000..1099 and 2000..2099;
here seeds 3000.. under both analytical follower laws."""

from __future__ import annotations

from pathlib import Path

import pytest

pytest.importorskip("stable_baselines3")

from cplx_marl.training.evaluate import evaluate_many  # noqa: E402

MODELS = Path(__file__).resolve().parents[1] / "models"

#: (model folder, most episodes with a collision, least success) on 10 episodes. All 10 were
#: measured to pass for each model; the bounds leave each model the tail its study rate allows.
SHIPPED = [
    # the named model (kickstarted on the fast teacher): 100 % and no collision over the
    # study's 200 held-out episodes per law, as for each of its recipe's three seeds
    ("passage_leaders_mappo", 0.0, 0.9),
    # round 7, shipped before it: 100 % and no collision over 200 held-out episodes per law
    ("passage_leaders_mappo_round7", 0.0, 0.9),
    # 95-96 % and no collision over 200 held-out episodes per law: a 1 % tail at that rate
    ("passage_leaders_mappo_ent01", 0.0, 0.8),
    # 98 % / 97 % with 2 % / 3 % collision episodes over 100: at most one collision episode
    ("passage_leaders_mappo_fast", 0.1, 0.8),
    # kickstarted on the scripted leaders: 100 % and no collision over 200 held-out episodes
    # per law, as for every training seed of the recipe
    ("passage_leaders_mappo_kickstart", 0.0, 0.9),
    ("passage_leaders_mappo_3d", 0.0, 0.9),
]


@pytest.mark.parametrize("law", ["ff3", "ff1"])
@pytest.mark.parametrize(("name", "max_collision_episodes", "min_success"), SHIPPED)
def test_the_shipped_mappo_leaders_pass_these_seeds(
    name, max_collision_episodes, min_success, law
) -> None:
    run = str(MODELS / name)
    summary = evaluate_many([run], episodes=10, seed=3000, env_overrides={"follower_law": law})[run]
    assert summary["collision_episodes"] <= max_collision_episodes
    assert summary["success_rate"] >= min_success

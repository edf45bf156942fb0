"""The shipped learned follower (models/track_follower_general) on formations it never saw.

It was trained on the largest random formations (models/random_formations_n40.toml, n = 40 to
50, at dt = 0.01) and evaluated during training on seeds 100000..; here it runs on the held-out
formations models/unseen_random_n*.toml, smaller ones included, on other seeds, beside
per-agent ff1 on the same episodes."""

from __future__ import annotations

from pathlib import Path

import pytest

pytest.importorskip("stable_baselines3")

from cplx_marl.training.config import GROUP_ENV  # noqa: E402
from cplx_marl.training.evaluate import evaluate_many  # noqa: E402

MODELS = Path(__file__).resolve().parents[1] / "models"
RUN = MODELS / "track_follower_general"


@pytest.mark.parametrize(
    "formation, episodes",
    [("unseen_random_n6.toml", 3), ("unseen_random_n12.toml", 3), ("unseen_random_n50.toml", 2)],
)
def test_the_shipped_follower_converges_on_an_unseen_formation(
    formation, episodes, monkeypatch
) -> None:
    monkeypatch.chdir(MODELS.parent)  # the run's config names its scenario from the repo root
    flags = {"task": "track", **GROUP_ENV["follower"]}
    over = {"scenario": str(MODELS / formation)}
    rows = evaluate_many([str(RUN), "ff1"], flags, episodes, seed=500, env_overrides=over)
    learned, ff1 = rows[str(RUN)], rows["ff1"]
    if "n50" not in formation:  # at n = 50 some episodes brush neighbours (models/README.md)
        assert learned["collision_episodes"] == 0
    assert learned["steady_state_error"] <= 2 * ff1["steady_state_error"]
    assert learned["success_rate"] == 1.0


def _against_ff1_on_n12(run: Path, level: dict, monkeypatch) -> tuple[dict, dict]:
    """``(learned, ff1)`` summaries on the unseen n = 12 formation at ``level`` (no other
    perturbation), 4 episodes on seeds the study does not use (500..)."""
    monkeypatch.chdir(MODELS.parent)
    flags = {"task": "track", **GROUP_ENV["follower"]}
    over = {
        "scenario": str(MODELS / "unseen_random_n12.toml"),
        "delay_steps": 0,
        "message_dropout": 0.0,
        **level,
    }
    rows = evaluate_many([str(run), "ff1"], flags, episodes=4, seed=500, env_overrides=over)
    return rows[str(run)], rows["ff1"]


def test_the_shipped_es_follower_beats_ff1_under_a_delay(monkeypatch) -> None:
    """models/track_follower_es (CMA-ES gains) under a known delay of 2 steps: lower mean e_F
    than per-agent ff1, no collision."""
    learned, ff1 = _against_ff1_on_n12(
        MODELS / "track_follower_es", {"delay_steps": 2}, monkeypatch
    )
    assert learned["collision_episodes"] == 0
    assert learned["tracking_error_mean"] < 0.9 * ff1["tracking_error_mean"]


@pytest.mark.parametrize("level", [{"delay_steps": 2}, {"message_dropout": 0.6}])
def test_the_shipped_packet_age_follower_beats_ff1_under_delay_and_loss(level, monkeypatch) -> None:
    """models/track_follower_es_age (CMA-ES gains with the packet-age term): lower mean e_F
    than per-agent ff1 under a delay of 2 steps and under a loss probability of 0.6, no
    collision."""
    learned, ff1 = _against_ff1_on_n12(MODELS / "track_follower_es_age", level, monkeypatch)
    assert learned["collision_episodes"] == 0
    assert learned["tracking_error_mean"] < 0.9 * ff1["tracking_error_mean"]

"""A trained model attached to an env it does not fit: one clear error, not a numpy traceback.

Uses the shipped models (models/track_follower: 2-D track followers on paper_2d's graph;
models/passage_commander: the 2-D passage commander).
"""

from __future__ import annotations

from pathlib import Path

import pytest

pytest.importorskip("stable_baselines3")
torch = pytest.importorskip("torch")

from cplx_marl.scenario import load_scenario  # noqa: E402
from cplx_marl.training.evaluate import evaluate_many, make_env  # noqa: E402
from cplx_marl.training.policies import ModelEnvMismatchError, load_run  # noqa: E402

torch.set_num_threads(1)
MODELS = Path(__file__).resolve().parents[1] / "models"


@pytest.fixture
def other_graph(tmp_path) -> str:
    """paper_2d with another follower graph (follower 3 read by two followers)."""
    text = load_scenario("paper_2d").to_toml()
    text = text[: text.index('[[maneuver.segment]]\nkind = "shape"')]  # its followers fit r
    text = text.replace(
        "neighbors = [[3, 1, 2], [4, 0, 1], [5, 3, 4]]",
        "neighbors = [[3, 1, 2], [4, 0, 3], [5, 3, 1]]",
    )
    path = tmp_path / "other_graph.toml"
    path.write_text(text)
    return str(path)


def _mismatch(model: str, overrides: dict) -> str:
    with pytest.raises(ModelEnvMismatchError) as info:
        evaluate_many([str(MODELS / model)], None, 1, 0, overrides)
    msg = str(info.value)
    assert "\n" not in msg  # the CLI prints it as one line
    assert str(MODELS / model) in msg
    assert isinstance(info.value, ValueError)
    return msg


def test_follower_model_on_another_graph(other_graph):
    msg = _mismatch("track_follower", {"scenario": other_graph})
    assert "observations of shape (15,)" in msg and "observations of shape (18,)" in msg
    assert "likely cause: another formation graph" in msg


def test_2d_commander_on_a_3d_scenario():
    msg = _mismatch("passage_commander", {"scenario": "paper_3d"})
    assert "(21,)" in msg and "(28,)" in msg and "actions of shape (5,)" in msg
    assert "likely cause: another dimension (2-D model, 3-D env)" in msg


def test_passage_commander_on_track():
    msg = _mismatch("passage_commander", {"task": "track"})
    assert "another task ('passage' in training, 'track' here)" in msg


def test_follower_model_under_a_real_laplacian_law():
    msg = _mismatch("track_follower", {"follower_law": "barycentric_ff"})
    assert "another follower law ('ff3' in training, 'barycentric_ff' here" in msg


def test_load_run_checks_the_env_it_is_given(other_graph):
    run = load_run(MODELS / "track_follower")
    good = make_env(run.config.env_kwargs())
    assert load_run(MODELS / "track_follower", env=good).config.group == "follower"
    bad = make_env({**run.config.env_kwargs(), "scenario": other_graph})
    with pytest.raises(ModelEnvMismatchError, match="another formation graph"):
        load_run(MODELS / "track_follower", env=bad)


def test_the_fitting_env_still_evaluates():
    rows = evaluate_many([str(MODELS / "track_follower")], None, 1, 0, {"max_cycles": 5})
    assert rows[str(MODELS / "track_follower")]["episodes"] == 1


def test_load_run_rejects_statistics_of_another_run(tmp_path):
    import shutil

    run = tmp_path / "mixed"
    shutil.copytree(MODELS / "track_follower", run)
    for name in ("vecnormalize.pkl", "best_vecnormalize.pkl"):
        shutil.copy(MODELS / "passage_commander" / name, run / name)
    with pytest.raises(
        ModelEnvMismatchError,
        match=r"statistics .* have shape \(21,\) but the "
        r"model takes observations of shape \(15,\)",
    ):
        load_run(run)


def test_follower_model_without_its_layout_option_names_the_option(monkeypatch):
    """A run trained with ``link_age`` on an env without it: the cause is that argument
    (the run's random-formation env cannot be resolved to one formation to compare)."""
    monkeypatch.chdir(MODELS.parent)
    over = {"scenario": str(MODELS / "unseen_random_n12.toml"), "link_age": False}
    msg = _mismatch("track_follower_es_age", over)
    assert "likely cause: another link_age (True in training, False here)" in msg

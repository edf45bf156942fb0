"""``cplx-marl render``: episode videos of baselines and shipped models, 2-D and 3-D; bad
``--out`` paths are one line with exit code 2 before the episode runs."""

from __future__ import annotations

from pathlib import Path

import pytest

pytest.importorskip("matplotlib")
pytest.importorskip("pettingzoo")
Image = pytest.importorskip("PIL.Image")

from cplx_marl.studies.cli import main  # noqa: E402
from cplx_marl.studies.render import RenderedEpisode, render_episode  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]


def _frames(path: Path) -> int:
    assert path.is_file() and path.stat().st_size > 0
    with Image.open(path) as im:
        assert im.format == "GIF"
        return im.n_frames


def test_render_scripted_passage_gif(tmp_path):
    out = tmp_path / "videos" / "passage_scripted.gif"  # the folder is created
    video = render_episode("scripted", out, task="passage", max_steps=5, fps=10)
    assert isinstance(video, RenderedEpisode)
    assert video == (out, 6)  # the reset state and one frame per step
    assert _frames(out) == 6


def test_render_every_keeps_the_last_step(tmp_path):
    out = tmp_path / "every.gif"
    video = render_episode("scripted", out, max_steps=5, every=2)
    assert video.frames == 4  # steps 0, 2, 4 and the last one, 5
    assert _frames(out) == 4


def test_render_shipped_model_from_the_command_line(tmp_path, capsys):
    pytest.importorskip("stable_baselines3")
    out = tmp_path / "passage_commander.gif"
    code = main(
        [
            "render",
            str(ROOT / "models" / "passage_commander"),
            "--max-steps",
            "4",
            "--seed",
            "3",
            "--out",
            str(out),
        ]
    )
    assert code == 0
    assert _frames(out) == 5
    assert "5 frames" in capsys.readouterr().out


def test_render_3d(tmp_path):
    out = tmp_path / "paper_3d.gif"
    video = render_episode("scripted", out, env_overrides={"scenario": "paper_3d"}, max_steps=3)
    assert video.frames == 4 and _frames(out) == 4
    with Image.open(out) as im:
        assert im.size[0] > im.size[1]  # the x-y projection beside the x-z view


def test_render_baseline_on_a_run_env(tmp_path):
    pytest.importorskip("stable_baselines3")
    out = tmp_path / "scripted_commander.gif"
    video = render_episode(
        "scripted", out, env_from=ROOT / "models" / "passage_commander", max_steps=2
    )
    assert video.frames == 3 and _frames(out) == 3


def _bad_out_cases(tmp_path: Path) -> list[tuple[str, str]]:
    a_file = tmp_path / "a_file"
    a_file.write_text("x")
    return [
        (str(tmp_path / "episode.txt"), ".txt"),
        (str(tmp_path / "episode"), "without an extension"),
        (str(a_file / "episode.gif"), "is a file"),
        (str(tmp_path / "episode.mp4"), "ffmpeg"),
    ]


@pytest.mark.parametrize("case", range(4))
def test_bad_out_is_one_line_before_the_episode(case, tmp_path, capsys, monkeypatch):
    import matplotlib.animation

    import cplx_marl.training.evaluate as evaluate

    out, words = _bad_out_cases(tmp_path)[case]
    monkeypatch.setattr(
        matplotlib.animation.FFMpegWriter, "isAvailable", classmethod(lambda cls: False)
    )

    def no_env(*args, **kwargs):
        raise AssertionError("the env was built before --out was checked")

    monkeypatch.setattr(evaluate, "make_env", no_env)
    assert main(["render", "scripted", "--max-steps", "2", "--out", out]) == 2
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and err.startswith("cplx-marl: error: --out ")
    assert words in err
    assert not Path(out).exists()


@pytest.mark.parametrize(
    "argv, words",
    [
        (["scripted", "--group", "follower"], "drives leaders"),
        (["scripted", "--every", "0"], "--every"),
        (["scripted", "--max-steps", "0"], "--max-steps"),
        (["no_such_run"], "no such run folder"),
        (["scripted", "--set", "dt"], "--set"),
    ],
)
def test_bad_arguments_are_one_line(argv, words, tmp_path, capsys):
    out = tmp_path / "x.gif"
    assert main(["render", *argv, "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and words in err
    assert not out.exists()


def test_a_run_keeps_its_own_env(tmp_path, capsys):
    pytest.importorskip("stable_baselines3")
    model = str(ROOT / "models" / "track_follower")
    out = tmp_path / "x.gif"
    assert main(["render", model, "--task", "passage", "--out", str(out)]) == 2
    assert "--task passage" in capsys.readouterr().err
    assert main(["render", model, "--set", "scenario=paper_3d", "--out", str(out)]) == 2
    assert "takes observations of shape" in capsys.readouterr().err  # the loader's check
    assert not out.exists()


def test_a_failed_episode_leaves_no_partial_video(tmp_path, monkeypatch):
    import cplx_marl.training.evaluate as evaluate

    out = tmp_path / "kept.gif"
    out.write_bytes(b"an older video")
    real = evaluate.policies_for

    class Breaks:
        def __init__(self, policy):
            self.policy, self.calls = policy, 0

        def predict(self, obs, deterministic=True):
            self.calls += 1
            if self.calls > 3:
                raise RuntimeError("policy failed")
            return self.policy.predict(obs, deterministic=deterministic)

    monkeypatch.setattr(
        evaluate, "policies_for", lambda src, tap: {a: Breaks(p) for a, p in real(src, tap).items()}
    )
    with pytest.raises(RuntimeError, match="policy failed"):
        render_episode("scripted", out, max_steps=10)
    assert out.read_bytes() == b"an older video"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["kept.gif"]


def test_mp4_with_ffmpeg(tmp_path):
    from matplotlib.animation import FFMpegWriter

    if not FFMpegWriter.isAvailable():
        pytest.skip("ffmpeg is not installed (the .mp4 error is tested above)")
    out = tmp_path / "episode.mp4"
    assert render_episode("scripted", out, max_steps=3).frames == 4
    assert out.stat().st_size > 0


def test_default_fps_is_real_time_capped_for_gif():
    from cplx_marl.studies.render import GIF_MAX_FPS, default_fps

    assert default_fps(0.1, 1, "a.gif") == pytest.approx(10.0)
    assert default_fps(0.1, 2, "a.mp4") == pytest.approx(5.0)
    assert default_fps(0.01, 1, "a.mp4") == pytest.approx(100.0)
    assert default_fps(0.01, 1, "a.gif") == GIF_MAX_FPS
    assert default_fps(0.01, 2, "a.gif") == pytest.approx(50.0)


def test_api_names_a_missing_policy(tmp_path):
    from cplx_marl.errors import FormationError

    with pytest.raises(FormationError, match="policy .*no_such_run"):
        render_episode(tmp_path / "no_such_run", tmp_path / "x.gif")
    with pytest.raises(FormationError, match="--env-from .*no_such_run"):
        render_episode("scripted", tmp_path / "x.gif", env_from=tmp_path / "no_such_run")

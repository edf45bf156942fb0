"""The command line's error matrix: every bad argument is one line, exit code 2, no traceback.

Each case runs ``cplx-marl`` in-process (``main`` must return 2, not raise) and checks that
the message names the option; a few run as a real process, as a user would.
"""

from __future__ import annotations

import importlib.util
import os
import subprocess
import sys
import zipfile
from pathlib import Path

import pytest

from cplx_marl.studies.cli import main

ROOT = Path(__file__).resolve().parents[1]
MODEL = ROOT / "models" / "track_follower"


@pytest.fixture
def files(tmp_path: Path) -> dict[str, Path]:
    a_file = tmp_path / "a_file"
    a_file.write_text("x")
    corrupt = tmp_path / "corrupt.zip"
    corrupt.write_bytes(b"PK\x03\x04 this is not a zip archive")
    truncated = tmp_path / "truncated.zip"
    good = next(MODEL.glob("*model.zip"))
    truncated.write_bytes(good.read_bytes()[: good.stat().st_size // 2])
    not_model = tmp_path / "not_model.zip"
    with zipfile.ZipFile(not_model, "w") as zf:
        zf.writestr("hello.txt", "hi")
    bad_models = tmp_path / "bad_models"
    bad_models.mkdir()
    (bad_models / "seeds.toml").write_text('[followers.f]\nruns = ["missing_run"]\n')
    no_config = tmp_path / "no_config"  # a model file copied without its run's config.json
    no_config.mkdir()
    (no_config / "model.zip").write_bytes((MODEL / "model.zip").read_bytes())
    no_stats = tmp_path / "no_stats"  # ... or without the observation statistics it needs
    no_stats.mkdir()
    for name in ("model.zip", "config.json"):
        (no_stats / name).write_bytes((MODEL / name).read_bytes())
    return {
        "no_config": no_config / "model.zip",
        "no_stats": no_stats / "model.zip",
        "bad_models": bad_models,
        "file": a_file,
        "corrupt": corrupt,
        "truncated": truncated,
        "not_model": not_model,
        "tmp": tmp_path,
    }


def _cases(f: dict[str, Path]) -> list[tuple[list[str], str]]:
    """(argv, text the one-line message must contain)."""
    ep = ["--episodes", "1"]
    track = ["--task", "track", "--group", "follower"]
    train_v1 = "train --task passage --group leader --env-version 1 --total-timesteps 64".split()
    return [
        (["simulate", "paper_2d", "--out", str(f["file"])], "--out"),
        (["simulate", "paper_2d", "--out", str(f["file"] / "below")], "--out"),
        (["simulate", str(f["tmp"] / "missing.toml"), "--out", str(f["tmp"])], "missing.toml"),
        (["compare-laws", "--out", str(f["file"]), "--quick"], "--out"),
        (["evaluate", str(f["tmp"] / "no_such_model"), *ep], "no_such_model"),
        (["evaluate", "ff7", *track, *ep], "ff7"),
        (["evaluate", "ff1-age", *track, *ep, "--set", "observation_layout=general"], "link_age"),
        (["evaluate", "ff1", *track, *ep, "--set", "link_age=1"], "link_age"),
        ([*train_v1, "--set", "progress_potential=nearest"], "progress_potential"),
        ([*train_v1, "--set", "heading_weight=-1"], "heading_weight"),
        ([*train_v1, "--warm-start", "scripted", "--task", "track"], "warm_start"),
        ([*train_v1, "--warm-start-steps", "0"], "warm_start_steps"),
        ([*train_v1, "--kickstart-timesteps", "1000"], "kickstart_timesteps"),
        ([*train_v1, "--warm-start", "scripted", "--teacher-plan-speed", "2"], "teacher_plan"),
        (["evaluate", "scripted", *track, *ep], "drives leaders"),
        (["evaluate", "scripted-fast", "--task", "track", "--group", "leader", *ep], "'track'"),
        (["evaluate", str(f["corrupt"]), *ep], "corrupt.zip"),
        (["evaluate", str(f["truncated"]), *ep], "truncated.zip"),
        (["evaluate", str(f["not_model"]), *ep], "not_model.zip"),
        (["evaluate", str(f["no_config"]), *ep], "config.json missing"),
        (["evaluate", str(f["no_stats"]), *ep], "VecNormalize file"),
        (["evaluate", "ff1", *track, *ep, "--json", str(f["file"] / "x.json")], "--json"),
        (["evaluate", "ff1", *track, "--episodes", "0"], "--episodes"),
        (["evaluate", "ff1", "--task", "track", *ep], "--group"),
        (["evaluate", "ff1", *track, *ep, "--set", "novalue"], "--set"),
        (["train", "--config", str(f["tmp"] / "missing.toml")], "--config"),
        (["train", "--resume", str(f["corrupt"]), "--total-timesteps", "64"], "--resume"),
        (["train", "--output-dir", str(f["file"]), "--total-timesteps", "64"], "--output-dir"),
        (["compare", "--out", str(f["file"])], "--out"),
        (["compare", "--study1-seed", "-1", "--out", str(f["tmp"] / "c")], "--study1-seed"),
        (
            [
                "compare",
                "--models",
                str(f["bad_models"]),
                "--studies",
                "formations",
                "--out",
                str(f["tmp"] / "c"),
            ],
            "missing_run",
        ),  # fmt: skip
        (["compare", "--sweep-episodes", "0", "--out", str(f["tmp"] / "c")], "--sweep-episodes"),
        (["compare", "--set", "novalue", "--out", str(f["tmp"] / "c")], "--set"),
        (["bench", "--json", str(f["file"] / "x.json")], "--json"),
    ]


def test_every_bad_argument_is_one_line_with_exit_code_2(files, capsys):
    failures = []
    for argv, expect in _cases(files):
        try:
            code = main(argv)
        except BaseException as exc:  # noqa: BLE001 - the point is that nothing escapes
            failures.append(f"{argv}: raised {type(exc).__name__}: {exc}")
            continue
        err = capsys.readouterr().err.strip()
        if code != 2 or not err.startswith("cplx-marl: error:") or "\n" in err or expect not in err:
            failures.append(f"{argv}: exit {code}, stderr {err!r}")
    assert not failures, "\n".join(failures)


@pytest.mark.skipif(importlib.util.find_spec("ray") is not None, reason="ray is installed")
def test_rllib_backend_without_ray_is_a_clear_error(capsys):
    assert main(["train", "--backend", "rllib", "--total-timesteps", "64"]) == 2
    err = capsys.readouterr().err
    assert "--backend rllib" in err and "pip install" in err


def test_a_real_process_prints_no_traceback(files):
    env = {**os.environ, "OPENBLAS_NUM_THREADS": "1"}
    for argv in (
        ["evaluate", str(files["corrupt"]), "--episodes", "1"],
        ["simulate", "paper_2d", "--out", str(files["file"])],
    ):
        proc = subprocess.run(
            [sys.executable, "-m", "cplx_marl.studies", *argv],
            env=env,
            capture_output=True,
            text=True,
            timeout=120,
        )
        assert proc.returncode == 2, proc.stderr
        assert "Traceback" not in proc.stderr
        assert proc.stderr.count("\n") == 1 and proc.stderr.startswith("cplx-marl: error:")


def test_simulate_checks_out_before_it_simulates(files, monkeypatch, capsys):
    """The output folder is checked first: a bad --out costs no simulation."""
    import cplx_marl  # noqa: F401  (the module, not the function the package re-exports)

    sim = sys.modules["cplx_marl.simulate"]

    def boom(*a, **k):
        raise AssertionError("simulated although --out is unusable")

    monkeypatch.setattr(sim, "simulate", boom)
    assert main(["simulate", "paper_2d", "--out", str(files["file"])]) == 2


def test_cuda_device_on_a_cpu_machine_warns(tmp_path):
    torch = pytest.importorskip("torch")
    if torch.cuda.is_available():
        pytest.skip("this machine has CUDA")
    import argparse

    from cplx_marl.training.cli import _check_train_args
    from cplx_marl.training.config import TrainConfig

    cfg = TrainConfig(output_dir=str(tmp_path), device="cuda:7")
    with pytest.warns(UserWarning, match="no CUDA device"):
        _check_train_args(argparse.Namespace(backend="sb3"), cfg)

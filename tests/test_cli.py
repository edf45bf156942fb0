"""The command line: `cplx-marl simulate` writes figures, the trajectory and a JSON summary."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from cplx_marl.studies.cli import main


def test_simulate_paper_2d_json(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert (
        main(["simulate", "paper_2d", "--follower-law", "ff3", "--out", str(tmp_path), "--json"])
        == 0
    )
    summary = json.loads(capsys.readouterr().out)
    # The paper's 2-D example: all agents converge through the whole maneuver.
    assert summary["final_follower_error"] < 1e-3
    assert summary["final_leader_error"] < 1e-3
    assert summary["min_pairwise_distance"] > 0.3
    assert summary["paper_gain_bound_fgh3"] > summary["sharp_gain_bound"] > 0
    assert summary["alpha_2"] >= summary["paper_gain_bound_fgh3"]
    for f in summary["files"]:
        assert Path(f).stat().st_size > 0 and Path(f).parent == tmp_path
    data = np.load(tmp_path / "paper_2d_ff3.npz")
    assert data["positions"].shape == (data["t"].size, 6)
    assert abs(data["t"][-1] - summary["duration"]) < 1e-9


def test_simulate_reports_bad_scenario(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    bad = tmp_path / "bad.toml"
    bad.write_text("[formation]\ndim = 4\n")
    assert main(["simulate", str(bad), "--out", str(tmp_path)]) == 2
    err = capsys.readouterr().err
    assert err.startswith("cplx-marl: error:") and "bad.toml" in err


def test_orientation_prints_drift_table(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["orientation", "--seed", "0"]) == 0
    out = capsys.readouterr().out
    assert "rebuild" in out and "nominal" in out and "pitch plane b" in out

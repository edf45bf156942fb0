"""Orientation stages by plane switching (Section "pitch", docs/paper-notes.md#plane-switching)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from cplx_marl import FormationError
from cplx_marl.orientation import (
    PAPER_GRAPH,
    PAPER_Q,
    OrientationStage,
    OrientationTargets,
    plane_rotation,
    plane_usability,
    run_orientation,
)
from cplx_marl.studies.cli import main as cli_main
from cplx_marl.studies.orientation_drift import (
    default_stages,
    format_table,
    random_configuration,
    switching_drift_table,
)


def main(argv):
    return cli_main(["orientation", *argv])


@pytest.fixture(scope="module")
def random_q():
    q, _ = random_configuration(seed=0)
    return q


def rot_z(a):
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def test_plane_rotations_are_rotations():
    for plane, axis in (("a", 2), ("b", 1), ("c", 0)):
        R = plane_rotation(plane, 0.7)
        assert np.allclose(R @ R.T, np.eye(3)) and np.isclose(np.linalg.det(R), 1.0)
        assert np.allclose(R[:, axis], np.eye(3)[axis])  # the plane's height axis is fixed
    assert np.allclose(plane_rotation("a", 0.7), rot_z(0.7))
    # pitch turns +x towards +z
    assert np.allclose(plane_rotation("b", math.pi / 2) @ [1, 0, 0], [0, 0, 1])


def test_targets_velocity_matches_finite_difference(random_q):
    tg = OrientationTargets(random_q, default_stages())
    for t in (0.7, 3.9, 6.5):
        h = 1e-6
        fd = (tg(t + h)[0] - tg(t - h)[0]) / (2 * h)
        assert np.allclose(tg(t)[1], fd, atol=1e-6)
    assert np.allclose(tg(100.0)[0] - tg.center, (random_q - tg.center) @ tg.final_rotation.T)


def test_paper_configuration_planes_b_and_c_unusable():
    usable = plane_usability(PAPER_Q, PAPER_GRAPH, 3)
    assert usable["a"] is None
    assert "pitch plane b" in usable["b"] and "follower 3" in usable["b"]
    assert "collocated" in usable["b"]
    assert "roll plane c" in usable["c"] and "follower 3" in usable["c"]
    assert "singular" in usable["c"]
    pitch = [OrientationStage("b", 0.0, 1.0, 0.3)]
    with pytest.raises(FormationError, match=r"stage 0 .*pitch plane b.*follower 3"):
        run_orientation(PAPER_Q, PAPER_GRAPH, 3, pitch, mode="nominal")
    rows = switching_drift_table(PAPER_Q, PAPER_GRAPH, 3, default_stages(), modes=["nominal"])
    assert [r["usable"] for r in rows] == [True, False, None]
    assert "pitch plane b" in rows[1]["reason"] and "follower 3" in rows[1]["reason"]
    assert "not run" in rows[2]["reason"]


def test_nominal_weights_drift_rebuilt_weights_keep_the_shape(random_q):
    stages = default_stages()  # yaw pi/6, pitch pi/4, roll pi/5
    rows = switching_drift_table(random_q, PAPER_GRAPH, 3, stages)
    nominal = [r for r in rows if r["mode"] == "nominal"]
    rebuild = [r for r in rows if r["mode"] == "rebuild"]
    assert nominal[0]["final_deviation"] < 1e-9  # the yaw stage alone is exact
    # after the yaw, the pitch stage's nominal weights put the followers elsewhere
    assert nominal[1]["switch_deviation"] > 1.0
    assert nominal[1]["final_deviation"] > 1.0
    assert nominal[1]["equilibrium_deviation"] == pytest.approx(
        nominal[1]["final_deviation"], rel=1e-6
    )
    for r in rebuild:
        assert r["usable"]
        assert r["switch_deviation"] < 1e-8
        assert r["equilibrium_deviation"] < 1e-8
        assert r["final_deviation"] < 1e-8
        assert r["leader_error"] < 1e-8
    text = format_table(rows)
    assert "nominal" in text and "rebuild" in text


def test_rebuild_converges_from_off_target_start(random_q):
    rng = np.random.default_rng(1)
    x0 = random_q + rng.uniform(-0.3, 0.3, random_q.shape)
    run = run_orientation(
        random_q, PAPER_GRAPH, 3, default_stages(), mode="rebuild", hold=6.0, x0=x0
    )
    assert run.results[-1].final_deviation < 1e-3


def test_yaw_only_reproduces_the_rotated_shape(random_q):
    stages = [OrientationStage("a", 0.0, 1.0, 0.4), OrientationStage("a", 1.5, 2.5, -1.1)]
    run = run_orientation(random_q, PAPER_GRAPH, 3, stages, mode="nominal", hold=0.5, record=True)
    c = random_q.mean(axis=0)
    expected = c + (random_q - c) @ rot_z(0.4 - 1.1).T
    last = run.results[-1]
    assert np.abs(last.final_positions - expected).max() < 1e-9
    assert all(r.equilibrium_deviation < 1e-9 for r in run.results)
    assert run.positions.shape == (run.t.size, 6, 3) and run.t[-1] == pytest.approx(3.0)


def test_stage_validation(random_q):
    with pytest.raises(FormationError, match="unknown plane"):
        OrientationStage("z", 0.0, 1.0, 0.1)
    with pytest.raises(FormationError, match="start < end"):
        OrientationStage("a", 1.0, 1.0, 0.1)
    with pytest.raises(FormationError, match="stage start must be a real number"):
        OrientationStage("a", "0", 1.0, 0.1)
    with pytest.raises(FormationError, match="stage angle must be a real number"):
        OrientationStage("a", 0.0, 1.0, True)
    with pytest.raises(FormationError, match="unknown plane"):
        OrientationStage(["a"], 0.0, 1.0, 0.1)
    assert OrientationStage("a", np.int64(0), 1, 0.1).start == 0.0
    overlap = [OrientationStage("a", 0.0, 2.0, 0.1), OrientationStage("b", 1.0, 3.0, 0.1)]
    with pytest.raises(FormationError, match="sequential"):
        run_orientation(random_q, PAPER_GRAPH, 3, overlap)
    with pytest.raises(FormationError, match="mode"):
        run_orientation(random_q, PAPER_GRAPH, 3, default_stages(), mode="other")


def test_main_prints_both_tables(capsys):
    assert main(["--dt", "0.02"]) == 0
    out = capsys.readouterr().out
    assert "random configuration" in out and "paper configuration" in out
    assert "pitch plane b" in out

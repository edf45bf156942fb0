"""Success by the goal's lateral offset from the gap (study 1's failure breakdown)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from cplx_marl.training.evaluate import EpisodeMetrics
from cplx_marl.training.goal_offset import (
    EDGES,
    SIGNED_EDGES,
    goal_offsets,
    offset_table,
    success_by_offset,
)
from cplx_marl.training.study1 import _geometry

ENV = {"task": "passage", "dt": 0.1, "leaders": "agents", "leader_action": "maneuver"}


def test_success_is_counted_per_bin():
    cells = success_by_offset([True, False, True, True, False], [0.1, 0.2, 0.3, 0.7, 0.9])
    assert cells == [(0.5, 2), (1.0, 1), (0.5, 2)]
    assert math.isnan(success_by_offset([True], [0.1])[2][0])
    with pytest.raises(ValueError, match="shape"):
        success_by_offset([True, False], [0.1])


def test_offsets_are_the_episode_geometry_in_units_of_the_formation_size():
    seeds = [3, 11, 1000]
    got = goal_offsets(ENV, seeds)
    for s, o in zip(seeds, got, strict=True):
        g = _geometry(ENV, s).task.geometry
        R = 2 * g.goal_radius  # the goal region's radius is R / 2
        assert o == pytest.approx(abs(g.goal[1] - g.gap_y) / R)
    # goal and gap heights are drawn within +-R/2 of the start: the offset is at most R
    many = goal_offsets(ENV, range(200))
    assert many.min() >= 0 and many.max() <= 1.0 and many.max() > EDGES[2]


def _episode(seed: int, success: bool) -> EpisodeMetrics:
    z = np.zeros(1)
    return EpisodeMetrics(seed, 0.0, 1, success, 0, 1.0, 1.0, z, z, np.zeros((1, 1, 2)))


def test_the_table_has_a_row_per_policy_whose_bins_hold_every_episode():
    seeds = range(20)
    offsets = goal_offsets(ENV, seeds)
    eps = [_episode(s, o < EDGES[1]) for s, o in zip(seeds, offsets, strict=True)]
    md = offset_table({"a": eps, "b": eps[:10]}, {"a": ENV, "b": ENV})
    rows = {
        ln.split(" | ")[0][2:]: ln for ln in md if ln.startswith("| a |") or ln.startswith("| b |")
    }
    assert set(rows) == {"a", "b"}
    counts = [int(c.split("(")[1].split(")")[0]) for c in rows["a"].split(" | ")[1:] if "(" in c]
    assert sum(counts) == 20
    assert rows["a"].split(" | ")[1].startswith("100 %")  # every near-gap goal succeeded
    assert all(
        c.strip(" |").startswith("0 %") or c.strip(" |") == "-" for c in rows["a"].split(" | ")[2:]
    )


def test_signed_offsets_keep_the_side_and_split_the_far_goals_by_it():
    seeds = range(60)
    signed = goal_offsets(ENV, seeds, signed=True)
    assert np.allclose(np.abs(signed), goal_offsets(ENV, seeds))
    assert signed.min() < SIGNED_EDGES[1] and signed.max() >= SIGNED_EDGES[2]  # both sides
    # a policy that only turns towards +y: success exactly where the goal is not far to -y
    eps = [_episode(s, o >= SIGNED_EDGES[1]) for s, o in zip(seeds, signed, strict=True)]
    row = next(ln for ln in offset_table({"a": eps}, {"a": ENV}, signed=True) if "| a |" in ln)
    cells = row.strip(" |").split(" | ")[1:]
    assert cells[0].startswith("0 %") and cells[1].startswith("100 %")
    assert cells[2].startswith("100 %")
    assert sum(int(c.split("(")[1].rstrip(")")) for c in cells) == 60


def test_offsets_of_a_task_without_a_gap_are_an_error_naming_the_task():
    with pytest.raises(ValueError, match="task='passage'"):
        goal_offsets({"task": "track"}, [0])


def test_cli_evaluate_by_goal_offset(capsys, tmp_path):
    import json

    from cplx_marl.studies.cli import main

    out = tmp_path / "rows.json"
    args = ["evaluate", "scripted", "--task", "passage", "--group", "leader", "--episodes", "6"]
    assert main([*args, "--set", "dt=0.1", "--by-goal-offset", "--json", str(out)]) == 0
    printed = capsys.readouterr().out
    assert "offset < -0.5 R" in printed and "| scripted | 0 of 6 |" in printed
    data = json.loads(out.read_text())
    bins = data["by_goal_offset"]["scripted"]
    assert [b["lo"] for b in bins] == [None, -0.5, 0.5] and sum(b["episodes"] for b in bins) == 6
    assert data["heading"]["scripted"]["episodes"] == 6  # the scripted plan keeps theta = 0
    assert data["heading"]["scripted"]["turned"] == 0
    track = ["evaluate", "ff1", "--task", "track", "--group", "follower", "--by-goal-offset"]
    assert main(track) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "--by-goal-offset" in err[0] and "track" in err[0]


def test_post_wall_steering_of_the_scripted_leaders_turns_to_the_goal_side():
    from cplx_marl.training.evaluate import evaluate_source
    from cplx_marl.training.goal_offset import STEER_EDGES, post_wall_steering, steering_table

    kw = {"task": "passage", "dt": 0.1, "leaders": "agents"}
    _, eps = evaluate_source("scripted", kw, episodes=8, seed=0)
    off, vy, vx = post_wall_steering(eps, kw)
    env = _geometry(kw, 0)
    past = sum(int((e.positions[:-1, :, 0].min(axis=1) > 0).sum()) for e in eps)
    assert 0 < len(off) == len(vy) == len(vx) < past  # only the steps past the walls
    assert (vx > 0).mean() > 0.9  # heading for the goal, away from the wall
    far = np.abs(off) >= STEER_EDGES[-2]
    assert far.sum() > 10 and (np.sign(vy[far]) == np.sign(off[far])).mean() > 0.8
    # on both sides: a policy that drifts one way whatever the goal's side fails this
    assert vy[off < STEER_EDGES[1]].mean() < 0 < vy[off >= STEER_EDGES[-2]].mean()
    md = steering_table({"scripted": eps}, {"scripted": kw})
    assert any(ln.startswith(f"| scripted | {len(off)} |") for ln in md)
    assert env.task.geometry.wall_x > 0


def test_cli_evaluate_of_baselines_alone_needs_their_env(capsys):
    from cplx_marl.studies.cli import main

    assert main(["evaluate", "scripted", "ff1"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "--task and --group" in err[0]

"""Seed groups of ``cplx-marl compare``: aggregation math, time-to-threshold, manifest checks,
failure description, and the report's skip of missing models (no training here)."""

from __future__ import annotations

import json
import math
import shutil
import statistics
from pathlib import Path

import numpy as np
import pytest

from cplx_marl.training import compare, seed_groups, study1
from cplx_marl.training.evaluate import EpisodeMetrics
from cplx_marl.training.seed_groups import Curve, SeedManifestError

MODELS = Path(__file__).resolve().parents[1] / "models"
HEADER = "timesteps,wall_time,success_rate,return_mean\n"


def _write_eval(folder: Path, rows: list[tuple[float, float, float]]) -> None:
    folder.mkdir(parents=True, exist_ok=True)
    body = "".join(f"{t},{w},{s},0.0\n" for t, w, s in rows)
    (folder / "eval.csv").write_text(HEADER + body)


def _write_heldout(folder: Path, law: str, episodes: int, seed: int, **row) -> None:
    folder.mkdir(parents=True, exist_ok=True)
    overrides = {} if law == "ff3" else {"follower_law": law}
    data = {"episodes": episodes, "seed": seed, "overrides": overrides, "rows": {"x": row}}
    (folder / f"heldout_{law}.json").write_text(json.dumps(data))


# ---------------------------------------------------------------------- math
def test_mean_std_is_the_sample_statistics_of_the_finite_values():
    vals = [0.84, 0.72, 0.84]
    mean, std, n = seed_groups.mean_std(vals)
    assert n == 3
    assert mean == pytest.approx(statistics.fmean(vals))
    assert std == pytest.approx(statistics.stdev(vals))  # ddof 1, as the README's "sample std"
    # a seed without the metric (NaN time to goal: never succeeded) is left out
    mean2, std2, n2 = seed_groups.mean_std([6.8, math.nan, 7.2, None])
    assert (n2, mean2) == (2, pytest.approx(7.0))
    assert std2 == pytest.approx(statistics.stdev([6.8, 7.2]))
    m1, s1, n1 = seed_groups.mean_std([0.5])
    assert (m1, n1) == (0.5, 1) and math.isnan(s1)
    m0, s0, n0 = seed_groups.mean_std([math.nan])
    assert n0 == 0 and math.isnan(m0) and math.isnan(s0)


def test_cumulative_wall_time_adds_earlier_legs():
    # leg 1 ends at 730 s, leg 2 restarts its clock at 134 s
    wall = np.array([160.0, 320.0, 730.0, 134.0, 238.0])
    np.testing.assert_allclose(seed_groups.cumulative_wall_time(wall), [160, 320, 730, 864, 968])
    # two resumes
    np.testing.assert_allclose(
        seed_groups.cumulative_wall_time(np.array([10.0, 5.0, 2.0, 4.0])), [10, 15, 17, 19]
    )
    mono = np.array([1.0, 2.0, 3.0])
    np.testing.assert_array_equal(seed_groups.cumulative_wall_time(mono), mono)


def test_first_reach_finds_the_first_evaluation_at_the_threshold():
    c = Curve(
        np.array([1e6, 2e6, 3e6, 4e6, 5e6]),
        np.array([60.0, 120.0, 180.0, 240.0, 300.0]),
        np.array([0.5, 0.9, 0.85, 19 / 20, 1.0]),
    )
    assert seed_groups.first_reach(c, 0.90) == (2e6, 120.0)
    assert seed_groups.first_reach(c, 0.95) == (4e6, 240.0)  # 19/20 counts as 95 %
    assert seed_groups.first_reach(c, 1.0) == (5e6, 300.0)
    never = Curve(c.timesteps, c.wall_time, np.full(5, 0.8))
    assert seed_groups.first_reach(never, 0.9) is None


def test_read_curve_parses_eval_csv_and_makes_wall_time_cumulative(tmp_path):
    _write_eval(tmp_path, [(1e6, 100.0, 0.1), (2e6, 200.0, 0.6), (3e6, 50.0, 0.96)])
    c = seed_groups.read_curve(tmp_path)
    np.testing.assert_allclose(c.wall_time, [100, 200, 250])
    assert seed_groups.first_reach(c, 0.95) == (3e6, 250.0)
    assert seed_groups.read_curve(tmp_path / "nothing") is None
    (tmp_path / "bad").mkdir()
    (tmp_path / "bad" / "eval.csv").write_text("timesteps,success_rate\n1,0\n")
    with pytest.raises(SeedManifestError, match="wall_time"):
        seed_groups.read_curve(tmp_path / "bad")


def test_band_interpolates_on_the_common_range():
    xa, ya = np.array([0.0, 2.0, 4.0]), np.array([0.0, 0.4, 0.8])
    xb, yb = np.array([1.0, 3.0, 5.0]), np.array([0.2, 0.2, 1.0])
    grid, mean, lo, hi = seed_groups.band([xa, xb], [ya, yb])
    np.testing.assert_array_equal(grid, [1.0, 2.0, 3.0, 4.0])  # inside both curves' range
    a, b = np.interp(grid, xa, ya), np.interp(grid, xb, yb)
    np.testing.assert_allclose(mean, (a + b) / 2)
    np.testing.assert_allclose(lo, np.minimum(a, b))
    np.testing.assert_allclose(hi, np.maximum(a, b))
    g1, m1, lo1, hi1 = seed_groups.band([xa], [ya])
    np.testing.assert_array_equal(g1, xa)
    np.testing.assert_array_equal(m1, ya)


def test_formatting_of_seed_cells():
    assert seed_groups.fmt_pm(0.8, 0.069, 3, percent=True) == "80.0 ± 6.9 %"
    assert seed_groups.fmt_pm(0.84, math.nan, 1, percent=True) == "84.0 %"
    assert seed_groups.fmt_pm(math.nan, math.nan, 0) == "-"
    steps, wall = seed_groups.fmt_reach([(2e6, 120.0), (4e6, 240.0), None])
    assert steps == "3 ± 1.41M (2/3 seeds)"
    assert wall == "3 ± 1.41 min (2/3 seeds)"
    assert seed_groups.fmt_reach([None, None]) == ("never", "never")
    assert seed_groups.fmt_reach([(1e6, 60.0)]) == ("1M", "1 min")


# ---------------------------------------------------------------------- manifest
def test_manifest_resolves_runs_relative_to_the_models_folder(tmp_path):
    (tmp_path / "seeds.toml").write_text(
        '[heldout]\nepisodes = 20\nseed = 500\n[groups.row]\nruns = ["row", "row/seeds/s1"]\n'
    )
    groups = seed_groups.load_manifest(tmp_path)
    g = groups["row"]
    assert g.runs == (tmp_path / "row", tmp_path / "row" / "seeds" / "s1")
    assert (g.episodes, g.seed) == (20, 500)
    assert seed_groups.load_manifest(tmp_path / "absent") == {}


def test_the_shipped_manifest_loads_and_names_existing_summaries():
    groups = seed_groups.load_manifest(MODELS)
    assert groups, "models/seeds.toml should define at least one seed group"
    for name, g in groups.items():
        assert (MODELS / name).is_dir()
        assert len(g.runs) >= 3, f"{name}: fewer than 3 training seeds"
        for run in g.runs:
            assert (run / "eval.csv").is_file(), run
            if run != MODELS / name:
                for law in ("ff1", "ff3"):
                    assert seed_groups.heldout_json(run, law, g.episodes, g.seed) is not None


@pytest.mark.parametrize(
    "text, match",
    [
        ("[groups.row]\nruns = ['other']\n", "shipped folder 'row'"),
        ("[groups.row]\nruns = ['row', 'row']\n", "twice"),
        ("[groups.row]\nruns = []\n", "list of folders"),
        ("[groups.row]\nruns = ['row']\nlabel = 'x'\n", "only that"),
        ("[heldout]\nepisodes = 0\n", "heldout.episodes"),
        ("[heldout]\nseed = -1\n", "heldout.seed"),
        ("[heldout]\nepisode = 10\n", "only episodes and seed"),
        ("[rows]\n", "unknown tables"),
        ("[groups\n", "not valid TOML"),
    ],
)
def test_bad_manifests_are_refused_naming_the_file(tmp_path, text, match):
    (tmp_path / "seeds.toml").write_text(text)
    with pytest.raises(SeedManifestError, match=match) as err:
        seed_groups.load_manifest(tmp_path)
    assert "seeds.toml" in str(err.value)


def test_heldout_json_must_match_the_manifests_evaluation(tmp_path):
    assert seed_groups.heldout_json(tmp_path, "ff3", 100, 1000) is None
    _write_heldout(tmp_path, "ff3", 100, 1000, success_rate=0.7, time_to_goal=None)
    row = seed_groups.heldout_json(tmp_path, "ff3", 100, 1000)
    assert row["success_rate"] == 0.7 and math.isnan(row["time_to_goal"])  # null -> NaN
    with pytest.raises(
        SeedManifestError, match="heldout_ff3.json: evaluated on 100 episodes.*is 50 from"
    ):
        seed_groups.heldout_json(tmp_path, "ff3", 50, 1000)
    with pytest.raises(SeedManifestError, match="from seed 1000"):
        seed_groups.heldout_json(tmp_path, "ff3", 100, 0)
    # an ff3 table stored under the ff1 name is refused
    data = json.loads((tmp_path / "heldout_ff3.json").read_text())
    data["overrides"] = {"follower_law": "ff3"}
    (tmp_path / "heldout_ff1.json").write_text(json.dumps(data))
    with pytest.raises(SeedManifestError, match="follower_law='ff3'"):
        seed_groups.heldout_json(tmp_path, "ff1", 100, 1000)


def test_config_differences_ignore_only_per_seed_fields(tmp_path):
    a, b = tmp_path / "a", tmp_path / "b"
    a.mkdir(), b.mkdir()
    base = {"seed": 0, "run_name": "x", "resume": None, "eval_freq": 1, "env": {"dt": 0.1}}
    (a / "config.json").write_text(json.dumps(base))
    (b / "config.json").write_text(json.dumps({**base, "seed": 2, "run_name": "y"}))
    assert seed_groups.config_differences(a, b) == []
    (b / "config.json").write_text(json.dumps({**base, "env": {"dt": 0.05}}))
    assert seed_groups.config_differences(a, b) == ["env: {'dt': 0.1} -> {'dt': 0.05}"]
    assert seed_groups.config_differences(a, tmp_path / "none") == []
    # a field an older run did not write counts as its default, not as a difference
    (b / "config.json").write_text(json.dumps({**base, "fused_adam": False}))
    assert seed_groups.config_differences(a, b) == []
    (b / "config.json").write_text(json.dumps({**base, "fused_adam": True}))
    assert seed_groups.config_differences(a, b) == ["fused_adam: False -> True"]


# ---------------------------------------------------------------------- failure
class _Geo:
    """A wall block at x in [10, 11], |y| >= 1 (the gap), goal at (20, 0)."""

    wall_x, wall_thickness, goal, goal_radius = 10.0, 1.0, np.array([20.0, 0.0]), 1.0

    def obstacle_distance(self, x):
        dx = np.maximum(np.maximum(10.0 - x[..., 0], x[..., 0] - 11.0), 0.0)
        dy = np.maximum(1.0 - np.abs(x[..., 1]), 0.0)
        return np.where(dy > 0, np.inf, 0.0) + dx


def _episode(x: np.ndarray, success: bool = False) -> EpisodeMetrics:
    t = np.arange(len(x)) * 0.1
    return EpisodeMetrics(7, 0.0, len(x) - 1, success, 1, 0.0, math.nan, t * 0, t, x)


def test_describe_failure_finds_the_first_close_pair():
    steps = 10
    x = np.zeros((steps + 1, 3, 2))
    x[:, 1, 0] = np.linspace(3.0, 0.5, steps + 1)  # agent 1 approaches agent 0
    x[:, 2] = [0.0, 5.0]
    what = study1.describe_failure(_episode(x), _Geo(), safety_radius=0.75, m=2, dt=0.1)
    k = int(np.flatnonzero(x[:, 1, 0] < 0.75)[0])
    assert what["t"] == pytest.approx(k * 0.1)
    assert what["agents"] == (0, 1)
    np.testing.assert_allclose(what["point"], 0.5 * (x[k, 0] + x[k, 1]))
    assert "agent 0 (leader) and agent 1 (leader)" in what["text"]
    assert "centroid was before the walls" in what["text"]


def test_describe_failure_finds_a_wall_hit_and_a_timeout():
    x = np.zeros((6, 2, 2))
    x[:, 0, 0] = [6.0, 7.0, 8.0, 9.0, 9.9, 10.5]
    x[:, 0, 1] = 3.0  # beside the gap: hits the upper wall
    x[:, 1] = [0.0, -3.0]
    what = study1.describe_failure(_episode(x), _Geo(), safety_radius=0.4, m=1, dt=0.1)
    assert what["agents"] == (0,) and what["t"] == pytest.approx(0.4)  # 9.9 is 0.1 < 0.2 away
    assert "agent 0 (leader) hit a wall" in what["text"]
    x[:, 0, 1] = 0.0  # through the gap, stops short of the goal
    x[:, 1] = [30.0, 0.0]  # the other agent waits far past the walls
    what = study1.describe_failure(_episode(x), _Geo(), safety_radius=0.4, m=1, dt=0.1)
    assert what["point"] is None and "no collision" in what["text"]
    assert what["t"] == pytest.approx(0.5)
    # centroid at x = (10.5 + 30) / 2 = 20.25, 0.25 from the goal centre (20, 0)
    assert "past the walls (x = 20.2" in what["text"] and "0.2 from the goal" in what["text"]


# ---------------------------------------------------------------------- report
def test_main_checks_its_arguments(tmp_path):
    with pytest.raises(ValueError, match="studies"):
        compare.main(tmp_path, tmp_path / "o", studies=("3",))
    with pytest.raises(ValueError, match="episodes"):
        compare.main(tmp_path, tmp_path / "o", episodes=0)
    with pytest.raises(ValueError, match="study1_seed"):
        compare.main(tmp_path, tmp_path / "o", study1_seed=-1)


def test_study1_without_models_skips_learned_rows_with_notes(tmp_path):
    md = "\n".join(study1.study1(tmp_path, tmp_path, episodes=1, seed=1000))
    for _, name, _ in study1.STUDY1_ROWS:
        assert f"model `{name}` not found" in md
    assert "| scripted leaders (vi2 on plan) | 100 % |" in md
    assert "failure figure: `passage_leaders_mappo_fast` not found" in md
    assert "### Study 1 in 3-D" in md and "passage_leaders_mappo_3d" in md
    assert "scripted rows only" in md
    assert "no `seeds.toml`" in md


def test_seed_group_row_is_the_mean_of_the_live_shipped_seed_and_the_summaries(tmp_path):
    """A group of the shipped v0 IPPO model (evaluated live, 2 episodes) and two summary
    seeds (written here): the table's cell is their sample mean ± std."""
    models = tmp_path / "models"
    shutil.copytree(MODELS / "passage_leader", models / "passage_leader")
    fake = {"s1": (0.5, 7.0), "s2": (1.0, 9.0)}
    for name, (succ, ttg) in fake.items():
        folder = models / "passage_leader" / "seeds" / name
        for law in ("ff1", "ff3"):
            _write_heldout(
                folder,
                law,
                2,
                1000,
                success_rate=succ,
                collision_episodes=1 - succ,
                return_mean=succ * 10,
                time_to_goal=ttg,
            )
        _write_eval(folder, [(1e6, 60.0, succ), (2e6, 120.0, 0.95)])
    (models / "seeds.toml").write_text(
        "[heldout]\nepisodes = 2\nseed = 1000\n[groups.passage_leader]\n"
        'runs = ["passage_leader", "passage_leader/seeds/s1", "passage_leader/seeds/s2"]\n'
    )
    md = "\n".join(study1.study1(models, tmp_path, episodes=2, seed=1000))
    live = json.loads((tmp_path / "study1_ff3.json").read_text())["rows"]
    live = live["IPPO leaders, v0 obs (PPO, shared)"]
    succ = [live["success_rate"], 0.5, 1.0]
    cell = seed_groups.fmt_pm(*seed_groups.mean_std(succ), percent=True)
    ret = seed_groups.fmt_pm(*seed_groups.mean_std([live["return_mean"], 5.0, 10.0]))
    rows = [
        ln for ln in md.splitlines() if ln.startswith("| IPPO leaders, v0 obs") and "n = 3" in ln
    ]
    assert len(rows) == 2  # ff1 and ff3
    assert f"| {cell} |" in rows[1] and f"| {ret} |" in rows[1]
    assert "| 0, ?, ? (n = 3) | seed 0 |" in rows[1]  # the summaries have no config.json
    # time to 95 %: the shipped v0 run never got there; s1 at 2M / 2 min, s2 (success 1.0
    # at its first evaluation) at 1M / 1 min: mean 1.5, sample std sqrt(0.5) = 0.707
    ttg = [
        ln for ln in md.splitlines() if ln.startswith("| IPPO leaders, v0 obs") and "| 3 |" in ln
    ]
    assert "| 1.5 ± 0.707M (2/3 seeds) | 1.5 ± 0.707 min (2/3 seeds) |" in ttg[0]
    assert (tmp_path / "study1_curves_leaders.png").stat().st_size > 1000


def test_the_3d_section_has_its_own_seed_rows_and_curves(tmp_path):
    """The shipped 3-D model (live, 2 episodes, ff3) and two summary seeds: the 3-D section
    gets the ff3 seed table (mean ± std of the three) and a curve figure; no ff1 table, since
    the 3-D section runs ff3 only."""
    models = tmp_path / "models"
    shutil.copytree(
        MODELS / "passage_leaders_mappo_3d",
        models / "passage_leaders_mappo_3d",
        ignore=shutil.ignore_patterns("seeds"),
    )
    for name, succ in (("s1", 0.5), ("s2", 1.0)):
        folder = models / "passage_leaders_mappo_3d" / "seeds" / name
        row = dict(success_rate=succ, collision_episodes=1 - succ, return_mean=0.0)
        _write_heldout(folder, "ff3", 2, 1000, **row, time_to_goal=9.0)
        _write_eval(folder, [(1e6, 60.0, 0.0), (2e6, 120.0, succ)])
    config = json.loads((models / "passage_leaders_mappo_3d" / "config.json").read_text())
    config["total_timesteps"] += 1
    (models / "passage_leaders_mappo_3d" / "seeds" / "s1" / "config.json").write_text(
        json.dumps(config)
    )
    (models / "seeds.toml").write_text(
        "[heldout]\nepisodes = 2\nseed = 1000\n[groups.passage_leaders_mappo_3d]\nruns = ["
        '"passage_leaders_mappo_3d", "passage_leaders_mappo_3d/seeds/s1", '
        '"passage_leaders_mappo_3d/seeds/s2"]\n'
    )
    md = "\n".join(study1.study1_3d(models, tmp_path, 2, 1000, {"task": "passage"}))
    live = json.loads((tmp_path / "study1_3d_ff3.json").read_text())["rows"]
    succ = [live["MAPPO leaders (3-D)"]["success_rate"], 0.5, 1.0]
    cell = seed_groups.fmt_pm(*seed_groups.mean_std(succ), percent=True)
    rows = [ln for ln in md.splitlines() if ln.startswith("| MAPPO leaders (3-D) |")]
    # the live table, the goal-offset breakdowns (by size, by side), the steering, the seeds
    assert len(rows) == 5
    assert "Success by the goal's lateral offset from the gap" in md
    assert "(`goal_y - gap_y`" in md and "Past the walls: the centroid's mean v_y" in md
    rows = [rows[0], rows[4]]
    shipped = seed_groups.training_seed(models / "passage_leaders_mappo_3d")
    assert f"(n = 3) | seed {shipped} |" in rows[1] and f"| {cell} |" in rows[1]
    assert "Across training seeds (3-D), followers ff3" in md
    # s1's recipe differs from the shipped one: named once, although 3-D has no ff1 table
    assert md.count("`s1` differs from the shipped run in total_timesteps") == 1
    assert "followers ff1" not in md
    assert (tmp_path / "study1_curves_leaders_3d.png").stat().st_size > 1000


def test_scripted_rows_run_on_v0_even_beside_a_v1_model():
    kw = study1._env(
        {"task": "passage", "dt": 0.1, "reward_sharing": "team", "max_leader_speed": 4},
        "commander",
        "ff1",
    )
    assert "reward_sharing" not in kw
    assert kw["follower_law"] == "ff1" and kw["leader_action"] == "maneuver" and kw["dt"] == 0.1

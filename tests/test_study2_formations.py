"""Study 2 across formations (training.study2_formations): manifest, envs, table."""

from __future__ import annotations

import pytest

pytest.importorskip("stable_baselines3")

from cplx_marl.scenario import load_scenario  # noqa: E402
from cplx_marl.training.config import TrainConfig  # noqa: E402
from cplx_marl.training.seed_groups import SeedManifestError  # noqa: E402
from cplx_marl.training.study2_formations import (  # noqa: E402
    curves_figure,
    evaluate_rows,
    formation_env,
    load_rows,
    markdown,
    sweep,
    sweep_markdown,
)
from cplx_marl.training.train import main  # noqa: E402

MODELS = "models"
GENERAL = {"dt": 0.05, "observation_layout": "general", "max_readers": 8}


def _tiny_gain_run(
    out, name: str, seed: int = 0, max_cycles: int = 30, dt: float = 0.05, **kw
) -> None:
    """A 64-step ff1-initialised gain run (the tests' model: cheap, and ff1 when frozen)."""
    main(
        TrainConfig(
            task="track", group="follower", total_timesteps=64, num_envs=1, n_steps=64,
            batch_size=64, n_epochs=1, eval_freq=0, checkpoint_freq=0, seed=seed,
            progress_bar=False, output_dir=str(out), run_name=name,
            env={**GENERAL, "max_cycles": max_cycles, "dt": dt}, policy_arch="ff1_gains",
            gain_init="ff1", normalize_obs=False, **kw,
        )
    )  # fmt: skip


def test_formation_env_keeps_the_training_action_scale() -> None:
    base = {"task": "track", "scenario": f"{MODELS}/random_formations.toml", "dt": 0.05}
    kw = formation_env(base, "unseen_random_n12.toml", __import__("pathlib").Path(MODELS))
    F = load_scenario(kw["scenario"]).formation
    R = abs(F.r - F.r.mean()).max()
    assert kw["max_follower_speed"] == pytest.approx(10 / 3 * R)
    assert kw["dt"] == 0.05 and kw["scenario"].endswith("unseen_random_n12.toml")
    # a run trained on one formation keeps its own speed setting
    assert "max_follower_speed" not in formation_env({"task": "track"}, "paper_2d", MODELS)


def test_manifest_rows_are_checked(tmp_path) -> None:
    assert load_rows(tmp_path) == []
    (tmp_path / "seeds.toml").write_text('[followers.f]\nruns = ["nope"]\n')
    with pytest.raises(SeedManifestError, match=r"\[followers.f\]: .*nope is not a run folder"):
        load_rows(tmp_path)
    (tmp_path / "seeds.toml").write_text("[followers.f]\nlabel = 'x'\n")
    with pytest.raises(SeedManifestError, match="needs runs"):
        load_rows(tmp_path)
    (tmp_path / "seeds.toml").write_text("[followers.f]\nrun = ['x']\n")
    with pytest.raises(SeedManifestError, match=r"takes label, runs and studies, got \['run'\]"):
        load_rows(tmp_path)
    (tmp_path / "r").mkdir()
    (tmp_path / "r" / "config.json").write_text("{}")
    (tmp_path / "seeds.toml").write_text("[followers.f]\nruns = ['r']\nstudies = ['nope']\n")
    with pytest.raises(SeedManifestError, match="studies must be a non-empty subset"):
        load_rows(tmp_path)
    (tmp_path / "seeds.toml").write_text("[followers.f]\nruns = ['r']\nstudies = ['sweep']\n")
    assert [r.shipped for r in load_rows(tmp_path, "sweep")] == ["f"]
    assert load_rows(tmp_path, "formations") == [] and len(load_rows(tmp_path)) == 1


def test_rows_evaluate_every_seed_beside_the_baselines(tmp_path) -> None:
    for s in (0, 1):  # a step size of 1e-12 moves nothing: both seeds are ff1
        _tiny_gain_run(tmp_path, f"s{s}", seed=s, learning_rate=1e-12)
    (tmp_path / "seeds.toml").write_text('[followers.s0]\nlabel = "gains"\nruns = ["s0", "s1"]\n')
    rows = load_rows(tmp_path)
    res = evaluate_rows(tmp_path, rows, {"paper_2d": 2}, 0, formations=[("paper_2d", "paper_2d")])
    cell = res["paper_2d"]["rows"]
    assert set(cell) == {
        "ff1 (per agent)", "ff3 + boundary layer (per agent)", "gains",
        "ff1 (core, exact step)", "ff3 (core, implicit step)",
    }  # fmt: skip
    assert len(cell["gains"]["seeds"]) == 2 and res["paper_2d"]["episodes"] == 2
    table = "\n".join(markdown(res, 0))
    assert table.count("| paper_2d (2 ep.) |") == 5
    # the ff1-initialised, unmoved gains are ff1: the ratio column is 1
    line = next(x for x in table.splitlines() if "| gains |" in x)
    assert abs(float(line.split("|")[4]) - 1.0) < 1e-3


def test_a_row_at_another_step_is_compared_with_the_baselines_at_its_step(tmp_path) -> None:
    """A row trained at dt = 0.02 beside one at 0.05: the baselines run at both steps, and
    each row's "x ff1" is over the ff1 of its own step (both rows are frozen ff1: ratio 1)."""
    _tiny_gain_run(tmp_path, "a", learning_rate=1e-12)
    _tiny_gain_run(tmp_path, "b", learning_rate=1e-12, dt=0.02, max_cycles=75)
    (tmp_path / "seeds.toml").write_text(
        '[followers.a]\nlabel = "at 0.05"\nruns = ["a"]\n'
        '[followers.b]\nlabel = "at 0.02"\nruns = ["b"]\n'
    )
    rows = load_rows(tmp_path)
    res = evaluate_rows(tmp_path, rows, {"paper_2d": 1}, 0, formations=[("paper_2d", "paper_2d")])
    cell = res["paper_2d"]["rows"]
    fine = "ff1 (per agent) at dt = 0.02"
    assert {"ff1 (per agent)", fine, "ff3 (core, implicit step) at dt = 0.02"} <= set(cell)
    ss = {k: cell[k]["seeds"][0]["steady_state_error"] for k in ("ff1 (per agent)", fine)}
    assert ss["ff1 (per agent)"] != ss[fine]  # the two steps really differ
    assert cell["at 0.02"]["ff1_row"] == fine and cell["at 0.05"]["ff1_row"] == "ff1 (per agent)"
    table = "\n".join(markdown(res, 0))
    for label in ("at 0.05", "at 0.02"):
        line = next(x for x in table.splitlines() if f"| {label} |" in x)
        assert abs(float(line.split("|")[4]) - 1.0) < 1e-3
    # the learning curves keep only the rows evaluated on the first row's env
    for name in ("a", "b"):
        (tmp_path / name / "eval.csv").write_text(
            "timesteps,wall_time,success_rate,tracking_error_mean\n100,1,0,0.5\n"
        )
    assert curves_figure(tmp_path, rows, tmp_path) is not None


def test_the_sweep_sets_each_level_and_tables_it(tmp_path) -> None:
    _tiny_gain_run(tmp_path, "s0", learning_rate=1e-12, eval_episodes=2)
    (tmp_path / "seeds.toml").write_text('[followers.s0]\nlabel = "gains"\nruns = ["s0"]\n')
    rows = load_rows(tmp_path)
    (tmp_path / "s0" / "eval.csv").write_text(
        "timesteps,wall_time,success_rate,tracking_error_mean\n100,1,0,0.5\n200,2,1,0.2\n"
    )
    fig = curves_figure(tmp_path, rows, tmp_path)
    assert fig is not None and fig.stat().st_size > 0
    levels = (("delay_steps", (0, 4)), ("max_accel", (None, 2.0)))
    res = sweep(tmp_path, rows, 2, 0, levels, ("paper_2d", "paper_2d"))
    assert list(res) == ["delay_steps", "max_accel"] and list(res["max_accel"]) == ["off", "2.0"]
    # the levels are applied: a delay of 4 steps changes every row's error
    for name in ("ff1 (per agent)", "gains"):
        e = [res["delay_steps"][k][name]["seeds"][0]["tracking_error_mean"] for k in ("0", "4")]
        assert e[0] != e[1]
    # ff1 with the delay compensated is ff1 at delay 0 and better than it at delay 4
    dc, ff1 = "ff1 + delay compensation (per agent)", "ff1 (per agent)"
    err = {k: {r: res["delay_steps"][k][r]["seeds"][0]["tracking_error_mean"] for r in (dc, ff1)}
           for k in ("0", "4")}  # fmt: skip
    assert err["0"][dc] == err["0"][ff1] and err["4"][dc] < err["4"][ff1]
    table = "\n".join(sweep_markdown(res, 2, 0))
    assert table.count("| off |") == 1 and "| 4 |" in table and "`max_accel`" in table


def test_baselines_follow_each_draw_of_a_random_formation_env() -> None:
    """On a random-formation env, 'ff1' is rebuilt for every drawn formation: its actions are
    those of the baseline built on that draw alone."""
    from cplx_marl.baselines.evaluate import make_baseline_policies
    from cplx_marl.training.evaluate import make_env, policies_for

    kw = {
        "task": "track", "leaders": "scripted", "followers": "agents", "dt": 0.05,
        "scenario": f"{MODELS}/random_formations.toml", "observation_layout": "general",
        "max_readers": 8, "max_cycles": 5,
    }  # fmt: skip
    tap = make_env(kw)
    pols = policies_for("ff1", tap)
    sizes = set()
    for seed in (3, 4):
        obs, _ = tap.reset(seed=seed)
        direct = make_baseline_policies(tap.unwrapped.inner, follower_law="ff1")
        sizes.add(len(tap.agents))
        for a in tap.agents:
            got = pols[a].predict(obs[a])[0]
            want = direct[a].predict(obs[a])[0]
            assert got.tolist() == want.tolist()
    assert len(sizes) == 2  # two draws with different n: the check covers a rebuild


def test_evaluate_keeps_a_random_formation_runs_action_scale_on_a_fixed_formation() -> None:
    from cplx_marl.training.evaluate import keep_action_scale

    trained = {"task": "track", "scenario": f"{MODELS}/random_formations.toml"}
    on = {"scenario": f"{MODELS}/unseen_random_n12.toml"}
    kw = keep_action_scale(trained, {**trained, **on}, on)
    F = load_scenario(on["scenario"]).formation
    assert kw["max_follower_speed"] == pytest.approx(10 / 3 * abs(F.r - F.r.mean()).max())
    # an explicit bound wins, and nothing changes without a new scenario
    given = {**on, "max_follower_speed": 7.0}
    assert keep_action_scale(trained, {**trained, **given}, given)["max_follower_speed"] == 7.0
    assert "max_follower_speed" not in keep_action_scale(trained, dict(trained), {})
    # a run trained on one formation keeps the env's default
    fixed = {"task": "track", "scenario": "paper_2d"}
    assert "max_follower_speed" not in keep_action_scale(fixed, {**fixed, **on}, on)


def test_evaluate_with_the_runs_task_and_group_uses_the_runs_env(tmp_path) -> None:
    """``cplx-marl evaluate RUN ff1 --task track --group follower``: the flags repeat the
    run's own task and group, so the env is the run's (here the general layout, whose
    observation the default env would not match)."""
    from cplx_marl.training.config import GROUP_ENV
    from cplx_marl.training.evaluate import evaluate_many

    _tiny_gain_run(tmp_path, "g", max_cycles=10)
    flags = {"task": "track", **GROUP_ENV["follower"]}
    rows = evaluate_many([str(tmp_path / "g"), "ff1"], flags, 1, 0)
    assert len(rows) == 2

r"""``cplx-marl compare``: the two training studies on the shipped models, as a report folder.

Study 1 -- learned leader maneuvers on ``passage`` (followers analytical, ff1 and ff3): the
scripted leaders (eq. vi2 on the keyframed plan), the scripted commander, the learned
commander, the learned shared-parameter leaders (IPPO) and the MAPPO leaders
(``formation_maneuver_v1`` observations, centralised critic), on the same seeds; learning curves;
trajectories of one episode through the gap.

Study 2 -- learned vs analytical followers on ``track`` with scripted leaders: the shared
follower policy (local observations only) against the per-agent laws ff1 and ff3 (explicit), and
the core's exact ff1 / implicit ff3 steps (analytical followers) as references;
tracking error over time, steady state, collisions; sweeps of observation noise and an
unseen formation (``models/unseen_2d.toml``).

Model folders (``--models``): ``passage_commander``, ``passage_leader``,
``passage_leaders_mappo``, ``track_follower``
(run folders as written by ``cplx-marl train``; missing ones are skipped with a note).
"""

from __future__ import annotations

import json
import math
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from . import plots
from .evaluate import COLUMNS, EpisodeMetrics, evaluate_source, to_json, to_markdown
from .policies import LoadedRun, load_run

#: Observation-noise levels of the sensitivity sweep (std, scenario units).
NOISE_LEVELS = (0.0, 0.01, 0.03, 0.1)
#: Columns of the study tables.
STUDY1_COLUMNS = (
    "success_rate",
    "return_mean",
    "return_std",
    "collisions",
    "collision_episodes",
    "min_distance",
    "tracking_error_mean",
    "time_to_goal",
)
STUDY2_COLUMNS = (
    "return_mean",
    "collisions",
    "min_distance",
    "tracking_error_mean",
    "steady_state_error",
    "tracking_error_final",
    "time_to_goal",
)


@dataclass
class Row:
    """One policy on one env: a label, a baseline name or a loaded run, env arguments."""

    label: str
    source: str | LoadedRun
    env: dict[str, Any]


def _load(models: Path, name: str, notes: list[str]) -> LoadedRun | None:
    folder = models / name
    if not folder.is_dir():
        notes.append(f"model `{name}` not found in `{models}`: its rows are skipped.")
        return None
    return load_run(folder)


def _run(
    rows: list[Row], episodes: int, seed: int
) -> tuple[dict[str, dict], dict[str, list[EpisodeMetrics]]]:
    table, eps = {}, {}
    for r in rows:
        table[r.label], eps[r.label] = evaluate_source(r.source, r.env, episodes, seed)
    return table, eps


# ---------------------------------------------------------------------- study 1
def study1(models: Path, out: Path, episodes: int, seed: int) -> list[str]:
    """Markdown lines of study 1; writes its figures into ``out``."""
    notes: list[str] = []
    learned = {
        "learned commander (PPO)": _load(models, "passage_commander", notes),
        "learned leaders (PPO, shared)": _load(models, "passage_leader", notes),
        "learned leaders (MAPPO)": _load(models, "passage_leaders_mappo", notes),
    }
    learned = {k: v for k, v in learned.items() if v is not None}
    base_env = (
        next(iter(learned.values())).config.env_kwargs()
        if learned
        else {"task": "passage", "dt": 0.1}
    )
    md = ["## Study 1: learned leader maneuvers on `passage`", ""]
    md += [f"_{n}_" for n in notes]
    all_eps: dict[str, dict[str, list[EpisodeMetrics]]] = {}
    for law in ("ff1", "ff3"):
        rows = [
            Row("scripted leaders (vi2 on plan)", "scripted", _env(base_env, "leader", law)),
            Row("scripted commander", "scripted", _env(base_env, "commander", law)),
        ]
        rows += [
            Row(label, run, {**run.config.env_kwargs(), "follower_law": law})
            for label, run in learned.items()
        ]
        table, eps = _run(rows, episodes, seed)
        all_eps[law] = eps
        md += [
            f"### Followers analytical {law}, {episodes} episodes (seeds {seed}.."
            f"{seed + episodes - 1})",
            "",
            to_markdown(table, STUDY1_COLUMNS),
            "",
        ]
        (out / f"study1_{law}.json").write_text(
            to_json(table, episodes=episodes, seed=seed, follower_law=law) + "\n"
        )
    if learned:
        curves = plots.learning_curves(
            {k: v.path.parent for k, v in learned.items()},
            out / "study1_learning_curves.png",
            "Study 1: learning curves (passage, PPO)",
        )
        md += [f"![learning curves]({curves.name})", ""]
        md += _wall_times(learned)
    geo_env = _geometry(_env(base_env, "commander", "ff1"), seed)
    traj = {k: v[0] for k, v in all_eps["ff1"].items()}
    fig = plots.passage_trajectories(
        traj,
        geo_env.task.geometry,
        geo_env.m,
        out / "study1_trajectories.png",
        f"Passage, seed {seed}, followers ff1 (blue: leaders, red dotted: followers)",
    )
    md += [f"![trajectories]({fig.name})", ""]
    return md


def _env(base: dict[str, Any], group: str, law: str) -> dict[str, Any]:
    from .config import GROUP_ENV

    return {**base, **GROUP_ENV[group], "follower_law": law}


def _geometry(env_kwargs: dict[str, Any], seed: int):
    from cplx_marl.envs import formation_maneuver_v0

    env = formation_maneuver_v0.parallel_env(**env_kwargs)
    env.reset(seed=seed)
    return env


def _wall_times(learned: dict[str, LoadedRun]) -> list[str]:
    """Timesteps and wall time per model; a resumed run adds its earlier legs'
    ``result*.json`` files (shipped next to it)."""
    lines = ["| model | timesteps | wall time | timesteps/s |", "|---|---:|---:|---:|"]
    for label, run in learned.items():
        legs = [json.loads(p.read_text()) for p in sorted(run.path.parent.glob("result*.json"))]
        if legs:
            steps = max(r["num_timesteps"] for r in legs)
            wall = sum(r["wall_time"] for r in legs)
            lines.append(f"| {label} | {steps} | {wall / 60:.1f} min | {steps / wall:.0f} |")
    return [*lines, ""] if len(lines) > 2 else []


# ---------------------------------------------------------------------- study 2
def study2(models: Path, out: Path, episodes: int, seed: int, sweep_episodes: int) -> list[str]:
    """Markdown lines of study 2; writes its figures into ``out``."""
    notes: list[str] = []
    run = _load(models, "track_follower", notes)
    env = (
        run.config.env_kwargs()
        if run
        else {"task": "track", "leaders": "scripted", "followers": "agents", "dt": 0.05}
    )
    md = ["## Study 2: learned vs analytical followers on `track` (scripted leaders)", ""]
    md += [f"_{n}_" for n in notes]
    exact = {**env, "leaders": "agents", "leader_action": "velocity", "followers": "analytical"}

    def rows(kw: dict[str, Any], with_exact: bool = True) -> list[Row]:
        out_rows = [Row("ff1 (per agent)", "ff1", kw), Row("ff3 (per agent, explicit)", "ff3", kw)]
        if with_exact:
            ex = {
                **exact,
                **{k: v for k, v in kw.items() if k in ("scenario", "observation_noise")},
            }
            out_rows += [
                Row("ff1 (core, exact step)", "scripted", {**ex, "follower_law": "ff1"}),
                Row("ff3 (core, implicit step)", "scripted", {**ex, "follower_law": "ff3"}),
            ]
        if run:
            out_rows.append(Row("learned (PPO, shared)", run, kw))
        return out_rows

    table, eps = _run(rows(env), episodes, seed)
    md += [
        f"### Nominal formation, {episodes} episodes (seeds {seed}..{seed + episodes - 1})",
        "",
        to_markdown(table, STUDY2_COLUMNS),
        "",
    ]
    (out / "study2.json").write_text(to_json(table, episodes=episodes, seed=seed) + "\n")
    fig = plots.tracking_error_over_time(
        eps, out / "study2_tracking_error.png", "Study 2: follower error on the same episodes"
    )
    md += [f"![tracking error]({fig.name})", ""]
    if run:
        curves = plots.learning_curves(
            {"learned followers": run.path.parent},
            out / "study2_learning_curve.png",
            "Study 2: learning curve (track, PPO)",
            metric="tracking_error_mean",
        )
        md += [f"![learning curve]({curves.name})", ""] + _wall_times({"learned followers": run})

    # observation noise: the core's followers read the true state, so only per-agent rows
    series: dict[str, list[float]] = {}
    noise_rows: dict[str, dict] = {}
    for sigma in NOISE_LEVELS:
        t, _ = _run(
            rows({**env, "observation_noise": sigma}, with_exact=False), sweep_episodes, seed
        )
        for label, r in t.items():
            series.setdefault(label, []).append(r["steady_state_error"])
            noise_rows[f"{label}, noise {sigma:g}"] = r
    fig = plots.sensitivity(
        NOISE_LEVELS,
        series,
        out / "study2_noise.png",
        "observation noise std",
        "steady-state |e_F|",
        "Study 2: sensitivity to observation noise",
    )
    md += [
        f"### Observation noise ({sweep_episodes} episodes per level)",
        "",
        to_markdown(noise_rows, ("steady_state_error", "tracking_error_mean", "collisions")),
        "",
        f"![noise]({fig.name})",
        "",
    ]

    unseen = Path(models) / "unseen_2d.toml"
    if unseen.is_file():
        t, _ = _run(rows({**env, "scenario": str(unseen)}), sweep_episodes, seed)
        md += [
            f"### Unseen formation `{unseen.name}` ({sweep_episodes} episodes)",
            "",
            to_markdown(t, STUDY2_COLUMNS),
            "",
        ]
        (out / "study2_unseen.json").write_text(to_json(t, episodes=sweep_episodes) + "\n")
    else:
        md += [f"_unseen formation `{unseen}` not found: sweep skipped._", ""]
    return md


# ---------------------------------------------------------------------- report
def main(
    models: str | Path = "models",
    out: str | Path = "out/compare",
    episodes: int = 30,
    seed: int = 0,
    sweep_episodes: int | None = None,
) -> Path:
    """Run both studies and write ``out/report.md`` (+ PNG and JSON files); returns its path."""
    import torch

    torch.set_num_threads(1)
    models, out = Path(models), Path(out)
    out.mkdir(parents=True, exist_ok=True)
    sweep = sweep_episodes or max(5, math.ceil(episodes / 3))
    t0 = time.time()
    md = [
        "# Learned vs analytical formation control: comparison report",
        "",
        f"Models from `{models}`; every row of a table runs the same seeds. "
        "Metrics: see `cplx_marl.training.evaluate` (|e_F| is the mean follower error of "
        "eq. eff1; collision steps count steps with any agent closer than the safety "
        "radius to another agent or a wall).",
        "",
    ]
    md += study1(models, out, episodes, seed)
    md += study2(models, out, episodes, seed, sweep)
    md += [
        f"_Generated in {time.time() - t0:.0f} s; columns: "
        + ", ".join(f"{v} = `{k}`" for k, v in COLUMNS.items())
        + "._",
        "",
    ]
    path = out / "report.md"
    path.write_text("\n".join(md))
    return path

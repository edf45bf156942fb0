r"""``cplx-marl compare``: the training studies on the shipped models, as a report folder.

Study 1 (learned leader maneuvers on ``passage``) is :mod:`cplx_marl.training.study1`; the
formations section of study 2 is :mod:`cplx_marl.training.study2_formations`.

Study 2 -- learned vs analytical followers on ``track`` with scripted leaders: the shared
follower policy (local observations only) against the per-agent laws ff1 and ff3 (explicit), and
the core's exact ff1 / implicit ff3 steps (analytical followers) as references;
tracking error over time, steady state, collisions; sweeps of observation noise and an
unseen formation (``models/unseen_2d.toml``).

Model folders (``--models``): those of study 1's rows, and ``track_follower`` (run folders as
written by ``cplx-marl train``; missing ones are skipped with a note).
"""

from __future__ import annotations

import math
import time
from pathlib import Path
from typing import Any

from . import plots
from .evaluate import COLUMNS, to_json, to_markdown
from .study1 import HELDOUT_SEED, study1, wall_times
from .study_rows import Row, load_model, run_rows

#: Observation-noise levels of the sensitivity sweep (std, scenario units).
NOISE_LEVELS = (0.0, 0.01, 0.03, 0.1)
#: Columns of the study 2 tables.
STUDY2_COLUMNS = (
    "return_mean",
    "collisions",
    "min_distance",
    "tracking_error_mean",
    "steady_state_error",
    "tracking_error_final",
    "time_to_goal",
)


# ---------------------------------------------------------------------- study 2
def study2(models: Path, out: Path, episodes: int, seed: int, sweep_episodes: int) -> list[str]:
    """Markdown lines of study 2; writes its figures into ``out``."""
    notes: list[str] = []
    run = load_model(models, "track_follower", notes)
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

    table, eps = run_rows(rows(env), episodes, seed)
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
        md += [f"![learning curve]({curves.name})", ""] + wall_times({"learned followers": run})

    # observation noise: the core's followers read the true state, so only per-agent rows
    series: dict[str, list[float]] = {}
    noise_rows: dict[str, dict] = {}
    for sigma in NOISE_LEVELS:
        t, _ = run_rows(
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
        t, _ = run_rows(rows({**env, "scenario": str(unseen)}), sweep_episodes, seed)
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
#: Study keys of :func:`main`.
STUDIES = ("1", "2", "formations", "sweep")


def main(
    models: str | Path = "models",
    out: str | Path = "out/compare",
    episodes: int = 30,
    seed: int = 0,
    sweep_episodes: int | None = None,
    study1_seed: int = HELDOUT_SEED,
    studies: tuple[str, ...] = ("1", "2"),
    overrides: dict[str, Any] | None = None,
) -> Path:
    """Run the studies and write ``out/report.md`` (+ PNG and JSON files); returns its path.

    Study 2 runs seeds ``seed ..``; study 1 the held-out seeds ``study1_seed ..`` (for the
    learned rows these were never seen in training; the scripted rows run them too, so every
    row of a table shares its episodes). ``studies`` selects ``"1"``, ``"2"`` and / or
    ``"formations"`` (:mod:`~cplx_marl.training.study2_formations`, ``episodes`` per
    formation, 10 at n = 50; ``overrides`` are env arguments for its every row) and
    ``"sweep"`` (its perturbation sweeps, ``sweep_episodes`` per level)."""
    bad = set(studies) - set(STUDIES)
    if bad or not studies:
        raise ValueError(f"studies: expected a non-empty subset of {STUDIES}, got {studies!r}")
    if episodes < 1:
        raise ValueError(f"episodes: must be >= 1, got {episodes}")
    if study1_seed < 0:
        raise ValueError(f"study1_seed: must be >= 0, got {study1_seed}")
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
    if "1" in studies:
        md += study1(models, out, episodes, study1_seed)
    if "2" in studies:
        md += study2(models, out, episodes, seed, sweep)
    if "formations" in studies:
        from . import study2_formations

        per = {label: episodes for label, _ in study2_formations.FORMATIONS}
        per["unseen n = 50"] = min(episodes, 10)
        md += study2_formations.section(models, out, per, seed, overrides)
    if "sweep" in studies:
        from . import study2_formations

        md += study2_formations.sweep_section(models, out, sweep, seed)
    md += [
        f"_Generated in {time.time() - t0:.0f} s; columns: "
        + ", ".join(f"{v} = `{k}`" for k, v in COLUMNS.items())
        + "._",
        "",
    ]
    path = out / "report.md"
    path.write_text("\n".join(md))
    return path

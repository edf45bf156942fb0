r"""Study 1 of ``cplx-marl compare``: learned leader maneuvers on ``passage``.

Followers are analytical (ff1 and ff3); every row runs the same held-out episode seeds
(:data:`HELDOUT_SEED` ..): the scripted leaders (eq. vi2 on the keyframed plan), the scripted
commander and the learned rows of :data:`STUDY1_ROWS` (commanders, IPPO leaders on v0 and on
v1 observations, MAPPO leaders, MAPPO leaders with learned followers). A learned row with a
seed group in ``models/seeds.toml`` (:mod:`cplx_marl.training.seed_groups`) also gets mean ±
std across its training seeds; every learned row gets the time its learning curve first
reached 90 / 95 % success and a learning-curve figure per row family (mean line, min-max band
over seeds); the first failing held-out episode of :data:`FAILURE_ROW` is drawn with its
collision point; a 3-D section runs the scripted rows (and the 3-D MAPPO leaders when
shipped, with their training seeds) on ``paper_3d``.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np

from cplx_marl.errors import FormationError

from . import plots, seed_groups
from .evaluate import EpisodeMetrics, evaluate_source, make_env, to_json, to_markdown
from .goal_offset import offset_table, steering_table
from .policies import LoadedRun, load_run
from .study_rows import Row, load_model, run_rows

#: Study 1's learned rows: (label, model folder, learning-curve family). A missing folder
#: is skipped with a note; training seeds of a row come from ``models/seeds.toml``
#: (:mod:`cplx_marl.training.seed_groups`).
STUDY1_ROWS = (
    ("learned commander (PPO)", "passage_commander", "commander"),
    ("fast commander (PPO)", "passage_commander_fast", "commander"),
    ("IPPO leaders, v0 obs (PPO, shared)", "passage_leader", "leaders"),
    ("IPPO leaders, v1 obs + team reward (PPO, shared)", "passage_leader_v1", "leaders"),
    ("MAPPO leaders", "passage_leaders_mappo", "leaders"),
    (
        "MAPPO leaders, round 7 (two stages, clearance terms)",
        "passage_leaders_mappo_round7",
        "leaders",
    ),
    ("MAPPO leaders, round 4 (after-gap clearance)", "passage_leaders_mappo_round4", "leaders"),
    ("MAPPO leaders, entropy 0.01", "passage_leaders_mappo_ent01", "leaders"),
    ("MAPPO leaders, entropy 0.01, fused Adam", "passage_leaders_mappo_fast", "leaders"),
    ("MAPPO leaders, round 8 (wall term from the start)", "passage_leaders_mappo_wall", "leaders"),
    ("MAPPO leaders, round 10 (kickstarted)", "passage_leaders_mappo_kickstart", "leaders"),
    ("MAPPO leaders + learned followers", "passage_leaders_mappo_joint", "leaders"),
)
#: The 3-D rows (``paper_3d``; the window height comes from the model's env).
STUDY1_3D_ROWS = (("MAPPO leaders (3-D)", "passage_leaders_mappo_3d"),)
#: First episode seed of study 1: held out from training, whose evaluations use seeds
#: 100000.. (``TrainConfig.eval_seed``) and whose episodes draw from the training seed.
HELDOUT_SEED = 1000
#: The row whose first failing held-out episode is drawn (followers ff3): the shipped MAPPO
#: model's stage 1 and round-6 stage 2, whose failures (a wall clipped at the gap's mouth)
#: are the ones the shipped model's clearance stage removes.
FAILURE_ROW = "passage_leaders_mappo_fast"
#: Env arguments that the learning group sets (left out where a report lists a run's env).
GROUP_KEYS = ("leaders", "followers", "leader_action")
#: Success thresholds of the time-to-success table.
SUCCESS_THRESHOLDS = (0.90, 0.95)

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


def _try_load(models: Path, name: str, notes: list[str]) -> LoadedRun | None:
    """Like :func:`~cplx_marl.training.study_rows.load_model`, but a folder that does not
    load (another trainer's layout, a half-written run) is a note too: one optional row
    must not stop the report."""
    try:
        return load_model(models, name, notes)
    except Exception as exc:  # noqa: BLE001 -- reported in the notes, the row is skipped
        notes.append(f"model `{name}` did not load ({type(exc).__name__}: {exc}): skipped.")
        return None


def _learned_env(run: LoadedRun, law: str) -> dict[str, Any]:
    """The run's env under follower law ``law``; a run whose followers are agents (learned
    followers) keeps its own followers, so it is the same row under both laws."""
    kw = run.config.env_kwargs()
    return kw if kw.get("followers") == "agents" else {**kw, "follower_law": law}


def study1(models: Path, out: Path, episodes: int, seed: int) -> list[str]:
    """Markdown lines of study 1 on episode seeds ``seed .. seed + episodes - 1`` (every row,
    scripted ones included); writes its figures and JSON tables into ``out``."""
    notes: list[str] = []
    learned: dict[str, LoadedRun] = {}
    folders: dict[str, str] = {}
    family: dict[str, str] = {}
    for label, name, fam in STUDY1_ROWS:
        run = _try_load(models, name, notes)
        if run is not None:
            learned[label], folders[label], family[label] = run, name, fam
    groups = seed_groups.load_manifest(models)
    base_env = (
        next(iter(learned.values())).config.env_kwargs()
        if learned
        else {"task": "passage", "dt": 0.1}
    )
    md = ["## Study 1: learned leader maneuvers on `passage`", ""]
    md += [*(f"_{n}_" for n in notes), ""]
    all_eps: dict[str, dict[str, list[EpisodeMetrics]]] = {}
    tables: dict[str, dict[str, dict]] = {}
    envs_of: dict[str, dict[str, dict[str, Any]]] = {}  # each law's row envs (goal offsets)
    for law in ("ff1", "ff3"):
        rows = [
            Row("scripted leaders (vi2 on plan)", "scripted", _env(base_env, "leader", law)),
            Row("scripted commander", "scripted", _env(base_env, "commander", law)),
        ]
        rows += [Row(label, run, _learned_env(run, law)) for label, run in learned.items()]
        failed: list[str] = []
        table, eps = run_rows(rows, episodes, seed, failed)
        tables[law], all_eps[law], envs_of[law] = table, eps, {r.label: r.env for r in rows}
        md += [
            f"### Followers analytical {law}, {episodes} episodes (seeds {seed}.."
            f"{seed + episodes - 1}), shipped models",
            "",
            to_markdown(table, STUDY1_COLUMNS),
            "",
            *(f"_{n}_\n" for n in failed),
        ]
        (out / f"study1_{law}.json").write_text(
            to_json(table, episodes=episodes, seed=seed, follower_law=law) + "\n"
        )
    runs_of = {
        label: list(groups[folders[label]].runs) if folders[label] in groups else [run.path.parent]
        for label, run in learned.items()
    }
    md += _seed_section(learned, folders, groups, tables, episodes, seed)
    md += _time_to_success(runs_of)
    for fam in dict.fromkeys(family.values()):
        md += _curve_figure(
            {k: runs_of[k] for k in learned if family[k] == fam},
            out / f"study1_curves_{fam}.png",
            f"Study 1, {fam} rows",
            f"learning curves, {fam}",
        )
    md += wall_times(learned)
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
    md += ["Followers ff3.", "", *offset_table(all_eps["ff3"], envs_of["ff3"])]
    md += _failure(learned, all_eps["ff3"], out)
    md += study1_3d(models, out, episodes, seed, base_env, groups)
    return md


def _curve_figure(runs_of: dict[str, list[Path]], path: Path, what: str, alt: str) -> list[str]:
    """The learning-curve figure of some rows (``runs_of``: each row's training-seed run
    folders) at ``path``, as Markdown lines; none when no run has an ``eval.csv``."""
    curves = {
        k: [c for c in map(seed_groups.read_curve, v) if c is not None] for k, v in runs_of.items()
    }
    curves = {k: v for k, v in curves.items() if v}
    if not curves:
        return []
    title = (
        f"{what}: success on the training-eval seeds "
        "(line: mean over training seeds, band: min-max)"
    )
    fig = plots.seed_learning_curves(curves, path, title)
    return [f"![{alt}]({fig.name})", ""]


def _seed_section(learned, folders, groups, tables, episodes, seed, where="") -> list[str]:
    """Mean ± std over training seeds of each learned row with a seed group (held-out
    evaluation of the manifest; the shipped seed reuses the live row when its episodes
    match); ``where`` is added to the headings (the 3-D section's)."""
    if not groups:
        return [f"_no `{seed_groups.MANIFEST}` in the models folder: no seed groups._", ""]
    md: list[str] = []
    for law in ("ff1", "ff3"):
        lines = [
            "| policy | training seeds | shipped | success | episodes w/ collision | "
            "return | time to goal (s) |",
            "|---|---|---|---:|---:|---:|---:|",
        ]
        notes: list[str] = []
        held = None
        for label, run in learned.items():
            g = groups.get(folders[label])
            if g is None or label not in tables[law]:
                continue
            # recipe differences once per seed, under the first law that has the row (3-D: ff3)
            note_law = next(k for k in ("ff1", "ff3") if label in tables[k])
            held = (g.episodes, g.seed)
            per_seed, seeds = [], []
            for folder in g.runs:
                # the shipped seed is always evaluated live (a JSON beside it could be stale
                # after the model is replaced); the others from their committed JSON
                shipped_seed = folder.resolve() == run.path.parent.resolve()
                row = None if shipped_seed else seed_groups.heldout_json(folder, law, *held)
                if shipped_seed and (episodes, seed) == held:
                    row = tables[law][label]  # the live table row is this very evaluation
                elif row is None and (folder / "best_model.zip").is_file():
                    row, _ = evaluate_source(
                        load_run(folder), _learned_env(run, law), g.episodes, g.seed
                    )
                    if not shipped_seed:
                        notes.append(f"{label}: `{folder}` has no held-out JSON, evaluated live.")
                elif row is None:
                    notes.append(
                        f"{label}: `{folder}` has no `heldout_{law}.json` and no model: left out."
                    )
                    continue
                per_seed.append(row)
                seeds.append(seed_groups.training_seed(folder))
                diff = seed_groups.config_differences(run.path.parent, folder)
                if diff and law == note_law:
                    notes.append(
                        f"{label}: `{folder.name}` differs from the shipped run in "
                        + "; ".join(diff)
                        + "."
                    )
            if not per_seed:
                continue
            cells = []
            for key, pct in (
                ("success_rate", True),
                ("collision_episodes", True),
                ("return_mean", False),
                ("time_to_goal", False),
            ):
                cells.append(
                    seed_groups.fmt_pm(
                        *seed_groups.mean_std([r[key] for r in per_seed]), percent=pct
                    )
                )
            shipped = seed_groups.training_seed(run.path.parent)
            seed_list = ", ".join("?" if s is None else str(s) for s in seeds)
            lines.append(
                f"| {label} | {seed_list} (n = {len(per_seed)}) | seed {shipped} | "
                + " | ".join(cells)
                + " |"
            )
        if len(lines) > 2 and held is not None:
            md += [
                f"### Across training seeds{where}, followers {law}: mean ± std (sample) of "
                f"{held[0]} held-out episodes per seed (seeds {held[1]}..{held[1] + held[0] - 1})",
                "",
                *lines,
                "",
                *[f"_{n}_\n" for n in notes],
            ]
    return md


def _time_to_success(runs_of: dict[str, list[Path]]) -> list[str]:
    """First evaluation on each run's learning curve (``eval.csv``: fixed training-eval
    seeds) at >= 90 % and >= 95 % success, mean ± std over the row's training seeds."""
    lines = [
        "### Time to success (learning curves on the training-eval seeds)",
        "",
        "First evaluation of `eval.csv` at which success reached the threshold; timesteps and"
        " wall time (cumulative over resumed legs), mean ± std over the seeds that got there.",
        "",
        "| policy | seeds | best eval success | 90 %: timesteps | 90 %: wall time | "
        "95 %: timesteps | 95 %: wall time |",
        "|---|---:|---:|---:|---:|---:|---:|",
    ]
    for label, folders in runs_of.items():
        curves = [c for c in map(seed_groups.read_curve, folders) if c is not None]
        if not curves:
            continue
        best = seed_groups.mean_std([float(np.nanmax(c.success)) for c in curves])
        cells = [seed_groups.fmt_pm(*best, percent=True)]
        for thr in SUCCESS_THRESHOLDS:
            cells += seed_groups.fmt_reach([seed_groups.first_reach(c, thr) for c in curves])
        lines.append(f"| {label} | {len(curves)} | " + " | ".join(cells) + " |")
    return [*lines, ""]


def _failure(learned: dict[str, LoadedRun], eps: dict[str, list[EpisodeMetrics]], out: Path):
    """Trajectories of the first failing held-out episode of :data:`FAILURE_ROW`."""
    label = next(lab for lab, name, _ in STUDY1_ROWS if name == FAILURE_ROW)
    if label not in learned:
        return [f"_failure figure: `{FAILURE_ROW}` not found, skipped._", ""]
    failed = next((e for e in eps.get(label, []) if not e.success), None)
    if failed is None:
        return [f"_failure figure: every episode of {label} succeeded._", ""]
    env = _geometry(_learned_env(learned[label], "ff3"), failed.seed)
    what = describe_failure(failed, env.task.geometry, env.safety_radius, env.m, env.dt)
    caption = f"{label}, followers ff3, held-out seed {failed.seed}: {what['text']}"
    fig = plots.failure_trajectory(
        failed, env.task.geometry, env.m, what, out / "study1_failure.png", caption
    )
    return [f"![failure]({fig.name})", "", f"_Failure figure: {caption}._", ""]


def describe_failure(ep: EpisodeMetrics, geometry, safety_radius: float, m: int, dt: float):
    """What ended a failed passage episode: the first step with two agents closer than
    ``safety_radius`` or an agent within ``safety_radius / 2`` of a wall (the env's
    collision rule), else no collision (time limit or goal missed). Returns ``{"text",
    "t", "point" (or None), "agents"}``."""
    from cplx_marl.envs.tasks import pairwise_distances

    def name(i: int) -> str:
        return f"agent {i} ({'leader' if i < m else 'follower'})"

    x = ep.positions
    wall_end = geometry.wall_x + geometry.wall_thickness

    def where(k: int) -> str:
        c = x[k].mean(axis=0)
        part = (
            "before the walls"
            if c[0] < geometry.wall_x
            else ("in the gap" if c[0] <= wall_end else "past the walls")
        )
        gap = float(np.linalg.norm(c[:2] - geometry.goal[:2]))
        return (
            f"; the centroid was {part} (x = {c[0]:.1f}; walls at x = {geometry.wall_x:.1f}.."
            f"{wall_end:.1f}), {gap:.1f} from the goal centre (x = {geometry.goal[0]:.1f}, "
            f"radius {geometry.goal_radius:.3g}), which it never reached"
        )

    for k in range(1, len(x)):
        d = pairwise_distances(x[k])
        i, j = np.unravel_index(int(np.argmin(d)), d.shape)
        if d[i, j] < safety_radius:
            return {
                "t": k * dt,
                "point": 0.5 * (x[k, i] + x[k, j]),
                "agents": (int(i), int(j)),
                "text": f"{name(i)} and {name(j)} closer than the safety radius "
                f"({d[i, j]:.3f} < {safety_radius:.3g}) at t = {k * dt:.1f} s" + where(k),
            }
        w = geometry.obstacle_distance(x[k])
        a = int(np.argmin(w))
        if w[a] < 0.5 * safety_radius:
            return {
                "t": k * dt,
                "point": x[k, a],
                "agents": (a,),
                "text": f"{name(a)} hit a wall ({w[a]:.3f} < {0.5 * safety_radius:.3g} from it) "
                f"at t = {k * dt:.1f} s" + where(k),
            }
    k = len(x) - 1
    return {
        "t": k * dt,
        "point": None,
        "agents": (),
        "text": f"no collision; the episode ended (time limit) at t = {k * dt:.1f} s" + where(k),
    }


def study1_3d(
    models: Path,
    out: Path,
    episodes: int,
    seed: int,
    base_env: dict[str, Any],
    groups: dict[str, seed_groups.SeedGroup] | None = None,
) -> list[str]:
    """The 3-D passage (``paper_3d``, the 3-D model's env when it is shipped): scripted rows
    and the 3-D MAPPO leaders, followers ff3; a 3-D row with a seed group gets its seed
    table and learning-curve figure as the 2-D rows do (``groups``: the models folder's
    manifest, read here when not given)."""
    notes: list[str] = []
    md = ["### Study 1 in 3-D (`paper_3d`)", ""]
    learned, folders = {}, {}
    for label, name in STUDY1_3D_ROWS:
        run = _try_load(models, name, notes)
        if run is not None:
            learned[label], folders[label] = run, name
    if learned:
        env3 = next(iter(learned.values())).config.env_kwargs()
    else:
        # the window (an opening bounded in z too) where the env has it, else the 2-D walls
        # extruded along z
        env3 = {**base_env, "scenario": "paper_3d", "window_height": "auto"}
        try:
            make_env(_env(env3, "leader", "ff3")).close()
            notes.append("no 3-D model: scripted rows only, through the window.")
        except FormationError as exc:
            if "window_height" not in str(exc):
                raise
            env3.pop("window_height")
            notes.append(
                "no 3-D model, and this env has no `window_height`: scripted rows only, on "
                "`paper_3d` with the 2-D walls extruded along z."
            )
    rows = [
        Row("scripted leaders (vi2 on plan)", "scripted", _env(env3, "leader", "ff3")),
        Row("scripted commander", "scripted", _env(env3, "commander", "ff3")),
    ]  # _env drops the v1 arguments of a v1 model's env: the scripted rows run on v0
    rows += [Row(label, run, _learned_env(run, "ff3")) for label, run in learned.items()]
    try:
        table, eps = run_rows(rows, episodes, seed, notes)
    except FormationError as exc:
        return [*md, f"_3-D section skipped: {exc}_", ""]
    (out / "study1_3d_ff3.json").write_text(
        to_json(table, episodes=episodes, seed=seed, follower_law="ff3") + "\n"
    )
    md += [
        *[f"_{n}_" for n in notes],
        "",
        f"Followers ff3, {episodes} episodes (seeds {seed}..{seed + episodes - 1}); env: "
        + ", ".join(f"`{k}={v}`" for k, v in env3.items() if k not in GROUP_KEYS),
        "",
        to_markdown(table, STUDY1_COLUMNS),
        "",
        *offset_table(eps, {r.label: r.env for r in rows}),
        # the 3-D model's far goals fail on one side: the signed bins and the steering show it
        *offset_table(eps, {r.label: r.env for r in rows}, signed=True),
        *steering_table(eps, {r.label: r.env for r in rows}),
    ]
    groups = seed_groups.load_manifest(models) if groups is None else groups
    grouped = {k: v for k, v in learned.items() if folders[k] in groups}
    if grouped:  # the 3-D rows' training seeds: the same table and curves as in 2-D
        md += _seed_section(
            grouped, folders, groups, {"ff1": {}, "ff3": table}, episodes, seed, " (3-D)"
        )
        md += _curve_figure(
            {k: list(groups[folders[k]].runs) for k in grouped},
            out / "study1_curves_leaders_3d.png",
            "Study 1 in 3-D",
            "learning curves, 3-D",
        )
    return md


def _env(base: dict[str, Any], group: str, law: str) -> dict[str, Any]:
    """A scripted row's env: ``base`` without v1 arguments (the scripted rows run on
    ``formation_maneuver_v0``), the group's modes, follower law ``law``."""
    from cplx_marl.envs.cooperation import split_v1_kwargs

    from .config import GROUP_ENV

    return {**split_v1_kwargs(base)[0], **GROUP_ENV[group], "follower_law": law}


def _geometry(env_kwargs: dict[str, Any], seed: int):
    """The env (v0 or v1, as the arguments say) reset at ``seed``: its geometry, m, dt."""
    tap = make_env(env_kwargs)
    tap.reset(seed=seed)
    return tap.unwrapped


def wall_times(learned: dict[str, LoadedRun]) -> list[str]:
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

r"""Study 2 across formations: follower policies on formations they never saw, against eq. (ff1).

One learned follower law is meant to serve every formation (every follower has two
neighbours, whatever n). This section of ``cplx-marl compare`` evaluates each learned row of
the seed manifest's ``[followers]`` table on ``paper_2d`` and on the unseen random formations
``models/unseen_random_n{6,12,20,50}.toml`` (drawn by the sampler from a seed outside the
training chain), beside the per-agent analytical laws ``ff1`` and ``ff3-bl`` (eq. ff3 with a
boundary layer) and the core's exact ff1 and implicit ff3 steps (references that read the
true state), all on the same episode seeds and the same env:

* the learned run's own env arguments (general observation layout, ``dt``, ``max_readers``)
  with ``scenario`` set to the formation;
* ``max_follower_speed = follower_speed_per_size * R`` of that formation (R its nominal size),
  the action scale every draw had in training;
* optional ``overrides`` (a perturbation level, e.g. ``{"delay_steps": 2}``) for every row.

Every training seed of a row is evaluated live (the models are small), and a cell is the mean
± sample std across seeds of the per-seed episode means, with the per-seed values beside it.
The "x ff1" column is the learned steady-state e_F over ff1's on the same episodes.

Rows trained at another step than the first row (``dt`` of their env) are compared at their
own step: the baselines are evaluated once more at each such ``dt``, labelled with it
("ff1 (per agent) at dt = 0.01"), and such a row's "x ff1" is over the ff1 of its step.

Manifest (``models/seeds.toml``)::

    [followers.track_follower_general]   # the shipped folder, its label and its seeds
    label = "learned gains on eq. ff1's terms, from zero"
    runs = ["track_follower_general", "track_follower_general/seeds/seed1", ...]
    studies = ["formations", "sweep"]    # optional: the sections the row appears in
"""

from __future__ import annotations

import functools
import json
import tomllib
from collections.abc import Sequence
from dataclasses import dataclass, fields
from pathlib import Path
from typing import Any

from cplx_marl.envs.config import FormationManeuverConfig
from cplx_marl.envs.follower_general import nominal_size
from cplx_marl.scenario import load_scenario

from .evaluate import evaluate_source, per_size_speed
from .policies import load_run
from .seed_groups import MANIFEST, SeedManifestError, fmt_pm, mean_std

#: ``(label, scenario)`` of the formations, unseen ones as files in the models folder.
FORMATIONS = (
    ("paper_2d", "paper_2d"),
    ("unseen n = 6", "unseen_random_n6.toml"),
    ("unseen n = 12", "unseen_random_n12.toml"),
    ("unseen n = 20", "unseen_random_n20.toml"),
    ("unseen n = 50", "unseen_random_n50.toml"),
)
#: Env arguments of a training run that are a perturbation level, not the formation's set-up:
#: left out of the evaluation env (each cell sets its own level).
PERTURBATION_ARGS = (
    "observation_noise",
    "delay_steps",
    "message_dropout",
    "max_accel",
    "dynamics",
    "velocity_gain",
    "failures",
    "failure_window",
    "repair",
)
#: The perturbation sweeps on one unseen formation: (argument, levels); None = off. The
#: double integrator is swept over its velocity-loop gain k_v (``velocity_gain``, with
#: ``dynamics="double_integrator"``, :data:`SWEEP_WITH`): at dt = 0.05 the default k_v = 20
#: gives k_v dt = 1, which reaches the commanded velocity in one step (the single integrator).
SWEEPS = (
    ("delay_steps", (0, 2, 5)),
    ("message_dropout", (0.0, 0.3, 0.6)),
    ("max_accel", (None, 20.0, 5.0)),
    ("velocity_gain", (None, 10.0, 5.0)),
)
#: Arguments set with a sweep's every level but "off".
SWEEP_WITH = {"velocity_gain": {"dynamics": "double_integrator"}}
#: The formation of the sweeps.
SWEEP_FORMATION = ("unseen n = 12", "unseen_random_n12.toml")
#: The analytical per-agent rows.
BASELINE_ROWS = (("ff1 (per agent)", "ff1"), ("ff3 + boundary layer (per agent)", "ff3-bl"))
#: The sweeps add ff1 with the known packet delay compensated (``ff1-dc``: eq. ff1 itself
#: at delay 0), the law a control engineer would deploy when the delay is known.
#: ``ff1-age`` predicts each neighbour over its held packet's age, read from the
#: ``link_age`` block (env argument added to its row: ``(label, name, env arguments)``).
SWEEP_BASELINE_ROWS = (
    *BASELINE_ROWS,
    ("ff1 + delay compensation (per agent)", "ff1-dc"),
    ("ff1 + packet-age compensation (per agent)", "ff1-age", {"link_age": True}),
)
#: The core's exact follower steps (references: they read the true state), ``(label, law)``.
EXACT_ROWS = (("ff1 (core, exact step)", "ff1"), ("ff3 (core, implicit step)", "ff3"))


def exact_env(kw: dict[str, Any], law: str) -> dict[str, Any]:
    """The env of a core row: the formation, dt and leaders of ``kw``, analytical followers
    under ``law`` (their scripted leaders are the leader agents' eq. vi2 baseline)."""
    keep = {k: kw[k] for k in ("task", "scenario", "dt", "max_cycles") if k in kw}
    return {
        **keep,
        "leaders": "agents",
        "leader_action": "velocity",
        "followers": "analytical",
        "follower_law": law,
    }


@dataclass(frozen=True)
class FollowerRow:
    """One learned follower row: its label and the run folders of its training seeds."""

    shipped: str
    label: str
    runs: tuple[Path, ...]


#: The sections a ``[followers.*]`` row can appear in (its ``studies``, default both).
SECTIONS = ("formations", "sweep")


def load_rows(models: Path, section: str | None = None) -> list[FollowerRow]:
    """The ``[followers.*]`` rows of ``models/seeds.toml`` (none without the table); with
    ``section``, only the rows whose ``studies`` (default :data:`SECTIONS`) name it."""
    path = models / MANIFEST
    if not path.is_file():
        return []
    data = tomllib.loads(path.read_text())
    rows = []
    for name, spec in data.get("followers", {}).items():
        keys = {"label", "runs", "studies"}
        if isinstance(spec, dict) and set(spec) - keys:
            extra = sorted(set(spec) - keys)
            raise SeedManifestError(
                f"{path}: [followers.{name}] takes label, runs and studies, got {extra}"
            )
        runs = spec.get("runs") if isinstance(spec, dict) else None
        if not runs or not all(isinstance(r, str) for r in runs):
            raise SeedManifestError(f"{path}: [followers.{name}] needs runs = [folder, ...]")
        studies = spec.get("studies", list(SECTIONS))
        if not isinstance(studies, list) or not studies or set(studies) - set(SECTIONS):
            raise SeedManifestError(
                f"{path}: [followers.{name}] studies must be a non-empty subset of "
                f"{list(SECTIONS)}, got {studies!r}"
            )
        folders = tuple(models / r for r in runs)
        for f in folders:
            if not (f / "config.json").is_file():
                raise SeedManifestError(f"{path}: [followers.{name}]: {f} is not a run folder")
        if section is None or section in studies:
            rows.append(FollowerRow(name, str(spec.get("label", name)), folders))
    return rows


def formation_env(base: dict[str, Any], scenario: str, models: Path) -> dict[str, Any]:
    """``base`` (a learned run's env) on ``scenario`` with the training action scale and
    without the run's perturbation levels (:data:`PERTURBATION_ARGS`)."""
    sps = per_size_speed(base)
    path = scenario if scenario.startswith("paper") else str(models / scenario)
    kw = {k: v for k, v in base.items() if k not in PERTURBATION_ARGS}
    kw["scenario"] = path
    if sps is not None:
        kw["max_follower_speed"] = float(sps) * nominal_size(load_scenario(path).formation)
    return kw


def evaluate_rows(
    models: Path,
    rows: Sequence[FollowerRow],
    episodes: dict[str, int],
    seed: int,
    overrides: dict[str, Any] | None = None,
    formations: Sequence[tuple[str, str]] = FORMATIONS,
    with_exact: bool = True,
    baselines: Sequence[tuple] = BASELINE_ROWS,
) -> dict[str, dict[str, Any]]:
    """``{formation: {"episodes": n, "rows": {row label: {"seeds": [per-seed summary]}}}}``
    (module docstring); ``episodes`` per formation label (default 20). ``with_exact`` adds
    the core's exact steps (:data:`EXACT_ROWS`; not with ``overrides``, which perturb the
    follower agents' links and actuators)."""
    if not rows:
        return {}
    steps = step_groups(rows)
    suffix_of = {row.label: steps[_step(row)][0] for row in rows}
    out: dict[str, dict[str, Any]] = {}
    for label, scenario in formations:
        n_ep = episodes.get(label, 20)
        cell: dict[str, Any] = {}
        for suffix, base in steps.values():
            kw_dt = {**formation_env(base, scenario, models), **(overrides or {})}
            ref = {"ff1_row": "ff1 (per agent)" + suffix}
            for name, src, *extra in baselines:  # a row's own env arguments: (label, src, kw)
                kw_b = {**kw_dt, **(extra[0] if extra else {})}
                res = evaluate_source(src, kw_b, n_ep, seed)[0]
                cell[name + suffix] = {"seeds": [res], **ref}
            if with_exact and not overrides:
                for name, law in EXACT_ROWS:
                    ex = exact_env(kw_dt, law)
                    res = evaluate_source("scripted", ex, n_ep, seed)[0]
                    cell[name + suffix] = {"seeds": [res], **ref}
        for row in rows:
            per = []
            for folder in row.runs:
                run = load_run(folder)
                kw_run = {**formation_env(run.config.env_kwargs(), scenario, models)}
                kw_run.update(overrides or {})
                per.append(evaluate_source(run, kw_run, n_ep, seed)[0])
            cell[row.label] = {"seeds": per, "ff1_row": "ff1 (per agent)" + suffix_of[row.label]}
        out[label] = {"episodes": n_ep, "rows": cell}
    return out


@functools.lru_cache(maxsize=64)
def _run_env(path: str) -> dict[str, Any]:
    """The env arguments of the run at ``path`` (its config read once per path)."""
    return load_run(path).config.env_kwargs()


def _step(row: FollowerRow) -> Any:
    """The ``dt`` of a row's env (its first run's; None: the scenario's own step)."""
    return _run_env(str(row.runs[0])).get("dt")


def step_groups(rows: Sequence[FollowerRow]) -> dict[Any, tuple[str, dict[str, Any]]]:
    """``{dt: (label suffix, env)}`` of the rows' steps in row order: the first row's step
    has no suffix, every other one ``" at dt = X"`` (module docstring); ``env`` is the first
    such row's, on which the baselines of that step run."""
    out: dict[Any, tuple[str, dict[str, Any]]] = {}
    for row in rows:
        env = dict(_run_env(str(row.runs[0])))  # a copy: the cached one stays as read
        dt = env.get("dt")
        if dt not in out:
            suffix = "" if not out else f" at dt = {'its scenario' if dt is None else dt}"
            out[dt] = (suffix, env)
    return out


def markdown(results: dict[str, dict[str, Any]], seed: int) -> list[str]:
    """The table: steady-state e_F and episodes with a collision, per formation and row."""
    md = [
        "| formation | policy | steady-state e_F, mean ± std over seeds (per seed) | x ff1 "
        "| episodes with a collision (per seed) | mean e_F |",
        "|---|---|---|---:|---|---:|",
    ]
    for label, res in results.items():
        for name, cell in res["rows"].items():
            ref = res["rows"][cell.get("ff1_row", "ff1 (per agent)")]
            ff1 = ref["seeds"][0]["steady_state_error"]
            ss = [s["steady_state_error"] for s in cell["seeds"]]
            col = [s["collision_episodes"] for s in cell["seeds"]]
            me = [s["tracking_error_mean"] for s in cell["seeds"]]
            m, sd, n = mean_std(ss)
            per = ", ".join(f"{v:.3g}" for v in ss)
            pm = fmt_pm(m, sd, n) + (f" ({per})" if n > 1 else "")
            cols = ", ".join(f"{100 * v:.0f} %" for v in col)
            md.append(
                f"| {label} ({res['episodes']} ep.) | {name} | {pm} | {m / ff1:.3g} | {cols} "
                f"| {mean_std(me)[0]:.3g} |"
            )
    return md + ["", f"_Episode seeds {seed}.. in every cell._", ""]


def sweep(
    models: Path,
    rows: Sequence[FollowerRow],
    episodes: int,
    seed: int,
    sweeps: Sequence[tuple[str, Sequence[Any]]] = SWEEPS,
    formation: tuple[str, str] = SWEEP_FORMATION,
) -> dict[str, dict[str, Any]]:
    """``{argument: {level: {row label: {"seeds": [...]}}}}``: every row at every level of
    every perturbation, on one unseen formation (levels as strings, ``"off"`` for None)."""
    defaults = {f.name: f.default for f in fields(FormationManeuverConfig)}
    # The env's default level of an argument is the unperturbed env (bit for bit), the same
    # cell in every sweep: it is evaluated once and shared.
    cells: dict[tuple, dict[str, Any]] = {}
    out: dict[str, dict[str, Any]] = {}
    for arg, levels in sweeps:
        out[arg] = {}
        for level in levels:
            off = level is None or level == defaults.get(arg)
            over = {} if off else {**SWEEP_WITH.get(arg, {}), arg: level}
            key = tuple(sorted(over.items()))
            if key not in cells:
                res = evaluate_rows(
                    models, rows, {formation[0]: episodes}, seed, over, [formation],
                    with_exact=False, baselines=SWEEP_BASELINE_ROWS,
                )  # fmt: skip
                cells[key] = res[formation[0]]["rows"]
            out[arg]["off" if level is None else str(level)] = cells[key]
    return out


def _with_text(arg: str) -> str:
    """`` with dynamics=...`` for a sweep with :data:`SWEEP_WITH` arguments."""
    extra = SWEEP_WITH.get(arg, {})
    return "".join(f" with `{k}={v}`" for k, v in extra.items())


def sweep_markdown(results: dict[str, dict[str, Any]], episodes: int, seed: int) -> list[str]:
    """One table per perturbation: mean and steady-state e_F and collision episodes."""
    md: list[str] = []
    for arg, levels in results.items():
        names = list(next(iter(levels.values())))
        md += [
            f"`{arg}`{_with_text(arg)} ({SWEEP_FORMATION[0]}, {episodes} episodes per cell, "
            f"seeds {seed}..; "
            "mean e_F / steady-state e_F / episodes with a collision, mean over training seeds):",
            "",
            "| level | " + " | ".join(names) + " |",
            "|---|" + "---|" * len(names),
        ]
        for level, cell in levels.items():
            parts = []
            for name in names:
                me = _mean_of(cell[name], "tracking_error_mean")
                ss = _mean_of(cell[name], "steady_state_error")
                col = _mean_of(cell[name], "collision_episodes")
                parts.append(f"{me:.3g} / {ss:.3g} / {100 * col:.0f} %")
            md.append(f"| {level} | " + " | ".join(parts) + " |")
        md.append("")
    return md


#: x-axis labels of sweeps whose level is not plotted as is.
_SWEEP_XLABEL = {
    "max_accel": "1 / max_accel (0 = unlimited)",
    "velocity_gain": "1 / k_v of the double integrator (0 = single integrator)",
}


def _sweep_x(arg: str, level: str) -> float:
    """The plotted x of a sweep level: ``max_accel`` and ``velocity_gain`` as their inverse
    (off = unlimited = single integrator = 0)."""
    if level == "off":
        return 0.0
    return 1.0 / float(level) if arg in _SWEEP_XLABEL else float(level)


def _mean_of(cell: dict[str, Any], key: str) -> float:
    """The mean over a row's training seeds of one per-seed summary value."""
    return mean_std([s[key] for s in cell["seeds"]])[0]


def sweep_figures(results: dict[str, dict[str, Any]], out: Path) -> list[Path]:
    """Mean e_F against the level, one figure per numeric perturbation."""
    from .plots import sensitivity

    paths = []
    for arg, levels in results.items():
        keys = list(levels)
        try:
            xs = [_sweep_x(arg, k) for k in keys]
        except ValueError:
            continue  # a categorical argument (dynamics): the table says it
        names = list(levels[keys[0]])
        series = {n: [_mean_of(levels[k][n], "tracking_error_mean") for k in keys] for n in names}
        paths.append(
            sensitivity(
                xs,
                series,
                out / f"study2_sweep_{arg}.png",
                _SWEEP_XLABEL.get(arg, arg + (" (0 = off)" if "off" in keys else "")),
                "mean e_F",
                f"Study 2: followers under {arg}, {SWEEP_FORMATION[0]}",
            )
        )
    return paths


def curves_figure(models: Path, rows: Sequence[FollowerRow], out: Path) -> Path | None:
    """Learning curves of the rows (``eval.csv``: mean e_F on the training-eval episodes)
    beside per-agent ff1 on the same episodes (the first run's env and eval seeds). A row
    whose training evaluations ran on another env (another step or formation range) is left
    out: its curve would not be on the same episodes."""
    from .plots import follower_learning_curves
    from .seed_groups import read_csv

    def evals(row: FollowerRow) -> tuple:  # the rewards do not change e_F
        cfg = load_run(row.runs[0]).config
        kw = {k: v for k, v in cfg.env_kwargs().items() if k != "reward_weights"}
        return kw, cfg.eval_episodes, cfg.eval_seed

    curves = {}
    first = evals(rows[0]) if rows else None
    for row in rows:
        if evals(row) != first:
            continue
        cs = []
        for folder in row.runs:
            if (folder / "eval.csv").is_file():
                cols = read_csv(folder / "eval.csv")
                cs.append((cols["timesteps"], cols["tracking_error_mean"]))
        if cs:
            curves[row.label] = cs
    if not curves:
        return None
    cfg = load_run(rows[0].runs[0]).config
    ff1 = evaluate_source("ff1", cfg.env_kwargs(), cfg.eval_episodes, cfg.eval_seed)[0]
    refs = {"ff1 (per agent), same episodes": ff1["tracking_error_mean"]}
    return follower_learning_curves(
        curves, out / "study2_curves_followers.png", "Study 2: followers across formations", refs
    )


def section(
    models: Path,
    out: Path,
    episodes: dict[str, int] | None = None,
    seed: int = 0,
    overrides: dict[str, Any] | None = None,
) -> list[str]:
    """Markdown lines of the section; writes ``study2_formations.json`` into ``out``."""
    rows = load_rows(models, "formations")
    head = ["## Study 2 across formations: one follower law on unseen formations", ""]
    if not rows:
        return [*head, f"_no `[followers]` table in `{models / MANIFEST}`: skipped._", ""]
    res = evaluate_rows(models, rows, episodes or {}, seed, overrides)
    suffix = "" if not overrides else "_" + "_".join(f"{k}{v}" for k, v in overrides.items())
    (out / f"study2_formations{suffix}.json").write_text(json.dumps(res, indent=1) + "\n")
    fig = None if overrides else curves_figure(models, rows, out)
    return [*head, *markdown(res, seed), *([f"![learning curves]({fig.name})", ""] if fig else [])]


def sweep_section(models: Path, out: Path, episodes: int, seed: int = 0) -> list[str]:
    """Markdown lines of the perturbation sweeps (:func:`sweep`); writes
    ``study2_sweep.json`` and the figures into ``out``."""
    rows = load_rows(models, "sweep")
    head = [f"## Study 2 under perturbations: followers on {SWEEP_FORMATION[0]}", ""]
    if not rows:
        return [*head, f"_no `[followers]` table in `{models / MANIFEST}`: skipped._", ""]
    res = sweep(models, rows, episodes, seed)
    (out / "study2_sweep.json").write_text(json.dumps(res, indent=1) + "\n")
    figs = [f"![{p.stem}]({p.name})" for p in sweep_figures(res, out)]
    return [*head, *sweep_markdown(res, episodes, seed), *figs, ""]

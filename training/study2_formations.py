r"""Study 2 across formations: follower policies on formations they never saw, against eq. (ff1).

One learned follower law is meant to serve every formation (every follower has two
neighbours, whatever n). This section of ``cplx-marl compare`` evaluates each learned row of
the seed manifest's ``[followers]`` table on ``paper_2d`` and on the unseen random formations
``models/unseen_random_n{6,12,20,50}.toml`` (drawn by the sampler from a seed outside the
training chain), beside the per-agent analytical laws ``ff1`` and ``ff3-bl`` (eq. ff3 with a
boundary layer), all on the same episode seeds and the same env:

* the learned run's own env arguments (general observation layout, ``dt``, ``max_readers``)
  with ``scenario`` set to the formation;
* ``max_follower_speed = follower_speed_per_size * R`` of that formation (R its nominal size),
  the action scale every draw had in training;
* optional ``overrides`` (a perturbation level, e.g. ``{"delay_steps": 2}``) for every row.

Every training seed of a row is evaluated live (the models are small), and a cell is the mean
± sample std across seeds of the per-seed episode means, with the per-seed values beside it.
The "x ff1" column is the learned steady-state e_F over ff1's on the same episodes.

Manifest (``models/seeds.toml``)::

    [followers.track_follower_general]   # the shipped folder, its label and its seeds
    label = "learned gains on eq. ff1's terms, from zero"
    runs = ["track_follower_general", "track_follower_general/seeds/seed1", ...]
"""

from __future__ import annotations

import json
import tomllib
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from cplx_marl.envs.follower_general import nominal_size
from cplx_marl.scenario import load_scenario

from .evaluate import evaluate_source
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
#: The analytical per-agent rows.
BASELINE_ROWS = (("ff1 (per agent)", "ff1"), ("ff3 + boundary layer (per agent)", "ff3-bl"))


@dataclass(frozen=True)
class FollowerRow:
    """One learned follower row: its label and the run folders of its training seeds."""

    shipped: str
    label: str
    runs: tuple[Path, ...]


def load_rows(models: Path) -> list[FollowerRow]:
    """The ``[followers.*]`` rows of ``models/seeds.toml`` (none without the table)."""
    path = models / MANIFEST
    if not path.is_file():
        return []
    data = tomllib.loads(path.read_text())
    rows = []
    for name, spec in data.get("followers", {}).items():
        runs = spec.get("runs") if isinstance(spec, dict) else None
        if not runs or not all(isinstance(r, str) for r in runs):
            raise SeedManifestError(f"{path}: [followers.{name}] needs runs = [folder, ...]")
        folders = tuple(models / r for r in runs)
        for f in folders:
            if not (f / "config.json").is_file():
                raise SeedManifestError(f"{path}: [followers.{name}]: {f} is not a run folder")
        rows.append(FollowerRow(name, str(spec.get("label", name)), folders))
    return rows


def formation_env(base: dict[str, Any], scenario: str, models: Path) -> dict[str, Any]:
    """``base`` (a learned run's env) on ``scenario`` with the training action scale."""
    random_file = Path(str(base.get("scenario", "")))
    sps = None
    if random_file.is_file():
        sps = tomllib.loads(random_file.read_text())["formation"]["random"].get(
            "follower_speed_per_size"
        )
    path = scenario if scenario.startswith("paper") else str(models / scenario)
    kw = {**base, "scenario": path}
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
) -> dict[str, dict[str, Any]]:
    """``{formation: {"episodes": n, "rows": {row label: {"seeds": [per-seed summary]}}}}``
    (module docstring); ``episodes`` per formation label (default 20)."""
    if not rows:
        return {}
    base = load_run(rows[0].runs[0]).config.env_kwargs()
    out: dict[str, dict[str, Any]] = {}
    for label, scenario in formations:
        kw = {**formation_env(base, scenario, models), **(overrides or {})}
        n_ep = episodes.get(label, 20)
        cell: dict[str, Any] = {}
        for name, src in BASELINE_ROWS:
            cell[name] = {"seeds": [evaluate_source(src, kw, n_ep, seed)[0]]}
        for row in rows:
            per = []
            for folder in row.runs:
                run = load_run(folder)
                kw_run = {**formation_env(run.config.env_kwargs(), scenario, models)}
                kw_run.update(overrides or {})
                per.append(evaluate_source(run, kw_run, n_ep, seed)[0])
            cell[row.label] = {"seeds": per}
        out[label] = {"episodes": n_ep, "rows": cell}
    return out


def markdown(results: dict[str, dict[str, Any]], seed: int) -> list[str]:
    """The table: steady-state e_F and episodes with a collision, per formation and row."""
    md = [
        "| formation | policy | steady-state e_F, mean ± std over seeds (per seed) | x ff1 "
        "| episodes with a collision (per seed) | mean e_F |",
        "|---|---|---|---:|---|---:|",
    ]
    for label, res in results.items():
        ff1 = res["rows"]["ff1 (per agent)"]["seeds"][0]["steady_state_error"]
        for name, cell in res["rows"].items():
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


def section(
    models: Path,
    out: Path,
    episodes: dict[str, int] | None = None,
    seed: int = 0,
    overrides: dict[str, Any] | None = None,
) -> list[str]:
    """Markdown lines of the section; writes ``study2_formations.json`` into ``out``."""
    rows = load_rows(models)
    head = ["## Study 2 across formations: one follower law on unseen formations", ""]
    if not rows:
        return [*head, f"_no `[followers]` table in `{models / MANIFEST}`: skipped._", ""]
    res = evaluate_rows(models, rows, episodes or {}, seed, overrides)
    suffix = "" if not overrides else "_" + "_".join(f"{k}{v}" for k, v in overrides.items())
    (out / f"study2_formations{suffix}.json").write_text(json.dumps(res, indent=1) + "\n")
    return [*head, *markdown(res, seed)]

"""Rows of the study tables: a policy source on an env, evaluated together on one seed set."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

from .evaluate import EpisodeMetrics, evaluate_source
from .policies import LoadedRun, load_run


@dataclass
class Row:
    """One policy on one env: a label, a baseline name or a loaded run, env arguments."""

    label: str
    source: str | LoadedRun
    env: dict[str, Any]


def load_model(models: Path, name: str, notes: list[str]) -> LoadedRun | None:
    folder = models / name
    if not folder.is_dir():
        notes.append(f"model `{name}` not found in `{models}`: its rows are skipped.")
        return None
    return load_run(folder)


def run_rows(
    rows: list[Row], episodes: int, seed: int, notes: list[str] | None = None
) -> tuple[dict[str, dict], dict[str, list[EpisodeMetrics]]]:
    """Evaluate every row on the same seeds. With ``notes``, a trained row whose evaluation
    fails (a model of a layout this evaluator does not know) is left out with a note;
    baselines always raise."""
    table, eps = {}, {}
    for r in rows:
        try:
            table[r.label], eps[r.label] = evaluate_source(r.source, r.env, episodes, seed)
        except Exception as exc:
            if notes is None or not isinstance(r.source, LoadedRun):
                raise
            notes.append(f"{r.label}: evaluation failed ({type(exc).__name__}: {exc}), skipped.")
    return table, eps

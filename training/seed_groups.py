r"""Training-seed groups of ``cplx-marl compare``: a learned row as several training runs.

A learned row of study 1 is one shipped model folder (``models/<row>``), evaluated live by
``compare``; its *seed group* is the list of run folders of all its training seeds, the shipped
one included, given by the manifest ``models/seeds.toml``::

    [heldout]            # the held-out evaluation every seed's numbers come from
    episodes = 100
    seed = 1000          # episodes use seeds 1000 .. 1099

    [groups.passage_leaders_mappo]          # key: the shipped model folder
    runs = ["passage_leaders_mappo",        # paths relative to the manifest's folder
            "passage_leaders_mappo/seeds/seed1",
            "passage_leaders_mappo/seeds/seed2"]

Run folders of the seeds that are not shipped are too large to commit, so a seed folder
needs only ``config.json`` (its training seed), ``eval.csv`` (learning curve),
``result*.json`` (wall time) and one held-out evaluation per follower law,
``heldout_<law>.json``, written by
``cplx-marl evaluate RUN --episodes 100 --seed 1000 --set follower_law=<law> --json ...``.
A seed whose JSON is missing is evaluated live when its folder still holds a model
(``best_model.zip``), else left out with a note. A JSON evaluated on other episodes or seeds
than ``[heldout]`` is refused (the seeds of one row must see the same episodes).

The math, kept separate so that it can be tested as math: sample mean and standard
deviation across seeds (:func:`mean_std`), the first evaluation at which a learning curve
reaches a success threshold (:func:`first_reach`), the wall time of a resumed run made
cumulative (:func:`cumulative_wall_time`) and the mean / spread band of several curves on a
common grid (:func:`band`).
"""

from __future__ import annotations

import csv
import dataclasses
import functools
import json
import math
import tomllib
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from cplx_marl.errors import FormationError

#: Name of the manifest in the models folder.
MANIFEST = "seeds.toml"
#: Held-out evaluation of every seed unless the manifest says otherwise.
DEFAULT_HELDOUT = {"episodes": 100, "seed": 1000}


class SeedManifestError(FormationError):
    """An invalid seed manifest or held-out JSON; the message names the file."""


@dataclass(frozen=True)
class SeedGroup:
    """The training runs of one learned row: ``runs[i]`` folders, the shipped one included."""

    shipped: str
    runs: tuple[Path, ...]
    episodes: int
    seed: int


@dataclass(frozen=True)
class Curve:
    """A learning curve from ``eval.csv``: timesteps, cumulative wall time (s), success."""

    timesteps: np.ndarray
    wall_time: np.ndarray
    success: np.ndarray


# ---------------------------------------------------------------------- manifest
def load_manifest(models: Path) -> dict[str, SeedGroup]:
    """``{shipped folder name: SeedGroup}`` from ``models/seeds.toml`` (``{}`` without it)."""
    path = Path(models) / MANIFEST
    if not path.is_file():
        return {}
    try:
        data = tomllib.loads(path.read_text())
    except tomllib.TOMLDecodeError as exc:
        raise SeedManifestError(f"{path}: not valid TOML ({exc})") from None
    # [followers] holds study 2's rows, read by cplx_marl.training.study2_formations
    unknown = set(data) - {"heldout", "groups", "followers"}
    if unknown:
        raise SeedManifestError(f"{path}: unknown tables {sorted(unknown)}")
    held = {**DEFAULT_HELDOUT, **data.get("heldout", {})}
    if set(held) != set(DEFAULT_HELDOUT):
        raise SeedManifestError(f"{path}: [heldout] takes only episodes and seed, got {held}")
    for key in ("episodes", "seed"):
        v = held[key]
        if not isinstance(v, int) or isinstance(v, bool) or v < (1 if key == "episodes" else 0):
            raise SeedManifestError(
                f"{path}: heldout.{key} must be an integer >= "
                f"{1 if key == 'episodes' else 0}, got {v!r}"
            )
    groups = {}
    for name, g in data.get("groups", {}).items():
        if not isinstance(g, dict) or set(g) != {"runs"}:
            raise SeedManifestError(f"{path}: groups.{name} takes `runs` (and only that)")
        runs = g["runs"]
        if not isinstance(runs, list) or not runs or not all(isinstance(r, str) for r in runs):
            raise SeedManifestError(f"{path}: groups.{name}.runs must be a list of folders")
        if len(set(runs)) != len(runs):
            raise SeedManifestError(f"{path}: groups.{name}.runs lists a folder twice")
        if name not in runs:
            raise SeedManifestError(
                f"{path}: groups.{name}.runs must include the shipped folder {name!r}"
            )
        groups[name] = SeedGroup(
            name, tuple(path.parent / r for r in runs), held["episodes"], held["seed"]
        )
    return groups


def heldout_json(folder: Path, law: str, episodes: int, seed: int) -> dict | None:
    """The table row of ``folder/heldout_<law>.json`` (``None`` if absent); refused when it
    was evaluated on other episodes / seeds, under another ``follower_law`` override or holds
    more than one row (no override: the run's own law, ff3 for every study-1 run)."""
    path = Path(folder) / f"heldout_{law}.json"
    if not path.is_file():
        return None
    data = json.loads(path.read_text())
    if data.get("episodes") != episodes or data.get("seed") != seed:
        raise SeedManifestError(
            f"{path}: evaluated on {data.get('episodes')} episodes from seed {data.get('seed')},"
            f" the manifest's held-out evaluation is {episodes} from seed {seed}"
        )
    law_used = data.get("overrides", {}).get("follower_law", law)
    if law_used != law:
        raise SeedManifestError(f"{path}: evaluated with follower_law={law_used!r}, not {law!r}")
    rows = list(data.get("rows", {}).values())
    if len(rows) != 1:
        raise SeedManifestError(f"{path}: expected one row, got {len(rows)}")
    return {k: (math.nan if v is None else v) for k, v in rows[0].items()}


def training_seed(folder: Path) -> int | None:
    """The ``seed`` of ``folder/config.json`` (``None`` without it)."""
    path = Path(folder) / "config.json"
    return json.loads(path.read_text()).get("seed") if path.is_file() else None


#: ``config.json`` fields that may differ between the seeds of one row.
SEED_FREE_FIELDS = frozenset(
    {"seed", "run_name", "output_dir", "resume", "progress_bar", "verbose", "checkpoint_freq"}
)


def config_differences(shipped: Path, folder: Path) -> list[str]:
    """Fields of ``folder/config.json`` other than :data:`SEED_FREE_FIELDS` that differ from
    the shipped run's, as ``"field: shipped -> this"`` (empty when either file is missing):
    a seed trained with another recipe is reported, not hidden in the mean."""
    a, b = Path(shipped) / "config.json", Path(folder) / "config.json"
    if not (a.is_file() and b.is_file()):
        return []
    ca, cb = json.loads(a.read_text()), json.loads(b.read_text())
    # A field that a run of an older version did not write had its default: options are
    # added with the default that keeps the earlier behaviour.
    defaults = _train_defaults()
    ca, cb = ({k: c.get(k, defaults.get(k)) for k in set(ca) | set(cb)} for c in (ca, cb))
    keys = sorted(set(ca) - SEED_FREE_FIELDS)
    return [f"{k}: {ca[k]!r} -> {cb[k]!r}" for k in keys if ca[k] != cb[k]]


@functools.cache
def _train_defaults() -> dict[str, object]:
    """``TrainConfig``'s field defaults as its ``config.json`` writes them."""
    from .config import TrainConfig

    out: dict[str, object] = {}
    for f in dataclasses.fields(TrainConfig):
        if f.default is not dataclasses.MISSING:
            out[f.name] = f.default
        elif f.default_factory is not dataclasses.MISSING:
            out[f.name] = f.default_factory()
    return json.loads(json.dumps(out, default=str))


# ---------------------------------------------------------------------- math
def mean_std(values: Sequence[float]) -> tuple[float, float, int]:
    """``(mean, sample std (ddof 1), n)`` of the finite values; std is NaN for n < 2 and
    both are NaN for n = 0 (a seed without the metric, e.g. no success, is left out)."""
    v = np.asarray([x for x in values if x is not None and math.isfinite(x)], float)
    if v.size == 0:
        return math.nan, math.nan, 0
    return float(v.mean()), float(v.std(ddof=1)) if v.size > 1 else math.nan, int(v.size)


def cumulative_wall_time(wall: np.ndarray) -> np.ndarray:
    """Wall time of ``eval.csv`` made cumulative over resumed legs: a resumed run restarts
    its clock, so each drop adds the previous row's time to everything after it."""
    wall = np.asarray(wall, float)
    out = wall.copy()
    offset = 0.0
    for i in range(1, len(wall)):
        if wall[i] < wall[i - 1]:
            offset += wall[i - 1]
        out[i] = wall[i] + offset
    return out


def read_csv(path: Path) -> dict[str, np.ndarray]:
    """Columns of a CSV file (SB3 ``monitor.csv`` has a ``#`` comment line first)."""
    with open(path) as fh:
        lines = [ln for ln in fh if not ln.startswith("#")]
    rows = list(csv.DictReader(lines))
    if not rows:
        return {}
    return {
        k: np.array([float(r[k]) if r[k] not in ("", "nan") else np.nan for r in rows])
        for k in rows[0]
    }


def read_curve(folder: Path) -> Curve | None:
    """The learning curve of a run folder (``None`` without ``eval.csv``)."""
    path = Path(folder) / "eval.csv"
    if not path.is_file():
        return None
    cols = read_csv(path)
    if not cols:
        return None
    for key in ("timesteps", "wall_time", "success_rate"):
        if key not in cols:
            raise SeedManifestError(f"{path}: no column {key!r}")
    return Curve(cols["timesteps"], cumulative_wall_time(cols["wall_time"]), cols["success_rate"])


def first_reach(curve: Curve, threshold: float) -> tuple[float, float] | None:
    """``(timesteps, wall time)`` of the first evaluation with success >= ``threshold``
    (``None``: never). A small tolerance keeps 19/20 = 0.95 at the 95 % threshold."""
    hit = np.flatnonzero(curve.success >= threshold - 1e-9)
    if hit.size == 0:
        return None
    k = int(hit[0])
    return float(curve.timesteps[k]), float(curve.wall_time[k])


def band(xs: Sequence[np.ndarray], ys: Sequence[np.ndarray]):
    """Mean and min-max band of curves ``(x_i, y_i)`` on a common grid: the union of their x
    inside the range every curve covers, each curve linearly interpolated;
    ``(grid, mean, lo, hi)``. One curve comes back as it is."""
    if len(xs) == 1:
        y = np.asarray(ys[0], float)
        return np.asarray(xs[0], float), y, y, y
    lo_x = max(float(np.min(x)) for x in xs)
    hi_x = min(float(np.max(x)) for x in xs)
    grid = np.unique(np.concatenate([np.asarray(x, float) for x in xs]))
    grid = grid[(grid >= lo_x) & (grid <= hi_x)]
    stack = np.stack([np.interp(grid, x, y) for x, y in zip(xs, ys, strict=True)])
    return grid, stack.mean(axis=0), stack.min(axis=0), stack.max(axis=0)


# ---------------------------------------------------------------------- formatting
def fmt_pm(mean: float, std: float, n: int, percent: bool = False, digits: int = 3) -> str:
    """``"80.0 ± 6.9 %"`` / ``"25.7 ± 3.1"``; ``"-"`` without values; no ``±`` for n = 1."""
    if n == 0 or not math.isfinite(mean):
        return "-"
    scale, unit = (100.0, " %") if percent else (1.0, "")

    def f(v: float) -> str:
        return f"{scale * v:.1f}" if percent else f"{v:.{digits}g}"

    if n == 1 or not math.isfinite(std):
        return f"{f(mean)}{unit}"
    return f"{f(mean)} ± {f(std)}{unit}"


def fmt_reach(reaches: Sequence[tuple[float, float] | None]) -> tuple[str, str]:
    """Table cells ``(timesteps, wall time)`` of the first-reach points of a row's seeds:
    mean ± std over the seeds that got there, with ``(k/n seeds)`` when not all did;
    ``"never"`` when none did."""
    got = [r for r in reaches if r is not None]
    if not got:
        return "never", "never"
    steps = mean_std([r[0] / 1e6 for r in got])
    wall = mean_std([r[1] / 60 for r in got])
    tail = "" if len(got) == len(reaches) else f" ({len(got)}/{len(reaches)} seeds)"
    return fmt_pm(*steps) + "M" + tail, fmt_pm(*wall) + " min" + tail

r"""PNG figures of the comparison report (matplotlib, Agg backend)."""

from __future__ import annotations

import csv
from collections.abc import Mapping, Sequence
from pathlib import Path

import numpy as np

from .evaluate import EpisodeMetrics


def _plt():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def tracking_error_over_time(
    runs: Mapping[str, Sequence[EpisodeMetrics]], path: Path, title: str
) -> Path:
    """Mean follower error |e_F| (eq. eff1) over the same episodes, one line per policy,
    with the 10-90 % band across episodes; log scale."""
    plt = _plt()
    fig, ax = plt.subplots(figsize=(7, 4))
    for name, eps in runs.items():
        n = min(len(e.error) for e in eps)
        err = np.stack([e.error[:n] for e in eps])
        t = eps[0].t[:n]
        (line,) = ax.plot(t, np.maximum(err.mean(axis=0), 1e-9), label=name)
        lo, hi = np.percentile(err, [10, 90], axis=0)
        ax.fill_between(
            t, np.maximum(lo, 1e-9), np.maximum(hi, 1e-9), alpha=0.15, color=line.get_color()
        )
    ax.set_yscale("log")
    ax.set_xlabel("t (s)")
    ax.set_ylabel("mean follower error |e_F|")
    ax.set_title(title)
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return path


def passage_trajectories(
    runs: Mapping[str, EpisodeMetrics], geometry, m: int, path: Path, title: str
) -> Path:
    """Leader (solid) and follower (dotted) paths of one episode per policy, walls and goal."""
    plt = _plt()
    k = len(runs)
    fig, axes = plt.subplots(1, k, figsize=(4.2 * k, 4), sharey=True, squeeze=False)
    for ax, (name, ep) in zip(axes[0], runs.items(), strict=True):
        for x0, x1, y0, y1 in geometry.rectangles():
            ax.fill([x0, x1, x1, x0], [y0, y0, y1, y1], color="k", alpha=0.8)
        goal = plt.Circle(tuple(geometry.goal[:2]), geometry.goal_radius, color="g", alpha=0.3)
        ax.add_patch(goal)
        xs = ep.positions
        for i in range(xs.shape[1]):
            style = (
                dict(color="tab:blue", lw=1.2) if i < m else dict(color="tab:red", lw=0.8, ls=":")
            )
            ax.plot(xs[:, i, 0], xs[:, i, 1], **style)
        ax.plot(xs[0, :, 0], xs[0, :, 1], "o", color="grey", ms=3)
        ax.plot(xs[-1, :, 0], xs[-1, :, 1], "s", color="k", ms=3)
        status = "success" if ep.success else "no success"
        ax.set_title(f"{name}\n{status}, {ep.collision_steps} collision steps", fontsize=9)
        ax.set_aspect("equal")
        lim = geometry.wall_extent
        ax.set_ylim(geometry.gap_y - 0.6 * lim, geometry.gap_y + 0.6 * lim)
        ax.set_xlabel("x")
    axes[0][0].set_ylabel("y")
    fig.suptitle(title, fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return path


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


def learning_curves(
    runs: Mapping[str, Path], path: Path, title: str, metric: str = "success_rate"
) -> Path:
    """Per run folder: an evaluation metric on fixed seeds (``eval.csv``: ``success_rate`` or
    ``tracking_error_mean``) and SB3's mean training episode return (``progress.csv``)."""
    plt = _plt()
    fig, axes = plt.subplots(1, 2, figsize=(10, 3.8))
    ylabel = {
        "success_rate": "success rate (eval seeds)",
        "tracking_error_mean": "mean follower error e_F (eval seeds)",
    }[metric]
    if metric == "tracking_error_mean":
        axes[0].set_yscale("log")
    for name, folder in runs.items():
        ev = read_csv(folder / "eval.csv") if (folder / "eval.csv").is_file() else {}
        prog = read_csv(folder / "progress.csv") if (folder / "progress.csv").is_file() else {}
        if ev:
            axes[0].plot(ev["timesteps"], ev[metric], marker=".", label=name)
        if prog and "rollout/ep_rew_mean" in prog:
            axes[1].plot(prog["time/total_timesteps"], prog["rollout/ep_rew_mean"], label=name)
    axes[0].set_xlabel("timesteps")
    axes[0].set_ylabel(ylabel)
    axes[1].set_xlabel("timesteps")
    axes[1].set_ylabel("mean training episode return")
    for ax in axes:
        ax.grid(True, alpha=0.3)
        ax.legend(fontsize=8)
    fig.suptitle(title, fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return path


def sensitivity(
    xs: Sequence[float],
    series: Mapping[str, Sequence[float]],
    path: Path,
    xlabel: str,
    ylabel: str,
    title: str,
) -> Path:
    """One line per policy of a metric against a swept parameter (log y)."""
    plt = _plt()
    fig, ax = plt.subplots(figsize=(6, 3.8))
    for name, ys in series.items():
        ax.plot(xs, np.maximum(np.asarray(ys, float), 1e-9), marker="o", label=name)
    ax.set_yscale("log")
    ax.set_xlabel(xlabel)
    ax.set_ylabel(ylabel)
    ax.set_title(title)
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return path

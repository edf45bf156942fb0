r"""PNG figures of the comparison report (matplotlib, Agg backend)."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path

import numpy as np

from .evaluate import EpisodeMetrics
from .seed_groups import band, read_csv


def _plt():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _save(plt, fig, path: Path) -> Path:
    """Lay out, write (120 dpi) and close ``fig``; its path."""
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return path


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
    return _save(plt, fig, path)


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
    return _save(plt, fig, path)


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
    return _save(plt, fig, path)


def sensitivity(
    xs: Sequence[float],
    series: Mapping[str, Sequence[float]],
    path: Path,
    xlabel: str,
    ylabel: str,
    title: str,
) -> Path:
    """One line per policy of a metric against a swept parameter (log y); the legend beside
    the axes. The colour cycle has 10 colours: later lines are dashed with square markers, so
    no two lines look alike."""
    plt = _plt()
    wide = len(series) > 6
    fig, ax = plt.subplots(figsize=(9.5 if wide else 6, 3.8))
    for i, (name, ys) in enumerate(series.items()):
        style = {"marker": "o"} if i < 10 else {"marker": "s", "linestyle": "--"}
        ax.plot(xs, np.maximum(np.asarray(ys, float), 1e-9), label=name, **style)
    ax.set_yscale("log")
    ax.set_xlabel(xlabel)
    ax.set_ylabel(ylabel)
    ax.set_title(title)
    ax.grid(True, which="both", alpha=0.3)
    if wide:
        ax.legend(fontsize=7, loc="center left", bbox_to_anchor=(1.01, 0.5))
    else:
        ax.legend(fontsize=8)
    return _save(plt, fig, path)


def seed_learning_curves(curves: Mapping[str, Sequence], path: Path, title: str) -> Path:
    """Success on the training-eval seeds against timesteps and against wall time, one line
    per row: the mean over its training seeds with the min-max band
    (:func:`~cplx_marl.training.seed_groups.band`; a row of one seed is its curve).
    ``curves``: ``{row: [Curve, ...]}``."""
    plt = _plt()
    fig, axes = plt.subplots(1, 2, figsize=(11, 4), sharey=True)
    for name, cs in curves.items():
        label = f"{name} ({len(cs)} seed{'s' if len(cs) > 1 else ''})"
        for ax, xs, scale in (
            (axes[0], [c.timesteps for c in cs], 1e6),
            (axes[1], [c.wall_time for c in cs], 60.0),
        ):
            grid, mean, lo, hi = band(xs, [c.success for c in cs])
            (line,) = ax.plot(grid / scale, 100 * mean, marker=".", label=label)
            if len(cs) > 1:
                ax.fill_between(grid / scale, 100 * lo, 100 * hi, alpha=0.2, color=line.get_color())
    axes[0].set_xlabel("timesteps (millions)")
    axes[1].set_xlabel("wall time (min, cumulative over resumed legs)")
    axes[0].set_ylabel("success (%)")
    for ax in axes:
        for level in (90, 95):  # the thresholds of the time-to-success table
            ax.axhline(level, color="grey", lw=0.6, ls=":")
        ax.set_ylim(-3, 103)
        ax.grid(True, alpha=0.3)
        ax.legend(fontsize=7)
    fig.suptitle(title, fontsize=10)
    return _save(plt, fig, path)


def follower_learning_curves(
    curves: Mapping[str, Sequence[tuple[np.ndarray, np.ndarray]]],
    path: Path,
    title: str,
    references: Mapping[str, float] | None = None,
) -> Path:
    """Mean e_F on the training-eval episodes against timesteps (log y), one line per row:
    the mean over its training seeds with the min-max band; ``curves``: ``{row: [(timesteps,
    e_F), ...]}``; ``references``: horizontal lines (an analytical law on the same episodes)."""
    from .seed_groups import band

    plt = _plt()
    fig, ax = plt.subplots(figsize=(6.5, 4))
    for name, cs in curves.items():
        grid, mean, lo, hi = band([c[0] for c in cs], [c[1] for c in cs])
        (line,) = ax.plot(grid / 1e6, mean, marker=".", label=f"{name} ({len(cs)} seeds)")
        if len(cs) > 1:
            ax.fill_between(grid / 1e6, lo, hi, alpha=0.2, color=line.get_color())
    for k, (name, value) in enumerate((references or {}).items()):
        ax.axhline(value, color="k", lw=0.8, ls=("--", ":", "-.")[k % 3], label=name)
    ax.set_yscale("log")
    ax.set_xlabel("timesteps (millions)")
    ax.set_ylabel("mean e_F, training-eval episodes")
    ax.set_title(title, fontsize=10)
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=7)
    return _save(plt, fig, path)


def failure_trajectory(
    ep: EpisodeMetrics, geometry, m: int, what: Mapping, path: Path, caption: str
) -> Path:
    """One failed passage episode: every agent's path (leaders solid, followers dotted),
    walls, goal, the formation at the failure step and the collision point (a red cross);
    ``what`` is :func:`~cplx_marl.training.study1.describe_failure`'s result."""
    import textwrap

    plt = _plt()
    fig, ax = plt.subplots(figsize=(8, 5.2))
    for x0, x1, y0, y1 in geometry.rectangles():
        ax.fill([x0, x1, x1, x0], [y0, y0, y1, y1], color="k", alpha=0.8)
    ax.add_patch(plt.Circle(tuple(geometry.goal[:2]), geometry.goal_radius, color="g", alpha=0.3))
    xs = ep.positions
    k = min(int(round(what["t"] / (ep.t[1] - ep.t[0]))), len(xs) - 1) if len(ep.t) > 1 else 0
    for i in range(xs.shape[1]):
        style = dict(color="tab:blue", lw=1.2) if i < m else dict(color="tab:red", lw=0.8, ls=":")
        ax.plot(xs[: k + 1, i, 0], xs[: k + 1, i, 1], **style)
        ax.annotate(str(i), xs[k, i, :2], fontsize=7, xytext=(3, 3), textcoords="offset points")
    ax.plot(xs[0, :, 0], xs[0, :, 1], "o", color="grey", ms=3, label="start")
    ax.plot(xs[k, :, 0], xs[k, :, 1], "s", color="k", ms=3, label=f"t = {what['t']:.1f} s")
    if what.get("point") is not None:
        p = what["point"]
        ax.plot(p[0], p[1], "x", color="red", ms=12, mew=2.5, label="collision")
    ax.set_aspect("equal")
    lim = geometry.wall_extent
    ax.set_ylim(geometry.gap_y - 0.6 * lim, geometry.gap_y + 0.6 * lim)
    ax.set_xlabel("x")
    ax.set_ylabel("y")
    ax.legend(fontsize=7, loc="upper left")
    ax.set_title("\n".join(textwrap.wrap(caption, 95)), fontsize=8)
    return _save(plt, fig, path)

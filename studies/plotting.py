"""Figures in the style of the paper: leaders blue, followers red (Figs. 2d1, 2d2, 3d1, 3d2).

matplotlib is imported here only, with the Agg backend, so the core stays importable without
it and plots are written on machines without a display.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from cplx_marl.errors import FormationError
from cplx_marl.simulate import Trajectory

LEADER = "tab:blue"
FOLLOWER = "tab:red"


def _pyplot():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _unbatched(traj: Trajectory, fn: str) -> None:
    """FormationError unless ``traj`` is one run: ``(T + 1, n)`` 2-D, ``(T + 1, n, 3)`` 3-D."""
    want = 2 if traj.dim == 2 else 3
    if traj.positions.ndim != want:
        batch = traj.positions.shape[1 : traj.positions.ndim - want + 1]
        raise FormationError(
            f"{fn} draws one run, but this {traj.dim}-D trajectory has batch axes {batch} "
            f"(positions {traj.positions.shape}); select one run first, e.g. by simulating "
            "it alone or slicing positions, targets and follower_error"
        )


def _snapshot_indices(
    traj: Trajectory, count: int = 7, times: np.ndarray | None = None
) -> np.ndarray:
    """Indices of the snapshots: the given times (e.g. a maneuver's keyframes) or evenly."""
    if times is None:
        return np.unique(np.linspace(0, traj.t.size - 1, count).round().astype(int))
    return np.unique(np.searchsorted(traj.t, np.asarray(times) - 1e-9).clip(0, traj.t.size - 1))


def _edges(neighbors: np.ndarray, m: int) -> list[tuple[int, int]]:
    return [(m + g, int(j)) for g, pair in enumerate(neighbors) for j in pair]


def plot_trajectory_2d(
    traj: Trajectory,
    neighbors: np.ndarray,
    path: Path,
    title: str = "",
    snapshot_times: np.ndarray | None = None,
) -> Path:
    """Trajectories in the plane with formation snapshots and graph edges (Fig. 2d1)."""
    _unbatched(traj, "plot_trajectory_2d")
    plt = _pyplot()
    p = traj.positions
    m = traj.n_leaders
    fig, ax = plt.subplots(figsize=(9, 5.5))
    for i in range(p.shape[-1]):
        col = LEADER if i < m else FOLLOWER
        ax.plot(p[:, i].real, p[:, i].imag, color=col, lw=1.2, alpha=0.9)
        ax.plot(
            traj.targets[:, i].real, traj.targets[:, i].imag, color=col, lw=0.8, ls=":", alpha=0.5
        )
    for s in _snapshot_indices(traj, times=snapshot_times):
        for i, j in _edges(neighbors, m):
            ax.plot(
                [p[s, i].real, p[s, j].real],
                [p[s, i].imag, p[s, j].imag],
                color="0.55",
                lw=0.7,
                zorder=1,
            )
        ax.scatter(p[s, :m].real, p[s, :m].imag, c=LEADER, s=22, zorder=3)
        ax.scatter(p[s, m:].real, p[s, m:].imag, c=FOLLOWER, s=22, zorder=3)
        ax.annotate(
            f"{traj.t[s]:.1f} s",
            (p[s].real.mean(), p[s].imag.max()),
            textcoords="offset points",
            xytext=(0, 6),
            ha="center",
            fontsize=8,
        )
    ax.plot([], [], color=LEADER, label="leaders")
    ax.plot([], [], color=FOLLOWER, label="followers")
    ax.plot([], [], color="0.3", ls=":", label="targets p*(t)")
    ax.set_xlabel("x")
    ax.set_ylabel("y")
    ax.set_aspect("equal", adjustable="datalim")
    ax.grid(alpha=0.3)
    ax.legend(loc="best", fontsize=8)
    ax.set_title(title or "Formation maneuver in the plane")
    fig.tight_layout()
    fig.savefig(path, dpi=130)
    plt.close(fig)
    return path


def plot_errors(traj: Trajectory, path: Path, title: str = "") -> Path:
    """Tracking errors p_i - p_i* per axis over time (Figs. 2d2, 3d2)."""
    _unbatched(traj, "plot_errors")
    plt = _pyplot()
    d = traj.positions - traj.targets
    if traj.dim == 2:
        comps = [("real axis (x)", d.real), ("imaginary axis (y)", d.imag)]
    else:
        comps = [(f"{a} axis", d[..., k]) for k, a in enumerate("xyz")]
    m = traj.n_leaders
    fig, axes = plt.subplots(len(comps), 1, figsize=(8, 2.4 * len(comps)), sharex=True)
    for ax, (name, e) in zip(axes, comps, strict=True):
        for i in range(e.shape[-1]):
            ax.plot(
                traj.t,
                e[:, i],
                color=LEADER if i < m else FOLLOWER,
                lw=1.1,
                label=("leaders" if i == 0 else "followers" if i == m else None),
            )
        ax.axhline(0, color="0.5", lw=0.6)
        ax.set_ylabel(f"error, {name}")
        ax.grid(alpha=0.3)
    axes[0].legend(fontsize=8)
    axes[0].set_title(title or "Tracking errors")
    axes[-1].set_xlabel("t [s]")
    fig.tight_layout()
    fig.savefig(path, dpi=130)
    plt.close(fig)
    return path


def plot_trajectory_3d(
    traj: Trajectory,
    neighbors: np.ndarray,
    path: Path,
    title: str = "",
    snapshot_times: np.ndarray | None = None,
) -> Path:
    """Trajectories in space with formation snapshots (Fig. 3d1)."""
    _unbatched(traj, "plot_trajectory_3d")
    plt = _pyplot()
    x = traj.positions
    m = traj.n_leaders
    fig = plt.figure(figsize=(8, 6.5))
    ax = fig.add_subplot(projection="3d")
    for i in range(x.shape[-2]):
        col = LEADER if i < m else FOLLOWER
        ax.plot(x[:, i, 0], x[:, i, 1], x[:, i, 2], color=col, lw=1.1)
    for s in _snapshot_indices(traj, 5, snapshot_times):
        for i, j in _edges(neighbors, m):
            ax.plot(*[[x[s, i, k], x[s, j, k]] for k in range(3)], color="0.55", lw=0.7)
        ax.scatter(*x[s, :m].T, c=LEADER, s=18)
        ax.scatter(*x[s, m:].T, c=FOLLOWER, s=18)
    ax.set_xlabel("x")
    ax.set_ylabel("y")
    ax.set_zlabel("z")
    ax.set_title(title or "Formation maneuver in space")
    fig.tight_layout()
    fig.savefig(path, dpi=130)
    plt.close(fig)
    return path


def plot_trajectory_3d_projection(
    traj: Trajectory, neighbors: np.ndarray, path: Path, snapshot_times: np.ndarray | None = None
) -> Path:
    """Two side views of a 3-D run, the X-Y and the X-Z projections, with graph edges at the
    snapshots: readable where the 3-D view is not. Leaders blue, followers red."""
    _unbatched(traj, "plot_trajectory_3d_projection")
    plt = _pyplot()
    x = traj.positions
    m = traj.n_leaders
    fig, axes = plt.subplots(1, 2, figsize=(11, 4.5))
    for ax, (a, b) in zip(axes, ((0, 1), (0, 2)), strict=True):
        for i in range(x.shape[-2]):
            ax.plot(x[:, i, a], x[:, i, b], color=LEADER if i < m else FOLLOWER, lw=1.1)
        for s in _snapshot_indices(traj, 5, snapshot_times):
            for i, j in _edges(neighbors, m):
                ax.plot([x[s, i, a], x[s, j, a]], [x[s, i, b], x[s, j, b]], color="0.6", lw=0.6)
        ax.set_xlabel("xyz"[a])
        ax.set_ylabel("xyz"[b])
        ax.set_aspect("equal", adjustable="datalim")
        ax.grid(alpha=0.3)
    axes[0].set_title("X-Y projection")
    axes[1].set_title("X-Z projection")
    fig.tight_layout()
    fig.savefig(path, dpi=130)
    plt.close(fig)
    return path

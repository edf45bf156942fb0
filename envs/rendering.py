r"""Headless-safe matplotlib rendering of ``formation_maneuver_v0``.

Leaders blue, followers red, their targets faded, sensing edges (follower -> neighbour) grey,
walls black, the goal region green. A 3-D formation is drawn as its x-y projection beside an
x-z side view. A passage wall with a window (``window_height``) is drawn as the walls in
black and the lintel and sill between them in grey in the x-y view, and as its section
through the window's centre (y = gap_y: the lintel above and the sill below the window) in
the x-z view. Frames are drawn on an Agg canvas (``rgb_array``); ``human`` shows the same
figure in a window when matplotlib has an interactive backend and a display, and otherwise
draws off-screen (one warning) so that the call never fails headless.
"""

from __future__ import annotations

import os
import warnings

import numpy as np

LEADER_COLOR = "#1f5fbf"
FOLLOWER_COLOR = "#c8312b"


class Renderer:
    """Owns one matplotlib figure; :meth:`draw` returns an ``(H, W, 3)`` uint8 frame."""

    def __init__(
        self, env, *, human: bool = False, size: tuple[float, float] = (6.4, 4.8), dpi: int = 80
    ) -> None:
        from matplotlib.figure import Figure

        self.human = False
        self._plt = None
        if human:
            import matplotlib

            backend = matplotlib.get_backend().lower()
            display = (
                os.environ.get("DISPLAY")
                or os.environ.get("WAYLAND_DISPLAY")
                or os.name == "nt"
                or "macosx" in backend
            )
            if display and "agg" not in backend:
                import matplotlib.pyplot as plt

                self._plt = plt
                plt.ion()
                self.fig = plt.figure(figsize=size, dpi=dpi)
                self.human = True
            else:
                warnings.warn(
                    "formation_maneuver_v0: render_mode='human' but matplotlib has no "
                    "interactive display here; drawing off-screen",
                    stacklevel=3,
                )
        if not self.human:
            from matplotlib.backends.backend_agg import FigureCanvasAgg

            self.fig = Figure(figsize=size, dpi=dpi)
            FigureCanvasAgg(self.fig)
        three_d = env.dim == 3
        self.axes = self.fig.subplots(1, 2) if three_d else [self.fig.subplots()]
        self.limits = self._limits(env)

    @staticmethod
    def _limits(env) -> list[tuple[float, float, float, float]]:
        """Fixed axis limits per view, from the whole reference trajectory and the walls."""
        T = env.max_cycles * env.dt
        ts = np.linspace(0.0, T, 50)
        pts = [env.engine.reference_world(float(t)) for t in ts] + [env.x]
        geo = getattr(env.task, "geometry", None)
        allp = np.concatenate(pts)
        if geo is not None:
            rect = geo.rectangles()
            extra = np.array(
                [
                    [rect[:, 0].min(), geo.gap_y - geo.gap_width],
                    [rect[:, 1].max(), geo.gap_y + geo.gap_width],
                ]
            )
            allp2 = np.concatenate([allp[:, :2], extra, geo.goal[None, :2]])
        else:
            allp2 = allp[:, :2]
        allp3 = allp[:, [0, 2]] if env.dim == 3 else None
        if geo is not None and getattr(geo, "window_height", None) is not None:
            z_bot, z_top = geo.window_z()
            rect = geo.rectangles()
            # show the window with a window height of wall above and below it
            edges = [
                [rect[:, 0].min(), z_bot - geo.window_height],
                [rect[:, 1].max(), z_top + geo.window_height],
            ]
            allp3 = np.concatenate([allp3, edges])
        out = []
        for cols in ([0, 1], [0, 2])[: env.dim - 1]:
            src = allp2 if cols == [0, 1] else allp3
            lo, hi = src.min(axis=0), src.max(axis=0)
            pad = 0.1 * max(float(np.max(hi - lo)), 1.0)
            out.append((lo[0] - pad, hi[0] + pad, lo[1] - pad, hi[1] + pad))
        return out

    def draw(self, env) -> np.ndarray:
        from matplotlib.patches import Circle, Rectangle

        m = env.m
        x = env.x
        targets = env.engine.reference_world(env.t)
        pairs = env.engine.sensing_pairs
        geo = getattr(env.task, "geometry", None)
        for v, ax in enumerate(self.axes):
            ax.clear()
            cols = [0, 1] if v == 0 else [0, 2]
            a, b = cols
            window = geo is not None and getattr(geo, "window_height", None) is not None
            if v == 0 and geo is not None:
                for x0, x1, y0, y1 in geo.rectangles():
                    ax.add_patch(Rectangle((x0, y0), x1 - x0, y1 - y0, color="0.15"))
                if window:  # lintel and sill: wall above and below the window
                    x0, x1, y0, y1 = geo.boxes()[2, :4]
                    ax.add_patch(
                        Rectangle((x0, y0), x1 - x0, y1 - y0, color="0.55", label="lintel/sill")
                    )
                ax.add_patch(
                    Circle((geo.goal[0], geo.goal[1]), geo.goal_radius, color="#2e9e44", alpha=0.25)
                )
            if v == 1 and window:  # the wall's section at y = gap_y
                z_lo, z_hi = self.limits[1][2:]
                z_bot, z_top = geo.window_z()
                x0, x1 = geo.rectangles()[0, :2]
                ax.add_patch(Rectangle((x0, z_top), x1 - x0, max(z_hi - z_top, 0), color="0.15"))
                ax.add_patch(Rectangle((x0, z_lo), x1 - x0, max(z_bot - z_lo, 0), color="0.15"))
            for i, nbr in pairs:
                ax.plot([x[i, a], x[nbr, a]], [x[i, b], x[nbr, b]], color="0.6", lw=0.8, zorder=1)
            ax.scatter(
                targets[:m, a], targets[:m, b], s=60, color=LEADER_COLOR, alpha=0.2, zorder=2
            )
            ax.scatter(
                targets[m:, a], targets[m:, b], s=60, color=FOLLOWER_COLOR, alpha=0.2, zorder=2
            )
            height = x[:, 2] if env.dim == 3 and v == 0 else None
            kw = {} if height is None else {"edgecolors": "k", "linewidths": 0.5}
            ax.scatter(x[:m, a], x[:m, b], s=40, color=LEADER_COLOR, zorder=3, **kw)
            ax.scatter(x[m:, a], x[m:, b], s=40, color=FOLLOWER_COLOR, zorder=3, **kw)
            x0, x1, y0, y1 = self.limits[v]
            ax.set_xlim(x0, x1)
            ax.set_ylim(y0, y1)
            ax.set_aspect("equal", adjustable="box")
            ax.set_xlabel("x")
            ax.set_ylabel("y" if v == 0 else "z")
        self.axes[0].set_title(
            f"{env.metadata['name']}  {env.config.task}  t = {env.t:.2f} s", fontsize=9
        )
        self.fig.canvas.draw()
        if self.human:
            self._plt.pause(1.0 / env.metadata["render_fps"])
        buf = np.asarray(self.fig.canvas.buffer_rgba())
        return np.ascontiguousarray(buf[..., :3])

    def close(self) -> None:
        if self._plt is not None:
            self._plt.close(self.fig)
        self.fig = None

r"""The tasks of ``formation_maneuver_v0``: what the formation must do, and how it is scored.

* :class:`TrackTask` -- follow the scenario's maneuver p*(t) of eq. (ti)/(ti1).
* :class:`PassageTask` -- the paper's motivating setting: pass a gap between two walls that is
  narrower than the formation, then reach a goal region. Its scripted reference
  (:meth:`PassageTask.plan`) is a keyframed translate/shrink/rotate maneuver built as a core
  :class:`~cplx_marl.maneuver.Maneuver`, so scripted leaders and the baseline policy follow
  it with the paper's leader law (vi2).

Reward terms (:func:`reward_terms`) are plain functions of the state, computed once per step;
termination reads the same numbers (no cache coupling reward and termination).
"""

from __future__ import annotations

import copy
import math
from dataclasses import dataclass

import numpy as np

from cplx_marl.errors import FormationError
from cplx_marl.formation import Formation
from cplx_marl.formation3d import Formation3D
from cplx_marl.maneuver import Maneuver, Maneuver3D, Segment

from .physics import Channels

#: Factor between the peak and the mean speed of the core's quintic smoothstep (15/8).
SMOOTHSTEP_PEAK = 1.875


def centred_shape(formation: Formation | Formation3D) -> np.ndarray:
    """Nominal world positions relative to their centroid, ``(n, d)``: the shape s of eq. (ti)."""
    if isinstance(formation, Formation3D):
        q = formation.q
    else:
        q = np.stack([formation.r.real, formation.r.imag], axis=-1)
    return q - q.mean(axis=0)


def pairwise_distances(x: np.ndarray) -> np.ndarray:
    """``(..., n, n)`` distances between world positions ``(..., n, d)``, +inf on the diagonal."""
    diff = x[..., :, None, :] - x[..., None, :, :]
    d = np.sqrt(np.einsum("...ijk,...ijk->...ij", diff, diff))
    n = d.shape[-1]
    d[..., np.arange(n), np.arange(n)] = np.inf
    return d


class Proximity:
    """Minimum pairwise distance and per-agent collision flags of B formations of n agents.

    Up to :attr:`PAIR_LIMIT` agents, all ``n (n - 1) / 2`` pairs are evaluated at once
    (squared distances, a pair-to-agent incidence product for the flags); beyond, one k-d
    tree per formation (O(n log n)), so large formations are not O(n^2) per step.
    """

    PAIR_LIMIT = 256

    def __init__(self, n: int) -> None:
        self.n = n
        if n <= self.PAIR_LIMIT:
            self.i, self.j = np.triu_indices(n, 1)
            inc = np.zeros((self.i.size, n))
            inc[np.arange(self.i.size), self.i] = 1.0
            inc[np.arange(self.i.size), self.j] = 1.0
            self.incidence = inc

    def __call__(self, x: np.ndarray, radius: float) -> tuple[np.ndarray, np.ndarray]:
        """``(min distance (B,), collides (B, n) bool)`` for world positions ``(B, n, d)``."""
        if self.n <= self.PAIR_LIMIT:
            diff = x[:, self.i] - x[:, self.j]
            d2 = np.einsum("bpk,bpk->bp", diff, diff)
            hit = (d2 < radius * radius).astype(float)
            return np.sqrt(d2.min(axis=1)), (hit @ self.incidence) > 0
        from scipy.spatial import cKDTree

        dmin = np.empty(x.shape[0])
        collide = np.zeros(x.shape[:2], dtype=bool)
        for b, xb in enumerate(x):
            tree = cKDTree(xb)
            dist, _ = tree.query(xb, k=2)
            dmin[b] = dist[:, 1].min()
            collide[b] = dist[:, 1] < radius
        return dmin, collide


def nominal_min_distance(formation: Formation | Formation3D) -> float:
    return float(pairwise_distances(centred_shape(formation)).min())


# ---------------------------------------------------------------------- track
class _LeaderTargetMemo:
    """Remembers the last two evaluations of ``leader_targets`` (a step asks for t and t + dt,
    the next step for t + dt again)."""

    def __init__(self) -> None:
        self.clear()

    def clear(self) -> None:
        self._memo: dict[float, list] = {}

    def get(self, t: float, fn) -> list:
        hit = self._memo.get(t)
        if hit is None:
            hit = fn(t)
            if len(self._memo) >= 2:
                self._memo.pop(next(iter(self._memo)))
            self._memo[t] = hit
        return hit


class TrackTask:
    """Follow the scenario maneuver: targets p*(t) of eq. (ti) (2-D) or (ti1) (3-D)."""

    name = "track"

    def __init__(self, scenario, ch: Channels) -> None:
        self.scenario = scenario
        self.ch = ch
        self.maneuver = scenario.maneuver
        self._memo = _LeaderTargetMemo()
        self._x0: np.ndarray | None = None

    def reset(self, rng: np.random.Generator, noise: float) -> np.ndarray:
        if self._x0 is None:  # the scenario's p(0), evaluated once
            self._x0 = self.ch.join(self._split_positions(self.scenario.initial_positions()))
        x0 = self._x0
        return x0 + noise * rng.standard_normal(x0.shape)

    def _split_positions(self, p: np.ndarray) -> list[np.ndarray]:
        return [p] if self.ch.dim == 2 else list(self.ch.formation.split(p))

    def leader_targets(self, t: float) -> list[tuple[np.ndarray, np.ndarray]]:
        """Per-channel ``(p_L*, dp_L*)`` of eq. (pro) at time t."""
        return self._memo.get(t, lambda tt: _split_targets(self.ch, self.maneuver, tt))

    def targets_world(self, t: float) -> tuple[np.ndarray, np.ndarray]:
        """All agents' targets and target velocities, world ``(n, d)``."""
        p, dp = self.maneuver.targets(t)
        if self.ch.dim == 2:
            return self.ch.join([p]), self.ch.join([dp])
        return p, dp


def _split_targets(ch: Channels, maneuver, t: float) -> list[tuple[np.ndarray, np.ndarray]]:
    if ch.dim == 2:
        return [maneuver.leader_targets(t)]
    return list(maneuver.leader_targets_split(t))


# ---------------------------------------------------------------------- passage
@dataclass(frozen=True)
class PassageGeometry:
    """One episode's walls, gap and goal (world coordinates).

    The two walls are the rectangles ``x in [wall_x, wall_x + wall_thickness]`` above and below
    the gap ``|y - gap_y| < gap_width / 2``, each ``wall_extent`` long, infinite along z in
    3-D. With a ``window_height`` (3-D only) the wall between them is closed too, except for
    the window ``|y - gap_y| < gap_width / 2, |z - gap_z| < window_height / 2``: the wall is
    then the slab over the walls' y range minus that opening, i.e. the union of the two walls,
    a lintel above the window and a sill below it (:meth:`boxes`).
    """

    start: np.ndarray  # (d,) formation centroid at t = 0
    gap_y: float
    gap_width: float
    wall_x: float
    wall_thickness: float
    wall_extent: float
    goal: np.ndarray  # (d,)
    goal_radius: float
    window_height: float | None = None  # None: the walls are infinite along z
    gap_z: float = 0.0  # the window's centre height (used only with a window_height)

    @property
    def gap_center(self) -> np.ndarray:
        c = self.start.copy()
        c[0], c[1] = self.wall_x + 0.5 * self.wall_thickness, self.gap_y
        if self.window_height is not None:
            c[2] = self.gap_z
        return c

    def rectangles(self) -> np.ndarray:
        """``(2, 4)`` rows ``(x0, x1, y0, y1)``: the upper and the lower wall."""
        x0, x1 = self.wall_x, self.wall_x + self.wall_thickness
        top = self.gap_y + 0.5 * self.gap_width
        bot = self.gap_y - 0.5 * self.gap_width
        return np.array(
            [[x0, x1, top, top + self.wall_extent], [x0, x1, bot - self.wall_extent, bot]]
        )

    def window_z(self) -> tuple[float, float]:
        """The window's lower and upper z edge; ``(-inf, inf)`` without a window."""
        if self.window_height is None:
            return -math.inf, math.inf
        half = 0.5 * self.window_height
        return self.gap_z - half, self.gap_z + half

    def boxes(self) -> np.ndarray:
        """The wall as closed boxes, rows ``(x0, x1, y0, y1, z0, z1)`` (+-inf where unbounded):
        the upper and the lower wall, then (with a window) the lintel and the sill."""
        (x0, x1, t0, t1), (_, _, b0, b1) = self.rectangles()
        inf = math.inf
        rows = [[x0, x1, t0, t1, -inf, inf], [x0, x1, b0, b1, -inf, inf]]
        if self.window_height is not None:
            z_bot, z_top = self.window_z()
            rows += [[x0, x1, b1, t0, z_top, inf], [x0, x1, b1, t0, -inf, z_bot]]
        return np.array(rows)

    def obstacle_distance(self, x: np.ndarray) -> np.ndarray:
        """Distance of each world point ``(..., d)`` to the wall, ``(...)`` (x-y without a
        window, where the walls are infinite along z; exact 3-D distance with one)."""
        best = np.full(x.shape[:-1], np.inf)
        for x0, x1, y0, y1 in self.rectangles():
            dx = np.maximum(np.maximum(x0 - x[..., 0], x[..., 0] - x1), 0.0)
            dy = np.maximum(np.maximum(y0 - x[..., 1], x[..., 1] - y1), 0.0)
            best = np.minimum(best, np.hypot(dx, dy))
        if self.window_height is not None:
            for x0, x1, y0, y1, z0, z1 in self.boxes()[2:]:
                dx = np.maximum(np.maximum(x0 - x[..., 0], x[..., 0] - x1), 0.0)
                dy = np.maximum(np.maximum(y0 - x[..., 1], x[..., 1] - y1), 0.0)
                dz = np.maximum(np.maximum(z0 - x[..., 2], x[..., 2] - z1), 0.0)
                best = np.minimum(best, np.sqrt(dx * dx + dy * dy + dz * dz))
        return best

    def potential(self, c: np.ndarray) -> float:
        """Minus the centroid's path length to the goal (via the gap centre until past it);
        x-y, or x-y-z with a window (whose centre height then matters)."""
        k = 2 if self.window_height is None else 3
        g = self.gap_center
        if c[0] < g[0]:
            return -float(np.linalg.norm(c[:k] - g[:k]) + np.linalg.norm(g[:k] - self.goal[:k]))
        return -float(np.linalg.norm(c[:k] - self.goal[:k]))

    def mission_vector(self) -> np.ndarray:
        """Mission constants the leaders observe: ``[gap_width, thickness, goal_radius]``."""
        return np.array([self.gap_width, self.wall_thickness, self.goal_radius])


def _width(s_xy: np.ndarray, theta: float) -> float:
    y = (np.exp(1j * theta) * s_xy).imag
    return float(y.max() - y.min())


class PassageTask:
    """Pass a gap narrower than the formation and reach the goal region.

    Geometry scales with the nominal formation: R = max_i |s_i| (centred shape), start at the
    origin (plus a random lateral offset), walls 3 R ahead, goal 3 R behind the walls, goal
    radius R / 2. Success: the centroid of all agents is within the goal radius.

    ``window_height`` (3-D only): the wall is closed above and below the gap except for a
    window of that height (``"auto"``: 0.6 x the formation's nominal z extent, as the
    default gap is 0.6 x its width, raised to the height the gap's shrink passes when that
    is more). The window's centre height ``gap_z`` is drawn like
    ``gap_y``, uniform in ``[-start_spread, start_spread]`` around the start's height, so the
    formation must also climb or descend to it; the scripted plan shrinks to fit the gap in y
    and the window in z at once (h scales z too, eq. ti1).

    ``goal_offset = (lo, hi)`` draws the goal's y as ``gap_y + U(lo, hi)`` instead of on its
    own, after the other draws (a curriculum on goals to one side of the gap).
    """

    name = "passage"

    def __init__(
        self,
        scenario,
        ch: Channels,
        *,
        gap_width: float | None,
        start_spread: float | None,
        agent_radius: float,
        goal_offset: tuple[float, float] | None = None,
        leader_speed: float,
        window_height: float | str | None = None,
    ) -> None:
        self.scenario = scenario
        self.ch = ch
        if ch.dim == 3 and ch.formation.plane != "a":
            raise FormationError(
                f"task 'passage' in 3-D needs the formation's plane 'a' (x + i y), got plane "
                f"{ch.formation.plane!r}: the walls stand in the x-y plane"
            )
        self.shape = centred_shape(ch.formation)
        s_xy = self.shape[:, 0] + 1j * self.shape[:, 1]
        self.s_xy = s_xy
        self.R = float(np.max(np.abs(s_xy)))
        thetas = np.linspace(-math.pi / 2, math.pi / 2, 181)
        widths = np.array([_width(s_xy, th) for th in thetas])
        w0 = _width(s_xy, 0.0)
        k = int(np.argmin(widths))
        # prefer no rotation unless it narrows the formation by more than 5 %
        self.theta_gap = 0.0 if widths[k] > 0.95 * w0 else float(thetas[k])
        self.width_gap = _width(s_xy, self.theta_gap)
        self.gap_width = 0.6 * self.width_gap if gap_width is None else float(gap_width)
        self.agent_radius = float(agent_radius)
        self.margin = 1.5 * self.agent_radius
        self.h_gap = min(1.0, (self.gap_width - 2 * self.margin) / self.width_gap)
        d_min = nominal_min_distance(ch.formation)
        if self.h_gap <= 0 or self.h_gap * d_min <= 2 * self.agent_radius:
            raise FormationError(
                f"task 'passage': gap_width={self.gap_width:g} is too narrow for this formation "
                f"(narrowest width {self.width_gap:g}, nominal minimum distance {d_min:g}) at "
                f"safety radius {2 * self.agent_radius:g}: shrinking to fit would make agents "
                "collide. Widen the gap or lower safety_radius"
            )
        self.window_height = self._window(window_height, d_min)
        self.spread = 0.5 * self.R if start_spread is None else float(start_spread)
        self.goal_offset = goal_offset
        self.leader_speed = float(leader_speed)
        self.plan_speed = 0.5 * self.leader_speed
        self.geometry = self._geometry(0.0, 0.0, 0.0)
        self._plan = self.plan(self.geometry)
        self._memo = _LeaderTargetMemo()
        # time limit: twice the nominal plan
        self.time_limit = 2.0 * self._plan.end_time

    def _window(self, window_height: float | str | None, d_min: float) -> float | None:
        """The window height (None: no window); shrinks ``h_gap`` so the formation's z extent
        fits it with the same margins as the gap."""
        if window_height is None:
            return None
        name = "window_height"
        if self.ch.dim != 3:
            raise FormationError(
                f"task 'passage': argument {name!r} needs a 3-D scenario (a 2-D formation has "
                f"no height), got {window_height!r}"
            )
        z = self.shape[:, 2]
        self.z_extent = float(z.max() - z.min())
        if window_height == "auto":
            # 0.6 x the z extent (as the default gap is 0.6 x the width), but never lower than
            # the window the gap's own shrink h_gap passes with the gap's margins: a thin
            # formation (paper_3d: z extent 2.4 at safety radius 0.75) could not shrink to
            # 0.6 x its height without its agents colliding.
            height = max(0.6 * self.z_extent, self.h_gap * self.z_extent + 2 * self.margin)
        else:
            height = float(window_height)
        if self.z_extent > 0:
            self.h_gap = min(self.h_gap, (height - 2 * self.margin) / self.z_extent)
        elif height <= 2 * self.margin:
            self.h_gap = 0.0
        if self.h_gap <= 0 or self.h_gap * d_min <= 2 * self.agent_radius:
            raise FormationError(
                f"task 'passage': argument {name!r}={height:g} is too low for this formation "
                f"(z extent {self.z_extent:g}, gap_width {self.gap_width:g}, nominal minimum "
                f"distance {d_min:g}) at safety radius {2 * self.agent_radius:g}: shrinking to "
                f"fit would make agents collide. Raise {name} or lower safety_radius"
            )
        return height

    def _geometry(self, ys: float, yg: float, yt: float, zg: float = 0.0) -> PassageGeometry:
        R = self.R
        d = self.ch.dim
        start = np.zeros(d)
        start[1] = ys
        goal = np.zeros(d)
        wall_x, th = 3.0 * R, 0.5 * R
        goal[0], goal[1] = wall_x + th + 3.0 * R, yt
        return PassageGeometry(
            start, yg, self.gap_width, wall_x, th, 4.0 * R, goal, 0.5 * R, self.window_height, zg
        )

    def reset(self, rng: np.random.Generator, noise: float) -> np.ndarray:
        ys, yg, yt = rng.uniform(-self.spread, self.spread, size=3)
        # the window's height is a fourth draw, so configurations without one keep their stream
        zg = 0.0 if self.window_height is None else rng.uniform(-self.spread, self.spread)
        if self.goal_offset is not None:
            # a last draw, so the start, gap and window of a seed stay those of the default
            yt = yg + rng.uniform(*self.goal_offset)
        self.geometry = self._geometry(float(ys), float(yg), float(yt), float(zg))
        self._plan = self.plan(self.geometry)
        self._memo.clear()
        x0 = self.geometry.start + self.shape
        return x0 + noise * rng.standard_normal(x0.shape)

    def spawn(self) -> PassageTask:
        """A copy for one more formation of a batch: same planner, its own episode state."""
        twin = copy.copy(self)
        twin._memo = _LeaderTargetMemo()
        return twin

    # -------------------------------------------------------------- the scripted plan
    def plan(self, geo: PassageGeometry, t0: float = 1.0) -> Maneuver | Maneuver3D:
        r"""Keyframed maneuver (eq. ti) through the gap: shrink and turn, pass, expand at the goal.

        Approach (translate to the gap's mouth while easing h to ``h_gap`` and theta to
        ``theta_gap``), pass (translate along x through the walls), exit (translate to the
        goal while easing h back to 1 and theta to 0). The front and rear of the formation
        are affine in the common smoothstep, so no agent target enters the wall before it has
        shrunk. Segment durations keep the peak target speed at ``plan_speed``.
        """
        s = self.s_xy
        rot = np.exp(1j * self.theta_gap) * s * self.h_gap
        y_mid = 0.5 * (rot.imag.max() + rot.imag.min())
        front, rear = rot.real.max(), rot.real.min()
        clear = self.margin + self.agent_radius
        pre = complex(geo.wall_x - front - clear, geo.gap_y - y_mid)
        post = complex(geo.wall_x + geo.wall_thickness - rear + clear, geo.gap_y - y_mid)
        start = complex(geo.start[0], geo.start[1])
        goal = complex(geo.goal[0], geo.goal[1])
        z = float(geo.start[2]) if self.ch.dim == 3 else 0.0
        z_gap = z_goal = z
        if self.window_height is not None:
            # centre the shrunk formation's z range on the window (yaw leaves z unchanged)
            zs = self.h_gap * self.shape[:, 2]
            z_gap = geo.gap_z - 0.5 * (zs.max() + zs.min())
            z_goal = float(geo.goal[2])
        R, v = self.R, self.plan_speed
        # math.hypot(a, 0.0) == a: without a window the durations are unchanged
        dur_a = (
            SMOOTHSTEP_PEAK
            * (
                math.hypot(abs(pre - start), z_gap - z)
                + R * (1 - self.h_gap)
                + R * abs(self.theta_gap)
            )
            / v
        )
        dur_b = SMOOTHSTEP_PEAK * abs(post - pre) / v
        dur_c = (
            SMOOTHSTEP_PEAK
            * (
                math.hypot(abs(goal - post), z_goal - z_gap)
                + R * (1 - self.h_gap)
                + R * abs(self.theta_gap)
            )
            / v
        )
        t1, t2, t3 = t0 + dur_a, t0 + dur_a + dur_b, t0 + dur_a + dur_b + dur_c

        def tr(c: complex, zc: float = z):
            return c if self.ch.dim == 2 else (c.real, c.imag, zc)

        segs = [
            Segment("translation", t0, t1, tr(pre, z_gap)),
            Segment("scale", t0, t1, self.h_gap),
            Segment("translation", t1, t2, tr(post, z_gap)),
            Segment("translation", t2, t3, tr(goal, z_goal)),
            Segment("scale", t2, t3, 1.0),
        ]
        if self.theta_gap != 0.0:
            segs += [Segment("rotation", t0, t1, self.theta_gap), Segment("rotation", t2, t3, 0.0)]
        m = self.ch.m
        if self.ch.dim == 2:
            return Maneuver(self.ch.formation, segs, beta0=start, s_L0=s[:m])
        return Maneuver3D(self.ch.formation, segs, beta0=tuple(geo.start), s_L0=self.shape[:m])

    def leader_targets(self, t: float) -> list[tuple[np.ndarray, np.ndarray]]:
        """Per-channel ``(p_L*, dp_L*)`` of the scripted plan at time t."""
        return self._memo.get(t, lambda tt: _split_targets(self.ch, self._plan, tt))

    def targets_world(self, t: float) -> tuple[np.ndarray, np.ndarray]:
        p, dp = self._plan.targets(t)
        if self.ch.dim == 2:
            return self.ch.join([p]), self.ch.join([dp])
        return p, dp

    def success(self, x: np.ndarray) -> bool:
        c = x.mean(axis=0)
        return bool(np.linalg.norm(c[:2] - self.geometry.goal[:2]) <= self.geometry.goal_radius)


class MissionArrays:
    """The passage missions of B formations as arrays, for vectorised rewards and observations.

    Row ``b`` mirrors the :class:`PassageGeometry` of formation b (set by :meth:`set`).
    ``window_z`` holds each row's window edges ``(z_bot, z_top)``, ``(-inf, inf)`` without a
    window (then the lintel and the sill are empty and every term is the x-y one).
    """

    def __init__(self, batch: int, dim: int) -> None:
        self.start = np.zeros((batch, dim))
        self.gap_center = np.zeros((batch, dim))
        self.goal = np.zeros((batch, dim))
        self.mission = np.zeros((batch, 3))  # gap width, wall thickness, goal radius
        self.rects = np.zeros((batch, 2, 4))
        self.window_z = np.tile([-np.inf, np.inf], (batch, 1))
        # Per-row constants of the vectorised terms: the walls' x range (the two walls of a
        # PassageGeometry share it), each wall's y range as (B, 1) columns, the window's z
        # edges likewise, and the length from the gap centre to the goal.
        self._x_range = np.zeros((2, batch, 1))
        self._y_ranges = np.zeros((2, 2, batch, 1))
        self._z_edges = np.zeros((2, batch, 1))
        self._z_edges[0], self._z_edges[1] = -np.inf, np.inf
        self._gap_to_goal = np.zeros(batch)
        self._windows = np.zeros(batch, dtype=bool)
        self._k = 2  # coordinates of the potential: x-y, or x-y-z once a row has a window

    @property
    def has_window(self) -> bool:
        return bool(self._windows.any())

    def set(self, b: int, geo: PassageGeometry) -> None:
        self.start[b], self.gap_center[b], self.goal[b] = geo.start, geo.gap_center, geo.goal
        self.mission[b] = geo.mission_vector()
        rects = self.rects[b] = geo.rectangles()
        if not np.array_equal(rects[0, :2], rects[1, :2]):
            raise ValueError("MissionArrays: the two walls must share their x range")
        self._x_range[:, b, 0] = rects[0, :2]
        self._y_ranges[:, :, b, 0] = rects[:, 2:]
        self.window_z[b] = self._z_edges[:, b, 0] = geo.window_z()
        self._windows[b] = geo.window_height is not None
        self._k = 3 if self.has_window else 2
        k = self._k
        g = self.gap_center[b : b + 1, :k] - self.goal[b : b + 1, :k]
        self._gap_to_goal[b] = np.linalg.norm(g, axis=-1)[0]

    def _wall_distance(self, x: np.ndarray, dx: np.ndarray) -> np.ndarray:
        """The distance given the x gap ``dx`` (``(B, n)``).

        Every box of the wall spans the same x range, so ``min_k |(dx, dy_k, dz_k)| =
        hypot(dx, min_k hypot(dy_k, dz_k))`` exactly; the two walls have dz = 0.
        """
        py = x[..., 1]
        (t0, t1), (b0, b1) = self._y_ranges
        dy_top = np.maximum(np.maximum(t0 - py, py - t1), 0.0)
        dy_bot = np.maximum(np.maximum(b0 - py, py - b1), 0.0)
        dyz = np.minimum(dy_top, dy_bot)
        if self.has_window:
            # lintel and sill: y between the walls (b1 .. t0), z beyond the window's edges
            pz = x[..., 2]
            z_bot, z_top = self._z_edges
            dy_mid = np.maximum(np.maximum(b1 - py, py - t0), 0.0)
            # the z gap to the nearer of lintel (z >= z_top) and sill (z <= z_bot); rows
            # without a window have infinite edges, so the term is inf and drops out
            dz = np.minimum(np.maximum(z_top - pz, 0.0), np.maximum(pz - z_bot, 0.0))
            dyz = np.minimum(dyz, np.hypot(dy_mid, dz))
        return np.hypot(dx, dyz)

    def obstacle_distance(self, x: np.ndarray) -> np.ndarray:
        """Distance of each world point ``(B, n, d)`` to the wall, ``(B, n)`` (x-y without a
        window: :meth:`PassageGeometry.obstacle_distance` row by row)."""
        px = x[..., 0]
        x0, x1 = self._x_range
        dx = np.maximum(np.maximum(x0 - px, px - x1), 0.0)
        return self._wall_distance(x, dx)

    def past_walls(self, x: np.ndarray) -> np.ndarray:
        """``(B,)``: every point of the formation ``(B, n, d)`` is beyond the walls' far face."""
        return (x[..., 0] > self._x_range[1]).all(axis=1)

    def obstacle_hits(self, x: np.ndarray, radius: float) -> np.ndarray:
        """``obstacle_distance(x) < radius`` ``(B, n)``, skipping the y-z part when no point
        is within ``radius`` of the walls' x range (the distance is at least the x gap)."""
        px = x[..., 0]
        x0, x1 = self._x_range
        dx = np.maximum(np.maximum(x0 - px, px - x1), 0.0)
        near = dx < radius
        if not near.any():
            return near
        return self._wall_distance(x, dx) < radius

    def potential(self, c: np.ndarray) -> np.ndarray:
        """:meth:`PassageGeometry.potential` of the centroids ``(B, d)``, ``(B,)``."""
        return self.potential_and_success(c)[0]

    def potential_and_success(self, c: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """:meth:`potential` and :meth:`success` of the centroids ``(B, d)`` together (they
        share the distance to the goal when there is no window)."""
        k = self._k
        g, goal = self.gap_center[:, :k], self.goal[:, :k]
        to_gap, to_goal = c[:, :k] - g, c[:, :k] - goal
        # np.linalg.norm(v, axis=-1) of real v, without its dispatch overhead
        d_goal = np.sqrt(np.add.reduce(to_goal * to_goal, axis=-1))
        before = -(np.sqrt(np.add.reduce(to_gap * to_gap, axis=-1)) + self._gap_to_goal)
        potential = np.where(c[:, 0] < g[:, 0], before, -d_goal)
        success = d_goal <= self.mission[:, 2] if k == 2 else self.success(c)
        return potential, success

    def agent_potential(self, x: np.ndarray, margin: float) -> np.ndarray:
        """``(B, n)``: minus each agent's path length to the goal through the part of the
        opening its centre can use (the gap, and the window if any, narrowed by ``margin``
        on every side).

        Before the walls the path runs straight to the nearest point ``q`` of that opening on
        the walls' entry face, through the wall along x to ``e`` on the exit face, then
        straight to the goal; between the faces it starts at ``e``; past the walls it is the
        straight distance to the goal (x-y, or x-y-z once a row has a window, as
        :meth:`potential`). It is continuous along every path that does not enter the wall,
        and an agent outside the usable opening before the walls gains potential by moving
        sideways into it: the shaping signal for shrinking through the gap that the
        centroid's potential cannot give (the centroid can be on the gap's centre line with
        the outer agents heading for the wall).
        """
        k = self._k
        x0, x1 = self._x_range  # (B, 1): entry and exit face
        half = np.maximum(0.5 * self.mission[:, 0:1] - margin, 0.0)
        gy = self.gap_center[:, 1:2]
        px = x[..., 0]
        q = [np.broadcast_to(x1, px.shape), np.clip(x[..., 1], gy - half, gy + half)]
        if k == 3:
            z_bot, z_top = self._z_edges  # (B, 1), infinite without a window
            lo, hi = z_bot + margin, z_top - margin
            narrow = lo > hi  # a window lower than 2 margins: its centre height only
            if narrow.any():
                mid = 0.5 * (z_bot + z_top)
                lo, hi = np.where(narrow, mid, lo), np.where(narrow, mid, hi)
            q.append(np.clip(x[..., 2], lo, hi))
        e = np.stack(q, axis=-1)  # (B, n, k): the exit-face point
        goal = self.goal[:, None, :k]
        exit_to_goal = np.linalg.norm(e - goal, axis=-1)
        p = x[..., :k]
        inside = np.linalg.norm(p - e, axis=-1) + exit_to_goal
        entry = e.copy()
        entry[..., 0] = np.broadcast_to(x0, px.shape)
        before = np.linalg.norm(p - entry, axis=-1) + (x1 - x0) + exit_to_goal
        after = np.linalg.norm(p - goal, axis=-1)
        return -np.where(px < x0, before, np.where(px < x1, inside, after))

    def success(self, c: np.ndarray) -> np.ndarray:
        """Centroids ``(B, d)`` inside their goal regions (x-y), ``(B,)`` bool."""
        to_goal = c[:, :2] - self.goal[:, :2]
        return np.sqrt(np.add.reduce(to_goal * to_goal, axis=-1)) <= self.mission[:, 2]


def wall_features(xl: np.ndarray, missions, rows=slice(None)) -> np.ndarray:
    """``(B, m, 4 d)``: the nearest point of the upper and of the lower half of the wall, then
    the upper and the lower corner of the gap's mouth (entry side), each minus the leader's
    position.

    ``xl`` are the leaders' world positions ``(B, m, d)``; ``missions`` a
    :class:`MissionArrays` (or any object with its ``rects`` ``(., 2, 4)`` and ``window_z``
    ``(., 2)``), of which ``rows`` are the B formations. Without a window this is
    ``envs.cooperation.wall_block(xl, missions.rects[rows])`` exactly: the halves are the
    upper and the lower wall, infinite along z, so their nearest points and the corners are
    level with the leader (0 along z). With a window the upper half is the upper wall plus
    the parts of the lintel and the sill with y >= gap_y (the lower half likewise), so the
    nearer of the two points is the nearest point of the whole wall in 3-D; the corners are
    ``(wall_x, top, z_top)`` and ``(wall_x, bottom, z_bot)``, the window's opposite corners.
    """
    B, m, d = xl.shape
    rects = missions.rects[rows]
    px, py = xl[..., 0, None], xl[..., 1, None]  # (B, m, 1)
    r = rects[:, None]  # (B, 1, 2, 4)
    near_x = np.minimum(np.maximum(px, r[..., 0]), r[..., 1]) - px  # (B, m, 2)
    near_y = np.minimum(np.maximum(py, r[..., 2]), r[..., 3]) - py
    corner_x = np.broadcast_to(r[:, :, 0:1, 0] - px, near_x.shape)
    corner_y = np.concatenate([r[:, :, 0:1, 2] - py, r[:, :, 1:2, 3] - py], axis=-1)
    near = [near_x, near_y]
    corners = [corner_x, corner_y]
    if d > 2:
        zeros = np.zeros((B, m, 2))
        near_z, corner_z = zeros, zeros
        wz = missions.window_z[rows]  # (B, 2)
        windowed = np.isfinite(wz).all(axis=1)
        if windowed.any():
            near_y, near_z = _with_window(xl, rects, wz, windowed, near_y)
            pz = xl[..., 2, None]
            edges = np.where(windowed[:, None], wz[:, ::-1], 0.0)[:, None]  # (B, 1, 2)
            corner_z = np.where(windowed[:, None, None], edges - pz, 0.0)
            near = [near_x, near_y]
        near.append(near_z)
        corners.append(np.broadcast_to(corner_z, near_x.shape))
        if d > 3:
            near += [zeros] * (d - 3)
            corners += [zeros] * (d - 3)
    pts = np.stack(
        [np.concatenate([a, c], axis=-1) for a, c in zip(near, corners, strict=True)], axis=-1
    )  # (B, m, 4, d)
    return pts.reshape(B, m, 4 * d)


def _with_window(xl, rects, wz, windowed, near_y):
    """The y and z of the nearest points ``(B, m, 2)`` of the wall's upper and lower halves
    minus the leader's, for rows with a window (the others keep the walls' nearest points);
    every part of the wall spans the same x range, so x is the walls'."""
    py, pz = xl[..., 1, None], xl[..., 2, None]
    wall_y = np.minimum(np.maximum(py, rects[:, None, :, 2]), rects[:, None, :, 3])
    top, bot = rects[:, None, 0:1, 2], rects[:, None, 1:2, 3]  # (B, 1, 1)
    mid = 0.5 * (top + bot)
    z_bot, z_top = wz[:, None, 0:1], wz[:, None, 1:2]
    # candidates per half: its wall (z free), its part of the lintel, its part of the sill
    y_lo = np.concatenate([mid, bot], axis=-1)  # the halves' y ranges between the walls
    y_hi = np.concatenate([top, mid], axis=-1)
    cy = np.minimum(np.maximum(py, y_lo), y_hi)  # (B, m, 2) nearest y in the lintel/sill part
    cz_lintel = np.maximum(pz, z_top)
    cz_sill = np.minimum(pz, z_bot)
    cands_y = np.stack([wall_y, cy, cy], axis=-1)  # absolute
    cands_z = np.stack(
        [
            np.broadcast_to(pz, cy.shape),
            np.broadcast_to(cz_lintel, cy.shape),
            np.broadcast_to(cz_sill, cy.shape),
        ],
        axis=-1,
    )
    dist2 = (cands_y - py[..., None]) ** 2 + (cands_z - pz[..., None]) ** 2  # (B, m, 2, 3)
    k = np.argmin(dist2, axis=-1)[..., None]  # first on ties: the wall
    ny = np.take_along_axis(cands_y, k, axis=-1)[..., 0] - py
    nz = np.take_along_axis(cands_z, k, axis=-1)[..., 0] - pz
    w = windowed[:, None, None]
    return np.where(w, ny, near_y), np.where(w, nz, 0.0)


class LeaderShapeResidual:
    """:func:`leader_shape_residual` for a batch, with the least-squares projector kept once.

    The best similar copy ``a s_L + b`` of the leaders' shape is the orthogonal projection of
    p_L onto span(s_L, 1), so the residual is ``(I - P) p_L`` with P fixed per channel.
    """

    def __init__(self, ch: Channels, shape: np.ndarray) -> None:
        self.ch, self.m = ch, ch.m
        self.complement = []
        for s in ch.split(shape[: ch.m]):
            A = np.stack([s, np.ones_like(s)], axis=1)
            P = A @ np.linalg.pinv(A)
            self.complement.append(np.eye(ch.m) - P)
        # The same projections as one real map of the leaders' world coordinates (m d,) to
        # the residual components: a step costs one product instead of a complex one per
        # channel (equal to rounding).
        m, d = ch.m, ch.dim
        basis = np.eye(m * d).reshape(m * d, m, d)
        parts = []
        for c, Q in zip(ch.split(basis), self.complement, strict=True):
            r = c @ Q.T
            parts += [r.real, r.imag] if np.iscomplexobj(r) else [r]
        self.map = np.concatenate(parts, axis=-1)  # (m d, components)

    def __call__(self, x: np.ndarray) -> np.ndarray:
        """RMS residual of the leaders of ``x`` (``(..., n, d)``), shape ``(...)``."""
        xL = x[..., : self.m, :]
        r = xL.reshape(*xL.shape[:-2], -1) @ self.map
        return np.sqrt(np.einsum("...k,...k->...", r, r) / self.m)


# ---------------------------------------------------------------------- reward terms
class FollowerErrors:
    """|e_F,i| of eq. (eff1) for B formations, ``(B, n_f)``.

    e_F = W_ff^{-1} W_f p is linear in the world positions, so for dense formations its real
    map (world ``(n d,)`` -> the followers' error components) is formed once, by the stored
    factorisation, and a step costs one product; sparse ones solve each step (O(n)).
    """

    def __init__(self, ch: Channels) -> None:
        self.ch = ch
        self.map: np.ndarray | None = None
        if not any(F.sparse for F in ch.formations):
            n, d = ch.n, ch.dim
            basis = np.eye(n * d).reshape(n * d, n, d)
            self.map = self._components(basis).reshape(n * d, -1)

    def _components(self, x: np.ndarray) -> np.ndarray:
        """Error components ``(B, n_f, c)`` (Re, Im per complex channel, value per real one)."""
        parts = []
        for F, c in zip(self.ch.formations, self.ch.split(x), strict=True):
            e = F.follower_error(c)
            parts += [e.real, e.imag] if np.iscomplexobj(e) else [e]
        return np.stack(parts, axis=-1)

    def __call__(self, x: np.ndarray) -> np.ndarray:
        if self.map is None:
            comp = self._components(x)
        else:
            B = x.shape[0]
            comp = (x.reshape(B, -1) @ self.map).reshape(B, self.ch.n - self.ch.m, -1)
        return np.sqrt(np.einsum("bic,bic->bi", comp, comp))


def follower_errors(ch: Channels, x: np.ndarray) -> np.ndarray:
    """|e_F,i| of eq. (eff1) per follower (world norm over the channels), ``(n_f,)``."""
    parts = [F.follower_error(c) for F, c in zip(ch.formations, ch.split(x), strict=True)]
    return np.sqrt(sum(np.abs(e) ** 2 for e in parts))


class FollowerResiduals:
    """The followers' constraint residuals ``|w_ij (p_j - p_i) + w_ik (p_k - p_i)| / |w_ij +
    w_ik|`` (world norm over the channels) of B formations, ``(B, n_f)``: each follower's
    row of ``W_f p`` over its own weight, zero for all exactly when e_F = 0 (eq. eff1)."""

    def __init__(self, ch: Channels) -> None:
        self.ch = ch
        self.tables = []
        for F in ch.formations:
            w = np.asarray(F.weights)
            self.tables.append((F.m, F.neighbors[:, 0], F.neighbors[:, 1], w, w.sum(axis=1)))

    def __call__(self, x: np.ndarray) -> np.ndarray:
        total = 0.0
        for (m, j, k, w, s), p in zip(self.tables, self.ch.split(x), strict=True):
            pi = p[:, m:]
            r = (w[:, 0] * (p[:, j] - pi) + w[:, 1] * (p[:, k] - pi)) / s
            total = total + (r.real * r.real + r.imag * r.imag if np.iscomplexobj(r) else r * r)
        return np.sqrt(total)


def leader_shape_residual(ch: Channels, x: np.ndarray, shape: np.ndarray) -> float:
    """RMS distance of the leaders from the best similar copy ``a s_L + b`` of their shape.

    Zero whenever p_L = beta + h e^{i theta} s_L (eq. pro): the leaders are in formation.
    """
    m = ch.m
    total = 0.0
    for c, s in zip(ch.split(x[:m]), ch.split(shape[:m]), strict=True):
        A = np.stack([s, np.ones_like(s)], axis=1)
        coef, *_ = np.linalg.lstsq(A, c, rcond=None)
        total += float(np.sum(np.abs(c - A @ coef) ** 2))
    return math.sqrt(total / m)

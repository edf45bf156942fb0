r"""The task references p*(t) of B formations, looked up by step index.

Env time is always ``t = k dt / substeps`` for an integer substep index k, so the ``track``
references (one scenario maneuver shared by the batch, eq. ti / ti1) are evaluated once on
that grid and then read by fancy indexing: a step costs one gather instead of a maneuver
evaluation. ``passage`` plans differ per formation (random mission) but share one segment
layout, so :class:`PlanStack` holds their segment times and values as arrays ``(B, ...)``
and evaluates all B plans, each at its own time, in one vectorised pass -- the same
telescoping sums (eq. ti / ti1) as :class:`cplx_marl.maneuver.Maneuver`, in the same order.
"""

from __future__ import annotations

import math

import numpy as np

from cplx_marl.formation3d import Formation3D
from cplx_marl.maneuver import (
    SEGMENT_KINDS,
    Maneuver,
    Maneuver3D,
    compose_heights,
    compose_targets,
    smoothstep,
)

from .physics import Channels
from .tasks import PassageTask, TrackTask, _split_targets

#: Largest number of table entries (grid points x leaders x channels) kept for ``track``.
MAX_TABLE_ENTRIES = 500_000  # about 50 MB at most; longer grids are evaluated per step


class TrackReference:
    """The ``track`` maneuver's leader targets on the substep grid, and its parameters.

    Parameters
    ----------
    task : TrackTask
    ch : Channels
    h : float
        Substep length dt / substeps.
    last_index : int
        Largest substep index tabulated (``max_cycles * substeps``); later indices are
        evaluated directly.
    commander : bool
        Also tabulate beta, ln h, theta and their rates (the commander's reference).
    """

    def __init__(
        self, task: TrackTask, ch: Channels, h: float, last_index: int, commander: bool = False
    ) -> None:
        self.task, self.ch, self.h = task, ch, float(h)
        self.maneuver = task.maneuver
        size = (last_index + 1) * ch.m * len(ch.formations)
        self.last = last_index if size <= MAX_TABLE_ENTRIES else -1
        self.commander = commander
        if self.last >= 0:
            times = np.arange(self.last + 1) * self.h
            self._chan = [p for p, _ in _split_targets(ch, self.maneuver, times)]
            self._world = np.stack(self._leader_world(times), axis=1)  # (K, 2, m, d)
            self._params = self._parameters(times) if commander else None

    def _leader_world(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        p, dp = self.maneuver.leader_targets(t)
        if self.ch.dim == 2:
            return self.ch.join([p]), self.ch.join([dp])
        return p, dp

    def _parameters(self, t: np.ndarray) -> tuple[np.ndarray, ...]:
        st = self.maneuver.parameters(t)
        if self.ch.dim == 2:
            beta = np.stack([st.beta.real, st.beta.imag], axis=-1)
            dbeta = np.stack([st.dbeta.real, st.dbeta.imag], axis=-1)
        else:
            F3 = self.ch.formation
            beta = F3.join(st.beta_p[..., None], st.beta_tau[..., None])[..., 0, :]
            dbeta = F3.join(st.dbeta_p[..., None], st.dbeta_tau[..., None])[..., 0, :]
        h = np.asarray(st.h, dtype=float)
        return (
            beta,
            np.log(h),
            np.asarray(st.theta, float),
            dbeta,
            np.asarray(st.dh, float) / h,
            np.asarray(st.dtheta, float),
        )

    def _tabulated(self, k: np.ndarray) -> bool:
        return self.last >= 0 and k.max() <= self.last

    def leader_channels(self, k: np.ndarray) -> list[np.ndarray]:
        """Per-channel leader targets ``(B, m)`` at substep indices ``k`` ``(B,)``."""
        if self._tabulated(k):
            return [c[k] for c in self._chan]
        return [p for p, _ in _split_targets(self.ch, self.maneuver, k * self.h)]

    def leader_world(self, k: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """World leader targets and velocities ``(B, m, d)`` at substep indices ``k``."""
        if self._tabulated(k):
            both = self._world[k]
            return both[:, 0], both[:, 1]
        return self._leader_world(k * self.h)

    def parameters(self, k: np.ndarray) -> tuple[np.ndarray, ...]:
        """beta ``(B, d)``, ln h, theta, dbeta ``(B, d)``, d ln h/dt, dtheta/dt ``(B,)``."""
        if self._params is not None and self._tabulated(k):
            return tuple(a[k] for a in self._params)
        return self._parameters(k * self.h)

    def targets_world(self, k: np.ndarray) -> np.ndarray:
        """World targets of all agents ``(B, n, d)`` (followers by eq. pro)."""
        return self.task.targets_world(k * self.h)[0]


class PlanStack:
    r"""B maneuvers with one segment layout, evaluated together (batch axis first).

    Row b holds maneuver b's start values and, per segment kind, its segments' start times,
    durations and value increments, in the order :class:`cplx_marl.maneuver.Maneuver` sums
    them; :meth:`parameters` then computes eq. (ti) / (ti1)'s telescoping sums
    ``v(t) = v_0 + sum_k (v_k - v_{k-1}) S(u_k(t))`` for all rows at their own times with the
    core's arithmetic, so a row equals its maneuver evaluated alone (to rounding). Every
    maneuver must have as many segments of each kind as the first (the passage plans of one
    :class:`PassageTask` do).

    Parameters
    ----------
    ch : Channels
    maneuvers : sequence of Maneuver or Maneuver3D
        Row b's plan; rows are replaced with :meth:`set`.
    """

    def __init__(self, ch: Channels, maneuvers) -> None:
        self.ch, self.B = ch, len(maneuvers)
        first = maneuvers[0]
        self.counts = {k: len(first._schedule.by_kind[k]) for k in SEGMENT_KINDS}
        m = ch.m
        if ch.dim == 2:  # quantity -> (segment kind, value shape, dtype)
            self.quantities = {
                "beta": ("translation", (), complex),
                "h": ("scale", (), float),
                "theta": ("rotation", (), float),
                "s": ("shape", (m,), complex),
            }
        else:
            self.quantities = {
                "beta_p": ("translation", (), complex),
                "beta_tau": ("translation", (), float),
                "h": ("scale", (), float),
                "theta": ("rotation", (), float),
                "s_p": ("shape", (m,), complex),
                "s_tau": ("shape", (m,), float),
            }
        B = self.B
        self.v0 = {
            q: np.zeros((B, *shape), dtype) for q, (_, shape, dtype) in self.quantities.items()
        }
        #: ``delta[q][j]`` ``(B, *shape)``: segment j's increment ``v_j - v_{j-1}``
        self.delta = {
            q: np.zeros((self.counts[kind], B, *shape), dtype)
            for q, (kind, shape, dtype) in self.quantities.items()
        }
        #: segment start times and durations ``(K, B)``, the kinds' segments one after another
        self._offset, k0 = {}, 0
        for k, c in self.counts.items():
            self._offset[k], k0 = k0, k0 + c
        self._start, self._duration = np.zeros((k0, B)), np.ones((k0, B))
        self._rot0 = np.ones((B, 1), complex)  # e^{i theta0} of each row
        #: bumped by :meth:`set`, so callers can memoise evaluations
        self.version = 0
        for b, man in enumerate(maneuvers):
            self.set(b, man)

    def set(self, b: int, maneuver: Maneuver | Maneuver3D) -> None:
        """Make ``maneuver`` row b (it must have this stack's segment layout)."""
        by_kind = maneuver._schedule.by_kind  # the order Maneuver.parameters sums them in
        counts = {k: len(v) for k, v in by_kind.items()}
        if counts != self.counts:
            raise ValueError(
                f"PlanStack: row {b}'s maneuver has segments {counts}, the "
                f"stack's layout is {self.counts}"
            )
        for kind, items in by_kind.items():
            for j, (_, seg) in enumerate(items):
                self._start[self._offset[kind] + j, b] = seg.start
                self._duration[self._offset[kind] + j, b] = seg.duration
        tg = maneuver._targets
        if self.ch.dim == 2:
            values = {
                "beta": (maneuver.beta0, tg["translation"]),
                "h": (maneuver.h0, tg["scale"]),
                "theta": (maneuver.theta0, tg["rotation"]),
                "s": (maneuver.s_L0, tg["shape"]),
            }
        else:
            st = maneuver._start
            values = {
                "beta_p": (st["translation"][0], [x[0] for x in tg["translation"]]),
                "beta_tau": (st["translation"][1], [x[1] for x in tg["translation"]]),
                "h": (maneuver.h0, tg["scale"]),
                "theta": (maneuver.theta0, tg["rotation"]),
                "s_p": (st["shape"][0], [x[0] for x in tg["shape"]]),
                "s_tau": (st["shape"][1], [x[1] for x in tg["shape"]]),
            }
        self._rot0[b] = np.exp(1j * np.asarray(maneuver.theta0, dtype=float))
        for q, (v0, tos) in values.items():
            prev = np.asarray(v0)
            self.v0[q][b] = prev
            for j, to in enumerate(tos):
                to = np.asarray(to)
                self.delta[q][j, b] = to - prev
                prev = to
        self.version += 1

    def parameters(self, t: np.ndarray, rows=slice(None), rates: bool = True) -> dict[str, tuple]:
        """``{quantity: (value, d/dt)}`` of rows ``rows`` at their times ``t`` ``(R,)``.

        ``rates=False`` skips the derivatives (returned as None).
        """
        start, dur = self._start[:, rows], self._duration[:, rows]
        u = (t - start) / dur  # every segment at once, (K, R)
        if rates:
            eased, deriv = smoothstep(u)
            deriv = deriv / dur
        else:  # the value of the core's smoothstep alone (np.clip's min(max()) inlined)
            c = np.minimum(np.maximum(u, 0.0), 1.0)
            eased, deriv = c**3 * (10.0 - 15.0 * c + 6.0 * c**2), None
        out = {}
        for q, (kind, shape, _) in self.quantities.items():
            v0 = self.v0[q][rows]
            val = v0
            der = np.zeros_like(v0) if rates else None
            o = self._offset[kind]
            for j in range(self.counts[kind]):
                delta = self.delta[q][j, rows]
                s, ds = eased[o + j], (deriv[o + j] if rates else None)
                if shape:  # a shape value (R, m): the easing per row
                    s, ds = s[:, None], (ds[:, None] if rates else None)
                val = val + s * delta
                if rates:
                    der = der + ds * delta
            out[q] = (val, der)
        return out

    def leader_split(self, t: np.ndarray, rows=slice(None)) -> list[tuple[np.ndarray, ...]]:
        """Per-channel ``(p_L*, dp_L*)`` ``(R, m)`` at times ``t`` (eq. pro / ti1)."""
        p = self.parameters(t, rows)
        h, dh = p["h"]
        theta, dtheta = p["theta"]
        if self.ch.dim == 2:
            return [compose_targets(*p["beta"], h, dh, theta, dtheta, *p["s"])]
        return [
            compose_targets(*p["beta_p"], h, dh, theta, dtheta, *p["s_p"]),
            compose_heights(*p["beta_tau"], h, dh, *p["s_tau"]),
        ]

    def leader_positions(self, t: np.ndarray, rows=slice(None)) -> list[np.ndarray]:
        """Per-channel p_L* ``(R, m)`` at times ``t``: :meth:`leader_split` without rates
        (the same expressions as :func:`cplx_marl.maneuver.compose_targets`)."""
        p = self.parameters(t, rows, rates=False)
        h_ = p["h"][0][..., None]
        if self.counts["rotation"]:
            rot = np.exp(1j * p["theta"][0])[..., None]
        else:  # theta is theta0 throughout
            rot = self._rot0[rows]
        if self.ch.dim == 2:
            return [p["beta"][0][..., None] + h_ * rot * p["s"][0]]
        return [
            p["beta_p"][0][..., None] + h_ * rot * p["s_p"][0],
            p["beta_tau"][0][..., None] + h_ * p["s_tau"][0],
        ]

    def leader_world(self, t: np.ndarray, rows=slice(None)) -> tuple[np.ndarray, np.ndarray]:
        """World leader targets and velocities ``(R, m, d)`` at times ``t``."""
        chans = self.leader_split(t, rows)
        if self.ch.dim == 2:
            ((p, dp),) = chans
            return self.ch.join([p]), self.ch.join([dp])
        (p, dp), (tau, dtau) = chans
        F: Formation3D = self.ch.formation
        return F.join(p, tau), F.join(dp, dtau)

    def targets_world(self, t: np.ndarray, rows=slice(None)) -> np.ndarray:
        """World targets of all agents ``(R, n, d)`` at times ``t`` (followers by eq. pro)."""
        chans = self.leader_positions(t, rows)
        if self.ch.dim == 2:
            return self.ch.join([self.ch.formation.full_positions(chans[0])])
        F: Formation3D = self.ch.formation
        return F.join(F.xy.full_positions(chans[0]), F.z.full_positions(chans[1]))


class PassageReference:
    """The scripted passage plans of B formations (one :class:`PassageTask` each).

    The plans live in a :class:`PlanStack`; :meth:`sync` copies the plans of formations the
    engine has just reset (a reset draws a new mission, hence a new plan).
    """

    def __init__(self, tasks: list[PassageTask], ch: Channels, h: float) -> None:
        self.tasks, self.ch, self.h = tasks, ch, float(h)
        self.plans = PlanStack(ch, [task._plan for task in tasks])
        self._memo: dict[tuple[int, bytes], list[np.ndarray]] = {}

    def sync(self, idx) -> None:
        """Take the current plans of formations ``idx`` (after their tasks were reset)."""
        for b in np.atleast_1d(idx):
            self.plans.set(int(b), self.tasks[b]._plan)

    def leader_channels(self, k: np.ndarray) -> list[np.ndarray]:
        """Per-channel leader targets ``(B, m)`` at substep indices ``k`` ``(B,)``.

        The last two evaluations are remembered: a step asks for its end targets, and the
        next step for the same ones as its start targets.
        """
        key = (self.plans.version, k.tobytes())
        hit = self._memo.get(key)
        if hit is None:
            hit = self.plans.leader_positions(k * self.h)
            if len(self._memo) >= 2:
                self._memo.pop(next(iter(self._memo)))
            self._memo[key] = hit
        return hit

    def targets_world(self, k: np.ndarray, rows=slice(None)) -> np.ndarray:
        """World targets ``(R, n, d)`` of formations ``rows`` at their substep indices ``k``."""
        if isinstance(rows, int | np.integer):
            rows = np.atleast_1d(rows)
        return self.plans.targets_world(k * self.h, rows)


def default_cycles(task, dt: float) -> int:
    """The task's default ``max_cycles``: track duration / dt, passage its time limit / dt."""
    if isinstance(task, TrackTask):
        return max(1, round(task.scenario.duration / dt))
    return max(1, math.ceil(task.time_limit / dt))

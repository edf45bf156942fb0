r"""A control-barrier-function safety filter for a nominal follower law (e.g. eq. ff1).

Each filtered agent i solves its own small quadratic program at every step,

    min_u |u - u_i^nom|^2   s.t.   a_c . u >= b_c   for every nearby agent and wall c,

with the barrier functions of the safety distance ``d_s`` (inter-agent) and ``d_w`` (walls):

- another filtered agent j: ``h = |p_i - p_j|^2 - d_s^2``; the two share the decrease,
  ``2 (p_i - p_j) . u_i >= -gamma h / 2`` (reciprocal CBF: j imposes the mirror constraint,
  so ``dh/dt >= -gamma h``);
- an agent that does not filter (a leader) with measured velocity v_j: i takes the whole
  constraint, ``2 (p_i - p_j) . (u_i - v_j) >= -gamma h``;
- a wall, an axis-aligned rectangle ``(x0, x1, y0, y1)`` as in the env's passage task, with
  q the point of the rectangle nearest to p_i: ``h = |p_i - q|^2 - d_w^2``,
  ``2 (p_i - q) . u_i >= -gamma h`` (the gradient of the distance to a convex set).

Only agents and walls within ``sensing_radius`` enter. The solve is exact in three cases of
increasing cost: the nominal input already satisfies every constraint (kept); one constraint
is violated and its projection ``u = u_nom + (b - a.u_nom) a / |a|^2`` satisfies the others
(then it is the QP's optimum: one active constraint with a non-negative multiplier);
otherwise the QP goes to DAQP (``daqp``, a dual active-set solver written in C for small
dense QPs, as they arise in MPC: microseconds for 2 variables and a few constraints, actively
maintained, wheels for every platform). An infeasible QP (agents squeezed from every side)
is solved again with soft constraints (DAQP's ``sense = 8``), which minimises the violation.

DAQP is an optional dependency: ``pip install cplx-marl[safety]``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


def _daqp():
    try:
        import daqp
    except ImportError:  # pragma: no cover - exercised only without the extra
        raise ImportError(
            "the CBF safety filter needs the QP solver DAQP: "
            "pip install 'cplx-marl[safety]' (or pip install daqp)"
        ) from None
    return daqp


@dataclass
class FilterStats:
    """How the last :meth:`CBFSafetyFilter.filter` call solved its agents' problems."""

    kept: int = 0
    projected: int = 0
    qp: int = 0
    soft: int = 0


class CBFSafetyFilter:
    """Per-agent CBF-QP safety filter (module docstring) in the plane (complex positions).

    Parameters
    ----------
    safety_distance : float
        d_s > 0, the inter-agent distance to keep.
    gamma : float
        Class-K gain (1/s) of ``dh/dt >= -gamma h``; keep ``gamma dt`` well below 1.
    wall_distance : float, optional
        d_w >= 0 to keep from walls (default ``safety_distance / 2``, the env's rule).
    sensing_radius : float, optional
        Agents and walls farther than this are ignored (default ``4 * safety_distance``).
    """

    def __init__(
        self,
        safety_distance: float,
        gamma: float = 5.0,
        *,
        wall_distance: float | None = None,
        sensing_radius: float | None = None,
    ) -> None:
        if not (np.isfinite(safety_distance) and safety_distance > 0):
            raise ValueError(
                f"CBFSafetyFilter: argument 'safety_distance' must be > 0, got {safety_distance!r}"
            )
        if not (np.isfinite(gamma) and gamma > 0):
            raise ValueError(f"CBFSafetyFilter: argument 'gamma' must be > 0, got {gamma!r}")
        self.d_s = float(safety_distance)
        self.gamma = float(gamma)
        self.d_w = 0.5 * self.d_s if wall_distance is None else float(wall_distance)
        if not (np.isfinite(self.d_w) and self.d_w >= 0):
            raise ValueError(
                f"CBFSafetyFilter: argument 'wall_distance' must be >= 0, got {wall_distance!r}"
            )
        self.radius = 4.0 * self.d_s if sensing_radius is None else float(sensing_radius)
        if not (self.radius > self.d_s):
            raise ValueError(
                f"CBFSafetyFilter: argument 'sensing_radius' must exceed the "
                f"safety distance {self.d_s}, got {sensing_radius!r}"
            )
        self.stats = FilterStats()

    def constraints(
        self,
        i: int,
        p: np.ndarray,
        filtered: np.ndarray,
        v: np.ndarray,
        walls: np.ndarray,
        radius: float | None = None,
    ) -> tuple[np.ndarray, np.ndarray]:
        """Rows ``A (k, 2)`` and bounds ``b (k,)`` of ``A u >= b`` for agent i."""
        radius = self.radius if radius is None else radius
        d = p[i] - p
        near = np.abs(d) < radius
        near[i] = False
        js = np.flatnonzero(near)
        dx = d[js]
        h = np.abs(dx) ** 2 - self.d_s**2
        a = np.stack([2 * dx.real, 2 * dx.imag], axis=1)
        coop = filtered[js]
        vj = v[js]
        b = np.where(coop, -0.5 * self.gamma * h, -self.gamma * h + 2 * np.real(np.conj(dx) * vj))
        rows, rhs = [a], [b]
        for x0, x1, y0, y1 in walls:
            qx = min(max(p[i].real, x0), x1)
            qy = min(max(p[i].imag, y0), y1)
            w = complex(p[i].real - qx, p[i].imag - qy)
            if abs(w) >= radius:
                continue
            rows.append(np.array([[2 * w.real, 2 * w.imag]]))
            rhs.append(np.array([-self.gamma * (abs(w) ** 2 - self.d_w**2)]))
        return np.concatenate(rows), np.concatenate(rhs)

    def filter(
        self,
        p: np.ndarray,
        u_nom: np.ndarray,
        agents: np.ndarray,
        *,
        velocities: np.ndarray | None = None,
        walls: np.ndarray | None = None,
        dt: float | None = None,
    ) -> np.ndarray:
        """Safe inputs for ``agents`` (indices into ``p``), shape ``(len(agents),)`` complex.

        ``p`` (n,) complex positions of every agent; ``u_nom`` (len(agents),) their nominal
        velocities; ``velocities`` (n,) the measured velocities of the agents that do not
        filter (default 0); ``walls`` ``(w, 4)`` rectangles ``(x0, x1, y0, y1)``.
        With the step ``dt`` the sensing radius grows to cover what can close in within one
        step, ``d_s + 2 dt (|u_i^nom| + max_j |v_j| + max_k |u_k^nom|)``: the linearised
        barrier is conservative for the constraints it has (the dropped ``dt^2 |u_i - u_j|^2``
        term only adds to h), so a pair is protected if it is in the set at the step's start.
        """
        p = np.asarray(p, dtype=complex)
        agents = np.asarray(agents, dtype=np.intp)
        u_nom = np.asarray(u_nom, dtype=complex)
        if u_nom.shape != agents.shape:
            raise ValueError(
                f"CBFSafetyFilter.filter: argument 'u_nom' must have shape "
                f"{agents.shape}, got {u_nom.shape}"
            )
        v = np.zeros(p.shape, complex) if velocities is None else np.asarray(velocities, complex)
        walls = np.zeros((0, 4)) if walls is None else np.asarray(walls, dtype=float).reshape(-1, 4)
        filtered = np.zeros(p.shape[0], dtype=bool)
        filtered[agents] = True
        self.stats = FilterStats()
        out = u_nom.copy()
        reach = (
            0.0
            if dt is None
            else 2.0
            * float(dt)
            * (float(np.max(np.abs(v), initial=0.0)) + float(np.max(np.abs(u_nom), initial=0.0)))
        )
        for a, i in enumerate(agents):
            radius = self.radius
            if dt is not None:
                radius = max(radius, self.d_s + reach + 2.0 * float(dt) * abs(u_nom[a]))
            rows, b = self.constraints(int(i), p, filtered, v, walls, radius)
            out[a] = self._solve(np.array([u_nom[a].real, u_nom[a].imag]), rows, b)
        return out

    def _solve(self, u0: np.ndarray, rows: np.ndarray, b: np.ndarray) -> complex:
        tol = 1e-12 * (1.0 + np.abs(b))
        slack = rows @ u0 - b
        if np.all(slack >= -tol):
            self.stats.kept += 1
            return complex(u0[0], u0[1])
        c = int(np.argmin(slack))
        a = rows[c]
        u1 = u0 + (b[c] - a @ u0) / (a @ a) * a
        if np.all(rows @ u1 - b >= -1e-9 * (1.0 + np.abs(b))):
            self.stats.projected += 1
            return complex(u1[0], u1[1])
        daqp = _daqp()
        H = np.eye(2)
        f = -u0
        up = np.full(b.shape, 1e30)
        x, _, flag, _ = daqp.solve(H, f, np.ascontiguousarray(rows), up, np.ascontiguousarray(b))
        if flag >= 1:
            self.stats.qp += 1
            return complex(x[0], x[1])
        sense = np.full(b.shape, 8, dtype=np.int32)
        x, _, flag, _ = daqp.solve(
            H, f, np.ascontiguousarray(rows), up, np.ascontiguousarray(b), sense
        )
        self.stats.soft += 1
        if flag < 1:
            return 0j
        return complex(x[0], x[1])

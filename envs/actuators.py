r"""Actuators of the velocity-commanded agents (``max_accel``, ``dynamics``, ``velocity_gain``).

The paper's agents are single integrators, ``p_i' = v_i`` with the command applied at once
(eq. sys). The env's agents with velocity actions (leader agents with
``leader_action="velocity"`` and follower agents) may instead go through the actuator
models of the core's per-agent simulator (:mod:`cplx_marl.perturb`, the same formulas):

- ``"single_integrator"`` with a finite ``max_accel``: the applied velocity moves towards
  the command by at most ``max_accel dt`` per step,
  ``v(t + dt) = v(t) + dv min(1, max_accel dt / |dv|)``, ``dv = v_cmd - v(t)``; where the
  bound does not bind, the applied velocity is the command itself (bit for bit).
- ``"double_integrator"``: ``dv/dt = a``, ``a = k_v (v_cmd - v)`` (``velocity_gain = k_v``)
  clipped to ``|a| <= max_accel``, semi-implicit Euler: ``v(t + dt) = v(t) + dt a``, then
  ``p(t + dt) = p(t) + dt v(t + dt)``.

Norms are Euclidean over an agent's d components. The actuator runs once per env step
(sample time dt, as the core's); the applied velocity is held over the physics substeps.
The velocity state of every agent is 0 at each reset (the agents start at rest, as
``env.v``). Scripted leaders, commander-driven leaders and analytical followers are not
actuated here (they follow the core's exact flows).
"""

from __future__ import annotations

import math

import numpy as np

from cplx_marl.perturb import Perturbations


class Actuators:
    """Velocity state and actuator step of B formations' n agents (module docstring).

    :meth:`apply` returns the applied velocities of some agent rows for a step and keeps
    them pending; :meth:`commit` makes them the state once the step has been accepted (a
    step refused for a non-finite state leaves the actuators as they were).
    """

    def __init__(self, perturbations: Perturbations, dt: float, batch: int, n: int, d: int) -> None:
        P = perturbations
        self.double = P.dynamics == "double_integrator"
        self.max_accel = float(P.max_accel)
        self.limited = math.isfinite(self.max_accel)
        self.k_v = float(P.velocity_gain)
        self.dt = float(dt)
        self.v = np.zeros((batch, n, d))
        self._pending: list[tuple[slice, np.ndarray]] = []

    def reset(self, idx: np.ndarray) -> None:
        """The agents of formations ``idx`` start at rest."""
        self.v[idx] = 0.0

    def apply(self, cmd: np.ndarray, rows: slice) -> np.ndarray:
        """Applied velocities ``(B, len(rows), d)`` for the commanded ones of agents ``rows``."""
        v = self.v[:, rows]
        if self.double:
            acc = self.k_v * (cmd - v)
            if self.limited:
                acc = self._clip(acc, self.max_accel)
            new = v + self.dt * acc
        else:
            dv = cmd - v
            size = np.sqrt(np.einsum("bik,bik->bi", dv, dv))[..., None]
            bound = self.max_accel * self.dt
            # the command itself where the bound does not bind (no rounding of v + (cmd - v))
            new = np.where(size > bound, v + dv * (bound / np.maximum(size, 1e-300)), cmd)
        self._pending.append((rows, new))
        return new

    @staticmethod
    def _clip(a: np.ndarray, bound: float) -> np.ndarray:
        size = np.sqrt(np.einsum("bik,bik->bi", a, a))[..., None]
        return np.where(size > bound, a * (bound / np.maximum(size, 1e-300)), a)

    def commit(self) -> None:
        """Make the pending applied velocities the state (after an accepted step)."""
        for rows, new in self._pending:
            self.v[:, rows] = new
        self._pending.clear()

    def discard(self) -> None:
        """Forget the pending velocities (a refused step)."""
        self._pending.clear()

r"""A CBF shield for follower agents: any follower policy, learned or analytical, filtered by
the per-agent CBF-QP of :mod:`cplx_marl.baselines.safety` on what each follower senses.

Eq. (ff1) has no term for the agents around a follower, and neither has a law learned on the
general follower observation: both steer by the two neighbours only. On a large formation a
follower far from its target can cross the path of another (docs/learned-followers.md,
"Collisions on large formations"). The shield is the control engineer's answer: leave the
law as it is and let a safety filter change its command only where a collision is coming.

At every step, every follower agent i solves the QP of
:class:`~cplx_marl.baselines.safety.CBFSafetyFilter` (distance ``distance`` times the env's
safety radius, class-K gain ``gamma``) around its command u_nom (the policy's action times
``max_follower_speed``), with the agents it senses: those within the filter's sensing radius
(``radius`` times the filter distance), grown to cover what can close in within one step of
dt. A sensed follower also runs the shield, so the two share the barrier's decrease
(reciprocal CBF); a sensed leader does not, so i takes the whole constraint with the
leader's measured velocity. What i needs is local: the positions of the agents near it,
which of them are leaders, and the leaders' velocities. The filtered velocity, divided by
``max_follower_speed`` and clipped to the action box, is the action the env receives.

The shield is a :class:`pettingzoo.utils.BaseParallelWrapper`: observations, rewards and
infos pass unchanged, so a trained follower loads as it was trained. It is planar, and it
filters velocities: under an acceleration limit or the double integrator the agent does not
follow the filtered velocity within a step, and the barrier is not guaranteed.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from pettingzoo.utils import BaseParallelWrapper

from cplx_marl.errors import FormationError

from .safety import CBFSafetyFilter

#: Defaults as in the core's perturbation study: filter distance 1.2 r_s, gamma 5/s, sensing
#: radius 4 filter distances (grown by one step of motion).
DEFAULT_DISTANCE = 1.2
DEFAULT_GAMMA = 5.0
DEFAULT_RADIUS = 4.0


class CBFShield(BaseParallelWrapper):
    """Follower actions through a per-agent CBF-QP on sensed agents (module docstring).

    Bad arguments, a 3-D env or an env without follower agents are a
    :class:`~cplx_marl.errors.FormationError` naming the argument.

    Parameters
    ----------
    env : ParallelEnv
        A ``formation_maneuver`` env (possibly wrapped) whose followers are agents, planar.
    distance : float
        Filter distance in units of the env's safety radius (default 1.2: a margin above it).
    gamma : float
        Class-K gain of the barrier, 1/s; ``gamma dt`` must be below 1.
    radius : float
        Sensing radius in units of the filter distance (default 4), grown by one step.
    """

    def __init__(
        self,
        env,
        distance: float = DEFAULT_DISTANCE,
        gamma: float = DEFAULT_GAMMA,
        radius: float = DEFAULT_RADIUS,
    ) -> None:
        super().__init__(env)
        base = env.unwrapped
        rc = base.resolved
        if rc.dim != 2:
            raise FormationError(f"CBFShield: planar formations only, got dim = {rc.dim}")
        for name, value in (("radius", radius), ("distance", distance), ("gamma", gamma)):
            if isinstance(value, bool) or not (np.isfinite(value) and value > 0):
                raise FormationError(f"CBFShield: argument '{name}' must be > 0, got {value!r}")
        if not radius > 1.0:
            raise FormationError(
                f"CBFShield: argument 'radius' must be > 1 (filter distances), got {radius!r}"
            )
        if not gamma * rc.dt < 1.0:
            raise FormationError(
                f"CBFShield: argument 'gamma' times dt must be < 1, got {gamma:g} x {rc.dt:g}"
            )
        if not rc.follower_agents:
            raise FormationError("CBFShield: the env has no follower agents to shield")
        #: Follower agent -> its row in the state (follower g is agent m + g).
        self.rows = {a: rc.ch.m + g for g, a in enumerate(rc.follower_agents)}
        d_s = float(distance) * float(rc.safety_radius)
        self.dt = float(rc.dt)
        self.max_speed = float(rc.max_follower_speed)
        self.filter = CBFSafetyFilter(d_s, float(gamma), sensing_radius=float(radius) * d_s)
        #: Actions the filter changed and actions it was asked about, since the last reset.
        self.changed = 0
        self.seen = 0

    def reset(self, seed=None, options=None):
        self.changed = self.seen = 0
        return super().reset(seed=seed, options=options)

    def step(self, actions: dict[str, Any]):
        return super().step(self.shield(actions))

    def shield(self, actions: dict[str, Any]) -> dict[str, Any]:
        """``actions`` with every live follower's action filtered."""
        base = self.env.unwrapped
        names = [a for a in actions if a in self.rows]
        if not names:
            return actions
        acts = np.stack([np.asarray(actions[a], dtype=float) for a in names])
        rows = np.array([self.rows[a] for a in names])
        p = base.x[:, 0] + 1j * base.x[:, 1]
        v = base.v[:, 0] + 1j * base.v[:, 1]  # the leaders' velocities enter the QP
        u0 = (acts[:, 0] + 1j * acts[:, 1]) * self.max_speed
        u = self.filter.filter(p, u0, rows, velocities=v, dt=self.dt)
        st = self.filter.stats
        self.seen += len(names)
        self.changed += st.projected + st.qp + st.soft
        out = dict(actions)
        filtered = np.clip(np.stack([u.real, u.imag], axis=1) / self.max_speed, -1.0, 1.0)
        for a, f, u_a, u0_a in zip(names, filtered, u, u0, strict=True):
            if u_a != u0_a:
                out[a] = f.astype(np.float32)
        return out

r"""One env step of the formation: leaders and followers on the core's channels.

The world is one complex channel (2-D) or a complex planar channel and a real height channel
(3-D, eq. comp3), each with its own constraint formation (W_f or M_f). Nothing here
re-derives the control laws: scripted leaders use
:func:`cplx_marl.dynamics.leader_exact_step` (the exact flow of eq. vi2), analytical
followers use :class:`cplx_marl.simulate.FollowerController` with the ``"exact"``
integrator (exact ff1, chattering-free backward-Euler ff3, docs/paper-notes.md#ff3-step), the
real-Laplacian laws use :class:`cplx_marl.affine.AffineFollowerController` with its
``"exact"`` step (through :class:`~cplx_marl.envs.follower_laws.RealLaplacianLaw`), and agents
move at the constant velocity their action sets over the step (``p += dt v``).

Positions at this boundary are world coordinates ``(B, n, d)`` float arrays (B formations,
batch axis first); inside, a list with one ``(B, n)`` array per channel (complex planar first).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence

import numpy as np

from cplx_marl.dynamics import leader_exact_step
from cplx_marl.formation import Formation
from cplx_marl.formation3d import Formation3D
from cplx_marl.simulate import FollowerController

#: Per-channel leader targets p_L* ``(B, m)`` at substep k of the step (k = 0..substeps).
SubstepTargets = Callable[[int], Sequence[np.ndarray]]


class Channels:
    """Conversion between world ``(..., n, d)`` arrays and the per-channel arrays."""

    def __init__(self, formation: Formation | Formation3D) -> None:
        self.formation = formation
        if isinstance(formation, Formation3D):
            self.dim = 3
            self.formations = (formation.xy, formation.z)
        else:
            self.dim = 2
            self.formations = (formation,)
        self.n = formation.n
        self.m = formation.m

    def split(self, x: np.ndarray) -> list[np.ndarray]:
        """World ``(..., n, d)`` (or any ``(..., d)``) to channel arrays ``(..., n)``."""
        x = np.asarray(x, dtype=float)
        if self.dim == 2:
            return [x[..., 0] + 1j * x[..., 1]]
        p, tau = self.formation.split(x)
        return [p, tau]

    def join(self, chans: Sequence[np.ndarray]) -> np.ndarray:
        """Channel arrays ``(..., n)`` to world ``(..., n, d)`` floats."""
        if self.dim == 2:
            z = chans[0]
            return np.stack([z.real, z.imag], axis=-1)
        return self.formation.join(chans[0], chans[1])


class FormationPhysics:
    """Advances B formations by one env step for any mix of scripted/agent leaders and followers.

    Parameters
    ----------
    formation : Formation or Formation3D
    follower_law, follower_gain : str, float
        Used for analytical followers (``None`` law: followers are agents).
    substeps : int
        The step ``dt`` is split into this many equal substeps; actions are held.
    real_law : RealLaplacianLaw, optional
        Analytical followers under a real-Laplacian law (then ``follower_law`` is its name).
        Those laws act on world coordinates with the same weight on every axis, so the
        followers step in world ``(B, n, d)`` arrays; only the leaders use the channels.

    Notes
    -----
    Every array carries the batch axis first; the core's steppers broadcast over it, so B
    formations cost one vectorised call per channel and substep.
    """

    def __init__(
        self,
        formation: Formation | Formation3D,
        follower_law: str | None,
        follower_gain: float,
        substeps: int = 1,
        real_law=None,
    ) -> None:
        self.ch = Channels(formation)
        self.substeps = int(substeps)
        self.real_law = real_law if follower_law is not None else None
        self.controllers = (
            None
            if follower_law is None or self.real_law is not None
            else [
                FollowerController(F, follower_law, follower_gain, "exact")
                for F in self.ch.formations
            ]
        )

    def step(
        self,
        x: np.ndarray,
        dt: float,
        *,
        leader_targets: SubstepTargets | None = None,
        leader_velocity: np.ndarray | None = None,
        follower_velocity: np.ndarray | None = None,
    ) -> np.ndarray:
        """World positions ``(B, n, d)`` one env step ``dt`` after the world positions ``x``.

        Exactly one of ``leader_targets`` (scripted leaders, eq. vi2 exact flow; called with
        the substep index ``k = 0..substeps``, it returns the per-channel leader targets
        ``(B, m)`` at ``t + k dt / substeps``) and ``leader_velocity`` (world ``(B, m, d)``)
        is given; ``follower_velocity`` (world ``(B, n_f, d)``) is given when the followers
        are agents, else the analytical controllers move them.
        """
        m = self.ch.m
        h = dt / self.substeps
        if leader_velocity is not None and follower_velocity is not None:
            # every agent moves at its commanded velocity: no channel algebra needed
            v = np.concatenate([leader_velocity, follower_velocity], axis=-2)
            for _ in range(self.substeps):
                x = x + h * v
            return x
        if self.real_law is not None and follower_velocity is None:
            return self._step_real_law(x, h, leader_targets, leader_velocity)
        chans = self.ch.split(x)
        vL = None if leader_velocity is None else self.ch.split(leader_velocity)
        vF = None if follower_velocity is None else self.ch.split(follower_velocity)
        nxt = leader_targets(0) if leader_targets is not None else None
        for k in range(self.substeps):
            if leader_targets is not None:
                now, nxt = nxt, leader_targets(k + 1)
                pL_next = [
                    leader_exact_step(c[..., :m], a, b, h)
                    for c, a, b in zip(chans, now, nxt, strict=True)
                ]
            else:
                pL_next = [c[..., :m] + h * v for c, v in zip(chans, vL, strict=True)]
            if vF is not None:
                pF_next = [c[..., m:] + h * v for c, v in zip(chans, vF, strict=True)]
            else:
                pF_next = [
                    ctrl.step(c, pl, h)
                    for ctrl, c, pl in zip(self.controllers, chans, pL_next, strict=True)
                ]
            chans = [
                np.concatenate([pl, pf], axis=-1) for pl, pf in zip(pL_next, pF_next, strict=True)
            ]
        return self.ch.join(chans)

    def _step_real_law(
        self,
        x: np.ndarray,
        h: float,
        leader_targets: SubstepTargets | None,
        leader_velocity: np.ndarray | None,
    ) -> np.ndarray:
        """:meth:`step` with analytical real-Laplacian followers (leaders as in :meth:`step`)."""
        m = self.ch.m
        nxt = leader_targets(0) if leader_targets is not None else None
        for k in range(self.substeps):
            xL = x[..., :m, :]
            if leader_targets is not None:
                now, nxt = nxt, leader_targets(k + 1)
                xL_next = self.ch.join(
                    [
                        leader_exact_step(c, a, b, h)
                        for c, a, b in zip(self.ch.split(xL), now, nxt, strict=True)
                    ]
                )
            else:
                xL_next = xL + h * leader_velocity
            x = np.concatenate([xL_next, self.real_law.step(x, xL_next, h)], axis=-2)
        return x

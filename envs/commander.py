r"""The ``maneuver`` action mode: one commander sets the rates of the parameters of eq. (ti).

The commander's action ``a`` in [-1, 1] sets, for one env step,

    d beta / dt = v_beta a[:d],   d ln h / dt = r_h a[d],   d theta / dt = r_theta a[d + 1],
    d delta_L / dt = v_s a[d + 2:]   (optional shape offsets, s_L = s_L0 + delta_L),

with h kept in ``scale_bounds``. The leaders' targets are eq. (pro),
``p_L* = beta + h e^{i theta} s_L`` (planar channel) and ``tau_L* = beta_tau + h s_tau,L``
(height channel, eq. ti1), and the leaders track them with the exact flow of eq. (vi2) --
the "maneuver policy" of the paper: only the leaders know beta, h, theta, s.

The parameters of B formations are held batch axis first (:class:`CommanderParams`).
"""

from __future__ import annotations

import math

import numpy as np

from cplx_marl.maneuver import compose_heights, compose_targets

from .physics import Channels

#: Rates of one step, batch first: ``(dbeta (B, d), dlog_h (B,), dtheta (B,), doff (B, m, d))``.
Rates = tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]


class CommanderParams:
    """beta (world ``(B, d)``), ln h ``(B,)``, theta ``(B,)``, shape offsets ``(B, m, d)``.

    Parameters
    ----------
    ch : Channels
    s_l0_world : array ``(m, d)``
        The leaders' start shape s_L0 (shared by the batch).
    beta0_world : array ``(d,)`` or ``(B, d)``
    h0, theta0 : float
    scale_bounds : (h_min, h_max)
    batch : int
        B, the number of formations.
    """

    def __init__(
        self,
        ch: Channels,
        s_l0_world: np.ndarray,
        beta0_world: np.ndarray,
        h0: float,
        theta0: float,
        scale_bounds: tuple[float, float],
        batch: int = 1,
    ) -> None:
        self.ch = ch
        self.s_L0 = np.asarray(s_l0_world, dtype=float)
        self.beta = np.broadcast_to(np.asarray(beta0_world, dtype=float), (batch, ch.dim)).copy()
        self.log_h = np.full(batch, math.log(h0))
        self.theta = np.full(batch, float(theta0))
        self.shape_offset = np.zeros((batch, *self.s_L0.shape))
        self.log_bounds = (math.log(scale_bounds[0]), math.log(scale_bounds[1]))

    def reset(self, idx: np.ndarray, beta0_world: np.ndarray, h0: float, theta0: float) -> None:
        """Start values for the formations ``idx`` (beta0 ``(d,)`` or ``(len(idx), d)``)."""
        self.beta[idx] = beta0_world
        self.log_h[idx] = math.log(h0)
        self.theta[idx] = theta0
        self.shape_offset[idx] = 0.0

    def subset(self, idx) -> CommanderParams:
        """The parameters of the formations ``idx`` (a copy; index or slice)."""
        sub = CommanderParams.__new__(CommanderParams)
        sub.__dict__.update(
            self.__dict__,
            beta=self.beta[idx],
            log_h=self.log_h[idx],
            theta=self.theta[idx],
            shape_offset=self.shape_offset[idx],
        )
        return sub

    def beta_world(self) -> np.ndarray:
        return self.beta

    def leader_targets(
        self, tau: float = 0.0, rates: Rates | None = None
    ) -> list[tuple[np.ndarray, np.ndarray]]:
        r"""Per-channel ``(p_L*, dp_L*)``, each ``(B, m)``, after holding ``rates`` for ``tau`` s.

        Eq. (pro) with the parameters advanced by ``tau`` times the rates (ln h clipped to the
        scale bounds; its rate is 0 where it sits on a bound).
        """
        beta, log_h, theta, off = self.beta, self.log_h, self.theta, self.shape_offset
        if rates is None:
            dbeta, dtheta, doff = np.zeros_like(beta), np.zeros_like(theta), np.zeros_like(off)
            dlog_h = np.zeros_like(log_h)
        else:
            dbeta, dlog_h, dtheta, doff = rates
            beta = beta + tau * dbeta
            log_h = np.clip(log_h + tau * dlog_h, *self.log_bounds)
            theta = theta + tau * dtheta
            off = off + tau * doff
            inside = (self.log_bounds[0] < log_h) & (log_h < self.log_bounds[1])
            dlog_h = np.where(inside, dlog_h, 0.0)
        h = np.exp(log_h)
        s = self.s_L0 + off
        out = []
        for c, (b, db, sc, dsc) in enumerate(
            zip(
                self.ch.split(beta[:, None]),
                self.ch.split(dbeta[:, None]),
                self.ch.split(s),
                self.ch.split(doff),
                strict=True,
            )
        ):
            # dh/dt = h d(ln h)/dt
            if c == 0:  # planar channel, eq. (ti)
                out.append(
                    compose_targets(b[:, 0], db[:, 0], h, dlog_h * h, theta, dtheta, sc, dsc)
                )
            else:  # height channel, eq. (ti1)
                out.append(compose_heights(b[:, 0], db[:, 0], h, dlog_h * h, sc, dsc))
        return out

    def advance(self, dt: float, rates: Rates) -> None:
        dbeta, dlog_h, dtheta, doff = rates
        self.beta = self.beta + dt * dbeta
        self.log_h = np.clip(self.log_h + dt * dlog_h, *self.log_bounds)
        self.theta = self.theta + dt * dtheta
        self.shape_offset = self.shape_offset + dt * doff

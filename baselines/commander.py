r"""Commander baseline (``leader_action="maneuver"``): follow a reference of beta, h, theta.

The commander sets rates (module :mod:`cplx_marl.envs.commander`). Tracking a reference
``(beta_r, ln h_r, theta_r)`` with feed-forward and proportional feedback,

    d beta/dt = dbeta_r + k (beta_r - beta),  d ln h/dt = dln h_r + k (ln h_r - ln h),
    d theta/dt = dtheta_r + k (theta_r - theta),

the parameter errors decay as exp(-k t) while the rates stay inside the action box. In
``track`` the reference is the scenario maneuver, given in the observation; in ``passage``
it is the keyframed plan of :class:`cplx_marl.envs.tasks.PassageTask`, rebuilt from the
observed mission (as :class:`~cplx_marl.baselines.leaders.PassageLeaderPolicy` does). A
batch of observations keeps one plan per row (rebuilt when that row's mission changes) and
evaluates all rows in one vectorised pass; one observation is a batch of one.
"""

from __future__ import annotations

import math

import numpy as np

from cplx_marl.envs.physics import Channels

from .base import blocks
from .leaders import PlanCache


class CommanderPolicy:
    """Reference-tracking commander; ``predict`` returns the normalised rates.

    Parameters
    ----------
    ch : Channels
    layout : commander observation layout
    max_rates : (translation speed, ln-scale rate, rotation rate)
        The env's action scaling (``max_leader_speed``, ``max_scale_rate``,
        ``max_rotation_rate``).
    n_shape : int
        Number of shape-rate action entries (kept at 0: the baseline holds the shape).
    planner : PassageTask or None
        For ``passage``: the planner whose :meth:`plan` gives the reference.
    gain : float
        k, in 1/s.
    """

    def __init__(
        self,
        ch: Channels,
        layout,
        max_rates: tuple[float, float, float],
        n_shape: int = 0,
        planner=None,
        gain: float = 2.0,
    ) -> None:
        self.ch, self.b = ch, blocks(layout)
        self.v_max, self.r_h, self.r_th = (float(x) for x in max_rates)
        self.n_shape, self.planner, self.k = int(n_shape), planner, float(gain)
        self.cache = PlanCache(planner) if planner is not None else None

    def _passage_batch(self, obs: np.ndarray) -> np.ndarray:
        """``passage``: the rates for observations ``(b, k)``, one plan per row."""
        b, d, k = self.b, self.ch.dim, self.k
        beta = obs[:, b["beta"]]
        log_h = obs[:, b["log_scale"]][:, 0]
        cs = obs[:, b["cos_sin_theta"]]
        theta = np.arctan2(cs[:, 1], cs[:, 0])
        t = obs[:, b["time"]][:, 0]
        mission = np.concatenate(
            [
                beta + obs[:, b["to_start"]],
                beta + obs[:, b["to_gap_center"]],
                beta + obs[:, b["to_goal"]],
                obs[:, b["gap_width_thickness_goal_radius"]],
            ],
            axis=1,
        )
        p = self.cache.plans(mission).parameters(np.asarray(t, dtype=float))
        if d == 2:
            (br, dbr) = p["beta"]
            beta_r = np.stack([br.real, br.imag], axis=-1)
            dbeta_r = np.stack([dbr.real, dbr.imag], axis=-1)
        else:
            F3 = self.ch.formation
            (bp, dbp), (bt, dbt) = p["beta_p"], p["beta_tau"]
            beta_r = F3.join(bp[:, None], bt[:, None])[:, 0]
            dbeta_r = F3.join(dbp[:, None], dbt[:, None])[:, 0]
        (h, dh), (theta_r, dth_r) = p["h"], p["theta"]
        dlog = np.log(h) - log_h
        dth = (theta_r - theta + math.pi) % (2 * math.pi) - math.pi
        action = np.concatenate(
            [
                (dbeta_r + k * (beta_r - beta)) / self.v_max,
                ((dh / h + k * dlog) / self.r_h)[:, None],
                ((dth_r + k * dth) / self.r_th)[:, None],
                np.zeros((obs.shape[0], self.n_shape)),
            ],
            axis=1,
        )
        return np.clip(action, -1.0, 1.0).astype(np.float32)

    def predict(self, observation, state=None, episode_start=None, deterministic=True):
        """``(rates, None)`` for one observation ``(k,)`` or a batch ``(b, k)``.

        One vectorised evaluation either way: in ``track`` the reference is in each row, in
        ``passage`` each row has its plan (rebuilt when its observed mission changes).
        """
        obs = np.asarray(observation, dtype=float)
        batch = self._track_batch if "reference_beta_minus_beta" in self.b else self._passage_batch
        if obs.ndim == 2:
            return batch(obs), None
        return batch(obs[None])[0], None

    def _track_batch(self, obs: np.ndarray) -> np.ndarray:
        """``track``: the rates for observations ``(b, k)``, elementwise over the rows."""
        b, k = self.b, self.k

        def rate(name: str, err: str, scale: float) -> np.ndarray:
            return (obs[:, b[f"reference_{name}_rate"]] + k * obs[:, b[f"reference_{err}"]]) / scale

        out = np.concatenate(
            [
                rate("beta", "beta_minus_beta", self.v_max),
                rate("log_scale", "log_scale_ratio", self.r_h),
                rate("theta", "theta_minus_theta", self.r_th),
                np.zeros((obs.shape[0], self.n_shape)),
            ],
            axis=1,
        )
        return np.clip(out, -1.0, 1.0).astype(np.float32)

r"""Follower baselines: the distributed follower laws, per agent, from one observation.

Complex Laplacian (``follower_law`` ff1 / ff3). The observation gives the relative positions
``d_j = p_j - p_i``, ``d_k = p_k - p_i``, the constant weights (eq. weight), the neighbours'
velocities over the last step and the messages gamma_gil of eq. (disj) (see
:mod:`cplx_marl.envs.observations`). Each channel (the complex plane; in 3-D also the real
height axis with its real weights) is handled alike.

* :class:`FollowerFF1Policy`, eq. (ff1):
  ``v_i = [w_ij (v_j + a d_j) + w_ik (v_k + a d_k)] / (w_ij + w_ik)`` with
  ``a = (1 - exp(-alpha_1 dt)) / dt`` (-> alpha_1 as dt -> 0): the exact discretisation,
  under which the follower's constraint residual decays by ``exp(-alpha_1 dt)`` per step
  when the neighbours keep their velocity (the per-agent form of the core's exact ff1 step).
  The neighbours' velocities are those of the previous step, a one-step delay.
  With ``delay_steps = k`` (a known packet delay, the env's ``delay_steps``) the follower
  predicts each neighbour over the k steps its packet is late, at the packet's velocity:
  ``d_j -> d_j + k dt v_j``, i.e. the velocity term gets the factor ``1 + a k dt``
  (docs/learned-followers.md, "A known delay"); ``k = 0`` is eq. (ff1) unchanged.
  With ``age_compensation`` (an env with ``link_age``) it predicts each neighbour over the
  age ``tau_j`` its held packet has, read from the observation: the factor ``1 + a tau_j``
  per link, which is the known-delay factor under a pure delay and also covers packets
  held after a loss (docs/learned-followers.md, "Packet age").
* :class:`FollowerFF3Policy`, eq. (ff3): ``u_i = gamma_ijk + sum_g gamma_gil``,
  ``v_i = u_i + alpha_2 F(u_i)``. Explicit in time, so at step dt it chatters in a band of
  about ``alpha_2 dt`` (docs/paper-notes.md#explicit-schemes); analytical followers (the core's
  backward-Euler step) do not. ``boundary_layer > 0`` saturates F: ``u / max(|u|, phi)``.

Real Laplacian (``follower_law`` barycentric[_ff] / stress[_ff];
:mod:`cplx_marl.envs.follower_laws`). The observation gives the relative positions
``d_j = p_j - p_i`` of the method's neighbours, their weights ``c_ij`` (barycentric
coordinates a_ij, or stresses omega_ij) and, for the ``_ff`` laws, their velocities; the
residual is ``eps_i = -sum_j c_ij d_j`` and ``gamma_i = sum_j c_ij`` (1 for barycentric
coordinates). :class:`BarycentricFollowerPolicy` and :class:`StressFollowerPolicy` compute

* feed-forward (Han et al.; Zhao 2018 with neighbour velocities):
  ``v_i = (sum_j c_ij v_j - a eps_i) / gamma_i``, ``a = (1 - exp(-k dt)) / dt``: per agent,
  the row of ``L_ff v_F + L_fl v_L = -k L_f p`` with the exact discretisation (eps_i decays
  by ``exp(-k dt)`` per step when the neighbours keep their velocity, as the core's exact
  step makes ``L_f p`` decay), one step of delay on the neighbours' velocities;
* relative positions only: ``v_i = -a_i eps_i / gamma_i``, ``a_i = (1 - exp(-k gamma_i dt))
  / dt``: the exact flow of ``p_i' = -k eps_i`` over one step with the neighbours held,
  -> ``-k eps_i`` as dt -> 0.

Every law here is elementwise over agents, so ``predict`` on a batch ``(b, k)`` is one
vectorised evaluation (:class:`~cplx_marl.baselines.base.BaselinePolicy`).
"""

from __future__ import annotations

import math

import numpy as np

from cplx_marl.dynamics import unit
from cplx_marl.envs.physics import Channels

from .base import BaselinePolicy, blocks


class _FollowerPolicy(BaselinePolicy):
    def __init__(
        self, ch: Channels, layout, max_speed: float, max_readers: int, length_scale: float = 1.0
    ) -> None:
        self.ch, self.max_speed, self.R = ch, float(max_speed), int(max_readers)
        self.b = blocks(layout)
        #: Length unit of the observation (the general layout's nominal size R, else 1):
        #: lengths and velocities are multiplied by it, weights and messages divided.
        self.L = float(length_scale)

    def _parts(self, obs: np.ndarray):
        """Per channel, over the rows ``(b,)``: ``(d_j, d_k, w_ij, w_ik, v_j, v_k, messages
        (b, R), mask (b, R))``."""
        b, ch = self.b, self.ch
        dj = ch.split(obs[:, b["neighbor_j_minus_self"]])
        dk = ch.split(obs[:, b["neighbor_k_minus_self"]])
        vj = ch.split(obs[:, b["neighbor_j_velocity"]])
        vk = ch.split(obs[:, b["neighbor_k_velocity"]])
        w = obs[:, b["weights"]]
        weights = [(w[:, 0] + 1j * w[:, 1], w[:, 2] + 1j * w[:, 3])]
        msg = obs[:, b["messages"]].reshape(obs.shape[0], self.R, -1)
        msgs = [msg[..., 0] + 1j * msg[..., 1]]
        if ch.dim == 3:
            weights.append((w[:, 4], w[:, 5]))
            msgs.append(msg[..., 2])
        mask = obs[:, b["message_mask"]]
        L = self.L
        return [
            (
                L * dj[c],
                L * dk[c],
                weights[c][0] / L,
                weights[c][1] / L,
                L * vj[c],
                L * vk[c],
                msgs[c] / L,
                mask,
            )
            for c in range(len(ch.formations))
        ]


class FollowerFF1Policy(_FollowerPolicy):
    """Eq. (ff1) per follower agent, with the exact-discretisation gain (module docstring)."""

    def __init__(
        self,
        ch: Channels,
        layout,
        max_speed: float,
        max_readers: int,
        alpha_1: float,
        dt: float,
        length_scale: float = 1.0,
        delay_steps: int = 0,
        age_compensation: bool = False,
    ) -> None:
        super().__init__(ch, layout, max_speed, max_readers, length_scale)
        if age_compensation and "link_age" not in self.b:
            raise ValueError(
                "age_compensation reads the follower observation's link_age block: build the "
                "env with observation_layout='general' and link_age=True"
            )
        if age_compensation and delay_steps:
            raise ValueError("age_compensation and delay_steps: the packet ages include the delay")
        self.age = bool(age_compensation)
        if not alpha_1 > 0:
            raise ValueError(f"alpha_1 of eq. (ff1) must be > 0, got {alpha_1}")
        if isinstance(delay_steps, bool) or not isinstance(delay_steps, int) or delay_steps < 0:
            raise ValueError(f"delay_steps must be an integer >= 0, got {delay_steps!r}")
        self.alpha_1, self.dt = float(alpha_1), float(dt)
        self.a = -math.expm1(-self.alpha_1 * self.dt) / self.dt
        #: Feed-forward factor: 1, or 1 + a k dt under a known delay of k steps (docstring).
        self.c = 1.0 + self.a * delay_steps * self.dt

    def act_batch(self, obs: np.ndarray) -> np.ndarray:
        out = []
        cj = ck = self.c
        if self.age:  # per-link packet ages (s): predict each neighbour over its own
            tau = obs[:, self.b["link_age"]]
            cj, ck = 1.0 + self.a * tau[:, 0], 1.0 + self.a * tau[:, 1]
        for dj, dk, wj, wk, vj, vk, _, _ in self._parts(obs):
            a = self.a
            out.append((wj * (cj * vj + a * dj) + wk * (ck * vk + a * dk)) / (wj + wk))
        return self.ch.join(out)


class FollowerFF3Policy(_FollowerPolicy):
    """Eq. (ff3) per follower agent from relative positions and received messages."""

    def __init__(
        self,
        ch: Channels,
        layout,
        max_speed: float,
        max_readers: int,
        alpha_2: float,
        boundary_layer: float = 0.0,
        length_scale: float = 1.0,
    ) -> None:
        super().__init__(ch, layout, max_speed, max_readers, length_scale)
        if not alpha_2 >= 0:
            raise ValueError(f"alpha_2 of eq. (ff3) must be >= 0, got {alpha_2}")
        self.alpha_2, self.phi = float(alpha_2), float(boundary_layer)

    def act_batch(self, obs: np.ndarray) -> np.ndarray:
        out = []
        for dj, dk, wj, wk, _, _, msg, mask in self._parts(obs):
            u = np.conj(wj + wk) * (wj * dj + wk * dk) + np.sum(mask * msg, axis=-1)
            sat = unit(u) if self.phi == 0 else u / np.maximum(np.abs(u), self.phi)
            out.append(u + self.alpha_2 * sat)
        return self.ch.join(out)


class _RealLaplacianFollowerPolicy(BaselinePolicy):
    """A real-Laplacian follower law per agent (module docstring), from its observation.

    Parameters
    ----------
    layout : list of (name, size)
        The follower observation layout of an env with this ``follower_law``
        (``env.obs_model.layout("follower")``).
    max_speed : float
        The env's ``max_follower_speed``.
    gain : float
        k > 0 (the env's ``follower_gain``).
    dt : float
        The env step.
    feedforward : bool
        The ``_ff`` law (needs the ``neighbor_velocities`` block) or the relative one.
    """

    family = ""

    def __init__(self, layout, max_speed: float, gain: float, dt: float, feedforward: bool) -> None:
        self.b = b = blocks(layout)
        need = {"neighbors_minus_self", "neighbor_weights", "neighbor_mask"}
        if feedforward:
            need.add("neighbor_velocities")
        missing = sorted(need - set(b))
        if missing:
            raise ValueError(
                f"{type(self).__name__}: the follower observation has no "
                f"{', '.join(missing)} block: build the env with follower_law="
                f"{self.family + ('_ff' if feedforward else '')!r}"
            )
        if not (math.isfinite(gain) and gain > 0):
            raise ValueError(f"{type(self).__name__}: gain k must be finite and > 0, got {gain}")
        self.K = b["neighbor_weights"].stop - b["neighbor_weights"].start
        self.d = (b["neighbors_minus_self"].stop - b["neighbors_minus_self"].start) // self.K
        self.max_speed, self.gain, self.dt = float(max_speed), float(gain), float(dt)
        self.feedforward = bool(feedforward)
        self.a = -math.expm1(-self.gain * self.dt) / self.dt

    def act_batch(self, obs: np.ndarray) -> np.ndarray:
        b, K, d, n = self.b, self.K, self.d, obs.shape[0]
        c = obs[:, b["neighbor_weights"]] * obs[:, b["neighbor_mask"]]
        gamma = c.sum(axis=1)
        rel = obs[:, b["neighbors_minus_self"]].reshape(n, K, d)
        pull = (c[..., None] * rel).sum(axis=1)  # -eps_i
        if self.feedforward:
            vel = obs[:, b["neighbor_velocities"]].reshape(n, K, d)
            return ((c[..., None] * vel).sum(axis=1) + self.a * pull) / gamma[:, None]
        a_i = -np.expm1(-self.gain * gamma * self.dt) / self.dt
        return (a_i / gamma)[:, None] * pull


class BarycentricFollowerPolicy(_RealLaplacianFollowerPolicy):
    """Han et al.'s barycentric-coordinate follower law (``follower_law="barycentric[_ff]"``)."""

    family = "barycentric"


class StressFollowerPolicy(_RealLaplacianFollowerPolicy):
    """Zhao 2018's stress-matrix follower law (``follower_law="stress[_ff]"``)."""

    family = "stress"

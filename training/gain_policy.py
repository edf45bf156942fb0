r"""A follower policy with the structure of eq. (ff1): learned complex gains on its two terms.

Why a structured policy
-----------------------
Across formations, eq. (ff1) multiplies the constant complex weights w_ij, w_ik by the
neighbours' relative positions and velocities. An MLP on the general follower observation
(:mod:`cplx_marl.envs.follower_general`) has to learn that bilinear map from samples, and in
the random-formation study it did not (models/README.md, study 2). This policy computes the
two complex terms of eq. (ff1) from the observation exactly, the way the law's structure
says, and learns only how to combine them:

* ``z_p = [w_ij (p_j - p_i) + w_ik (p_k - p_i)] / (w_ij + w_ik) / R`` (the layout's
  ``ff1_term`` block, the follower's constraint residual);
* ``z_v = (w_ij v_j + w_ik v_k) / (w_ij + w_ik) / R`` (from the ``weights`` and
  ``neighbor_*_velocity`` blocks);
* the action mean is ``g_v z_v + g_p z_p`` (complex products; the action's x and y are its
  real and imaginary parts), with ``g = g0 + dg(q)``: learned constants ``g0`` plus a
  correction from a small MLP on rotation-invariant features
  ``q = (|z_p|, |z_v|, Re(z_p conj z_v), Im(z_p conj z_v))`` (scaled by ``feature_scale``).

Per-agent eq. (ff1) is ``g_v = 1 / sigma``, ``g_p = a / sigma``, ``a = (1 - exp(-alpha_1
dt)) / dt`` and ``sigma = max_follower_speed / R`` (the action is the velocity over
``max_follower_speed``). ``init="ff1"`` starts the constants there (the policy starts as the
law and learns a correction: a residual policy, reported as such); ``init="zero"`` starts
them at 0 (it must find the law from the reward). The last MLP layer starts at 0 in both, so
``dg = 0`` at the start.

Properties that follow from the structure, whatever was learned (tests check them):
rotating the formation rotates the action (equivariance), and the action is 0 when both terms
are 0 (a formation at rest at its targets is a fixed point), so the steady-state error has
no floor from an offset, which an MLP's bias gives it.

With ``sensing = k > 0`` (the env's ``follower_sensing``, the layout's ``nearby`` block) the
action mean gets a third, learned term that steers around the sensed agents:

``sum_a  s * max(0, c_a) * g_a(q_a) * (-d_a / |d_a|)``

over the occupied slots, with ``d_a`` the sensed agent's relative position and ``c_a`` its
approach per step along ``d_a`` (both in units of the safety radius, from the relative
velocity), ``s`` the layout's ``sensing_scale`` (the action that moves the follower by one
safety radius in a step) and ``g_a`` a complex coefficient from a small MLP on the slot's
rotation-invariant features ``q_a = (|d_a|, c_a, tangential approach)``. ``g_a = 1`` would
cancel the approach in one step, a real ``g_a`` pushes straight away, an imaginary part
steers around. The term is 0 for agents that keep their distance, so the fixed point at the
targets stays exact and the equivariance holds; its last layer starts at 0 (no avoidance at
the start: it is learned from the collision reward).

With ``age = True`` (the env's ``link_age``, the layout's ``link_age`` block of packet ages
``tau_j``, ``tau_k`` in seconds) the action mean gets a third term ``g_a z_a`` with

``z_a = (w_ij tau_j v_j + w_ik tau_k v_k) / (w_ij + w_ik) / R``,

how far the neighbours have moved, at their packets' velocities, since they sent them. A
learned complex constant ``g_a`` (it starts at 0) weighs it; ``g_a = g_p`` predicts each
neighbour over its packet's age, the ``ff1-dc`` compensation with the age of each link in
place of a known delay. The term is 0 for fresh packets and for a formation at rest, so
the fixed point and the equivariance stay.

With ``saturation = z_s > 0`` the position term saturates: ``g_p z_p / (1 + |z_p| / z_s)``
in place of ``g_p z_p``, with ``z_s`` learned (the parameter is ``log z_s``). Near the
targets (``|z_p| << z_s``) the law is the linear one, so the local gain, the fixed point, the
steady state and the equivariance are unchanged; far from them the position term's share
of the speed is at most ``|g_p| z_s`` of the speed bound. Why: on the largest formations the
start's constraint residuals, driven out at a high position gain, move close pairs into
each other within the first tenth of a second (docs/learned-followers.md, "Saturating the
position term"); a saturated term drives them out more slowly while keeping the high gain
that makes the steady state small. The cap binds on any large residual, not only the start's:
on a formation whose maneuver the feed-forward does not carry the followers lag (same
section, measured on ``paper_2d``).

The critic is SB3's MLP on the whole observation. The policy needs the raw (un-normalised)
observation, so train it with ``normalize_obs = false`` (the general layout is already scaled
by R); reward normalisation is unaffected.
"""

from __future__ import annotations

import math
from typing import Any

import torch as th
from stable_baselines3.common.policies import ActorCriticPolicy
from torch import nn

from cplx_marl.envs.follower_general import SENSED_SIZE

#: Offsets of the blocks this policy reads in the general follower layout
#: (cplx_marl.envs.follower_general.general_follower_layout).
W_J, W_K, V_J, V_K, Z_P = 4, 6, 8, 10, 12
INITS = ("ff1", "zero", "feedforward")


def _cmul(ar, ai, br, bi):
    return ar * br - ai * bi, ar * bi + ai * br


class GainExtractor(nn.Module):
    """Actor: the structured action mean (module docstring); critic: an MLP on the obs."""

    def __init__(
        self,
        obs_dim: int,
        net_arch: list[int],
        g0: tuple[float, float],
        feature_scale: float,
        gain_hidden: int = 32,
        sensing: int = 0,
        age: bool = False,
        saturation: float | None = None,
    ) -> None:
        super().__init__()
        self.latent_dim_pi = 2
        self.feature_scale = float(feature_scale)
        self.sensing = int(sensing)
        #: Start of the layout's ``nearby`` block (it, ``own_velocity`` and ``sensing_scale``
        #: end the layout).
        self.nearby_at = obs_dim - SENSED_SIZE * self.sensing - 3
        self.age = bool(age)
        #: Start of the ``link_age`` block (just before the sensing block, or last).
        self.age_at = (self.nearby_at if self.sensing else obs_dim) - 2
        if self.sensing:
            self.avoid_net = nn.Sequential(
                nn.Linear(3, gain_hidden), nn.Tanh(), nn.Linear(gain_hidden, 2)
            )
            nn.init.zeros_(self.avoid_net[-1].weight)
            nn.init.zeros_(self.avoid_net[-1].bias)
        # g0 = (g_v, g_p[, g_a]), each complex: (re, im) pairs; g_a starts at 0
        start = [g0[0], 0.0, g0[1], 0.0] + ([0.0, 0.0] if self.age else [])
        self.g0 = nn.Parameter(th.tensor(start, dtype=th.float32))
        #: ``log z_s`` of the saturated position term (module docstring), or None (linear)
        self.log_zsat = (
            None
            if saturation is None
            else nn.Parameter(th.tensor(math.log(float(saturation)), dtype=th.float32))
        )
        self.gain_net = nn.Sequential(
            nn.Linear(4, gain_hidden), nn.Tanh(), nn.Linear(gain_hidden, 4)
        )
        nn.init.zeros_(self.gain_net[-1].weight)
        nn.init.zeros_(self.gain_net[-1].bias)
        layers: list[nn.Module] = []
        last = obs_dim
        for h in net_arch:
            layers += [nn.Linear(last, h), nn.Tanh()]
            last = h
        self.value_net = nn.Sequential(*layers)
        self.latent_dim_vf = last

    @staticmethod
    def _weighted(obs: th.Tensor, sj: th.Tensor, sk: th.Tensor) -> tuple[th.Tensor, th.Tensor]:
        """``(w_ij sj v_j + w_ik sk v_k) / (w_ij + w_ik)`` (real, imaginary part) of the
        observation rows, ``sj``, ``sk`` real factors per row."""
        wjr, wji, wkr, wki = (obs[:, i] for i in (W_J, W_J + 1, W_K, W_K + 1))
        nr, ni = _cmul(wjr, wji, sj * obs[:, V_J], sj * obs[:, V_J + 1])
        mr, mi = _cmul(wkr, wki, sk * obs[:, V_K], sk * obs[:, V_K + 1])
        dr, di = wjr + wkr, wji + wki
        den = dr * dr + di * di  # |w_ij + w_ik|^2 > 0 for a localizable formation
        return _cmul(nr + mr, ni + mi, dr / den, -di / den)

    def terms(self, obs: th.Tensor) -> tuple[th.Tensor, th.Tensor, th.Tensor, th.Tensor]:
        """``(Re z_v, Im z_v, Re z_p, Im z_p)`` of the observation rows."""
        zvr, zvi = self._weighted(obs, 1.0, 1.0)
        return zvr, zvi, obs[:, Z_P], obs[:, Z_P + 1]

    def forward_actor(self, obs: th.Tensor) -> th.Tensor:
        zvr, zvi, zpr, zpi = self.terms(obs)
        s = self.feature_scale
        q = th.stack(
            [
                th.hypot(zpr, zpi) * s,
                th.hypot(zvr, zvi) * s,
                (zpr * zvr + zpi * zvi) * s * s,
                (zpi * zvr - zpr * zvi) * s * s,
            ],
            dim=1,
        )
        g = self.g0[:4] + self.gain_net(th.tanh(q))
        ar, ai = _cmul(g[:, 0], g[:, 1], zvr, zvi)
        br, bi = _cmul(g[:, 2], g[:, 3], zpr, zpi)
        if self.log_zsat is not None:
            f = 1.0 / (1.0 + th.hypot(zpr, zpi) * th.exp(-self.log_zsat))
            br, bi = br * f, bi * f
        mean = th.stack([ar + br, ai + bi], dim=1)
        if self.age:
            zar, zai = self.age_term(obs)
            cr, ci = _cmul(self.g0[4], self.g0[5], zar, zai)
            mean = mean + th.stack([cr, ci], dim=1)
        if self.sensing:
            mean = mean + self.avoidance(obs)
        return mean

    def age_term(self, obs: th.Tensor) -> tuple[th.Tensor, th.Tensor]:
        """``(Re z_a, Im z_a)``: the neighbours' motion over their packets' ages (module
        docstring)."""
        return self._weighted(obs, obs[:, self.age_at], obs[:, self.age_at + 1])

    def avoidance(self, obs: th.Tensor) -> th.Tensor:
        """The sensing term of the action mean (module docstring), ``(N, 2)``."""
        k, o = self.sensing, self.nearby_at
        slots = obs[:, o : o + SENSED_SIZE * k].reshape(-1, k, SENSED_SIZE)
        scale = obs[:, -1:]  # sensing_scale
        d, u, mask = slots[..., 0:2], slots[..., 2:4], slots[..., 4]
        dist = th.linalg.vector_norm(d, dim=-1).clamp_min(1e-6)
        hr, hi = d[..., 0] / dist, d[..., 1] / dist  # unit vector towards the sensed agent
        closing = -(hr * u[..., 0] + hi * u[..., 1])
        tangential = hr * u[..., 1] - hi * u[..., 0]
        g = self.avoid_net(th.stack([dist, closing, tangential], dim=-1))
        w = mask * th.relu(closing)
        pr, pi = _cmul(g[..., 0], g[..., 1], -hr, -hi)
        return scale * th.stack([(w * pr).sum(dim=1), (w * pi).sum(dim=1)], dim=1)

    def forward_critic(self, obs: th.Tensor) -> th.Tensor:
        return self.value_net(obs)

    def forward(self, obs: th.Tensor) -> tuple[th.Tensor, th.Tensor]:
        return self.forward_actor(obs), self.forward_critic(obs)


class FF1GainPolicy(ActorCriticPolicy):
    """SB3 ``ActorCriticPolicy`` whose action mean is :class:`GainExtractor`'s structured one.

    Extra keyword arguments (``policy_kwargs``): ``g0`` (the initial ``(g_v, g_p)``, real),
    ``feature_scale``, ``gain_hidden``, ``sensing`` (k slots of the layout's ``nearby``
    block; 0: no avoidance term), ``age`` (the layout has the ``link_age`` block: the
    packet-age term), ``saturation`` (the saturated position term's initial ``z_s``; None:
    linear).
    """

    def __init__(
        self,
        *args: Any,
        g0: tuple[float, float] = (0.0, 0.0),
        feature_scale: float = 10.0,
        gain_hidden: int = 32,
        sensing: int = 0,
        age: bool = False,
        saturation: float | None = None,
        **kwargs: Any,
    ) -> None:
        self._g0 = (float(g0[0]), float(g0[1]))
        self._feature_scale = float(feature_scale)
        self._gain_hidden = int(gain_hidden)
        self._sensing = int(sensing)
        self._age = bool(age)
        self._saturation = None if saturation is None else float(saturation)
        kwargs.setdefault("ortho_init", False)  # GainExtractor initialises itself
        super().__init__(*args, **kwargs)

    def _build_mlp_extractor(self) -> None:
        arch = self.net_arch
        vf = arch.get("vf", [64, 64]) if isinstance(arch, dict) else list(arch)
        self.mlp_extractor = GainExtractor(
            self.features_dim,
            vf,
            self._g0,
            self._feature_scale,
            self._gain_hidden,
            self._sensing,
            self._age,
            self._saturation,
        )

    def _build(self, lr_schedule) -> None:
        super()._build(lr_schedule)
        # the extractor's actor output is already the action mean
        self.action_net = nn.Identity()
        self.optimizer = self.optimizer_class(
            self.parameters(), lr=lr_schedule(1), **self.optimizer_kwargs
        )

    def _get_constructor_parameters(self) -> dict[str, Any]:
        data = super()._get_constructor_parameters()
        data.update(
            g0=self._g0,
            feature_scale=self._feature_scale,
            gain_hidden=self._gain_hidden,
            sensing=self._sensing,
            age=self._age,
            saturation=self._saturation,
        )
        return data


def ff1_gains(alpha_1: float, dt: float, max_follower_speed: float, size: float) -> tuple:
    """``(g_v, g_p)`` of per-agent eq. (ff1) in this policy's units (module docstring)."""
    a = -math.expm1(-alpha_1 * dt) / dt
    sigma = max_follower_speed / size
    return 1.0 / sigma, a / sigma

r"""Delayed and lossy follower links: the packets follower agents hold (``delay_steps``,
``message_dropout``).

The information model is the core's (:mod:`cplx_marl.perturb`, module docstring): follower
i receives one packet per link and step -- from each neighbour j, k its position and last
applied velocity, and from every follower g that reads it the eq. (disj) message gamma_gil.
Its own position is known at once.

- ``delay_steps = k``: every packet is k steps old: ``p_j(t - k)``, ``v_j(t - k)`` and
  gamma_gil computed by g from the positions at ``t - k``; i observes
  ``p_j(t - k) - p_i(t)``. A ring buffer of the last k + 1 states serves them; it is filled
  with the initial state at reset, so before k steps exist the packets carry the initial
  state (positions at reset, velocities 0).
- ``message_dropout = q``: after every step each (follower, link) packet is lost with
  probability q, independently (the neighbour links carry position and velocity together;
  each reader slot is one link); the follower then holds the last packet it got on that
  link. The packets of the reset observation always arrive (as the core's first step).
  The losses come from one generator per formation, seeded from the reset seed on a stream
  of its own, so the observation noise and every other draw are those of the run without
  dropout, and ``reset(seed=s)`` replays the same losses.
- a range ``[lo, hi]`` of either (``delay_steps``: integers, inclusive; ``message_dropout``:
  uniform): each formation draws its level at every reset, from a generator of its own
  seeded from the reset seed on a third stream (a reset without a seed draws on), so a
  fixed level draws nothing and is the run without ranges bit for bit. The ring buffer is
  ``hi + 1`` deep; the episode's levels are :attr:`FollowerLinks.delay` and
  :attr:`FollowerLinks.dropout`.

:class:`FollowerLinks` keeps the ring buffer and the held packets of B formations; the
engine (:class:`~cplx_marl.envs.batched.FormationBatch`) pushes each new state after a step
and builds the follower observations from the held packets and the current own positions
(:meth:`~cplx_marl.envs.observations.ObservationModel.followers_from_links`).
"""

from __future__ import annotations

import numpy as np

from cplx_marl.perturb import Perturbations

from .observations import FollowerPackets, ObservationModel

#: Second entropy word of the dropout generators' seeds (``[seed, DROPOUT_STREAM]``): a
#: stream apart from the formation's own generator (initial state, observation noise).
DROPOUT_STREAM = 0x70AC


#: Second entropy word of the failure generators' seeds (``[seed, FAILURE_STREAM]``): which
#: followers fail and when, apart from every other draw (``failures = 0`` changes none).
FAILURE_STREAM = 0xFA11

#: Second entropy word of the generators that draw a formation's levels per episode when
#: ``delay_steps`` or ``message_dropout`` is a range.
LEVEL_STREAM = 0x1E7E1


class FollowerLinks:
    """Ring buffer and held packets of the follower links of B formations (module doc).

    Parameters
    ----------
    obs_model : ObservationModel
        Computes the packets a state sends (:meth:`ObservationModel.follower_links`).
    perturbations : Perturbations
        ``delay_steps`` and ``message_dropout`` are read when no range is given.
    batch, n, d : int
        Formations, agents, dimension.
    delay_range, dropout_range : tuple, optional
        ``(lo, hi)`` levels drawn per episode (module docstring); default the fixed levels.
    """

    def __init__(
        self,
        obs_model: ObservationModel,
        perturbations: Perturbations,
        batch: int,
        n: int,
        d: int,
        delay_range: tuple[int, int] | None = None,
        dropout_range: tuple[float, float] | None = None,
    ) -> None:
        self.obs_model = obs_model
        P = perturbations
        lo_k, hi_k = delay_range or (P.delay_steps, P.delay_steps)
        lo_q, hi_q = dropout_range or (P.message_dropout, P.message_dropout)
        self.k = int(hi_k)  # the largest delay: the ring buffer's depth
        self.q = float(hi_q)  # the largest loss probability
        self._delay_range = (int(lo_k), int(hi_k)) if lo_k != hi_k else None
        self._dropout_range = (float(lo_q), float(hi_q)) if lo_q != hi_q else None
        #: The delay (steps) and loss probability of each formation's current episode.
        self.delay = np.full(batch, self.k, dtype=np.int64)
        self.dropout = np.full(batch, self.q)
        self._level_rngs = [np.random.default_rng() for _ in range(batch)]
        size = self.k + 1
        # slot s % size holds the state after step s of the episode
        self.X = np.zeros((size, batch, n, d))
        self.V = np.zeros((size, batch, n, d))
        self.rngs = [np.random.default_rng() for _ in range(batch)]
        self.packets: FollowerPackets | None = None
        #: Age in steps of the neighbour packets each follower holds ``(B, n_f, 2)`` (j, k):
        #: the general layout's ``link_age`` block (the delay, plus the steps a packet has
        #: been held since it arrived). Kept only when the layout has that block; else 0.
        self.age = np.zeros((batch, n - obs_model.ch.m, 2))
        general = obs_model.general
        self._track_age = general is not None and general.age_dt is not None
        #: Packets lost so far in each formation's episode (neighbour links and used slots).
        self.lost = np.zeros(batch, dtype=np.int64)
        self._used = obs_model.tables[0].mask > 0  # (n_f, R_F): reader slots that carry one
        #: The formations' agent failures (:class:`~.failures.FollowerFailures`), set by the
        #: engine when ``failures > 0``: failed senders' links hold, repaired ones re-wire.
        self.failures = None

    def reset(self, idx: np.ndarray, x: np.ndarray, v: np.ndarray, seeds: list[int | None]) -> None:
        """New episodes in formations ``idx`` from their initial state ``x``, ``v``
        ``(len(idx), n, d)``; an int in ``seeds`` re-seeds that formation's loss stream."""
        self.X[:, idx] = x[None]
        self.V[:, idx] = v[None]
        for b, seed in zip(idx.tolist(), seeds, strict=True):
            if seed is not None:
                self.rngs[b] = np.random.default_rng([seed, DROPOUT_STREAM])
                self._level_rngs[b] = np.random.default_rng([seed, LEVEL_STREAM])
            if self._delay_range is not None:
                lo, hi = self._delay_range
                self.delay[b] = self._level_rngs[b].integers(lo, hi + 1)
            if self._dropout_range is not None:
                self.dropout[b] = self._level_rngs[b].uniform(*self._dropout_range)
        self.lost[idx] = 0
        self.age[idx] = 0.0
        fresh = self.obs_model.follower_links(x, v)
        if self.packets is None:
            B = self.X.shape[1]
            self.packets = FollowerPackets(
                *(np.zeros((B, *a.shape[1:])) for a in vars(fresh).values())
            )
        for name, a in vars(fresh).items():
            getattr(self.packets, name)[idx] = a

    def push(self, x: np.ndarray, v: np.ndarray, steps: np.ndarray) -> None:
        """After a step of every formation: store the new state (``steps`` its step count
        ``(B,)``) and update the held packets (delay, then losses)."""
        size = self.k + 1
        rows = np.arange(x.shape[0])
        self.X[steps % size, rows] = x
        self.V[steps % size, rows] = v
        if self.k == 0:
            xd, vd = x, v
        else:  # the state after step s - k, or the initial one while s < k
            src = (steps - self.delay) % size
            xd, vd = self.X[src, rows], self.V[src, rows]
        fl = self.failures
        fresh = (
            self.obs_model.follower_links(xd, vd)
            if fl is None
            else fl.packets(self.obs_model, xd, vd)
        )
        if self._track_age:  # a fresh packet is the state after step max(s - delay, 0)
            fresh_age = np.minimum(steps, self.delay).astype(float)[:, None, None]
        if self.q == 0.0 and fl is None:
            self.packets = fresh
            if self._track_age:
                self.age[:] = fresh_age
            return
        held = self.packets
        n_f, R = fresh.messages.shape[1:3]
        lose_n = np.zeros((rows.size, n_f, 2), dtype=bool)
        lose_s = np.zeros((rows.size, n_f, R), dtype=bool)
        if self.q > 0.0:
            for b, rng in enumerate(self.rngs):
                lose_n[b] = rng.random((n_f, 2)) < self.dropout[b]
                lose_s[b] = rng.random((n_f, R)) < self.dropout[b]
            r_f = self._used.shape[1]
            self.lost += lose_n.sum(axis=(1, 2)) + (lose_s[:, :, :r_f] & self._used).sum(
                axis=(1, 2)
            )
        if fl is not None:  # a failed sender sends nothing: its readers hold its last packet
            silent_n, silent_s, rewired = fl.silent_links(steps - self.delay)
            lose_n = (lose_n | silent_n) & ~rewired[..., None]
            lose_s = (lose_s | silent_s) & ~rewired[..., None]
        keep_n = lose_n[..., None]
        if self._track_age:
            self.age = np.where(lose_n, self.age + 1.0, fresh_age)
        self.packets = FollowerPackets(
            np.where(keep_n, held.positions, fresh.positions),
            np.where(keep_n, held.velocities, fresh.velocities),
            np.where(lose_s[..., None], held.messages, fresh.messages),
        )

r"""Local observations under the paper's information model, and the global state.

Layouts are lists of ``(name, size)`` blocks (:meth:`ObservationModel.layout`); the module
docstring of :mod:`cplx_marl.envs.formation_maneuver_v0` tabulates them. All vectors are
float32 and finite.

* A leader measures its own position and knows its target p_i*(t) and dp_i*(t)
  (Assumption lle1), or in ``passage`` the mission (start, gap, goal).
* A follower measures the relative positions of its two neighbours, knows its constant
  weights w_ij, w_ik (eq. weight), receives its neighbours' velocities (what eq. ff1 uses) and
  the messages gamma_gil of eq. (disj) from the followers g that read it (what eq. ff3 uses;
  with w_gl, correcting the paper's w_gs). The number of readers varies by follower, so
  messages sit in ``max_readers`` slots with a 0/1 mask. With ``observation_layout="general"``
  the follower vector is that of :mod:`cplx_marl.envs.follower_general` instead: the same
  size on every planar formation, lengths scaled by the nominal size.
* Under a real-Laplacian ``follower_law``, a follower agent observes what that law
  uses instead: the relative positions of its method's neighbours (d + 1 barycentric ones, or
  its stress-graph neighbours), their constant weights c_ij and, for the ``_ff`` laws, their
  velocities, in ``max_neighbors`` slots with a 0/1 mask
  (:meth:`cplx_marl.envs.follower_laws.RealLaplacianLaw.observe`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from cplx_marl.dynamics import ff3_message_table, ff3_messages

from .physics import Channels


@dataclass
class FollowerPackets:
    """What each follower holds on each of its links, batch axis first.

    ``positions`` and ``velocities`` ``(B, n_f, 2, d)``: of its neighbours j, k (one packet
    per neighbour link); ``messages`` ``(B, n_f, R, per)``: the eq. (disj) messages
    gamma_gil, one packet per reader slot (``per`` = 2 real entries of the complex plane,
    plus the height channel's in 3-D; 0 in empty slots).
    """

    positions: np.ndarray
    velocities: np.ndarray
    messages: np.ndarray

    def __getitem__(self, idx) -> FollowerPackets:
        """The packets of formations ``idx`` (a view for a slice)."""
        return FollowerPackets(self.positions[idx], self.velocities[idx], self.messages[idx])


class ObservationModel:
    """Builds every agent's observation vector and the global state from the env's state.

    Parameters
    ----------
    ch : Channels
    task : {"track", "passage"}
    commander : bool
        The leaders are driven by one ``commander_0`` agent (maneuver action mode).
    shape_actions : bool
        The commander also sets the leaders' shape offsets.
    follower_info : RealLaplacianLaw, optional
        Follower agents under a real-Laplacian law: their layout and vectors are that law's.
    """

    def __init__(
        self,
        ch: Channels,
        task: str,
        *,
        commander: bool = False,
        shape_actions: bool = False,
        follower_info=None,
        general=None,
    ) -> None:
        self.ch = ch
        self.task = task
        self.commander = commander
        self.shape_actions = shape_actions
        self.d = ch.dim
        self.follower_info = follower_info
        # The core's eq. (disj) slot tables, one per channel; the channels of a 3-D formation
        # share one graph, hence one slot order and one mask.
        self.tables = [ff3_message_table(F) for F in ch.formations]
        self.max_readers = self.tables[0].max_readers
        #: The general follower layout (``observation_layout="general"``), else None; then
        #: ``follower_scale`` is its length unit R (1 for the default layout).
        self.general = general
        self.follower_scale = 1.0
        if general is not None:
            self.max_readers = general.K
            self.follower_scale = general.R
        F0 = ch.formations[0]
        self.neighbors = F0.neighbors
        self.weights = [F.weights for F in ch.formations]
        self._linear: tuple[np.ndarray, np.ndarray] | None = None
        self._leader_template: tuple[np.ndarray, np.ndarray] | None = None
        self._sizes: dict[str, int] = {}

    # ------------------------------------------------------------ layouts
    def layout(self, kind: str) -> list[tuple[str, int]]:
        """``(name, size)`` blocks of a leader, follower, commander or state vector."""
        d, m, n, R = self.d, self.ch.m, self.ch.n, self.max_readers
        mission = (
            [
                ("to_start", d),
                ("to_gap_center", d),
                ("to_goal", d),
                ("gap_width_thickness_goal_radius", 3),
            ]
            if self.task == "passage"
            else []
        )
        if kind == "leader":
            head = [("position", d), ("nominal_offset", d), ("time", 1)]
            if self.task == "track":
                return head + [("target_minus_position", d), ("target_velocity", d)]
            return head + mission
        if kind == "follower" and self.follower_info is not None:
            return self.follower_info.layout()
        if kind == "follower" and self.general is not None:
            return list(self.general.layout)
        if kind == "follower":
            n_w = 4 if d == 2 else 6
            return [
                ("neighbor_j_minus_self", d),
                ("neighbor_k_minus_self", d),
                ("weights", n_w),
                ("neighbor_j_velocity", d),
                ("neighbor_k_velocity", d),
                ("messages", R * (2 if d == 2 else 3)),
                ("message_mask", R),
            ]
        if kind == "commander":
            out = [
                ("beta", d),
                ("log_scale", 1),
                ("cos_sin_theta", 2),
                ("time", 1),
                ("leader_position_minus_target", m * d),
            ]
            if self.shape_actions:
                out.append(("shape_offsets", m * d))
            if self.task == "track":
                return out + [
                    ("reference_beta_minus_beta", d),
                    ("reference_log_scale_ratio", 1),
                    ("reference_theta_minus_theta", 1),
                    ("reference_beta_rate", d),
                    ("reference_log_scale_rate", 1),
                    ("reference_theta_rate", 1),
                ]
            return out + mission
        if kind == "state":
            return [
                ("positions", n * d),
                ("reference_targets", n * d),
                ("velocities", n * d),
                ("time", 1),
            ] + (
                [
                    ("start", d),
                    ("gap_center", d),
                    ("goal", d),
                    ("gap_width_thickness_goal_radius", 3),
                ]
                if self.task == "passage"
                else []
            )
        raise ValueError(f"unknown observation kind {kind!r}")

    def size(self, kind: str) -> int:
        """Length of a ``kind`` vector (cached: it is read every step)."""
        try:
            return self._sizes[kind]
        except KeyError:
            self._sizes[kind] = sum(s for _, s in self.layout(kind))
            return self._sizes[kind]

    # ------------------------------------------------------------ vectors (batch first)
    def leaders(
        self,
        x: np.ndarray,
        t: np.ndarray,
        nominal: np.ndarray,
        target: tuple[np.ndarray, np.ndarray] | None,
        missions,
    ) -> np.ndarray:
        """Observations of all leaders, ``(B, m, size)``, from positions ``x`` ``(B, n, d)``.

        ``target = (p_L*, dp_L*)`` (world ``(B, m, d)``) for ``track``; ``missions`` (a
        :class:`~cplx_marl.envs.tasks.MissionArrays`) for ``passage``.
        """
        d, m = self.d, self.ch.m
        B = x.shape[0]
        # the nominal-offset block is constant: copied from a template kept per (B, nominal)
        tpl = self._leader_template
        if tpl is None or tpl[0] is not nominal or tpl[1].shape[0] != B:
            base = np.zeros((B, m, self.size("leader")), dtype=np.float32)
            base[..., d : 2 * d] = nominal[:m]
            tpl = self._leader_template = (nominal, base)
        out = tpl[1].copy()
        xl = x[:, :m]
        out[..., :d] = xl
        out[..., 2 * d] = t[:, None]
        o = 2 * d + 1
        if self.task == "track":
            np.subtract(target[0], xl, out=out[..., o : o + d])  # float64, rounded once
            out[..., o + d : o + 2 * d] = target[1]
        else:
            for k, pt in enumerate((missions.start, missions.gap_center, missions.goal)):
                out[..., o + k * d : o + (k + 1) * d] = pt[:, None] - xl
            out[..., o + 3 * d :] = missions.mission[:, None]
        return out

    def leader_track_rows(
        self, t: np.ndarray, target: tuple[np.ndarray, np.ndarray], nominal: np.ndarray
    ) -> np.ndarray:
        """``track``: the blocks of the leaders' vectors that do not depend on the positions,
        at S steps at once: :meth:`leaders` at x = 0 for times ``t`` (S,) and targets
        ``(S, m, d)``; row s serves :meth:`leaders_from_row` at step s."""
        x0 = np.zeros((len(t), self.ch.n, self.d))
        return self.leaders(x0, t, nominal, target, None)

    def leaders_from_row(self, row: np.ndarray, x: np.ndarray, target: np.ndarray) -> np.ndarray:
        """:meth:`leaders` (``track``) of one formation from its step's row ``(1, m, size)`` of
        :meth:`leader_track_rows`: only the position blocks are written, the same values."""
        d, m = self.d, self.ch.m
        out = row.copy()
        xl = x[:, :m]
        out[..., :d] = xl
        np.subtract(target, xl, out=out[..., 2 * d + 1 : 3 * d + 1])  # float64, rounded once
        return out

    def followers(self, x: np.ndarray, v: np.ndarray) -> np.ndarray:
        """Observations of all followers, ``(B, n_f, size)``, from positions and last velocities.

        ``x`` and ``v`` are world ``(B, n, d)``. Every entry is linear in ``(x, v)`` or
        constant (weights, mask), so for small formations the map is tabulated once and a
        step is one matrix product; large ones gather neighbours (O(n)).
        """
        if self._linear is None and self.ch.n <= self.LINEAR_LIMIT:
            n, d = self.ch.n, self.d
            eye = np.eye(2 * n * d).reshape(2 * n * d, 2, n, d)
            const = self._followers_gather(np.zeros((1, n, d)), np.zeros((1, n, d)))
            lin = self._followers_gather(eye[:, 0], eye[:, 1]) - const
            self._linear = (lin.reshape(2 * n * d, -1), const.reshape(-1))
        B = x.shape[0]
        if self._linear is not None:
            L, c = self._linear
            xv = np.concatenate([x, v], axis=1).reshape(B, -1)  # [x (n d), v (n d)] per row
            out = (xv @ L + c).astype(np.float32).reshape(B, self.ch.n - self.ch.m, -1)
        else:
            out = self._followers_gather(x, v).astype(np.float32)
        if self.general is not None:  # the sensing block is not linear: appended here
            return self.general.with_sensing(out, x, v)
        return out

    #: Formations up to this many agents get the tabulated linear follower-observation map.
    LINEAR_LIMIT = 64

    def _followers_gather(self, x: np.ndarray, v: np.ndarray) -> np.ndarray:
        """:meth:`followers` by gathering the neighbours' entries, in float64."""
        if self.follower_info is not None:
            return self.follower_info.observe(x, v)
        if self.general is not None:  # without the sensing block (followers() adds it)
            return self.general.links(x, v)
        return self._from_links(x, self.follower_links(x, v))

    # ------------------------------------------------------------ follower packets
    def follower_links(self, x: np.ndarray, v: np.ndarray) -> FollowerPackets:
        """The packets every follower receives on its links when the senders' state is
        ``(x, v)`` (world ``(B, n, d)``): its neighbours' positions and velocities and the
        eq. (disj) messages, as the senders compute them from ``x``.

        Complex-Laplacian follower layouts only (the default and the general one).
        """
        m, d, R = self.ch.m, self.d, self.max_readers
        B, n_f = x.shape[0], self.ch.n - m
        nb = self.neighbors
        per = 2 if d == 2 else 3
        msg = np.zeros((B, n_f, R, per))
        for c, (F, p) in enumerate(zip(self.ch.formations, self.ch.split(x), strict=True)):
            g = ff3_messages(F, p)
            r = min(g.shape[-1], R)  # the general layout may have more slots than readers
            if np.iscomplexobj(g):
                msg[..., :r, 0], msg[..., :r, 1] = g.real[..., :r], g.imag[..., :r]
            else:
                msg[..., :r, c + 1] = g.real[..., :r]
        return FollowerPackets(x[:, nb], v[:, nb], msg)

    def followers_from_links(
        self,
        x: np.ndarray,
        links: FollowerPackets,
        v: np.ndarray,
        age: np.ndarray | None = None,
    ) -> np.ndarray:
        """Follower observations ``(B, n_f, size)`` float32 from the followers' own current
        positions (``x``, world ``(B, n, d)``) and the packets they hold (``links``); ``v``,
        the agents' last velocities, feeds the general layout's sensing block (direct, not
        a packet), ``age`` ``(B, n_f, 2)`` (steps) its ``link_age`` block."""
        if self.general is not None:
            g = links.messages
            out = self.general.from_links(
                x[:, self.ch.m :],
                links.positions,
                links.velocities,
                g[..., 0] + 1j * g[..., 1],
                age=age,
            )
            return self.general.with_sensing(out, x, v)
        return self._from_links(x, links).astype(np.float32)

    def _from_links(self, x: np.ndarray, links: FollowerPackets) -> np.ndarray:
        """The default follower layout from own positions and packets, in float64."""
        m, d, R = self.ch.m, self.d, self.max_readers
        xf = x[:, m:]
        B, n_f = x.shape[0], xf.shape[1]
        pos, vel = links.positions, links.velocities
        out = np.empty((B, n_f, self.size("follower")))
        out[..., :d] = pos[:, :, 0] - xf
        out[..., d : 2 * d] = pos[:, :, 1] - xf
        o = 2 * d
        for W in self.weights:
            if np.iscomplexobj(W):
                w = np.stack([W[:, 0].real, W[:, 0].imag, W[:, 1].real, W[:, 1].imag], axis=1)
            else:
                w = W.astype(float)
            out[..., o : o + w.shape[1]] = w
            o += w.shape[1]
        out[..., o : o + d] = vel[:, :, 0]
        out[..., o + d : o + 2 * d] = vel[:, :, 1]
        o += 2 * d
        per = 2 if d == 2 else 3
        out[..., o : o + R * per] = links.messages.reshape(B, n_f, R * per)
        out[..., o + R * per :] = self.tables[0].mask
        return out

    def commanders(
        self,
        params,
        x: np.ndarray,
        t: np.ndarray,
        leader_targets_world: np.ndarray,
        reference,
        missions,
    ) -> np.ndarray:
        """Observations of ``commander_0`` of each formation, ``(B, 1, size)``."""
        m, d = self.ch.m, self.d
        B = x.shape[0]
        out = np.empty((B, 1, self.size("commander")), dtype=np.float32)
        o = out[:, 0]
        beta = params.beta_world()
        o[:, :d] = beta
        o[:, d] = params.log_h
        o[:, d + 1] = np.cos(params.theta)
        o[:, d + 2] = np.sin(params.theta)
        o[:, d + 3] = t
        k = d + 4
        o[:, k : k + m * d] = (x[:, :m] - leader_targets_world).reshape(B, m * d)
        k += m * d
        if self.shape_actions:
            o[:, k : k + m * d] = params.shape_offset.reshape(B, m * d)
            k += m * d
        if self.task == "track":
            beta_ref, log_h_ref, theta_ref, dbeta_ref, dlogh_ref, dtheta_ref = reference
            dth = (theta_ref - params.theta + np.pi) % (2 * np.pi) - np.pi
            o[:, k : k + d] = beta_ref - beta
            o[:, k + d] = log_h_ref - params.log_h
            o[:, k + d + 1] = dth
            o[:, k + d + 2 : k + 2 * d + 2] = dbeta_ref
            o[:, k + 2 * d + 2] = dlogh_ref
            o[:, k + 2 * d + 3] = dtheta_ref
        else:
            for q, pt in enumerate((missions.start, missions.gap_center, missions.goal)):
                o[:, k + q * d : k + (q + 1) * d] = pt - beta
            o[:, k + 3 * d :] = missions.mission
        return out

    def states(
        self, x: np.ndarray, targets: np.ndarray, v: np.ndarray, t: np.ndarray, missions
    ) -> np.ndarray:
        """Global states ``(B, size)`` (positions, reference targets, velocities, t[, mission])."""
        B, n, d = x.shape
        out = np.empty((B, self.size("state")), dtype=np.float32)
        nd = n * d
        out[:, :nd] = x.reshape(B, nd)
        out[:, nd : 2 * nd] = targets.reshape(B, nd)
        out[:, 2 * nd : 3 * nd] = v.reshape(B, nd)
        out[:, 3 * nd] = t
        if self.task == "passage":
            o = 3 * nd + 1
            for q, pt in enumerate((missions.start, missions.gap_center, missions.goal)):
                out[:, o + q * d : o + (q + 1) * d] = pt
            out[:, o + 3 * d :] = missions.mission
        return out

r"""A graph-agnostic follower observation: the same size on every planar formation.

The complex Laplacian gives every follower exactly two neighbours, on any formation of any
size, so a follower's local problem has the same shape everywhere. Only the eq. (disj)
messages vary: follower i receives one gamma_gil from each follower g that reads it. This
layout keeps them in a fixed number ``K`` of masked slots (``max_readers``; a formation
where some follower has more readers is an error that names it) and adds their sum, which is
all that eq. (ff3) needs. Every length is divided by the nominal formation's size
``R = max_i |r_i - mean(r)|`` (and every weight, ~1/length, multiplied by it), so that one
policy serves small and large formations:

======================  ====  ===============================================================
block                   size  content (world x-y; ``R`` = nominal size)
======================  ====  ===============================================================
neighbor_j_minus_self   2     ``(p_j - p_i) / R``
neighbor_k_minus_self   2     ``(p_k - p_i) / R``
weights                 4     ``R w_ij``, ``R w_ik`` (eq. weight; real, imaginary parts)
neighbor_j_velocity     2     ``v_j / R`` (the neighbour's last velocity, as eq. ff1 uses it)
neighbor_k_velocity     2     ``v_k / R``
ff1_term                2     ``[w_ij (p_j - p_i) + w_ik (p_k - p_i)] / (w_ij + w_ik) / R``
messages                2 K   ``R gamma_gil`` per reader slot (eq. disj), 0 in empty slots
message_mask            K     1 for a used slot
message_sum             2     ``R (gamma_ijk + sum_g gamma_gil) = -R zeta_i`` (eq. ff3)
======================  ====  ===============================================================

Size ``16 + 3 K`` (28 for the default ``K = 4``), whatever n. The ``ff1_term`` is the
position part of eq. (ff1) (zero exactly when i sits at the point its neighbours define), so
a policy can learn the law ``v_i = weighted v_j, v_k + a ff1_term``.

Packet age
----------
Under a delay or message loss (:mod:`cplx_marl.envs.perturbations`) a follower's neighbour
packets are old, and by how much changes from step to step under loss. Packets in networked
control usually carry the time they were sent, so the receiver knows their age; eq. (ff1)
does not use it. With ``link_age = True`` (env argument) the layout has one more block
before the sensing block:

======================  ====  ===============================================================
link_age                2     the age of the held packet from j and from k, in seconds (steps
                              since it was sent, times dt); 0 without delay and loss
======================  ====  ===============================================================

It is what a law needs to predict each neighbour over its own packet's age (the velocity
in the packet times the age), which is the ``ff1-dc`` compensation of a known delay with the
delay replaced by the age each link has (docs/learned-followers.md, "Packet age").

Sensing
-------
The two neighbours say where a follower should be, not who is in its way: eq. (ff1) has no
term for the other agents, and a follower far from its target on a large formation can run
into one (docs/learned-followers.md, "Collisions on large formations"). With
``follower_sensing = k > 0`` (env argument) the layout ends with what an on-board range
sensor gives: the ``k`` nearest other agents, leaders or followers, within
``follower_sensing_radius``, nearest first. These lengths are in units of the safety radius
``r_s``, not of R, because a collision is a matter of ``r_s`` on every formation:

======================  ====  ===============================================================
nearby                  5 k   per slot ``(p_a - p_i) / r_s``, ``(v_a - v_i) dt / r_s`` (the
                              relative last velocity as a displacement per step), 1; empty
                              slots all 0
own_velocity            2     ``v_i dt / r_s``, the follower's own last velocity (with the
                              block above it gives the sensed agents' velocities, which a
                              safety filter needs)
sensing_scale           1     ``r_s / (dt max_follower_speed)``: the action that moves the
                              follower by ``r_s`` in one step
======================  ====  ===============================================================

Sensing is local and direct (a range sensor, no message), so link delays and message loss
do not apply to it and a failed agent is still sensed where it stopped; observation noise is
not added to it.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from cplx_marl.dynamics import ff3_message_table, ff3_messages
from cplx_marl.formation import Formation

from .config import ConfigError
from .nearest import nearest_others

#: Default number of ff3 reader slots of the general layout.
DEFAULT_MAX_READERS = 4


#: Entries per sensed agent in the ``nearby`` block: relative position, velocity, mask.
SENSED_SIZE = 5
#: The blocks that sensing appends to the layout (module docstring, "Sensing").
SENSING_BLOCKS = ("nearby", "own_velocity", "sensing_scale")


@dataclass(frozen=True)
class FollowerSensing:
    """The sensing block's settings (module docstring, "Sensing")."""

    k: int
    """Sensed agents, nearest first."""
    radius: float
    """Sensing radius (world units)."""
    safety_radius: float
    """The env's collision distance r_s, the block's length unit."""
    dt: float
    max_speed: float
    """The follower's velocity bound (the action scale)."""


def general_follower_layout(
    max_readers: int = DEFAULT_MAX_READERS, sensing: int = 0, link_age: bool = False
) -> list[tuple[str, int]]:
    """``(name, size)`` blocks of the general follower observation (module docstring);
    ``sensing`` = k sensed agents adds the ``nearby`` and ``sensing_scale`` blocks,
    ``link_age`` the ``link_age`` block."""
    K = _check_k(max_readers)
    age = [("link_age", 2)] if link_age else []
    tail = (
        [("nearby", SENSED_SIZE * sensing), ("own_velocity", 2), ("sensing_scale", 1)]
        if sensing
        else []
    )
    return [
        ("neighbor_j_minus_self", 2),
        ("neighbor_k_minus_self", 2),
        ("weights", 4),
        ("neighbor_j_velocity", 2),
        ("neighbor_k_velocity", 2),
        ("ff1_term", 2),
        ("messages", 2 * K),
        ("message_mask", K),
        ("message_sum", 2),
        *age,
        *tail,
    ]


def _check_k(max_readers: object) -> int:
    if (
        isinstance(max_readers, bool)
        or not isinstance(max_readers, int | np.integer)
        or max_readers < 1
    ):
        raise ConfigError(f"argument 'max_readers' must be an integer >= 1, got {max_readers!r}")
    return int(max_readers)


def nominal_size(formation: Formation) -> float:
    """``R = max_i |r_i - mean(r)|``, the length unit of the general observation."""
    return float(np.max(np.abs(formation.r - formation.r.mean())))


class GeneralFollowerObservation:
    """Builds the general follower observation (module docstring) of a planar formation.

    Parameters
    ----------
    formation : Formation
    max_readers : int
        K, the number of message slots.
    sensing : FollowerSensing, optional
        Adds the sensing block (module docstring, "Sensing").
    age_dt : float, optional
        The env's step: adds the ``link_age`` block (module docstring, "Packet age").

    Raises
    ------
    ConfigError
        A 3-D formation, or a follower read by more than K followers (the message names it
        and its readers).
    """

    def __init__(
        self,
        formation: Formation,
        max_readers: int = DEFAULT_MAX_READERS,
        sensing: FollowerSensing | None = None,
        age_dt: float | None = None,
    ) -> None:
        if not isinstance(formation, Formation):
            raise ConfigError(
                "argument 'observation_layout': the general follower layout is "
                f"planar only, got a {type(formation).__name__}"
            )
        self.K = K = _check_k(max_readers)
        F = self.formation = formation
        for g, readers in enumerate(F.readers):
            if len(readers) > K:
                raise ConfigError(
                    f"argument 'max_readers': follower {F.m + g} is read by {len(readers)} "
                    f"followers {[s for s, _ in readers]}, more than max_readers = {K}; raise "
                    "max_readers or change the graph"
                )
        self.R = nominal_size(F)
        self.table = ff3_message_table(F)
        self.sensing = sensing
        self.age_dt = None if age_dt is None else float(age_dt)
        self.layout = general_follower_layout(
            K, sensing.k if sensing else 0, link_age=self.age_dt is not None
        )
        self.size = sum(s for _, s in self.layout)
        #: Size of the blocks before the sensing block (linear in positions and velocities;
        #: the packet ages are 0 in the world state).
        self.link_size = sum(s for name, s in self.layout if name not in SENSING_BLOCKS)

    def __call__(self, x: np.ndarray, v: np.ndarray) -> np.ndarray:
        """Observations ``(B, n_f, size)`` float32 from world positions and velocities
        ``(B, n, 2)``."""
        return self.with_sensing(self.links(x, v), x, v)

    def links(self, x: np.ndarray, v: np.ndarray) -> np.ndarray:
        """The blocks up to ``message_sum`` ``(B, n_f, link_size)`` of the world state: every
        packet as its sender has it now (no delay, no loss)."""
        nb = self.formation.neighbors
        p = x[..., 0] + 1j * x[..., 1]
        return self.from_links(x[:, self.formation.m :], x[:, nb], v[:, nb], None, p)

    def with_sensing(self, links: np.ndarray, x: np.ndarray, v: np.ndarray) -> np.ndarray:
        """``links`` (the blocks up to ``message_sum``, ``(B, n_f, link_size)``) followed by
        the sensing block of the world state ``(x, v)`` ``(B, n, 2)``, if there is one."""
        if self.sensing is None:
            return links
        return np.concatenate([links, self.sensing_block(x, v)], axis=-1).astype(np.float32)

    def sensing_block(self, x: np.ndarray, v: np.ndarray) -> np.ndarray:
        """The ``nearby``, ``own_velocity`` and ``sensing_scale`` blocks ``(B, n_f, 5 k +
        3)`` (module docstring, "Sensing")."""
        S = self.sensing
        m = self.formation.m
        near = nearest_others(x, v, slice(m, None), S.k, S.radius)
        B, n_f = near.shape[:2]
        near = near.reshape(B, n_f, S.k, SENSED_SIZE)
        near[..., :2] /= S.safety_radius
        near[..., 2:4] *= S.dt / S.safety_radius
        own = v[:, m:] * (S.dt / S.safety_radius)
        scale = np.full((B, n_f, 1), S.safety_radius / (S.dt * S.max_speed))
        return np.concatenate([near.reshape(B, n_f, -1), own, scale], axis=-1)

    def from_links(
        self,
        xf: np.ndarray,
        pos: np.ndarray,
        vel: np.ndarray,
        messages: np.ndarray | None,
        p: np.ndarray | None = None,
        age: np.ndarray | None = None,
    ) -> np.ndarray:
        """Observations from what each follower holds: its own position ``xf`` ``(B, n_f, 2)``,
        its neighbours' positions and velocities ``pos``, ``vel`` ``(B, n_f, 2, 2)`` (j, k)
        and the messages gamma_gil ``(B, n_f, >= R_F)`` complex (slots past K are dropped;
        None: computed from the positions ``p`` ``(B, n)`` complex, as the senders would).
        Delayed or held packets enter here (:mod:`cplx_marl.envs.perturbations`), with their
        ages ``age`` ``(B, n_f, 2)`` in steps (None: 0, fresh packets). The blocks
        up to ``message_sum`` only, ``(B, n_f, link_size)``: :meth:`with_sensing` adds the
        rest."""
        F, R, K = self.formation, self.R, self.K
        pi = xf[..., 0] + 1j * xf[..., 1]
        pj = pos[:, :, 0, 0] + 1j * pos[:, :, 0, 1]
        pk = pos[:, :, 1, 0] + 1j * pos[:, :, 1, 1]
        dj, dk = pj - pi, pk - pi
        wj, wk = F.weights[:, 0], F.weights[:, 1]
        B, n_f = pi.shape[0], F.n_f
        out = np.zeros((B, n_f, self.link_size))  # the sensing block: with_sensing

        def put(o: int, z: np.ndarray) -> int:
            out[..., o], out[..., o + 1] = z.real, z.imag
            return o + 2

        o = put(0, dj / R)
        o = put(o, dk / R)
        o = put(o, np.broadcast_to(R * wj, (B, n_f)))
        o = put(o, np.broadcast_to(R * wk, (B, n_f)))
        o = put(o, (vel[:, :, 0, 0] + 1j * vel[:, :, 0, 1]) / R)
        o = put(o, (vel[:, :, 1, 0] + 1j * vel[:, :, 1, 1]) / R)
        o = put(o, (wj * dj + wk * dk) / (wj + wk) / R)
        g = ff3_messages(F, p) if messages is None else messages[..., : self.table.max_readers]
        msg = g * R  # (B, n_f, R_F)
        r_f = msg.shape[-1]
        slots = out[..., o : o + 2 * K].reshape(B, n_f, K, 2)
        slots[..., :r_f, 0], slots[..., :r_f, 1] = msg.real, msg.imag
        o += 2 * K
        out[..., o : o + min(r_f, K)] = self.table.mask[:, :K]
        o += K
        # gamma_ijk of eq. (disj) (ff3_own_term) from the held neighbour positions
        own = np.conj(wj + wk) * (wj * dj + wk * dk)
        o = put(o, R * own + msg.sum(axis=-1))
        if self.age_dt is not None and age is not None:
            out[..., o : o + 2] = age * self.age_dt
        return out.astype(np.float32)

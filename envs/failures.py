r"""Follower-agent failures of ``formation_maneuver_v0`` and the graph repair (``failures``,
``failure_window``, ``repair``).

The semantics are the core's per-agent simulator's (:mod:`cplx_marl.perturb`, "Failures"),
with the env's step count in place of its time grid:

- At reset, ``failures`` distinct followers and their failure steps are drawn from a
  generator of their own, seeded ``[seed, FAILURE_STREAM]`` (so ``failures = 0`` leaves every
  other draw -- initial state, observation noise, packet losses -- unchanged, and
  ``reset(seed=s)`` replays the same failures). A failure step is
  ``k = min(T, max(1, round(u T)) + 1)`` with ``u`` uniform in ``failure_window`` and
  ``T = max_cycles``: the core's failure time ``s = max(1, round(u T))`` frozen from the
  transition ``s -> s + 1`` on, which is the env's step ``s + 1`` (kept in the episode).
- From its failure step k on, a follower does not move: its position stays ``x(k - 1)``
  and its velocity is 0, whatever its action. It sends nothing either: every packet built
  from a state after ``k - 1`` is not sent, so its readers hold the last one, which carries
  its frozen position ``x(k - 1)`` and its last applied velocity
  (:class:`~cplx_marl.envs.perturbations.FollowerLinks`; with ``delay_steps`` the packets
  already in flight still arrive).
- ``repair=True``: at the failure step the core's :func:`cplx_marl.repair.repair` re-wires,
  on the nominal formation, the followers that read a failed agent among the live ones (all
  failures of the episode so far). The re-wired followers then receive their new
  neighbours' packets and observe their new weights (eq. weight); the eq. (disj) messages
  and their mask follow the repaired graph; e_F (eq. eff1) and the residual reward term of
  the live followers are those of the repaired formation: targets ``-W_ff^-1 W_fl p_L`` on
  the live agents. When the core finds no repair (it raises), or the repaired graph gives
  a follower more readers than the observation's message slots, the formation's episode
  is truncated and :attr:`FollowerFailures.repair_failed` says why.

Only planar formations are repaired (the core's repair is planar); failures without repair
work in 3-D too.
"""

from __future__ import annotations

import numpy as np

from cplx_marl.dynamics import ff3_message_table
from cplx_marl.errors import FormationError
from cplx_marl.repair import Repair
from cplx_marl.repair import repair as repair_formation

from .observations import FollowerPackets, ObservationModel
from .perturbations import FAILURE_STREAM

#: ``fail_step`` of an agent that does not fail (never reached by a step counter).
NEVER = np.iinfo(np.int64).max


class FollowerFailures:
    """Failure draws, frozen agents and repaired graphs of B formations (module docstring).

    Parameters
    ----------
    rc : ResolvedConfig
        ``perturbations.failures``, ``failure_window`` and ``repair`` are read, with the
        scenario's formation and the observation model.
    batch : int
        B, the formations.
    """

    def __init__(self, rc, batch: int) -> None:
        P = rc.perturbations
        self.count, self.window, self.repair = P.failures, P.failure_window, P.repair
        self.m, self.n, self.B = rc.m, rc.n, batch
        self.formation = rc.scenario.formation
        om: ObservationModel = rc.obs_model
        self.R = om.max_readers
        tb = om.tables[0]
        n_f, R = self.n - self.m, self.R
        self.rngs = [np.random.default_rng() for _ in range(batch)]
        #: Step of each agent's failure ``(B, n)`` (leaders and live followers: NEVER).
        self.fail_step = np.full((batch, self.n), NEVER, dtype=np.int64)
        #: Followers failed so far ``(B, n_f)``.
        self.failed = np.zeros((batch, n_f), dtype=bool)
        #: Why formation b's repair failed (its episode was truncated), else None.
        self.repair_failed: list[str | None] = [None] * batch
        #: The core's repair in force in formation b, else None (the nominal graph).
        self.repairs: list[Repair | None] = [None] * batch
        # the nominal link tables (original agent indices), copied per formation on repair
        pad = np.zeros((n_f, R))
        self._nominal = {
            "nbr": np.asarray(om.neighbors, dtype=np.intp),
            "sender": _pad(tb.sender, R, np.arange(self.m, self.n)),
            "other": _pad(tb.other, R, np.arange(self.m, self.n)),
            "mask": pad + _pad(tb.mask, R, 0.0),
        }
        if self.repair:
            self._nominal["w"] = np.asarray(self.formation.weights)
            self._nominal["w_gi"] = pad + _pad(tb.w_gi, R, 0.0)
            self._nominal["w_gl"] = pad + _pad(tb.w_gl, R, 0.0)
        self.tables: list[dict[str, np.ndarray] | None] = [None] * batch
        self._rewired = np.zeros((batch, n_f), dtype=bool)
        blocks, o = {}, 0
        for name, size in om.layout("follower"):
            blocks[name] = slice(o, o + size)
            o += size
        self._blocks = blocks

    # ------------------------------------------------------------------ episodes
    def reset(self, idx: np.ndarray, seeds: list[int | None], max_cycles: int) -> None:
        """New episodes in formations ``idx``: draw who fails and when (an int in ``seeds``
        re-seeds that formation's failure stream, None continues it)."""
        T, n_f, lo, hi = int(max_cycles), self.n - self.m, *self.window
        for b, seed in zip(np.asarray(idx).tolist(), seeds, strict=True):
            if seed is not None:
                self.rngs[b] = np.random.default_rng([seed, FAILURE_STREAM])
            rng = self.rngs[b]
            who = rng.choice(n_f, size=self.count, replace=False)
            u = rng.uniform(lo, hi, size=self.count)
            steps = np.minimum(T, np.maximum(1, np.round(u * T).astype(np.int64)) + 1)
            self.fail_step[b] = NEVER
            self.fail_step[b, self.m + who] = steps
            self.failed[b] = False
            self.repair_failed[b] = None
            self.repairs[b] = None
            self.tables[b] = None

    def frozen(self, steps: np.ndarray) -> np.ndarray:
        """Agents that do not move in the coming step ``(B, n)`` (``steps``: the counters
        before it): failed, or failing in it."""
        return self.fail_step <= (steps + 1)[:, None]

    def commit(self, steps: np.ndarray) -> np.ndarray:
        """After a step (``steps``: the counters after it): mark the new failures, repair
        their formations if asked; returns the followers that failed in it ``(B, n_f)``."""
        now = self.fail_step[:, self.m :] <= steps[:, None]
        new = now & ~self.failed
        self.failed |= new
        self._rewired[:] = False
        if self.repair:
            for b in np.flatnonzero(new.any(axis=1)).tolist():
                if self.repair_failed[b] is None:
                    self._repair(b)
        return new

    def _repair(self, b: int) -> None:
        dead = (np.flatnonzero(self.failed[b]) + self.m).tolist()
        try:
            rep = repair_formation(self.formation, dead)
        except FormationError as exc:
            self.repair_failed[b] = str(exc)
            return
        F, live, m = rep.formation, rep.live, self.m
        tb = ff3_message_table(F)
        if tb.mask.shape[1] > self.R:
            self.repair_failed[b] = (
                f"the repaired graph gives a follower {tb.mask.shape[1]} readers, more than "
                f"the {self.R} message slots of the follower observation"
            )
            return
        t = {k: v.copy() for k, v in self._nominal.items()}
        rows = live[m:] - m  # the live followers' rows of the original formation
        R = self.R
        t["nbr"][rows] = live[F.neighbors]
        t["w"][rows] = F.weights
        t["sender"][rows] = _pad(live[tb.sender], R, live[m:])
        t["other"][rows] = _pad(live[tb.other], R, live[m:])
        t["w_gi"][rows] = _pad(tb.w_gi, R, 0.0)
        t["w_gl"][rows] = _pad(tb.w_gl, R, 0.0)
        t["mask"][rows] = _pad(tb.mask, R, 0.0)
        # the followers whose links change (new neighbours or new readers) take their new
        # links' packets at once: a held packet of the old graph would be another sender's
        old = self.tables[b] or self._nominal
        self._rewired[b] = (
            (t["nbr"] != old["nbr"]).any(axis=1)
            | (t["sender"] != old["sender"]).any(axis=1)
            | (t["mask"] != old["mask"]).any(axis=1)
        )
        self.tables[b], self.repairs[b] = t, rep

    def truncated(self) -> np.ndarray:
        """``(B,)``: the formations whose repair failed (their episode ends)."""
        return np.array([r is not None for r in self.repair_failed])

    # ------------------------------------------------------------------ links
    def packets(self, om: ObservationModel, x: np.ndarray, v: np.ndarray) -> FollowerPackets:
        """:meth:`ObservationModel.follower_links` of the state ``(x, v)``, on the repaired
        graph in the formations that have one."""
        fresh = om.follower_links(x, v)
        for b, t in enumerate(self.tables):
            if t is None:
                continue
            p = x[b, :, 0] + 1j * x[b, :, 1]
            fresh.positions[b] = x[b, t["nbr"]]
            fresh.velocities[b] = v[b, t["nbr"]]
            p_g, p_l = p[t["sender"]], p[t["other"]]
            p_i = p[self.m :, None]
            g = np.abs(t["w_gi"]) ** 2 * (p_g - p_i) + np.conj(t["w_gi"]) * t["w_gl"] * (p_g - p_l)
            g = g * t["mask"]
            fresh.messages[b, ..., 0], fresh.messages[b, ..., 1] = g.real, g.imag
        return fresh

    def silent_links(self, src: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """For the packets built from the states at steps ``src`` ``(B,)``: which neighbour
        links ``(B, n_f, 2)`` and message slots ``(B, n_f, R)`` carry nothing (their sender
        failed at a step <= src), and the followers re-wired in this step ``(B, n_f)``
        (their new links deliver at once)."""
        B = self.B
        nbr = np.empty((B, *self._nominal["nbr"].shape), dtype=np.intp)
        snd = np.empty((B, *self._nominal["sender"].shape), dtype=np.intp)
        for b, t in enumerate(self.tables):
            tt = self._nominal if t is None else t
            nbr[b], snd[b] = tt["nbr"], tt["sender"]
        gone = self.fail_step <= src[:, None]  # (B, n)
        rows = np.arange(B)[:, None, None]
        return gone[rows, nbr], gone[rows, snd], self._rewired.copy()

    # ------------------------------------------------------------------ observation, scores
    def patch_observation(self, obs: np.ndarray, idx) -> None:
        """Write the repaired weights and message masks into the follower observations
        ``obs`` ``(len(idx), n_f, size)`` of formations ``idx`` (in place)."""
        rows = np.arange(self.B)[idx]
        wb, mb = self._blocks["weights"], self._blocks["message_mask"]
        for r, b in enumerate(np.atleast_1d(rows).tolist()):
            t = self.tables[b]
            if t is None:
                continue
            w = t["w"]
            obs[r, :, wb] = np.stack([w[:, 0].real, w[:, 0].imag, w[:, 1].real, w[:, 1].imag], 1)
            obs[r, :, mb] = t["mask"]

    def errors(self, x: np.ndarray, e_f: np.ndarray) -> np.ndarray:
        """|e_F,i| ``(B, n_f)`` with the live followers' entries of the repaired formations
        measured against the repaired targets (eq. eff1 on the live agents); the failed
        followers keep their nominal entries (reported only in their failure step)."""
        for b, rep in enumerate(self.repairs):
            if rep is None:
                continue
            p = x[b, rep.live, 0] + 1j * x[b, rep.live, 1]
            e_f[b, rep.live[self.m :] - self.m] = np.abs(rep.formation.follower_error(p))
        return e_f

    def residuals(self, x: np.ndarray, res: np.ndarray) -> np.ndarray:
        """The followers' constraint residuals ``(B, n_f)`` (FollowerResiduals) with the
        repaired neighbours and weights in the repaired formations."""
        for b, t in enumerate(self.tables):
            if t is None:
                continue
            p = x[b, :, 0] + 1j * x[b, :, 1]
            w, j, k, pi = t["w"], t["nbr"][:, 0], t["nbr"][:, 1], p[self.m :]
            r = (w[:, 0] * (p[j] - pi) + w[:, 1] * (p[k] - pi)) / (w[:, 0] + w[:, 1])
            res[b] = np.abs(r)
        return res


def _pad(a: np.ndarray, width: int, fill) -> np.ndarray:
    """``a`` ``(n_f, r)`` with ``width - r`` more columns of ``fill`` (a scalar, or one value per
    row ``(n_f,)``: an empty slot points at the follower itself)."""
    a = np.asarray(a)
    if a.shape[1] >= width:
        return a[:, :width].copy()
    extra = np.broadcast_to(
        np.asarray(fill)[..., None] if np.ndim(fill) else fill, (a.shape[0], width - a.shape[1])
    )
    return np.concatenate([a, extra.astype(a.dtype)], axis=1)

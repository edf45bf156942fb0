r"""The control laws of the paper and their time steppers, for one channel.

A *channel* is either the complex plane (a :class:`~cplx_marl.Formation`, complex positions)
or the real height axis of a 3-D formation (an :class:`~cplx_marl.AxisFormation`, real
positions). Every function here works on both, so the 3-D laws (vi23)/(vif23) are the 2-D
laws applied to the two channels. Arrays carry the agent axis last and any batch axes first.

Laws
----
- leaders, eq. (vi2)/(vi23): ``v_i = -tanh(Re e_i) - i tanh(Im e_i) + dp_i*``
- followers with neighbour velocities, eq. (ff1), in matrix form (ff2):
  ``W_ff v_F + W_fl v_L = -alpha_1 W_f p``
- followers with relative positions only, eq. (ff3), matrix form (ff4):
  ``v_F = -zeta_F - alpha_2 F(zeta_F)`` with ``zeta_F = D_ff p_F + D_fl p_L``

Steppers (``integrator``)
-------------------------
- ``"exact"``: the exact flow of the tanh leader law (``sinh e(t) = sinh e(0) exp(-t)`` per
  real component) and of ff1 (``W_f p(t) = exp(-alpha_1 t) W_f p(0)`` whatever the leaders
  do); for ff3, whose Filippov flow has no closed form, the backward-Euler step of the
  inclusion (docs/paper-notes.md#ff3-step), which is chattering-free at any dt and slides exactly.
- ``"rk4"`` and ``"euler"``: classical explicit schemes of the same right-hand sides. On
  ff3 they chatter with a band of about alpha_2 * dt (docs/paper-notes.md#explicit-schemes);
  they are offered to show that, not for production runs.
"""

from __future__ import annotations

import weakref
from dataclasses import dataclass

import numpy as np

from .errors import FormationError
from .formation import _ConstraintFormation
from .prox import ProxOperator, solve_prox

INTEGRATORS = ("exact", "rk4", "euler")
FOLLOWER_LAWS = ("ff1", "ff3")


# ---------------------------------------------------------------------------- helpers
def channelwise(fn, e: np.ndarray) -> np.ndarray:
    """Apply a real function to the real and imaginary parts of ``e`` (or to ``e`` if real)."""
    if np.iscomplexobj(e):
        return fn(e.real) + 1j * fn(e.imag)
    return fn(e)


def unit(z: np.ndarray) -> np.ndarray:
    r"""F(z) of eq. (sig): ``z / |z|`` for ``z != 0`` and 0 at 0, elementwise."""
    a = np.abs(z)
    safe = np.where(a > 0, a, 1.0)
    return np.where(a > 0, z / safe, 0)


def soft_threshold(x: np.ndarray, tau: float | np.ndarray) -> np.ndarray:
    """Group soft-thresholding per entry: the prox of ``tau |x|`` (complex or real entries)."""
    a = np.abs(x)
    scale = np.maximum(1.0 - tau / np.where(a > 0, a, 1.0), 0.0)
    return x * scale


def _asinh_step(e: np.ndarray, dt: float) -> np.ndarray:
    r"""Exact flow of ``de/dt = -tanh(e)`` over dt: ``sinh e(t+dt) = sinh e(t) exp(-dt)``.

    For ``|e| <= 20`` this is ``arcsinh(sinh(e) exp(-dt))`` directly. Beyond, sinh would
    soon overflow, so the step works with ``x = log sinh|e| - dt``, written overflow-free as
    ``|e| - log 2 + log1p(-exp(-2|e|)) - dt``, and returns ``sign(e) arcsinh(exp(x))``, which
    is ``sign(e) (x + log 2)`` to rounding once ``x > 20``. This stays exact when the step
    carries a large error below 20 (``_asinh_step(25, 24) = 1.11400149680632``), where the
    linear shortcut ``e - sign(e) dt`` is wrong (checked against a DOP853 solve in the tests).
    """
    e = np.asarray(e)
    a = np.abs(e)
    big = a > 20.0
    ec = np.where(big, 0.0, e)
    small = np.arcsinh(np.sinh(ec) * np.exp(-dt))
    if not np.any(big):
        return small
    ab = np.where(big, a, 21.0)
    x = ab - np.log(2.0) + np.log1p(-np.exp(-2.0 * ab)) - dt
    far = np.where(x > 20.0, x + np.log(2.0), np.arcsinh(np.exp(np.minimum(x, 20.0))))
    return np.where(big, np.sign(e) * far, small)


# ---------------------------------------------------------------------------- leaders
def leader_velocity(p_L: np.ndarray, target: np.ndarray, target_velocity: np.ndarray) -> np.ndarray:
    r"""Leader law, eq. (vi2) (complex channel) or the height row of eq. (vi23) (real channel).

    ``v_i = -tanh(x_i - x_i*) - i tanh(y_i - y_i*) + dp_i*``; by Lemma "2l" the error of each
    real component obeys ``de/dt = -tanh(e)``.
    """
    return -channelwise(np.tanh, p_L - target) + target_velocity


def leader_exact_step(
    p_L: np.ndarray, target_now: np.ndarray, target_next: np.ndarray, dt: float
) -> np.ndarray:
    """Advance leaders under eq. (vi2) by its exact flow (targets at t and t + dt)."""
    return target_next + channelwise(lambda e: _asinh_step(e, dt), p_L - target_now)


# ---------------------------------------------------------------------------- ff1
def ff1_velocity(
    F: _ConstraintFormation, p: np.ndarray, v_L: np.ndarray, alpha_1: float
) -> np.ndarray:
    r"""Follower velocities of eq. (ff1), solved in matrix form (ff2).

    ``W_ff v_F = -W_fl v_L - alpha_1 W_f p``; the solve resolves the algebraic loop of
    follower-to-follower edges (each follower uses its neighbours' current velocities).
    """
    return F.solve_ff(-F.leader_term(v_L) - alpha_1 * F.residual(p))


def ff1_velocity_per_agent(
    F: _ConstraintFormation, p: np.ndarray, v_L: np.ndarray, alpha_1: float
) -> np.ndarray:
    r"""eq. (ff1) agent by agent, for follower graphs without cycles (reference form).

    Followers are visited in an order where each follower's neighbours come first, so every
    ``v_j`` that follower i reads is known: this is what a real robot does, one message a step.
    Raises FormationError if the follower graph has a cycle (then only (ff2) applies).
    """
    m = F.m
    v = np.zeros(p.shape, dtype=np.result_type(p, v_L, F.weights))
    v[..., :m] = v_L
    done = np.zeros(F.n, dtype=bool)
    done[:m] = True
    order: list[int] = []
    while len(order) < F.n_f:
        ready = [m + g for g in range(F.n_f) if not done[m + g] and done[F.neighbors[g]].all()]
        if not ready:
            raise FormationError(
                "ff1 per agent needs an acyclic follower graph; use ff1_velocity (ff2)"
            )
        for i in ready:
            done[i] = True
        order += ready
    for i in order:
        g = i - m
        j, k = F.neighbors[g]
        w_ij, w_ik = F.weights[g]
        num = w_ij * (v[..., j] - alpha_1 * (p[..., i] - p[..., j])) + w_ik * (
            v[..., k] - alpha_1 * (p[..., i] - p[..., k])
        )
        v[..., i] = num / (w_ij + w_ik)
    return v[..., m:]


def ff1_exact_step(
    F: _ConstraintFormation, p: np.ndarray, p_L_next: np.ndarray, alpha_1: float, dt: float
) -> np.ndarray:
    r"""Exact ff1 update: (ff2) reads ``d/dt (W_f p) = -alpha_1 W_f p`` for any leader motion.

    Hence ``W_f p(t+dt) = exp(-alpha_1 dt) W_f p(t)`` and
    ``p_F(t+dt) = W_ff^{-1} (exp(-alpha_1 dt) W_f p(t) - W_fl p_L(t+dt))``, so that
    ``e_F(t) = exp(-alpha_1 t) e_F(0)`` holds to rounding (Theorem "3ll").
    """
    eps_next = np.exp(-alpha_1 * dt) * F.residual(p)
    return F.solve_ff(eps_next - F.leader_term(p_L_next))


# ---------------------------------------------------------------------------- ff3
def ff3_velocity(F: _ConstraintFormation, p: np.ndarray, alpha_2: float) -> np.ndarray:
    r"""Follower velocities of eq. (ff3) in the matrix form (ff4): ``-zeta - alpha_2 F(zeta)``."""
    z = F.zeta(p)
    return -z - alpha_2 * unit(z)


@dataclass(frozen=True)
class MessageTable:
    r"""Who sends follower i which eq. (disj) message: arrays of shape ``(n_f, R)``.

    Slot r of follower i (row i - m) holds a follower g = ``sender[i - m, r]`` that reads i,
    g's other neighbour l = ``other``, and g's weights ``w_gi``, ``w_gl``. R is the largest
    number of readers of one follower; unused slots have ``mask = 0`` and point at i itself,
    so they carry a zero message.
    """

    sender: np.ndarray
    other: np.ndarray
    w_gi: np.ndarray
    w_gl: np.ndarray
    mask: np.ndarray

    @property
    def max_readers(self) -> int:
        return int(self.sender.shape[1])


_MESSAGE_CACHE: weakref.WeakKeyDictionary = weakref.WeakKeyDictionary()


def ff3_message_table(F: _ConstraintFormation) -> MessageTable:
    """The :class:`MessageTable` of a formation (built once, cached)."""
    if F in _MESSAGE_CACHE:
        return _MESSAGE_CACHE[F]
    m, n_f = F.m, F.n_f
    R = max(1, max(len(r) for r in F.readers))
    sender = np.repeat(np.arange(m, F.n)[:, None], R, axis=1)
    other = sender.copy()
    w_gi = np.zeros((n_f, R), dtype=F.weights.dtype)
    w_gl = np.zeros((n_f, R), dtype=F.weights.dtype)
    mask = np.zeros((n_f, R))
    for g, readers in enumerate(F.readers):
        for r, (s, slot) in enumerate(readers):
            sender[g, r] = s
            other[g, r] = F.neighbors[s - m, 1 - slot]
            w_gi[g, r] = F.weights[s - m, slot]
            w_gl[g, r] = F.weights[s - m, 1 - slot]
            mask[g, r] = 1.0
    table = MessageTable(sender, other, w_gi, w_gl, mask)
    _MESSAGE_CACHE[F] = table
    return table


def ff3_own_term(F: _ConstraintFormation, p: np.ndarray) -> np.ndarray:
    r"""gamma_ijk of eq. (disj) for every follower, from its own relative measurements.

    ``gamma_ijk = conj(w_ij + w_ik) [w_ij (p_j - p_i) + w_ik (p_k - p_i)]``, shape ``(..., n_f)``.
    """
    w = F.weights
    p_i = p[..., F.m :]
    rel_j = p[..., F.neighbors[:, 0]] - p_i
    rel_k = p[..., F.neighbors[:, 1]] - p_i
    return np.conj(w[:, 0] + w[:, 1]) * (w[:, 0] * rel_j + w[:, 1] * rel_k)


def ff3_messages(F: _ConstraintFormation, p: np.ndarray) -> np.ndarray:
    r"""The messages gamma_gil of eq. (disj) each follower receives, shape ``(..., n_f, R)``.

    ``gamma_gil = |w_gi|^2 (p_g - p_i) + conj(w_gi) w_gl (p_g - p_l)``, computed as the sender
    g would from its own relative measurements (eq. disj with the typo w_gs -> w_gl corrected,
    docs/paper-notes.md#typos); padded slots are 0. See :func:`ff3_message_table` for the slots.
    """
    tb = ff3_message_table(F)
    p_g = p[..., tb.sender]
    p_i = p[..., F.m :][..., None]
    p_l = p[..., tb.other]
    msg = np.abs(tb.w_gi) ** 2 * (p_g - p_i) + np.conj(tb.w_gi) * tb.w_gl * (p_g - p_l)
    return msg * tb.mask


def ff3_velocity_per_agent(F: _ConstraintFormation, p: np.ndarray, alpha_2: float) -> np.ndarray:
    r"""eq. (ff3) per agent from relative positions and messages (docs/paper-notes.md#ff3-messages).

    Follower i forms gamma_ijk from its own measurements (:func:`ff3_own_term`) and adds the
    messages gamma_gil of the followers g that read it (:func:`ff3_messages`):
    ``u_i = gamma_ijk + sum_g gamma_gil`` and ``v_i = u_i + alpha_2 F(u_i)``. Equal to
    :func:`ff3_velocity` since ``u = -zeta_F`` (checked on random graphs by the tests).
    """
    u = ff3_own_term(F, p) + ff3_messages(F, p).sum(axis=-1)
    return u + alpha_2 * unit(u)


_PROX_CACHE: weakref.WeakKeyDictionary = weakref.WeakKeyDictionary()


def _prox_operator(F: _ConstraintFormation, dt: float) -> ProxOperator:
    """A = D_ff^{-1} + dt I of the ff3 backward-Euler problem, cached per formation and dt.

    A is applied through the LU of W_ff (``W^{-1} W^{-H}``), not a factorisation of D_ff.
    """
    per_formation = _PROX_CACHE.setdefault(F, {})
    if dt not in per_formation:
        D = F.D_ff_sparse if F.sparse else F.D_ff
        per_formation[dt] = ProxOperator(D, dt, lambda x: F.solve_ff(F.solve_ff_H(x)))
    return per_formation[dt]


@dataclass(frozen=True)
class ProxStats:
    """What the last backward-Euler ff3 solve did (for benchmarks and tests)."""

    iterations: int  # Newton iterations (worst formation) + FISTA fallback iterations
    sliding: bool  # every formation of the batch was on the sliding manifold (zeta = 0)
    newton_iterations: int = 0
    factorizations: int = 0  # sparse factorisations, summed over the batch
    fallbacks: int = 0  # formations that Newton left to FISTA
    violation: float = 0.0  # worst verified optimality violation, in units of tau


last_prox_stats = ProxStats(0, True)


def ff3_implicit_step(
    F: _ConstraintFormation,
    p: np.ndarray,
    p_L_next: np.ndarray,
    alpha_2: float,
    dt: float,
    *,
    tol: float = 1e-13,
    max_iter: int = 20_000,
) -> np.ndarray:
    r"""Backward Euler of the ff3 Filippov inclusion (docs/paper-notes.md#ff3-step), no chattering.

    With ``c = D_ff p_F + D_fl p_L(t+dt)`` the step solves the strongly convex problem

        min_zeta 1/2 (zeta - c)^H D_ff^{-1} (zeta - c) + dt/2 |zeta|^2 + dt alpha_2 sum_j |zeta_j|,

    i.e. ``1/2 zeta^H A zeta - Re(zeta^H b) + tau sum_j |zeta_j|`` with
    ``A = D_ff^{-1} + dt I``, ``b = D_ff^{-1} c = p_F + X p_L(t+dt)`` (the follower error the
    leaders' move would leave) and ``tau = dt alpha_2``, and returns
    ``p_F(t+dt) = D_ff^{-1} (zeta - D_fl p_L(t+dt)) = W_ff^{-1}(W_ff^{-H} zeta - W_fl p_L(t+dt))``.

    ``zeta = 0`` is optimal exactly when every ``|b_j| <= tau`` (the sliding case): then the
    followers land on ``-X p_L(t+dt)`` with no iteration. Otherwise a semismooth Newton
    method (:func:`cplx_marl.prox.solve_prox`) solves it to rounding: batched dense solves for
    small formations, one sparse factorisation with the pattern of D_ff per iteration for
    sparse ones (5 to 25 iterations on ring formations up to n = 10,000). The
    optimality conditions are verified; formations Newton leaves unsolved are finished by
    FISTA (the former solver) to ``tol`` relative to |b| within ``max_iter`` iterations.
    Zeros of zeta (followers on their sliding manifold) are exact either way.

    The step is a pure function of its arguments. (A warm start from the previous step's
    support saved about a fifth of the Newton iterations late in the reaching phase, but kept
    hidden state per formation: two environments sharing a formation, or an environment and
    its unpickled copy, then differed in the last bit.)
    """
    global last_prox_stats
    op = _prox_operator(F, dt)
    # b = p_F + X p_L(t+dt) = W_ff^{-1} W_f [p_L(t+dt), p_F(t)]
    b = F.solve_ff(F.residual(np.concatenate([p_L_next, p[..., F.m :]], axis=-1)))
    tau = dt * alpha_2
    if np.all(np.abs(b) <= tau):
        last_prox_stats = ProxStats(0, True)
        return -F.solve_ff(F.leader_term(p_L_next))
    sol = solve_prox(op, b, tau, None, tol=tol, max_iter=max_iter)
    z = sol.z
    last_prox_stats = ProxStats(
        sol.newton_iterations + sol.fista_iterations,
        bool(np.all(z == 0)),
        sol.newton_iterations,
        sol.factorizations,
        sol.fallbacks,
        sol.violation,
    )
    return F.solve_ff(F.solve_ff_H(z) - F.leader_term(p_L_next))

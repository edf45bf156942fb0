r"""Follower laws at a sampled dt under perturbations: delays, lost messages, actuators, failures.

The analytical steps of :mod:`cplx_marl.dynamics` assume what the paper assumes: every
follower knows its neighbours' current positions (and, for eq. ff1, velocities) and the
eq. (disj) messages at once, and moves at the commanded velocity. :func:`simulate_perturbed`
runs the *per-agent* laws as a robot would, at the sample time dt with a zero-order hold,
and breaks those assumptions one option of :class:`Perturbations` at a time.

Information model (follower i, step t -> t + dt)
------------------------------------------------
Each follower receives one packet per link and step: from each of its two neighbours j, k
their position and their last applied velocity, and from every follower g that reads it the
eq. (disj) message gamma_gil (the ff3 messages, docs/paper-notes.md#ff3-messages). Its own
position is known at once.

- ``delay_steps = k``: every packet is k steps old: ``p_j(t - k dt)``, ``v_j(t - k dt)``,
  and gamma_gil computed from the positions at ``t - k dt``. i uses ``p_j(t - k) - p_i(t)``.
- ``message_dropout = q``: each packet (link, step) is lost with probability q, independently;
  the receiver then holds the last packet it got on that link.

Laws (``law``)
--------------
- ``"ff1"``: eq. (ff1) per agent with the exact-discretisation gain
  ``a = (1 - exp(-alpha_1 dt)) / dt`` (the per-agent baseline of the env):
  ``v_i = [w_ij (v_j + a (p_j - p_i)) + w_ik (v_k + a (p_k - p_i))] / (w_ij + w_ik)``.
- ``"ff3"``: eq. (ff3) per agent, explicit: ``u_i = gamma_ijk + sum_g gamma_gil``,
  ``v_i = u_i + alpha_2 F(u_i)``. It chatters with a band of about ``alpha_2 dt``
  (docs/paper-notes.md#explicit-schemes).
- ``"ff3_bl"``: eq. (ff3) with a boundary layer, ``v_i = u_i + alpha_2 u_i / max(|u_i|, eps)``
  (``sat(zeta/eps)`` in place of F), with eps of :func:`boundary_layer_width`.

Actuators (``dynamics``, ``max_accel``)
---------------------------------------
- ``"single_integrator"`` (the paper's eq. sys): the applied velocity is the command; with a
  finite ``max_accel`` it changes by at most ``max_accel dt`` a step.
- ``"double_integrator"``: ``dv/dt = a``, with the standard velocity-tracking extension of a
  kinematic law, ``a_i = k_v (v_i^cmd - v_i)`` (``velocity_gain = k_v``), clipped to
  ``|a_i| <= max_accel``; semi-implicit Euler (v first, then p).

Failures (``failures``, ``repair``)
-----------------------------------
``failures`` agents (followers, or any agent with ``failure_agents="any"``) stop at times
drawn uniformly in ``failure_window`` (fractions of the duration): from then on they do not
move and send nothing (their readers hold the last packet). Without repair the followers
that read a failed agent keep reading its frozen position. With ``repair=True`` the core's
:func:`cplx_marl.repair.repair` re-wires them at the failure step, and the live agents then
track the repaired formation's targets.

Every option at its level 0 (the defaults) leaves the run identical, bit for bit, to the run
without the option (``tests/test_perturb.py``). Leaders follow the scripted law (vi2) by its
exact flow and are never perturbed, except that a failed leader stops.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from . import dynamics as dyn
from .errors import FormationError
from .formation import Formation
from .repair import repair as repair_formation
from .simulate import Trajectory, _lambda_max_D_ff, _step_count, time_grid

PERTURBED_LAWS = ("ff1", "ff3", "ff3_bl")
DYNAMICS = ("single_integrator", "double_integrator")
FAILURE_AGENTS = ("followers", "any")

#: Largest accepted ``delay_steps``.
MAX_DELAY_STEPS = 10_000


def _arg(name: str, reason: str) -> FormationError:
    return FormationError(f"perturbations: argument {name!r} {reason}")


def _number(value: object, name: str) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float | np.integer | np.floating):
        raise _arg(name, f"must be a number, got {value!r}")
    v = float(value)
    if math.isnan(v):
        raise _arg(name, "must be a number, got NaN")
    return v


@dataclass(frozen=True)
class Perturbations:
    """Perturbation levels of :func:`simulate_perturbed` (module docstring); defaults are 0.

    Parameters
    ----------
    delay_steps : int in 0..MAX_DELAY_STEPS
    message_dropout : float in [0, 1)
    max_accel : float > 0 or inf
    dynamics : "single_integrator" or "double_integrator"
    velocity_gain : float > 0, k_v of the double integrator's velocity loop (1/s)
    failures : int >= 0, number of agents that fail
    failure_window : (lo, hi) with 0 <= lo <= hi <= 1, fractions of the duration
    failure_agents : "followers" or "any"
    repair : bool, re-wire the graph at each failure (:func:`cplx_marl.repair.repair`)
    """

    delay_steps: int = 0
    message_dropout: float = 0.0
    max_accel: float = math.inf
    dynamics: str = "single_integrator"
    velocity_gain: float = 20.0
    failures: int = 0
    failure_window: tuple[float, float] = (0.2, 0.6)
    failure_agents: str = "followers"
    repair: bool = False

    def __post_init__(self) -> None:
        for name, hi in (("delay_steps", MAX_DELAY_STEPS), ("failures", None)):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, int | np.integer):
                raise _arg(name, f"must be an integer, got {v!r}")
            if v < 0 or (hi is not None and v > hi):
                raise _arg(name, f"must be in 0..{hi if hi is not None else 'n'}, got {v}")
            object.__setattr__(self, name, int(v))
        q = _number(self.message_dropout, "message_dropout")
        if not 0.0 <= q < 1.0:
            raise _arg("message_dropout", f"is a probability in [0, 1), got {q}")
        object.__setattr__(self, "message_dropout", q)
        a = _number(self.max_accel, "max_accel")
        if not a > 0:
            raise _arg("max_accel", f"must be > 0 (inf: no limit), got {a}")
        object.__setattr__(self, "max_accel", a)
        k = _number(self.velocity_gain, "velocity_gain")
        if not (k > 0 and math.isfinite(k)):
            raise _arg("velocity_gain", f"must be a finite number > 0, got {k}")
        object.__setattr__(self, "velocity_gain", k)
        if self.dynamics not in DYNAMICS:
            raise _arg("dynamics", f"must be one of {', '.join(DYNAMICS)}, got {self.dynamics!r}")
        if self.failure_agents not in FAILURE_AGENTS:
            raise _arg(
                "failure_agents",
                f"must be one of {', '.join(FAILURE_AGENTS)}, got {self.failure_agents!r}",
            )
        try:
            lo, hi = (float(x) for x in self.failure_window)
        except (TypeError, ValueError):
            raise _arg(
                "failure_window", f"must be a pair (lo, hi), got {self.failure_window!r}"
            ) from None
        if not 0.0 <= lo <= hi <= 1.0:
            raise _arg(
                "failure_window",
                f"needs 0 <= lo <= hi <= 1 (fractions of the "
                f"duration), got {self.failure_window!r}",
            )
        object.__setattr__(self, "failure_window", (lo, hi))
        if not isinstance(self.repair, bool | np.bool_):
            raise _arg("repair", f"must be a boolean, got {self.repair!r}")


def boundary_layer_width(F: Formation, alpha_2: float, dt: float, c: float = 1.0) -> float:
    r"""eps of the boundary-layer ff3, ``eps = c alpha_2 dt lambda_max(D_ff)``.

    Inside the layer (all ``|zeta_i| <= eps``) the law is linear,
    ``v_F = -(1 + alpha_2/eps) zeta_F``, and its explicit step multiplies e_F by
    ``I - dt (1 + alpha_2/eps) D_ff``, whose eigenvalues lie in ``[-dt lambda_max, 1)``
    for ``c = 1``: stable (no chattering) for any ``dt lambda_max(D_ff) < 1``, and the
    narrowest layer with that property up to the factor c (c >= 1/(2 - dt lambda_max)).
    The band of the stepped law, checked by ``tests/test_perturb.py``: once the followers
    are in the layer they stay there, so

        |zeta_i| <= eps  and  |e_F|_2 <= sqrt(n_f) eps / lambda_min(D_ff)

    (:func:`boundary_layer_bound`), and e_F -> 0 geometrically once the leaders stop.
    The sign law at the same dt chatters in a band of about alpha_2 dt instead.
    """
    for name, v in (("alpha_2", alpha_2), ("dt", dt), ("c", c)):
        if not (isinstance(v, int | float) and math.isfinite(v) and v > 0):
            raise FormationError(
                f"boundary_layer_width: argument {name!r} must be a finite number > 0, got {v!r}"
            )
    return float(c * alpha_2 * dt * _lambda_max_D_ff(F))


def boundary_layer_bound(F: Formation, eps: float) -> float:
    r"""``sqrt(n_f) eps / lambda_min(D_ff)``: |e_F|_2 while every ``|zeta_i| <= eps``."""
    return float(math.sqrt(F.n_f) * eps / F.D_ff_eigenvalues[0])


@dataclass
class _Tables:
    """Per-follower link tables of the current formation, in original agent indices."""

    followers: np.ndarray  # (n_f,) original index of each follower
    nbr: np.ndarray  # (n_f, 2)
    w: np.ndarray  # (n_f, 2)
    sender: np.ndarray  # (n_f, R)
    other: np.ndarray
    w_gi: np.ndarray
    w_gl: np.ndarray
    mask: np.ndarray
    formation: Formation
    live: np.ndarray  # (n',) original index of each agent of ``formation``


def _tables(F: Formation, live: np.ndarray) -> _Tables:
    tb = dyn.ff3_message_table(F)
    return _Tables(
        live[F.m :],
        live[F.neighbors],
        F.weights,
        live[tb.sender],
        live[tb.other],
        tb.w_gi,
        tb.w_gl,
        tb.mask,
        F,
        live,
    )


def simulate_perturbed(
    scenario,
    law: str = "ff1",
    perturbations: Perturbations | None = None,
    *,
    seed: int = 0,
    dt: float | None = None,
    duration: float | None = None,
    gain: float | None = None,
    boundary_layer: float | None = None,
    initial: np.ndarray | None = None,
    command_filter=None,
) -> Trajectory:
    """Run a planar scenario with per-agent followers under ``perturbations`` (module doc).

    Returns a :class:`~cplx_marl.simulate.Trajectory` whose ``follower_error`` is e_F of
    eq. (eff1) per original follower on the formation in force (the repaired one after a
    repair), NaN for failed followers. ``meta`` holds ``failed`` (agent -> failure time),
    ``repairs`` (the :class:`~cplx_marl.repair.Repair` objects), ``lost_packets`` and the
    law's ``gain`` and ``boundary_layer``.

    ``command_filter(p, cmd, agents, v)``, if given, replaces the followers' commanded
    velocities before the actuators (e.g. a safety filter): ``p`` and ``v`` are the current
    positions and last velocities of every agent ``(n,)``, ``agents`` the original indices of
    the live followers in the order of ``cmd``.
    """
    P = Perturbations() if perturbations is None else perturbations
    if not isinstance(P, Perturbations):
        raise FormationError(
            f"simulate_perturbed: argument 'perturbations' must be a "
            f"Perturbations, got {type(P).__name__}"
        )
    if law not in PERTURBED_LAWS:
        raise FormationError(
            f"simulate_perturbed: argument 'law' must be one of "
            f"{', '.join(PERTURBED_LAWS)}, got {law!r}"
        )
    if scenario.dim != 2:
        raise FormationError("simulate_perturbed: argument 'scenario' must be planar (dim 2)")
    F0: Formation = scenario.formation
    dt = float(scenario.dt if dt is None else dt)
    T = float(scenario.duration if duration is None else duration)
    steps, last_dt = _step_count(T, dt)
    if last_dt != dt:
        raise FormationError(
            f"simulate_perturbed: argument 'duration' {T:g} must be a whole "
            f"number of steps dt = {dt:g}"
        )
    t, _ = time_grid(T, dt)
    if gain is None:
        gain = scenario.alpha_1 if law == "ff1" else scenario.alpha_2
    gain = float(gain)
    if not (math.isfinite(gain) and (gain > 0 if law == "ff1" else gain >= 0)):
        raise FormationError(f"simulate_perturbed: argument 'gain' bad for {law}: {gain!r}")
    eps = np.zeros(F0.n_f)
    if law == "ff3_bl":
        raw = (
            boundary_layer_width(F0, max(gain, 1e-300), dt)
            if boundary_layer is None
            else boundary_layer
        )
        try:
            eps = np.broadcast_to(np.asarray(raw, dtype=float), (F0.n_f,)).copy()
        except (TypeError, ValueError):
            raise FormationError(
                f"simulate_perturbed: argument 'boundary_layer' must be a number or one per "
                f"follower ({F0.n_f}), got {boundary_layer!r}"
            ) from None
        if not (np.all(np.isfinite(eps)) and np.all(eps > 0)):
            raise FormationError(
                f"simulate_perturbed: argument 'boundary_layer' must be > 0, got {boundary_layer!r}"
            )
    a1 = -math.expm1(-gain * dt) / dt if law == "ff1" else 0.0
    n, m = F0.n, F0.m
    rng = np.random.default_rng(seed)

    # failures, drawn first so that the other options do not change them
    fail_at: dict[int, int] = {}
    if P.failures:
        pool = np.arange(m, n) if P.failure_agents == "followers" else np.arange(n)
        if P.failures > pool.size:
            raise _arg(
                "failures",
                f"{P.failures} exceeds the {pool.size} candidate agents ({P.failure_agents})",
            )
        who = rng.choice(pool, size=P.failures, replace=False)
        lo, hi = P.failure_window
        when = rng.uniform(lo, hi, size=P.failures) * steps
        fail_at = {int(a): max(1, int(round(s))) for a, s in zip(who, when, strict=True)}

    p = (
        F0.check_positions(
            scenario.initial_positions() if initial is None else initial, "initial positions"
        )
        .astype(complex)
        .copy()
    )
    if p.shape != (n,):
        raise FormationError(f"simulate_perturbed: argument 'initial' must have shape ({n},)")
    v = np.zeros(n, dtype=complex)
    P_hist = np.empty((steps + 1, n), dtype=complex)
    V_hist = np.zeros((steps + 1, n), dtype=complex)
    eF = np.full((steps + 1, F0.n_f), np.nan, dtype=complex)
    P_hist[0] = p
    tabs = _tables(F0, np.arange(n))
    alive = np.ones(n, dtype=bool)
    failed: dict[int, float] = {}
    repairs = []
    held: dict[str, np.ndarray] | None = None
    lost = 0
    k = P.delay_steps
    q = P.message_dropout
    tgt_all, _ = scenario.maneuver.targets(t)

    def record(s: int) -> None:
        F, live = tabs.formation, tabs.live
        e = F.follower_error(P_hist[s][live])
        eF[s] = np.nan
        eF[s, tabs.followers - m] = e

    record(0)
    for s in range(steps):
        # failures at this step: stop, and repair the graph if asked
        new = [a for a, st in fail_at.items() if st == s and alive[a]]
        if new:
            for a in new:
                alive[a] = False
                failed[a] = float(t[s])
            if P.repair:
                rep = repair_formation(F0, sorted(failed))
                repairs.append(rep)
                tabs = _tables(rep.formation, rep.live)
                held = None
        # leaders: scripted exact flow; a failed leader stays
        p_L = p[:m]
        p_L_next = dyn.leader_exact_step(p_L, tgt_all[s, :m], tgt_all[s + 1, :m], dt)
        p_L_next = np.where(alive[:m], p_L_next, p_L)
        # what the followers receive this step
        src = max(s - k, 0)
        Ps, Vs = P_hist[src], V_hist[src]
        pos = Ps[tabs.nbr]
        vel = Vs[tabs.nbr]
        msg = None
        if law != "ff1":
            p_g, p_i, p_l = Ps[tabs.sender], Ps[tabs.followers][:, None], Ps[tabs.other]
            msg = (
                np.abs(tabs.w_gi) ** 2 * (p_g - p_i) + np.conj(tabs.w_gi) * tabs.w_gl * (p_g - p_l)
            ) * tabs.mask
        dead_nbr = ~alive[tabs.nbr]
        dead_snd = ~alive[tabs.sender]
        if held is None:
            held = {
                "pos": pos.copy(),
                "vel": vel.copy(),
                "msg": None if msg is None else msg.copy(),
            }
        else:
            keep_n = dead_nbr.copy()
            keep_s = dead_snd.copy()
            if q > 0:
                keep_n |= rng.uniform(size=keep_n.shape) < q
                keep_s |= rng.uniform(size=keep_s.shape) < q
                lost += int(keep_n.sum()) + (
                    int((keep_s & (tabs.mask > 0)).sum()) if msg is not None else 0
                )
            held["pos"] = np.where(keep_n, held["pos"], pos)
            held["vel"] = np.where(keep_n, held["vel"], vel)
            if msg is not None:
                held["msg"] = np.where(keep_s, held["msg"], msg)
        pos, vel = held["pos"], held["vel"]
        p_i = p[tabs.followers]
        wj, wk = tabs.w[:, 0], tabs.w[:, 1]
        dj, dk = pos[:, 0] - p_i, pos[:, 1] - p_i
        if law == "ff1":
            cmd = (wj * (vel[:, 0] + a1 * dj) + wk * (vel[:, 1] + a1 * dk)) / (wj + wk)
        else:
            u = np.conj(wj + wk) * (wj * dj + wk * dk) + held["msg"].sum(axis=-1)
            if law == "ff3":
                cmd = u + gain * dyn.unit(u)
            else:
                cmd = u + gain * u / np.maximum(np.abs(u), eps[tabs.followers - m])
        idx = tabs.followers
        if command_filter is not None:
            live = idx[alive[idx]]
            keep = alive[idx]
            cmd = cmd.copy()
            cmd[keep] = command_filter(p, cmd[keep], live, v)
        # actuators
        v_prev = v[idx]
        if P.dynamics == "single_integrator":
            dv = cmd - v_prev
            if math.isfinite(P.max_accel):
                dv = dv * np.minimum(1.0, P.max_accel * dt / np.maximum(np.abs(dv), 1e-300))
            v_new = v_prev + dv if math.isfinite(P.max_accel) else cmd
        else:
            acc = P.velocity_gain * (cmd - v_prev)
            if math.isfinite(P.max_accel):
                acc = acc * np.minimum(1.0, P.max_accel / np.maximum(np.abs(acc), 1e-300))
            v_new = v_prev + dt * acc
        v_new = np.where(alive[idx], v_new, 0)
        p_next = p.copy()
        p_next[:m] = p_L_next
        p_next[idx] = p[idx] + dt * v_new
        v = np.zeros(n, dtype=complex)
        v[:m] = (p_L_next - p_L) / dt
        v[idx] = v_new
        p = p_next
        P_hist[s + 1] = p
        V_hist[s + 1] = v
        record(s + 1)
    for a in failed:
        if a >= m:
            eF[t >= failed[a], a - m] = np.nan
    meta = {
        "follower_law": law,
        "integrator": "per-agent zero-order hold",
        "dt": dt,
        "last_dt": dt,
        "gain": gain,
        "boundary_layer": float(eps[0]) if np.all(eps == eps[0]) else eps,
        "failed": failed,
        "repairs": repairs,
        "lost_packets": lost,
        "perturbations": P,
    }
    return Trajectory(t, P_hist, np.array(tgt_all), eF, m, 2, meta)

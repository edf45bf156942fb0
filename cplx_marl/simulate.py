r"""Closed-loop simulation: scripted leaders (eq. vi2/vi23) and analytical followers.

The simulator splits the state into channels (the complex plane; in 3-D also the real
height axis) and advances each with the steppers of :mod:`cplx_marl.dynamics`. The same
:class:`FollowerController` serves the PettingZoo environment, where the leaders may be moved
by a policy instead of the maneuver law.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np
import scipy.sparse.linalg as spla

from . import dynamics as dyn
from .errors import FormationError
from .formation import _ConstraintFormation
from .formation3d import real_xyz

TargetFn = Callable[[float], tuple[np.ndarray, np.ndarray]]

#: Largest positions array :func:`simulate` allocates (bytes); the targets and follower
#: errors it also stores are of the same size.
MAX_TRAJECTORY_BYTES = 2 * 2**30

#: ``duration / dt`` within this relative distance of an integer counts as whole steps.
STEP_RTOL = 1e-9

#: Linear stability limit of the explicit schemes on the negative real axis: a linear mode
#: ``dy/dt = -lambda y`` stays bounded iff ``dt * lambda <= EXPLICIT_STABILITY[scheme]``.
EXPLICIT_STABILITY = {"euler": 2.0, "rk4": 2.785293563405282}


def _check_choice(value: str, allowed: tuple[str, ...], what: str) -> str:
    if value not in allowed:
        raise FormationError(f"unknown {what} {value!r}; choose one of {', '.join(allowed)}")
    return value


@dataclass
class FollowerController:
    """An analytical follower law with its stepper, on one channel.

    Parameters
    ----------
    formation : Formation or AxisFormation
    law : "ff1" or "ff3"
    gain : alpha_1 for ff1 (> 0), alpha_2 for ff3 (>= 0)
    integrator : "exact", "rk4" or "euler" (see :mod:`cplx_marl.dynamics`)

    Notes
    -----
    The explicit schemes are only linearly stable for ``dt <= stability_limit()``
    (``c / lambda_max`` with ``c`` = 2 for Euler, 2.785 for RK4; ``lambda_max`` =
    lambda_max(D_ff) for ff3, alpha_1 for ff1; 0.079 s for Euler on the paper's z channel,
    see docs/paper-notes.md#explicit-schemes). Beyond it the error grows geometrically, so
    stepping with such a dt raises a FormationError instead of returning a diverging run.
    ``"exact"`` has no limit.
    """

    formation: _ConstraintFormation
    law: str
    gain: float
    integrator: str = "exact"
    _rate: float | None = field(default=None, init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        _check_choice(self.law, dyn.FOLLOWER_LAWS, "follower law")
        _check_choice(self.integrator, dyn.INTEGRATORS, "integrator")
        g = float(self.gain)
        if not np.isfinite(g) or g < 0 or (self.law == "ff1" and g == 0):
            need = "alpha_1 > 0" if self.law == "ff1" else "alpha_2 >= 0"
            raise FormationError(f"bad gain {self.gain!r} for {self.law}: need a finite {need}")
        self.gain = g

    def linear_rate(self) -> float:
        r"""lambda_max of the followers' linearised closed loop: the largest eigenvalue of
        D_ff for ff3 (its linear part ``-zeta = -D_ff e_F``), alpha_1 for ff1."""
        if self._rate is None:
            self._rate = self.gain if self.law == "ff1" else _lambda_max_D_ff(self.formation)
        return self._rate

    def stability_limit(self, leader_rate: float = 0.0) -> float:
        """Largest dt for which the integrator is linearly stable (inf for ``"exact"``).

        ``leader_rate`` adds the leaders' own linear rate when they are stepped by the same
        explicit scheme (1 for the tanh law of eq. vi2).
        """
        if self.integrator == "exact":
            return math.inf
        rate = max(self.linear_rate(), leader_rate)
        return EXPLICIT_STABILITY[self.integrator] / rate if rate > 0 else math.inf

    def check_dt(self, dt: float, leader_rate: float = 0.0) -> None:
        """FormationError if an explicit step of size dt would be linearly unstable."""
        if self.integrator == "exact":
            return
        limit = self.stability_limit(leader_rate)
        if dt > limit * (1 + 1e-12):
            what = "lambda_max(D_ff)" if self.law == "ff3" else "alpha_1"
            if leader_rate > self.linear_rate():
                what = "the rate 1 of the leaders' tanh law, stepped by the same scheme"
            raise FormationError(
                f"dt = {dt:g} is beyond the linear stability limit of the explicit "
                f"{self.integrator!r} scheme for {self.law} on this channel "
                f"({getattr(self.formation, 'label', '') or type(self.formation).__name__}): "
                f"dt * lambda_max must be <= {EXPLICIT_STABILITY[self.integrator]:.4g} with "
                f"lambda_max = {max(self.linear_rate(), leader_rate):.4g} ({what}), "
                f"i.e. dt <= {limit:.4g}; "
                "use a smaller dt or integrator='exact'"
            )

    def velocity(self, p: np.ndarray, v_L: np.ndarray) -> np.ndarray:
        """Follower velocities at state ``p`` with leader velocities ``v_L``."""
        if self.law == "ff1":
            return dyn.ff1_velocity(self.formation, p, v_L, self.gain)
        return dyn.ff3_velocity(self.formation, p, self.gain)

    def step(self, p: np.ndarray, p_L_next: np.ndarray, dt: float) -> np.ndarray:
        """Followers at t + dt, given the state at t and where the leaders are at t + dt.

        Between the two instants the leaders are taken to move at the constant velocity
        ``(p_L_next - p_L) / dt`` (what a policy's velocity action does). The exact ff1 step
        does not need that assumption.
        """
        F = self.formation
        if self.integrator == "exact":
            if self.law == "ff1":
                return dyn.ff1_exact_step(F, p, p_L_next, self.gain, dt)
            return dyn.ff3_implicit_step(F, p, p_L_next, self.gain, dt)
        self.check_dt(dt)
        p_L = p[..., : F.m]
        v_L = (p_L_next - p_L) / dt
        if self.integrator == "euler":
            return p[..., F.m :] + dt * self.velocity(p, v_L)

        def f(c: float, p_F: np.ndarray) -> np.ndarray:
            state = np.concatenate([p_L + c * dt * v_L, p_F], axis=-1)
            return self.velocity(state, v_L)

        return _rk4(f, p[..., F.m :], dt)


def _lambda_max_D_ff(F: _ConstraintFormation) -> float:
    """Largest eigenvalue of D_ff = W_ff^H W_ff (dense, or Lanczos on the sparse D_ff)."""
    if not F.sparse:
        return float(F.D_ff_eigenvalues[-1])
    D = F.D_ff_sparse
    if F.n_f <= 2:
        return float(np.linalg.eigvalsh(D.toarray())[-1])
    try:
        return float(spla.eigsh(D, k=1, which="LA", return_eigenvectors=False)[0])
    except spla.ArpackNoConvergence:
        # lambda_max(D_ff) = |W_ff|_2^2 <= |W_ff|_1 |W_ff|_inf: conservative
        W = abs(F.W_ff_sparse)
        return float(W.sum(axis=0).max() * W.sum(axis=1).max())


def _rk4(f: Callable[[float, np.ndarray], np.ndarray], y: np.ndarray, dt: float) -> np.ndarray:
    """One classical RK4 step of ``dy/dt = f(c, y)`` where c in [0, 1] is the stage time."""
    k1 = f(0.0, y)
    k2 = f(0.5, y + 0.5 * dt * k1)
    k3 = f(0.5, y + 0.5 * dt * k2)
    k4 = f(1.0, y + dt * k3)
    return y + dt / 6.0 * (k1 + 2 * k2 + 2 * k3 + k4)


def step_channel(
    controller: FollowerController, p: np.ndarray, t: float, dt: float, targets: TargetFn
) -> np.ndarray:
    """Advance leaders (eq. vi2 on the maneuver's targets) and followers on one channel."""
    F = controller.formation
    m = F.m
    integ = controller.integrator
    p_L = p[..., :m]
    if integ == "exact":
        tgt_now, _ = targets(t)
        tgt_next, _ = targets(t + dt)
        p_L_next = dyn.leader_exact_step(p_L, tgt_now, tgt_next, dt)
        return np.concatenate([p_L_next, controller.step(p, p_L_next, dt)], axis=-1)

    controller.check_dt(dt, leader_rate=1.0)  # the tanh leader law linearises to -e

    def rhs(tt: float, state: np.ndarray) -> np.ndarray:
        tgt, dtgt = targets(tt)
        v_L = dyn.leader_velocity(state[..., :m], tgt, dtgt)
        return np.concatenate([v_L, controller.velocity(state, v_L)], axis=-1)

    if integ == "euler":
        return p + dt * rhs(t, p)
    return _rk4(lambda c, y: rhs(t + c * dt, y), p, dt)


@dataclass
class Trajectory:
    """A simulated run: times, positions and the maneuver's targets, with error summaries.

    ``positions`` and ``targets`` are complex ``(T + 1, ..., n)`` in 2-D and real
    ``(T + 1, ..., n, 3)`` in 3-D. ``follower_error`` is e_F of eq. (eff1) per channel,
    stacked like the positions (objective obj2: followers relative to where the leaders are).
    """

    t: np.ndarray
    positions: np.ndarray
    targets: np.ndarray
    follower_error: np.ndarray
    n_leaders: int
    dim: int
    meta: dict = field(default_factory=dict)

    def errors(self) -> np.ndarray:
        """Per-agent distance to the target, ``(T + 1, ..., n)``."""
        d = self.positions - self.targets
        return np.abs(d) if self.dim == 2 else np.linalg.norm(d, axis=-1)

    def min_pairwise_distance(self) -> float:
        x = self.positions
        if self.dim == 2:
            x = np.stack([x.real, x.imag], axis=-1)
        diff = x[..., :, None, :] - x[..., None, :, :]
        dist = np.linalg.norm(diff, axis=-1)
        n = dist.shape[-1]
        dist[..., np.arange(n), np.arange(n)] = np.inf
        return float(dist.min())

    def summary(self) -> dict[str, float]:
        """The scalar figures printed by ``cplx-marl simulate --json``."""
        err = self.errors()
        m = self.n_leaders
        tail = self.t >= self.t[0] + 0.7 * (self.t[-1] - self.t[0])
        eF = (
            np.abs(self.follower_error)
            if self.dim == 2
            else np.linalg.norm(self.follower_error, axis=-1)
        )
        return {
            "final_leader_error": float(err[-1, ..., :m].max()),
            "final_follower_error": float(err[-1, ..., m:].max()),
            "max_follower_error_last_30pct": float(err[tail][..., m:].max()),
            "max_leader_error_last_30pct": float(err[tail][..., :m].max()),
            "final_follower_objective_error": float(eF[-1].max()),
            "min_pairwise_distance": self.min_pairwise_distance(),
            "initial_max_error": float(err[0].max()),
            "duration": float(self.t[-1] - self.t[0]),
            "steps": int(self.t.size - 1),
        }

    def save(self, path: str) -> None:
        np.savez_compressed(
            path,
            t=self.t,
            positions=self.positions,
            targets=self.targets,
            follower_error=self.follower_error,
            n_leaders=self.n_leaders,
            dim=self.dim,
        )


def time_grid(duration: float, dt: float) -> tuple[np.ndarray, float]:
    """Sample times ``0, dt, 2 dt, ..., duration`` and the length of the last step.

    If ``duration / dt`` is an integer to ``STEP_RTOL`` (relative), every step is dt and the
    last time is set to ``duration`` exactly. Otherwise the last step is shortened so that
    the run still ends at ``duration`` (``dt = 3, duration = 10``: times 0, 3, 6, 9, 10).
    FormationError if the duration is not a finite number > 0 or shorter than one step.
    """
    T = float(duration)
    steps, last = _step_count(T, dt)
    t = np.arange(steps + 1) * dt
    t[-1] = T
    return t, last


def _step_count(T: float, dt: float) -> tuple[int, float]:
    """Number of steps and length of the last one, see :func:`time_grid`."""
    if not (np.isfinite(T) and T > 0):
        raise FormationError(f"duration must be a finite number > 0, got {T!r}")
    if not (np.isfinite(dt) and dt > 0):
        raise FormationError(f"dt must be a finite number > 0, got {dt!r}")
    ratio = T / dt
    if not np.isfinite(ratio) or ratio > 2**53:
        raise FormationError(
            f"duration {T:g} / dt {dt:g} = {ratio:g} steps is too many; use a larger dt"
        )
    k = round(ratio)
    if k >= 1 and abs(ratio - k) <= STEP_RTOL * ratio:
        steps, last = k, dt
    elif ratio < 1:
        raise FormationError(f"duration {T:g} is shorter than one step dt={dt:g}")
    else:
        steps = math.ceil(ratio)
        last = T - (steps - 1) * dt
    return steps, last


def _check_size(steps: int, state_shape: tuple[int, ...], itemsize: int) -> None:
    size = (steps + 1) * math.prod(state_shape) * itemsize
    if size > MAX_TRAJECTORY_BYTES:
        raise FormationError(
            f"the trajectory would hold {steps + 1} samples of shape {state_shape}, "
            f"{size / 2**30:.3g} GiB for the positions alone (and as much again for the targets "
            f"and the follower errors), above the {MAX_TRAJECTORY_BYTES / 2**30:.3g} GiB limit "
            "(simulate.MAX_TRAJECTORY_BYTES); use a larger dt, a shorter duration or a smaller "
            "batch"
        )


def simulate(
    scenario,
    *,
    follower_law: str | None = None,
    integrator: str | None = None,
    dt: float | None = None,
    duration: float | None = None,
    initial: np.ndarray | None = None,
) -> Trajectory:
    """Run a scenario (see :func:`cplx_marl.load_scenario`) with scripted leaders.

    Keyword arguments override the scenario's own settings. ``initial`` replaces the
    scenario's initial positions and may carry batch axes in front (``(..., n)`` complex in
    2-D, ``(..., n, 3)`` real in 3-D); the whole batch is stepped in one vectorised call.

    The run always ends at ``duration``: when it is not a whole number of steps dt, the
    last step is shortened (:func:`time_grid`; ``meta["last_dt"]`` gives its length).
    Raises FormationError for a duration that is not finite and > 0, for a trajectory larger
    than ``MAX_TRAJECTORY_BYTES``, and for an explicit integrator beyond its linear
    stability limit (:meth:`FollowerController.check_dt`).
    """
    law = follower_law or scenario.follower_law
    integ = integrator or scenario.integrator
    try:
        dt = float(dt if dt is not None else scenario.dt)
        T = float(duration if duration is not None else scenario.duration)
    except (TypeError, ValueError):
        raise FormationError(
            f"dt and duration must be numbers, got dt={dt!r}, duration={duration!r}"
        ) from None
    steps, last_dt = _step_count(T, dt)
    gain = scenario.alpha_1 if law == "ff1" else scenario.alpha_2
    man = scenario.maneuver
    p0 = scenario.initial_positions() if initial is None else initial
    meta = {"follower_law": law, "integrator": integ, "dt": dt, "last_dt": last_dt}

    def h(s: int) -> float:
        return last_dt if s == steps - 1 else dt

    if scenario.dim == 2:
        F = scenario.formation
        ctrl = FollowerController(F, law, gain, integ)
        ctrl.check_dt(dt, leader_rate=1.0)
        p = F.check_positions(p0, "initial positions").astype(complex)
        _check_size(steps, p.shape, 16)
        t, _ = time_grid(T, dt)
        out = np.empty((steps + 1, *p.shape), dtype=complex)
        out[0] = p
        for s in range(steps):
            p = step_channel(ctrl, p, t[s], h(s), man.leader_targets)
            out[s + 1] = p
        eF = F.follower_error(out)
        tgt, _ = man.targets(t)
        tgt = np.broadcast_to(tgt.reshape(steps + 1, *([1] * (p.ndim - 1)), F.n), out.shape)
        return Trajectory(t, out, np.array(tgt), eF, F.m, 2, meta)

    F3 = scenario.formation
    ctrl_xy = FollowerController(F3.xy, law, gain, integ)
    ctrl_z = FollowerController(F3.z, law, gain, integ)
    for ctrl in (ctrl_xy, ctrl_z):
        ctrl.check_dt(dt, leader_rate=1.0)
    xyz = real_xyz(p0, "initial positions")
    if xyz.ndim < 2 or xyz.shape[-2:] != (F3.n, 3) or not np.all(np.isfinite(xyz)):
        raise FormationError(
            f"initial positions must be finite with shape (..., {F3.n}, 3), got {xyz.shape}"
        )
    _check_size(steps, xyz.shape, 8)
    t, _ = time_grid(T, dt)
    p, tau = F3.split(xyz)
    out = np.empty((steps + 1, *xyz.shape))
    out[0] = xyz

    def targets_xy(tt: float):
        return man.leader_targets_split(tt)[0]

    def targets_z(tt: float):
        return man.leader_targets_split(tt)[1]

    for s in range(steps):
        p = step_channel(ctrl_xy, p, t[s], h(s), targets_xy)
        tau = step_channel(ctrl_z, tau, t[s], h(s), targets_z)
        out[s + 1] = F3.join(p, tau)
    P, TAU = F3.split(out)
    eF = F3.join(F3.xy.follower_error(P), F3.z.follower_error(TAU))
    tgt, _ = man.targets(t)
    tgt = np.broadcast_to(tgt.reshape(steps + 1, *([1] * (xyz.ndim - 2)), F3.n, 3), out.shape)
    return Trajectory(t, out, np.array(tgt), eF, F3.m, 3, meta)

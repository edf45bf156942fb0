r"""Any orientation in 3-D by switching projection planes (Section "pitch", eqs. oliu, oliu1).

The 3-D method of Section "3dp" can only turn the formation in its complex plane (yaw). The
paper turns it about any axis by a sequence of stages: during a stage in plane P (``a``
yaw: x + i y / z, ``b`` pitch: x + i z / y, ``c`` roll: y + i z / x, eq. oliu) the targets
follow eq. (ti1) in plane P coordinates, ``p* = beta + h e^{i theta(t)} s_p``,
``tau* = beta_tau + h s_tau``; the leaders run eq. (vi23) in that plane and the followers
switch their constant weights in eq. (disj1) to ``W^P_f, M^P_f`` built from the nominal q
(eq. oliu1).

What goes wrong (docs/paper-notes.md#plane-switching)
----------------------------------------------------
The weights ``W^P, M^P`` of the nominal q encode the *projection of q* on plane P. After an
earlier stage has rotated the formation by R (about another axis), the formation's
projection on P is that of R q, which is in general not a similarity of q's projection.
The followers then settle at ``-X^P p_L`` for the rotated leaders, which is not where the
rotated formation puts them: the shape drifts. Only weights built from the formation's
current orientation keep it. Hence two modes:

``mode="nominal"``
    The paper: every stage uses the weights of the nominal q in its plane.
``mode="rebuild"``
    Followers rebuild the weights of the next stage's plane from ``R_prev q``, the nominal
    rotated by the announced angles of all earlier stages. The stage's own rotation is a
    multiplication by ``e^{i theta}`` in plane P and leaves P's heights alone, so the
    weights stay valid throughout the stage (eq. ty1) and the shape is kept exactly.

Targets here are ``x*(t) = c + R(t) (q - c)`` (c the centroid of q, no scaling or
translation), so the three leaders (not collinear) pin the similarity: the deviation
``max_i |x_i - x_i*|`` over followers is the shape error, nothing to re-align.

A plane can also be unusable for a configuration (a follower collocated with a neighbour in
the projection, coinciding neighbours, singular W_ff/M_ff): with the paper's own
``[r, eps]`` planes b and c fail. This is detected up front and reported with the plane and
the follower (:meth:`cplx_marl.Formation3D.usable_planes`).

``cplx-marl orientation`` (:mod:`cplx_marl.studies.orientation_drift`) prints the drift
table of a random and of the paper's configuration.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

from .errors import FormationError
from .formation3d import PLANE_NAMES, PLANES, Formation3D, from_plane, to_plane
from .graph import NeighborMap
from .paper import PAPER_GRAPH, PAPER_Q  # the paper formation [r, eps] (eq. sj1), re-exported
from .simulate import FollowerController, step_channel

__all__ = [
    "MODES",
    "PAPER_GRAPH",
    "PAPER_Q",
    "OrientationRun",
    "OrientationStage",
    "OrientationTargets",
    "StageResult",
    "plane_rotation",
    "plane_usability",
    "run_orientation",
]

MODES = ("nominal", "rebuild")
ANGLE_NAMES = {"a": "yaw", "b": "pitch", "c": "roll"}


def _ease(u: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Quintic smoothstep ``10u^3 - 15u^4 + 6u^5`` and its derivative, u clipped to [0, 1]."""
    c = np.clip(u, 0.0, 1.0)
    return c**3 * (10.0 - 15.0 * c + 6.0 * c**2), np.where(
        (u > 0) & (u < 1), 30.0 * c**2 * (1.0 - c) ** 2, 0.0
    )


@dataclass(frozen=True)
class OrientationStage:
    r"""One stage: turn by ``angle`` (rad) in plane ``plane`` over ``[start, end]`` seconds.

    ``plane`` is ``"a"`` (yaw, theta_xy), ``"b"`` (pitch, theta_xz) or ``"c"`` (roll,
    theta_yz), eq. (oliu). The angle turns plane P's complex coordinate by ``e^{i angle}``
    (for b from +x towards +z), eased with the quintic smoothstep.
    """

    plane: str
    start: float
    end: float
    angle: float

    def __post_init__(self) -> None:
        if not isinstance(self.plane, str) or self.plane not in PLANES:
            raise FormationError(
                f"unknown plane {self.plane!r}; use 'a' (yaw), 'b' (pitch), 'c' (roll)"
            )
        for name in ("start", "end", "angle"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(
                value, int | float | np.integer | np.floating
            ):
                raise FormationError(
                    f"stage {name} must be a real number, got {value!r} ({type(value).__name__})"
                )
            if not math.isfinite(float(value)):
                raise FormationError(f"stage {name} must be finite, got {value}")
            object.__setattr__(self, name, float(value))
        if not 0.0 <= self.start < self.end:
            raise FormationError(f"stage needs 0 <= start < end, got [{self.start}, {self.end}]")

    @property
    def name(self) -> str:
        return f"{ANGLE_NAMES[self.plane]} {self.angle:+.4g} rad in plane {self.plane}"

    def theta(self, t: np.ndarray | float) -> tuple[np.ndarray, np.ndarray]:
        """Stage angle theta(t) and its rate at time(s) t."""
        s, ds = _ease((np.asarray(t, float) - self.start) / (self.end - self.start))
        return self.angle * s, self.angle * ds / (self.end - self.start)


def plane_rotation(plane: str, angle: float) -> np.ndarray:
    r"""The 3x3 rotation that multiplies plane P's complex coordinate by ``e^{i angle}``.

    Heights along P's normal axis are unchanged; ``det = +1``.
    """
    p, tau = to_plane(np.eye(3), plane)  # column j of the result = image of basis vector j
    return from_plane(p * np.exp(1j * angle), tau, plane).T


def _check_stages(stages: Sequence[OrientationStage]) -> list[OrientationStage]:
    stages = list(stages)
    if not stages:
        raise FormationError("give at least one orientation stage")
    for k, s in enumerate(stages):
        if not isinstance(s, OrientationStage):
            raise FormationError(f"stage {k} is not an OrientationStage: {s!r}")
        if k and s.start < stages[k - 1].end:
            raise FormationError(
                f"stage {k} ({s.name}) starts at {s.start} before stage {k - 1} ends at "
                f"{stages[k - 1].end}; stages are sequential"
            )
    return stages


class OrientationTargets:
    r"""Targets ``x*(t) = c + R(t) (q - c)`` of a staged rotation, in world ``[x, y, z]``.

    ``R(t) = R_P(theta_k(t)) R_{k-1}`` during stage k (eq. ti1 in plane P with
    ``s_p, s_tau`` the plane-P parts of ``R_{k-1}(q - c)``, h = 1), held between stages.
    """

    def __init__(
        self, q: np.ndarray, stages: Sequence[OrientationStage], center: np.ndarray | None = None
    ) -> None:
        self.q = np.asarray(q, dtype=float)
        self.stages = _check_stages(stages)
        self.center = self.q.mean(axis=0) if center is None else np.asarray(center, float)
        self.before: list[np.ndarray] = []  # R_{k-1}: rotation when stage k starts
        R = np.eye(3)
        for s in self.stages:
            self.before.append(R)
            R = plane_rotation(s.plane, s.angle) @ R
        self.final_rotation = R

    def stage_at(self, t: float) -> int:
        """Index of the stage whose rotation is running or most recently begun at t (-1: none)."""
        k = -1
        for i, s in enumerate(self.stages):
            if t >= s.start:
                k = i
        return k

    def rotation(self, t: float) -> np.ndarray:
        k = self.stage_at(t)
        if k < 0:
            return np.eye(3)
        s = self.stages[k]
        return plane_rotation(s.plane, float(s.theta(t)[0])) @ self.before[k]

    def __call__(self, t: float) -> tuple[np.ndarray, np.ndarray]:
        """World targets and their velocities, each ``(n, 3)``, at a scalar time t."""
        k = self.stage_at(t)
        if k < 0:
            return self.q.copy(), np.zeros_like(self.q)
        s = self.stages[k]
        theta, dtheta = (float(v) for v in s.theta(t))
        rel = (plane_rotation(s.plane, theta) @ self.before[k] @ (self.q - self.center).T).T
        z, _ = to_plane(rel, s.plane)
        vel = from_plane(1j * dtheta * z, np.zeros(len(z)), s.plane)
        return self.center + rel, vel

    def in_plane(self, plane: str, m: int):
        """Leader targets of eq. (vi23) in plane P: two callables ``t -> (target, velocity)``."""

        def split(t: float):
            x, v = self(t)
            (p, tau), (dp, dtau) = to_plane(x[:m], plane), to_plane(v[:m], plane)
            return (p, dp), (tau, dtau)

        return (lambda t: split(t)[0]), (lambda t: split(t)[1])


@dataclass
class StageResult:
    """What one stage did. Deviations are ``max_i |x_i - x_i*|`` over the followers.

    Attributes
    ----------
    index, stage, mode
    weights_from : str
        ``"q"`` (nominal) or ``"R_prev q"`` (rebuilt from the announced angles).
    switch_deviation : float
        Equilibrium of the new weights right at the switch (leaders on target at
        ``stage.start``) against the formation rotated so far.
    equilibrium_deviation : float
        Equilibrium of the stage's weights with the leaders on their targets at the end of
        the stage's interval, against the truly rotated formation.
    final_deviation : float
        Simulated followers at the end of the stage's interval (next stage's start, or the
        end of the run), against the truly rotated formation.
    leader_error : float
        Simulated leaders against their targets at that time.
    final_time : float
    final_positions, target_positions : ``(n, 3)``
    """

    index: int
    stage: OrientationStage
    mode: str
    weights_from: str
    switch_deviation: float
    equilibrium_deviation: float
    final_deviation: float
    leader_error: float
    final_time: float
    final_positions: np.ndarray = field(repr=False)
    target_positions: np.ndarray = field(repr=False)


@dataclass
class OrientationRun:
    """All stages of one run; ``failure`` names the first unusable stage (None if all ran)."""

    mode: str
    stages: list[OrientationStage]
    results: list[StageResult]
    failure: tuple[int, str] | None = None
    t: np.ndarray = field(default_factory=lambda: np.zeros(0), repr=False)
    positions: np.ndarray = field(default_factory=lambda: np.zeros((0, 0, 3)), repr=False)


def _stage_formation(
    q: np.ndarray,
    neighbors: NeighborMap,
    m: int,
    stage: OrientationStage,
    index: int,
    mode: str,
    R_prev: np.ndarray,
) -> Formation3D:
    source = q if mode == "nominal" else q @ R_prev.T
    what = "the nominal q" if mode == "nominal" else "the rotated nominal R_prev q"
    try:
        return Formation3D(source, neighbors, m, plane=stage.plane)
    except FormationError as exc:
        raise FormationError(
            f"stage {index} ({stage.name}, mode {mode!r}): no usable weights from {what} "
            f"in {PLANE_NAMES[stage.plane]}: {exc}"
        ) from None


def _follower_deviation(x: np.ndarray, target: np.ndarray, m: int) -> float:
    return float(np.max(np.linalg.norm(x[m:] - target[m:], axis=-1)))


def _run(
    q, neighbors, m, stages, mode, law, gain, dt, hold, center, x0, integrator, record
) -> OrientationRun:
    if mode not in MODES:
        raise FormationError(f"unknown mode {mode!r}; choose one of {', '.join(MODES)}")
    q = np.asarray(q, dtype=float)
    if q.ndim != 2 or q.shape[1] != 3 or not np.all(np.isfinite(q)):
        raise FormationError(f"q must be a finite (n, 3) array, got shape {q.shape}")
    if not (math.isfinite(dt) and dt > 0 and math.isfinite(hold) and hold >= 0):
        raise FormationError(f"need dt > 0 and hold >= 0, got dt={dt}, hold={hold}")
    targets = OrientationTargets(q, stages, center)
    stages = targets.stages
    x = q.copy() if x0 is None else np.array(x0, dtype=float)
    if x.shape != q.shape or not np.all(np.isfinite(x)):
        raise FormationError(f"x0 must be finite with shape {q.shape}")
    run = OrientationRun(mode, stages, [])
    ts, xs = [0.0], [x.copy()]
    t = 0.0
    if stages[0].start > 0:  # before the first stage: plane a, nominal weights, hold
        x, t = _advance(
            _stage_formation(
                q, neighbors, m, OrientationStage("a", 0.0, 1.0, 0.0), -1, "nominal", np.eye(3)
            ),
            x,
            t,
            stages[0].start,
            dt,
            law,
            gain,
            integrator,
            targets,
            ts,
            xs,
            record,
        )
    for k, s in enumerate(stages):
        R_prev = targets.before[k]
        try:
            F3 = _stage_formation(q, neighbors, m, s, k, mode, R_prev)
        except FormationError as exc:
            run.failure = (k, str(exc))
            break
        x_start, _ = targets(s.start)
        switch = _follower_deviation(_equilibrium(F3, x_start, m), x_start, m)
        t_end = stages[k + 1].start if k + 1 < len(stages) else s.end + hold
        x, t = _advance(F3, x, t, t_end, dt, law, gain, integrator, targets, ts, xs, record)
        x_star, _ = targets(t)
        run.results.append(
            StageResult(
                index=k,
                stage=s,
                mode=mode,
                weights_from="q" if mode == "nominal" else "R_prev q",
                switch_deviation=switch,
                equilibrium_deviation=_follower_deviation(_equilibrium(F3, x_star, m), x_star, m),
                final_deviation=_follower_deviation(x, x_star, m),
                leader_error=float(np.max(np.linalg.norm(x[:m] - x_star[:m], axis=-1))),
                final_time=t,
                final_positions=x.copy(),
                target_positions=x_star,
            )
        )
    if record:
        run.t, run.positions = np.array(ts), np.array(xs)
    return run


def _equilibrium(F3: Formation3D, x_star: np.ndarray, m: int) -> np.ndarray:
    """Leaders on their targets, followers where the stage's weights put them (eq. re1)."""
    return np.concatenate([x_star[:m], F3.follower_targets(x_star[:m])], axis=0)


def _advance(F3, x, t0, t1, dt, law, gain, integrator, targets, ts, xs, record):
    """Step both channels of plane ``F3.plane`` from t0 to t1 (step size <= dt)."""
    steps = max(1, int(math.ceil((t1 - t0) / dt - 1e-9)))
    h = (t1 - t0) / steps
    plane, m = F3.plane, F3.m
    cp = FollowerController(F3.xy, law, gain, integrator)
    cz = FollowerController(F3.z, law, gain, integrator)
    tgt_p, tgt_z = targets.in_plane(plane, m)
    p, tau = to_plane(x, plane)
    for s in range(steps):
        t = t0 + s * h
        p = step_channel(cp, p, t, h, tgt_p)
        tau = step_channel(cz, tau, t, h, tgt_z)
        if record:
            ts.append(t + h)
            xs.append(from_plane(p, tau, plane))
    return from_plane(p, tau, plane), t1


def run_orientation(
    q: np.ndarray,
    neighbors: NeighborMap,
    n_leaders: int,
    stages: Sequence[OrientationStage],
    *,
    mode: str = "nominal",
    law: str = "ff1",
    gain: float = 5.0,
    dt: float = 1e-2,
    hold: float = 2.0,
    center: np.ndarray | None = None,
    x0: np.ndarray | None = None,
    integrator: str = "exact",
    record: bool = False,
) -> OrientationRun:
    r"""Simulate a sequence of orientation stages with the paper's weight switching.

    Parameters
    ----------
    q : real ``(n, 3)``
        Nominal configuration, leaders first (Section "pitch").
    neighbors, n_leaders
        The graph, as for :class:`~cplx_marl.Formation3D`.
    stages : sequence of OrientationStage
        Sequential (each starts after the previous ends). Stage k's weights are active from
        its start until the next stage starts (the last one until ``end + hold``); before
        the first stage, plane a with the nominal weights.
    mode : {"nominal", "rebuild"}
        Weights from the nominal q (the paper, eq. oliu1) or rebuilt from ``R_prev q``.
    law, gain, integrator
        Follower law ("ff1": alpha_1, "ff3": alpha_2) and stepper of
        :class:`cplx_marl.simulate.FollowerController`, per channel (eq. vif23); leaders
        follow eq. (vi23) in the stage's plane.
    dt, hold
        Largest step and the settling time after the last stage.
    center, x0
        Rotation centre (default: centroid of q) and initial positions (default: q).
    record
        Keep the trajectory in :attr:`OrientationRun.positions`.

    Raises
    ------
    FormationError
        If a stage's plane is unusable (the message names the stage, the plane and the
        follower); :func:`switching_drift_table` reports it instead.
    """
    run = _run(
        q,
        neighbors,
        n_leaders,
        stages,
        mode,
        law,
        gain,
        float(dt),
        float(hold),
        center,
        x0,
        integrator,
        record,
    )
    if run.failure is not None:
        raise FormationError(run.failure[1])
    return run


def plane_usability(q: np.ndarray, neighbors: NeighborMap, n_leaders: int) -> dict[str, str | None]:
    """For each plane a, b, c: None if the projection of q is localizable, else why not."""
    out: dict[str, str | None] = {}
    for plane in PLANES:
        try:
            Formation3D(q, neighbors, n_leaders, plane=plane)
        except FormationError as exc:
            out[plane] = str(exc)
        else:
            out[plane] = None
    return out

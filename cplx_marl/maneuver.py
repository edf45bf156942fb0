r"""Time-varying target formations: translation, scaling, rotation and shape change.

A maneuver is a list of :class:`Segment` s. Each segment eases one maneuver parameter from
the value it had before the segment to a new value ``to`` over ``[start, end]`` with the
quintic :func:`smoothstep`, whose first and second derivatives vanish at both ends, so
targets, target velocities and target accelerations are continuous.

* 2-D, eq. (ti): ``p*(t) = 1_n beta(t) + h(t) e^{i theta(t)} s(t)`` with the shape parameter
  ``s = [s_L, s_F]`` kept in the null space of W_f (eq. vcon) by the shape lemma
  ``s_F = -W_ff^{-1} W_fl s_L`` (eq. sha). The leaders' targets are eq. (pro) and the
  followers' are ``p_F* = -X p_L*`` with ``X = W_ff^{-1} W_fl``.
* 3-D, eq. (ti1): ``p* = beta_p + h e^{i theta_p} s_p`` in the formation's complex plane and
  ``tau* = beta_tau + h s_tau`` along its height axis, followers by eq. (re1).

Every parameter is a telescoping sum ``v(t) = v_0 + sum_k (v_k - v_{k-1}) S(u_k(t))``; since
segments of one kind do not overlap, this equals the piecewise definition and vectorises
over time. Derivatives are analytic (tests compare them with finite differences).

Time arrays broadcast with the time axis first: ``t`` of shape ``T`` gives ``beta`` of shape
``T``, ``s_L`` of shape ``T + (m,)`` and 3-D targets of shape ``T + (n, 3)``. Vectors given
in 3-D (translations, shapes) are world ``[x, y, z]`` coordinates; they are split into the
formation's plane with :meth:`Formation3D.split`, so planes "b" and "c" work unchanged.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from .errors import FormationError
from .formation import Formation
from .formation3d import Formation3D

#: The maneuver parameters a segment can change.
SEGMENT_KINDS = ("translation", "scale", "rotation", "shape")

#: Relative tolerance for a full shape's follower part against -X s_L (eq. sha).
SHAPE_RTOL = 1e-9


def smoothstep(u: np.ndarray | float) -> tuple[np.ndarray, np.ndarray]:
    r"""Quintic easing ``S(u) = 10u^3 - 15u^4 + 6u^5`` and ``dS/du = 30u^2 (1 - u)^2``.

    ``u`` is clipped to ``[0, 1]``; outside that interval ``S`` is 0 or 1 and ``dS/du = 0``.
    ``S'`` and ``S''`` vanish at both ends, so a chain of segments is C^2.
    """
    u = np.asarray(u, dtype=float)
    c = np.clip(u, 0.0, 1.0)
    value = c**3 * (10.0 - 15.0 * c + 6.0 * c**2)
    deriv = np.where((u > 0.0) & (u < 1.0), 30.0 * c**2 * (1.0 - c) ** 2, 0.0)
    return value, deriv


def _real(x: object, what: str) -> float:
    if isinstance(x, bool) or not isinstance(x, int | float | np.integer | np.floating):
        if isinstance(x, complex | np.complexfloating) and x.imag == 0:
            x = x.real
        else:
            raise FormationError(f"{what} must be a real number, got {x!r}")
    v = float(x)
    if not math.isfinite(v):
        raise FormationError(f"{what} must be finite, got {v}")
    return v


@dataclass(frozen=True)
class Segment:
    r"""One maneuver segment: a parameter eases to ``to`` over ``[start, end]`` seconds.

    Parameters
    ----------
    kind : {"translation", "scale", "rotation", "shape"}
        The parameter of eq. (ti)/(ti1) that changes: beta, h, theta or s_L.
    start, end : float
        Time interval, ``0 <= start < end``. Outside it the segment holds its end values.
    to : object
        Target value. translation: complex beta (2-D) or world ``[x, y, z]`` (3-D, split
        into beta_p and beta_tau by the formation's plane); scale: h > 0; rotation: theta in
        radians (yaw in the formation's complex plane); shape: s_L, complex ``(m,)`` in 2-D or
        real ``(m, 3)`` in 3-D, or a full shape ``(n,)`` / ``(n, 3)`` whose follower part must
        satisfy eq. (sha). Values are stored as (nested) tuples so the segment is immutable.
    """

    kind: str
    start: float
    end: float
    to: object

    def __post_init__(self) -> None:
        if self.kind not in SEGMENT_KINDS:
            raise FormationError(
                f"unknown segment kind {self.kind!r}; use one of {', '.join(SEGMENT_KINDS)}"
            )
        start = _real(self.start, f"{self.kind} segment start")
        end = _real(self.end, f"{self.kind} segment end")
        if start < 0:
            raise FormationError(f"{self.kind} segment starts at t = {start} < 0")
        if not end > start:
            raise FormationError(
                f"{self.kind} segment must end after it starts, got start = {start}, end = {end}"
            )
        object.__setattr__(self, "start", start)
        object.__setattr__(self, "end", end)
        object.__setattr__(self, "to", self._normalise_to())

    def _normalise_to(self) -> object:
        what = f"{self.describe()}: `to`"
        to = self.to
        if self.kind in ("scale", "rotation"):
            v = _real(to, what)
            if self.kind == "scale" and not v > 0:
                raise FormationError(f"{what} must be a positive scale h > 0, got {v}")
            return v
        arr = np.asarray(to)
        if arr.dtype == object or arr.dtype.kind not in "biufc" or arr.dtype.kind == "b":
            raise FormationError(f"{what} must be numeric, got {to!r}")
        if not np.all(np.isfinite(arr)):
            raise FormationError(f"{what} has non-finite entries: {to!r}")
        if self.kind == "translation":
            if arr.ndim == 0:
                return complex(arr)
            if arr.shape == (3,) and not np.iscomplexobj(arr):
                return tuple(float(x) for x in arr)
            raise FormationError(
                f"{what} must be a complex number (2-D) or a real [x, y, z] (3-D), got shape "
                f"{arr.shape} of {arr.dtype}"
            )
        # shape
        if arr.ndim == 1 and arr.size > 0:
            return tuple(complex(x) for x in arr)
        if arr.ndim == 2 and arr.shape[1] == 3 and arr.shape[0] > 0 and not np.iscomplexobj(arr):
            return tuple(tuple(float(x) for x in row) for row in arr)
        raise FormationError(
            f"{what} must be complex (m,) or (n,) in 2-D, or real (m, 3) or (n, 3) in 3-D, "
            f"got shape {arr.shape} of {arr.dtype}"
        )

    @property
    def duration(self) -> float:
        return self.end - self.start

    def describe(self, index: int | None = None) -> str:
        """``"segment 2 (rotation, 2..6 s)"``, used in error messages."""
        head = "segment" if index is None else f"segment {index}"
        return f"{head} ({self.kind}, {self.start:g}..{self.end:g} s)"

    def ease(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``S(u)`` and ``dS/dt`` at times ``t`` for this segment's interval."""
        value, deriv = smoothstep((t - self.start) / self.duration)
        return value, deriv / self.duration


@dataclass(frozen=True, eq=False)
class ManeuverState:
    """Parameters of eq. (ti) and their time derivatives at the requested times.

    ``beta, dbeta`` complex of shape ``T``; ``h, dh, theta, dtheta`` real of shape ``T``;
    ``s_L, ds_L`` complex of shape ``T + (m,)``.
    """

    beta: np.ndarray
    dbeta: np.ndarray
    h: np.ndarray
    dh: np.ndarray
    theta: np.ndarray
    dtheta: np.ndarray
    s_L: np.ndarray
    ds_L: np.ndarray


@dataclass(frozen=True, eq=False)
class ManeuverState3D:
    """Parameters of eq. (ti1) in the formation's plane, and their time derivatives.

    ``beta_p`` complex and ``beta_tau`` real of shape ``T``; ``h, theta`` of shape ``T``;
    ``s_p_L`` complex and ``s_tau_L`` real of shape ``T + (m,)``; ``d*`` their derivatives.
    """

    beta_p: np.ndarray
    dbeta_p: np.ndarray
    beta_tau: np.ndarray
    dbeta_tau: np.ndarray
    h: np.ndarray
    dh: np.ndarray
    theta: np.ndarray
    dtheta: np.ndarray
    s_p_L: np.ndarray
    ds_p_L: np.ndarray
    s_tau_L: np.ndarray
    ds_tau_L: np.ndarray


def _times(t: np.ndarray | float) -> np.ndarray:
    t = np.asarray(t, dtype=float)
    if not np.all(np.isfinite(t)):
        raise FormationError("maneuver times must be finite")
    return t


class _Schedule:
    """Segments grouped by kind, validated against overlap; evaluates telescoping sums."""

    def __init__(self, segments: Sequence[Segment]) -> None:
        segs = list(segments)
        for i, seg in enumerate(segs):
            if not isinstance(seg, Segment):
                raise FormationError(f"segment {i} is not a Segment: {seg!r}")
        self.segments = tuple(segs)
        self.by_kind: dict[str, list[tuple[int, Segment]]] = {k: [] for k in SEGMENT_KINDS}
        for i, seg in enumerate(segs):
            self.by_kind[seg.kind].append((i, seg))
        for kind, items in self.by_kind.items():
            items.sort(key=lambda item: item[1].start)
            for (i, a), (j, b) in zip(items, items[1:], strict=False):
                # Touching segments are fine; overlapping ones would both claim the parameter.
                if b.start < a.end:
                    raise FormationError(
                        f"{a.describe(i)} and {b.describe(j)} overlap in time; segments of "
                        f"the same kind ({kind}) must not overlap"
                    )

    @property
    def end_time(self) -> float:
        return max((s.end for s in self.segments), default=0.0)

    def evaluate(
        self, kind: str, t: np.ndarray, v0: np.ndarray, targets: list[np.ndarray]
    ) -> tuple[np.ndarray, np.ndarray]:
        """``v(t)`` and ``dv/dt`` for one kind; ``targets`` are its segments' values in order.

        ``v0`` has the value shape ``V``; results have shape ``t.shape + V``.
        """
        v0 = np.asarray(v0)
        extra = (None,) * v0.ndim
        value = np.broadcast_to(v0, t.shape + v0.shape).copy()
        deriv = np.zeros(t.shape + v0.shape, dtype=value.dtype)
        prev = v0
        for (_, seg), to in zip(self.by_kind[kind], targets, strict=True):
            s, ds = seg.ease(t)
            delta = to - prev
            value = value + s[(..., *extra)] * delta
            deriv = deriv + ds[(..., *extra)] * delta
            prev = to
        return value, deriv


class Maneuver:
    r"""A 2-D time-varying target formation, eq. (ti), on a localizable nominal formation.

    Parameters
    ----------
    formation : Formation
        The nominal formation ``(G, r)``; its W_f defines the admissible shapes (eq. vcon).
    segments : sequence of Segment
        The maneuver; segments of the same kind must not overlap in time.
    beta0, h0, theta0 : complex, float, float
        Start values of translation, scale (> 0) and rotation (radians).
    s_L0 : complex array, shape ``(m,)`` or ``(n,)``, optional
        Start leader shape; default the nominal leaders ``r[:m]``, so that ``p*(0) = r``
        when the other start values are the identity.

    Raises
    ------
    FormationError
        Overlapping segments, a segment value of the wrong kind or length, a non-positive
        scale, or a full shape whose followers violate eq. (sha).

    Notes
    -----
    Invariants checked by the tests: ``W_f @ shape(t) = 0`` for every t (eq. vcon), the
    targets satisfy ``W_f p*(t) = 0``, and the analytic derivatives match finite differences.
    """

    def __init__(
        self,
        formation: Formation,
        segments: Sequence[Segment],
        *,
        beta0: complex = 0j,
        h0: float = 1.0,
        theta0: float = 0.0,
        s_L0: np.ndarray | None = None,
    ) -> None:
        if not isinstance(formation, Formation):
            raise FormationError(f"Maneuver needs a Formation, got {type(formation).__name__}")
        self.formation = formation
        self._schedule = _Schedule(segments)
        self.segments = self._schedule.segments
        self.beta0 = _complex(beta0, "beta0")
        self.h0 = _positive(h0, "h0")
        self.theta0 = _real(theta0, "theta0")
        self.s_L0 = _leader_shape_2d(
            formation, formation.r[: formation.m] if s_L0 is None else s_L0, "s_L0"
        )
        self._targets: dict[str, list[np.ndarray]] = {k: [] for k in SEGMENT_KINDS}
        for kind, items in self._schedule.by_kind.items():
            for i, seg in items:
                self._targets[kind].append(self._value(i, seg))

    def _value(self, i: int, seg: Segment) -> np.ndarray:
        if seg.kind == "translation":
            if not isinstance(seg.to, complex):
                raise FormationError(
                    f"{seg.describe(i)}: a 2-D translation must be a complex number, got {seg.to!r}"
                )
            return np.asarray(seg.to)
        if seg.kind == "shape":
            return _leader_shape_2d(self.formation, seg.to, seg.describe(i))
        return np.asarray(seg.to, dtype=float)

    @property
    def end_time(self) -> float:
        """Time at which the last segment ends (0 without segments)."""
        return self._schedule.end_time

    def parameters(self, t: np.ndarray | float) -> ManeuverState:
        """beta, h, theta, s_L of eq. (ti) and their time derivatives at times ``t``."""
        t = _times(t)
        ev = self._schedule.evaluate
        beta, dbeta = ev("translation", t, np.asarray(self.beta0), self._targets["translation"])
        h, dh = ev("scale", t, np.asarray(self.h0), self._targets["scale"])
        theta, dtheta = ev("rotation", t, np.asarray(self.theta0), self._targets["rotation"])
        s_L, ds_L = ev("shape", t, self.s_L0, self._targets["shape"])
        return ManeuverState(beta, dbeta, h, dh, theta, dtheta, s_L, ds_L)

    def leader_targets(self, t: np.ndarray | float) -> tuple[np.ndarray, np.ndarray]:
        r"""p_L*(t) of eq. (pro) and its analytic derivative, each of shape ``T + (m,)``.

        ``d/dt [beta + h e^{i theta} s_L] = dbeta + (dh + i h dtheta) e^{i theta} s_L
        + h e^{i theta} ds_L``.
        """
        st = self.parameters(t)
        return compose_targets(st.beta, st.dbeta, st.h, st.dh, st.theta, st.dtheta, st.s_L, st.ds_L)

    def targets(self, t: np.ndarray | float) -> tuple[np.ndarray, np.ndarray]:
        r"""p*(t) and dp*/dt for all agents, shape ``T + (n,)``; followers by eq. (pro)."""
        p_L, dp_L = self.leader_targets(t)
        F = self.formation
        return F.full_positions(p_L), F.full_positions(dp_L)

    def shape(self, t: np.ndarray | float) -> np.ndarray:
        r"""The full shape parameter ``s = [s_L, -X s_L]`` (eq. sha), with ``W_f s(t) = 0``."""
        return self.formation.full_positions(self.parameters(t).s_L)

    def max_leader_speed(self, dt: float = 1e-3) -> float:
        r"""delta of Assumption lle1: ``max_i |dp_i*(t)|`` over leaders, on a grid of step dt.

        The grid covers ``[0, end_time]`` and includes every segment boundary.
        """
        times = _grid(self.segments, self.end_time, dt)
        _, dp_L = self.leader_targets(times)
        return float(np.max(np.abs(dp_L)))


class Maneuver3D:
    r"""A 3-D time-varying target formation, eq. (ti1), in the formation's projection plane.

    Parameters
    ----------
    formation3d : Formation3D
        The nominal formation ``(G, [r, eps])``; W_f and M_f define the admissible shapes
        (eq. vcon1).
    segments : sequence of Segment
        translation ``to`` is a world ``[x, y, z]``, shape ``to`` a real ``(m, 3)`` or
        ``(n, 3)``; rotation is the angle theta_p in the formation's complex plane.
    beta0 : world ``[x, y, z]``; h0, theta0 as in :class:`Maneuver`
    s_L0 : real ``(m, 3)`` or ``(n, 3)``, optional
        Start leader shape; default the nominal leaders ``q[:m]``.
    """

    def __init__(
        self,
        formation3d: Formation3D,
        segments: Sequence[Segment],
        *,
        beta0: Sequence[float] | np.ndarray = (0.0, 0.0, 0.0),
        h0: float = 1.0,
        theta0: float = 0.0,
        s_L0: np.ndarray | None = None,
    ) -> None:
        if not isinstance(formation3d, Formation3D):
            raise FormationError(
                f"Maneuver3D needs a Formation3D, got {type(formation3d).__name__}"
            )
        self.formation = formation3d
        self._schedule = _Schedule(segments)
        self.segments = self._schedule.segments
        self.beta0 = _vector3(beta0, "beta0")
        self.h0 = _positive(h0, "h0")
        self.theta0 = _real(theta0, "theta0")
        m = formation3d.m
        self.s_L0 = _leader_shape_3d(
            formation3d, formation3d.q[:m] if s_L0 is None else s_L0, "s_L0"
        )
        # Plane-split start values and targets: index 0 complex channel, 1 height channel.
        self._start = {
            "translation": self._split_vec(self.beta0),
            "shape": formation3d.split(self.s_L0),
        }
        self._targets: dict[str, list] = {k: [] for k in SEGMENT_KINDS}
        for kind, items in self._schedule.by_kind.items():
            for i, seg in items:
                self._targets[kind].append(self._value(i, seg))

    def _split_vec(self, v: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        p, tau = self.formation.split(v[None, :])
        return p[0], tau[0]

    def _value(self, i: int, seg: Segment) -> object:
        if seg.kind == "translation":
            if not isinstance(seg.to, tuple):
                raise FormationError(
                    f"{seg.describe(i)}: a 3-D translation must be a real [x, y, z], got {seg.to!r}"
                )
            return self._split_vec(np.asarray(seg.to, dtype=float))
        if seg.kind == "shape":
            return self.formation.split(_leader_shape_3d(self.formation, seg.to, seg.describe(i)))
        return np.asarray(seg.to, dtype=float)

    @property
    def end_time(self) -> float:
        return self._schedule.end_time

    def parameters(self, t: np.ndarray | float) -> ManeuverState3D:
        """beta_p, beta_tau, h, theta_p, s^p_L, s^tau_L of eq. (ti1) and their derivatives."""
        t = _times(t)
        ev = self._schedule.evaluate
        tr, sh = self._targets["translation"], self._targets["shape"]
        b_p, db_p = ev("translation", t, self._start["translation"][0], [x[0] for x in tr])
        b_tau, db_tau = ev("translation", t, self._start["translation"][1], [x[1] for x in tr])
        h, dh = ev("scale", t, np.asarray(self.h0), self._targets["scale"])
        theta, dtheta = ev("rotation", t, np.asarray(self.theta0), self._targets["rotation"])
        s_p, ds_p = ev("shape", t, self._start["shape"][0], [x[0] for x in sh])
        s_tau, ds_tau = ev("shape", t, self._start["shape"][1], [x[1] for x in sh])
        return ManeuverState3D(
            b_p, db_p, b_tau, db_tau, h, dh, theta, dtheta, s_p, ds_p, s_tau, ds_tau
        )

    def leader_targets_split(self, t: np.ndarray | float):
        r"""((p_L*, dp_L*), (tau_L*, dtau_L*)) in plane coordinates, eq. (ti1), ``T + (m,)``.

        ``tau* = beta_tau + h s_tau`` so ``dtau* = dbeta_tau + dh s_tau + h ds_tau``.
        """
        st = self.parameters(t)
        planar = compose_targets(
            st.beta_p, st.dbeta_p, st.h, st.dh, st.theta, st.dtheta, st.s_p_L, st.ds_p_L
        )
        return planar, compose_heights(
            st.beta_tau, st.dbeta_tau, st.h, st.dh, st.s_tau_L, st.ds_tau_L
        )

    def targets_split(self, t: np.ndarray | float):
        r"""((p*, dp*), (tau*, dtau*)) for all agents, followers by eq. (re1), ``T + (n,)``."""
        (p_L, dp_L), (tau_L, dtau_L) = self.leader_targets_split(t)
        xy, z = self.formation.xy, self.formation.z
        return (
            (xy.full_positions(p_L), xy.full_positions(dp_L)),
            (z.full_positions(tau_L), z.full_positions(dtau_L)),
        )

    def leader_targets(self, t: np.ndarray | float) -> tuple[np.ndarray, np.ndarray]:
        """Leader targets and velocities in world coordinates, shape ``T + (m, 3)``."""
        (p, dp), (tau, dtau) = self.leader_targets_split(t)
        join = self.formation.join
        return join(p, tau), join(dp, dtau)

    def targets(self, t: np.ndarray | float) -> tuple[np.ndarray, np.ndarray]:
        """Targets and velocities of all agents in world coordinates, ``T + (n, 3)``."""
        (p, dp), (tau, dtau) = self.targets_split(t)
        join = self.formation.join
        return join(p, tau), join(dp, dtau)

    def shape(self, t: np.ndarray | float) -> np.ndarray:
        r"""Full shape ``[s_p, s_tau]`` joined to world ``(..., n, 3)``; W_f s_p = M_f s_tau = 0."""
        st = self.parameters(t)
        F = self.formation
        return F.join(F.xy.full_positions(st.s_p_L), F.z.full_positions(st.s_tau_L))

    def max_leader_speed(self, dt: float = 1e-3) -> float:
        r"""delta_mu of Assumption lle13: ``max_i max(|dp_i*|, |dtau_i*|)`` over a time grid.

        The planar and height speeds are bounded separately, as in the paper, not as a 3-D
        norm (the 3-D norm is at most sqrt(2) times this value).
        """
        times = _grid(self.segments, self.end_time, dt)
        (_, dp), (_, dtau) = self.leader_targets_split(times)
        return float(max(np.max(np.abs(dp)), np.max(np.abs(dtau))))


# ---------------------------------------------------------------------- helpers
def compose_targets(beta, dbeta, h, dh, theta, dtheta, s, ds):
    r"""Planar targets of eq. (ti), ``beta + h e^{i theta} s``, and their time derivative.

    ``d/dt = dbeta + (dh + i h dtheta) e^{i theta} s + h e^{i theta} ds``. Parameters have
    shape T (scalars allowed), shapes ``s, ds`` have shape ``T + (k,)``.
    """
    beta, dbeta, h, dh, theta, dtheta = (np.asarray(x) for x in (beta, dbeta, h, dh, theta, dtheta))
    rot = np.exp(1j * theta)[..., None]
    h_ = h[..., None]
    p = beta[..., None] + h_ * rot * s
    dp = dbeta[..., None] + (dh[..., None] + 1j * h_ * dtheta[..., None]) * rot * s + h_ * rot * ds
    return p, dp


def compose_heights(beta_tau, dbeta_tau, h, dh, s_tau, ds_tau):
    r"""Height targets of eq. (ti1), ``tau* = beta_tau + h s_tau``, and their time derivative."""
    beta_tau, dbeta_tau, h, dh = (np.asarray(x) for x in (beta_tau, dbeta_tau, h, dh))
    h_ = h[..., None]
    tau = beta_tau[..., None] + h_ * s_tau
    dtau = dbeta_tau[..., None] + dh[..., None] * s_tau + h_ * ds_tau
    return tau, dtau


def _grid(segments: Sequence[Segment], end: float, dt: float) -> np.ndarray:
    dt = _positive(dt, "dt")
    steps = max(int(math.ceil(end / dt)), 1)
    edges = [x for s in segments for x in (s.start, s.end)]
    return np.unique(np.concatenate([np.linspace(0.0, end, steps + 1), edges]))


def _positive(x: object, what: str) -> float:
    v = _real(x, what)
    if not v > 0:
        raise FormationError(f"{what} must be positive, got {v}")
    return v


def _complex(x: object, what: str) -> complex:
    if isinstance(x, bool) or not isinstance(x, int | float | complex | np.number):
        raise FormationError(f"{what} must be a complex number, got {x!r}")
    z = complex(x)
    if not (math.isfinite(z.real) and math.isfinite(z.imag)):
        raise FormationError(f"{what} must be finite, got {z}")
    return z


def _vector3(x: object, what: str) -> np.ndarray:
    v = np.asarray(x)
    if v.shape != (3,) or v.dtype.kind not in "iuf":
        raise FormationError(f"{what} must be a real [x, y, z], got {x!r}")
    v = v.astype(float)
    if not np.all(np.isfinite(v)):
        raise FormationError(f"{what} must be finite, got {x!r}")
    return v


def _check_followers(
    name: str, given: np.ndarray, implied: np.ndarray, scale: float, m: int, channel: str = ""
) -> None:
    """Raise if a full shape's follower part differs from -X s_L (eq. sha).

    The tolerance is relative to the shape's size (``scale`` = max |s|), so a tiny shape is
    checked as strictly as a large one; the floor only keeps an all-zero shape admissible.
    """
    diff = np.abs(given - implied)
    tol = SHAPE_RTOL * max(scale, np.finfo(float).tiny)
    bad = np.flatnonzero(diff > tol)
    if bad.size:
        where = ", ".join(
            f"follower {m + g} by {diff[g]:.3g} (given {given[g]:.6g}, implied {implied[g]:.6g})"
            for g in bad
        )
        raise FormationError(
            f"{name}: the full shape is not admissible{channel}: its followers must be "
            f"s_F = -W_ff^{{-1}} W_fl s_L (eq. sha); {where}. Give the leaders' shape only, "
            "or use shape.leader_shape_for to find leaders for a desired follower shape"
        )


def _leader_shape_2d(F: Formation, value: object, name: str) -> np.ndarray:
    """s_L from a leader shape ``(m,)`` or a full shape ``(n,)`` checked against eq. (sha)."""
    s = np.asarray(value)
    if s.ndim != 1 or s.size not in (F.m, F.n) or s.dtype.kind not in "iufc":
        raise FormationError(
            f"{name}: a 2-D shape must be complex with {F.m} (leaders) or {F.n} (all agents) "
            f"entries, got shape {s.shape}"
        )
    s = s.astype(complex)
    if not np.all(np.isfinite(s)):
        raise FormationError(f"{name}: the shape has non-finite entries")
    s_L = s[: F.m].copy()
    if s.size == F.n:
        _check_followers(name, s[F.m :], F.follower_targets(s_L), float(np.max(np.abs(s))), F.m)
    return s_L


def _leader_shape_3d(F: Formation3D, value: object, name: str) -> np.ndarray:
    """World s_L ``(m, 3)`` from ``(m, 3)`` or ``(n, 3)``, the latter checked by eq. (vcon1)."""
    s = np.asarray(value)
    if s.ndim != 2 or s.shape[1] != 3 or s.shape[0] not in (F.m, F.n) or s.dtype.kind not in "iuf":
        raise FormationError(
            f"{name}: a 3-D shape must be real with shape ({F.m}, 3) (leaders) or ({F.n}, 3) "
            f"(all agents), got shape {s.shape}"
        )
    s = s.astype(float)
    if not np.all(np.isfinite(s)):
        raise FormationError(f"{name}: the shape has non-finite entries")
    if s.shape[0] == F.n:
        p, tau = F.split(s)
        scale = float(np.max(np.abs(s)))
        _check_followers(
            name, p[F.m :], F.xy.follower_targets(p[: F.m]), scale, F.m, " in the complex plane"
        )
        _check_followers(
            name,
            tau[F.m :],
            F.z.follower_targets(tau[: F.m]),
            scale,
            F.m,
            " along the height axis (M_f)",
        )
    return s[: F.m].copy()

r"""``cplx-marl compare-laws``: the complex Laplacian beside the real-Laplacian baselines.

Measures the paper's comparative claims (Introduction and Section "dis") on several nominal
formations, each method on its own minimal graph (:mod:`cplx_marl.affine.graphs`):

1. edges (sensing links) and messages per step;
2. tracking error, settling time and transient over a paper-like maneuver: translation
   0-6 s, rotation by 60 degrees 2-6 s, scaling to 0.5 4-5 s (eq. ti with s = r: a
   similarity, hence affine, so every method can track it); the leaders run eq. (vi2);
3. static-leader transients (non-normal growth, slowest decay at equal bandwidth);
4. the shapes reachable by moving the leaders only (collinear leaders; a shear);
5. which configurations each method rejects, with the error messages;
6. sensitivity to Gaussian noise on the followers' relative-position measurements.

Laws and gains (same for every formation): the velocity-feed-forward laws (complex ff1,
barycentric feed-forward, Zhao's law with neighbour velocities) all use k = alpha_1 = 2, so
their follower error decays as exp(-2 t) exactly. The relative-position laws are
normalised to the same bandwidth B (their fastest linear mode is B): barycentric
``k = B / rho(I - A_ff)``, stress ``k = B / lambda_max(Omega_ff)``, complex ff3 on weights
scaled so that ``lambda_max(D_ff) = B``, with ``alpha_2 = 1.2 |X|_inf (delta + sqrt 2)``
(``|X|_inf`` the largest row sum of ``|W_ff^{-1} W_fl|`` per channel, delta the largest
leader target speed): enough for sliding whatever the tanh leader transient does.

This module is the study (cases, methods, simulation, metrics); the report, its plots and
the ``cplx-marl compare-laws --out DIR [--quick]`` command (which writes ``DIR/report.md``
and PNG plots) are :mod:`.compare_laws_report`.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field

import numpy as np

from cplx_marl import dynamics as dyn
from cplx_marl.affine import (
    AffineFollowerController,
    BarycentricFormation,
    StressFormation,
    barycentric_graph,
    complex_graph,
    stress_graph,
)
from cplx_marl.affine.laws import BANDWIDTH, K_FF, config_scale
from cplx_marl.errors import FormationError
from cplx_marl.formation import AxisFormation, Formation
from cplx_marl.maneuver import Maneuver, Segment, smoothstep
from cplx_marl.paper import PAPER_EPS, PAPER_GRAPH, PAPER_R

#: Settling tolerance, relative to the formation size R.
SETTLE_TOL = 0.02


# ============================================================================ formations
@dataclass
class Case:
    """A nominal formation: real ``(n, d)`` positions, leaders first."""

    name: str
    nominal: np.ndarray
    n_leaders: int
    note: str
    complex_neighbors: dict | None = None
    prune_budget: int = 200
    noise: bool = False

    @property
    def n(self) -> int:
        return int(self.nominal.shape[0])

    @property
    def d(self) -> int:
        return int(self.nominal.shape[1])


def _random_2d(n: int, seed: int) -> np.ndarray:
    rng = np.random.default_rng(seed)
    R = math.sqrt(n)
    rho = R * np.sqrt(rng.uniform(size=n))
    ang = rng.uniform(0, 2 * np.pi, size=n)
    q = np.column_stack([rho * np.cos(ang), rho * np.sin(ang)])
    q[:3] = R * np.array([[0.0, 1.05], [-0.95, -0.55], [0.95, -0.55]])
    return q


def _random_3d(n: int, seed: int) -> np.ndarray:
    rng = np.random.default_rng(seed)
    R = n ** (1 / 3) * 1.5
    q = rng.uniform(-R, R, size=(n, 3))
    q[:4] = R * np.array([[1.1, 0, -0.4], [-0.6, 1.0, -0.4], [-0.6, -1.0, -0.4], [0, 0, 1.1]])
    return q


def cases(quick: bool) -> list[Case]:
    """The formations of the study (``quick`` drops the large ones)."""
    paper = np.column_stack([PAPER_R.real, PAPER_R.imag])
    chevron = np.array(
        [
            [0, 0],
            [-1, 2],
            [-1, -2],
            [-1.5, 0.6],
            [-1.5, -0.6],
            [-2.5, 2.8],
            [-2.5, -2.8],
            [-0.2, 3.6],
            [-0.2, -3.6],
        ],
        float,
    )
    gx, gy = np.meshgrid(np.arange(4.0), np.arange(3.0))
    grid = np.column_stack([gx.ravel(), gy.ravel()])
    lead = [0, 3, 8]
    grid = np.vstack([grid[lead], np.delete(grid, lead, axis=0)])
    convoy = np.column_stack([np.array([0, 1.0, 2.5, 3.5, 5.0, 6.0]), np.zeros(6)])
    coll = np.array(
        [[0, 0], [2, 0], [4, 0], [1, 1.5], [3, 1.5], [2, 3], [1, -1.5], [3, -1.5]], float
    )
    out = [
        Case(
            "paper-2d",
            paper,
            3,
            "the paper's r (eq. sj1) and graph (docs/paper-notes.md)",
            complex_neighbors=dict(PAPER_GRAPH),
            noise=True,
        ),
        Case("chevron-2d", chevron, 3, "non-convex (chevron) shape"),
        Case("grid-2d", grid, 3, "non-generic: 3x4 lattice, many collinear triples"),
        Case("convoy-2d", convoy, 2, "non-generic: all agents collinear"),
        Case("collinear-leaders-2d", coll, 3, "leaders on a line, followers off it"),
        Case(
            "random-20-2d",
            _random_2d(20, 3),
            3,
            "20 random agents",
            prune_budget=0 if quick else 200,
            noise=not quick,
        ),
        Case(
            "paper-3d",
            np.column_stack([paper, PAPER_EPS]),
            3,
            "the paper's [r, eps] (3 leaders)",
            complex_neighbors=dict(PAPER_GRAPH),
        ),
        Case(
            "random-12-3d",
            _random_3d(12, 5),
            4,
            "12 random agents, 4 leaders",
            prune_budget=0 if quick else 100,
        ),
    ]
    if not quick:
        out.insert(
            6, Case("random-100-2d", _random_2d(100, 4), 3, "100 random agents", prune_budget=0)
        )
    return out


# ============================================================================ maneuver
@dataclass(frozen=True)
class AffineManeuver:
    r"""``p*(t) = beta(t) + h(t) R(theta(t)) r`` (eq. ti with s = r), rotation about z.

    Translation to ``beta_end`` over 0-6 s, rotation to 60 degrees over 2-6 s, scale to 0.5
    over 4-5 s, each eased by :func:`cplx_marl.maneuver.smoothstep`.
    """

    r: np.ndarray
    beta_end: np.ndarray
    theta_end: float = math.pi / 3
    h_end: float = 0.5

    def __call__(self, t: float) -> tuple[np.ndarray, np.ndarray]:
        sb, dsb = smoothstep(t / 6.0)
        st, dst = smoothstep((t - 2.0) / 4.0)
        sh, dsh = smoothstep(t - 4.0)
        beta, dbeta = self.beta_end * sb, self.beta_end * dsb / 6.0
        th, dth = self.theta_end * st, self.theta_end * dst / 4.0
        h, dh = 1.0 + (self.h_end - 1.0) * sh, (self.h_end - 1.0) * dsh
        c, s = math.cos(th), math.sin(th)
        d = self.r.shape[1]
        Rm = np.eye(d)
        Rm[:2, :2] = [[c, -s], [s, c]]
        dR = np.zeros((d, d))
        dR[:2, :2] = [[-s, -c], [c, -s]]
        p = beta + h * self.r @ Rm.T
        v = dbeta + dh * self.r @ Rm.T + h * dth * self.r @ dR.T
        return p, v

    def complex_maneuver(self, F: Formation) -> Maneuver:
        """The same maneuver as a :class:`cplx_marl.Maneuver` (2-D only)."""
        b = complex(self.beta_end[0], self.beta_end[1])
        return Maneuver(
            F,
            [
                Segment("translation", 0.0, 6.0, b),
                Segment("rotation", 2.0, 6.0, self.theta_end),
                Segment("scale", 4.0, 5.0, self.h_end),
            ],
        )


def maneuver_for(case: Case) -> AffineManeuver:
    R = config_scale(case.nominal)
    beta = np.zeros(case.d)
    beta[0] = 4.0 * R
    if case.d == 3:
        beta[2] = R
    return AffineManeuver(case.nominal, beta)


# ============================================================================ methods
class Method:
    """One follower law on one formation, on real ``(n, d)`` positions."""

    family = ""
    law = ""
    n: int
    m: int
    d: int

    @property
    def name(self) -> str:
        return f"{self.family} {self.law}"

    def leader_targets(self, man: AffineManeuver, t: float) -> np.ndarray:
        return man(t)[0][: self.m]

    def step_followers(
        self, p: np.ndarray, p_L_next: np.ndarray, dt: float, sigma: float, rng: np.random.Generator
    ) -> np.ndarray:
        raise NotImplementedError

    def follower_targets(self, p_L: np.ndarray) -> np.ndarray:
        raise NotImplementedError


class AffineMethod(Method):
    def __init__(self, F: BarycentricFormation | StressFormation, law: str) -> None:
        self.F = F
        self.family = "barycentric" if isinstance(F, BarycentricFormation) else "stress"
        self.law = "feedforward" if law == "feedforward" else "relative"
        self.n, self.m, self.d = F.n, F.m, F.d
        if law == "feedforward":
            k = K_FF
        else:
            k = BANDWIDTH / float(np.max(np.abs(F.L_ff_eigenvalues)))
        self.ctrl = AffineFollowerController(F, self.law, k, "exact")

    def step_followers(self, p, p_L_next, dt, sigma, rng):
        eta = None
        if sigma > 0:
            eta = sigma * self.F.row_norms[:, None] * rng.normal(size=(self.F.n_f, self.d))
        return self.ctrl.step(p, p_L_next, dt, eta)

    def follower_targets(self, p_L):
        return self.F.follower_targets(p_L)


class ComplexMethod(Method):
    """ff1 or ff3 on the complex plane (and the height axis in 3-D)."""

    family = "complex"

    def __init__(
        self, nominal: np.ndarray, neighbors: dict, m: int, law: str, man: AffineManeuver
    ) -> None:
        self.law = law
        self.n, self.d = nominal.shape
        self.m = m
        z = nominal[:, 0] + 1j * nominal[:, 1]
        base = [Formation(z, neighbors, m)]
        if self.d == 3:
            base.append(AxisFormation(nominal[:, 2], neighbors, m, label="height part"))
        self.base = base
        if law == "ff3":
            chans = []
            for F in base:
                lam = float(np.linalg.eigvalsh(F.D_ff)[-1])
                s = math.sqrt(BANDWIDTH / lam)
                cls = Formation if F is base[0] else AxisFormation
                chans.append(cls(F.r * s, neighbors, m))
            self.chans = chans
            # alpha_2 per channel: 1.2 |X|_inf (delta + sqrt 2), delta = max leader target speed
            ts = np.linspace(0, 10, 401)
            delta = max(float(np.max(np.linalg.norm(man(t)[1][:m], axis=-1))) for t in ts)
            self.alpha_2 = [
                1.2 * float(np.max(np.sum(np.abs(F.follower_map), axis=1))) * (delta + math.sqrt(2))
                for F in chans
            ]
        else:
            self.chans = base
        self._maneuver = man.complex_maneuver(base[0]) if self.d == 2 else None

    def leader_targets(self, man, t):
        if self._maneuver is None:
            return man(t)[0][: self.m]
        z = self._maneuver.leader_targets(t)[0]
        return np.column_stack([z.real, z.imag])

    def _split(self, p: np.ndarray) -> list[np.ndarray]:
        out = [p[..., 0] + 1j * p[..., 1]]
        if self.d == 3:
            out.append(p[..., 2])
        return out

    def _join(self, parts: list[np.ndarray]) -> np.ndarray:
        cols = [parts[0].real, parts[0].imag] + ([parts[1]] if self.d == 3 else [])
        return np.stack(cols, axis=-1)

    def step_followers(self, p, p_L_next, dt, sigma, rng):
        parts, nexts = self._split(p), self._split(p_L_next)
        out = []
        for c, (F, x, xL) in enumerate(zip(self.chans, parts, nexts, strict=True)):
            eta = None
            if sigma > 0:
                norms = np.sqrt(np.sum(np.abs(F.weights) ** 2, axis=1))
                xi = rng.normal(size=F.n_f)
                if np.iscomplexobj(F.W_ff):
                    xi = xi + 1j * rng.normal(size=F.n_f)
                eta = sigma * norms * xi
            if self.law == "ff1":
                a = math.exp(-K_FF * dt)
                eps = F.residual(x)
                eps_next = a * eps if eta is None else a * eps + (a - 1.0) * eta
                out.append(F.solve_ff(eps_next - F.leader_term(xL)))
            else:
                shift = 0 if eta is None else F.solve_ff(eta)
                xs = x.copy()
                xs[self.m :] = x[self.m :] + shift
                out.append(dyn.ff3_implicit_step(F, xs, xL, self.alpha_2[c], dt) - shift)
        return self._join(out)

    def follower_targets(self, p_L):
        return self._join(
            [F.follower_targets(x) for F, x in zip(self.base, self._split(p_L), strict=True)]
        )


# ============================================================================ building
@dataclass
class Built:
    case: Case
    complex_nb: dict | None = None
    bary: BarycentricFormation | None = None
    stress: StressFormation | None = None
    errors: dict = field(default_factory=dict)
    build_time: dict = field(default_factory=dict)


def _short(msg: str, limit: int = 260) -> str:
    msg = " ".join(str(msg).split())
    return msg if len(msg) <= limit else msg[: limit - 3] + "..."


def build(case: Case) -> Built:
    """Each method's minimal graph and formation; rejections are recorded, not raised."""
    b = Built(case)
    q, m = case.nominal, case.n_leaders
    t0 = time.perf_counter()
    try:
        nb = case.complex_neighbors or complex_graph(q, m)
        z = q[:, 0] + 1j * q[:, 1]
        Formation(z, nb, m)
        if case.d == 3:
            AxisFormation(q[:, 2], nb, m, label="height part")
        b.complex_nb = nb
    except FormationError as exc:
        b.errors["complex"] = _short(exc)
    b.build_time["complex"] = time.perf_counter() - t0
    t0 = time.perf_counter()
    try:
        b.bary = BarycentricFormation(q, barycentric_graph(q, m), m)
    except FormationError as exc:
        b.errors["barycentric"] = _short(exc)
    b.build_time["barycentric"] = time.perf_counter() - t0
    t0 = time.perf_counter()
    try:
        b.stress = StressFormation(q, stress_graph(q, m, prune_budget=case.prune_budget), m)
    except FormationError as exc:
        b.errors["stress"] = _short(exc)
    b.build_time["stress"] = time.perf_counter() - t0
    return b


def methods(b: Built, man: AffineManeuver) -> list[Method]:
    out: list[Method] = []
    if b.complex_nb is not None:
        for law in ("ff1", "ff3"):
            out.append(ComplexMethod(b.case.nominal, b.complex_nb, b.case.n_leaders, law, man))
    for F in (b.bary, b.stress):
        if F is not None:
            for law in ("feedforward", "relative"):
                out.append(AffineMethod(F, law))
    return out


# ============================================================================ simulation
def simulate(
    meth: Method,
    man: AffineManeuver,
    p0: np.ndarray,
    dt: float,
    T: float,
    *,
    sigma: float = 0.0,
    seed: int = 0,
    static: bool = False,
) -> np.ndarray:
    """Leaders under eq. (vi2) (exact tanh flow), followers by ``meth``; ``(steps+1, n, d)``.

    ``static``: leaders hold the nominal leaders (no maneuver).
    """
    rng = np.random.default_rng(seed)
    steps = int(round(T / dt))
    out = np.empty((steps + 1, *p0.shape))
    p = p0.copy()
    out[0] = p
    m = meth.m
    for s in range(steps):
        t = s * dt
        if static:
            p_L_next = p[:m]
        else:
            p_L_next = dyn.leader_exact_step(
                p[:m], meth.leader_targets(man, t), meth.leader_targets(man, t + dt), dt
            )
        p_F = meth.step_followers(p, p_L_next, dt, sigma, rng)
        p = np.concatenate([p_L_next, p_F], axis=0)
        out[s + 1] = p
    return out


def tracking_metrics(
    meth: Method, man: AffineManeuver, traj: np.ndarray, dt: float, R: float
) -> dict:
    t = np.arange(traj.shape[0]) * dt
    tgt = np.stack([man(tt)[0] for tt in t])
    err = np.linalg.norm(traj[:, meth.m :] - tgt[:, meth.m :], axis=-1)
    emax = err.max(axis=1)
    win = (t >= 2.0) & (t <= 6.0)
    tol = SETTLE_TOL * R
    above = np.flatnonzero(emax > tol)
    settle = (
        0.0
        if above.size == 0
        else (math.inf if above[-1] == t.size - 1 else float(t[above[-1] + 1]))
    )
    return {
        "rms": float(np.sqrt(np.mean(err**2))) / R,
        "max_2_6": float(emax[win].max()) / R,
        "settle": settle,
        "final": float(emax[-1]) / R,
    }


def static_metrics(meth: Method, traj: np.ndarray, dt: float) -> dict:
    """Static leaders: peak ``|p_F - p_F*| / |p_F(0) - p_F*|`` and time to 1 %."""
    tgt = meth.follower_targets(traj[0, : meth.m])
    e = np.linalg.norm((traj[:, meth.m :] - tgt).reshape(traj.shape[0], -1), axis=1)
    ratio = e / e[0]
    below = np.flatnonzero(ratio > 1e-2)
    t1 = (
        math.inf
        if below.size and below[-1] == ratio.size - 1
        else (float((below[-1] + 1) * dt) if below.size else 0.0)
    )
    return {"peak": float(ratio.max()), "t1pct": t1}


# ============================================================================ counts
def counts(b: Built) -> dict:
    """Sensing links (directed) and messages per step of each law."""
    c = b.case
    n_f = c.n - c.n_leaders
    out: dict = {}
    if b.complex_nb is not None:
        ff_reads = sum(1 for js in b.complex_nb.values() for j in js if j >= c.n_leaders)
        out["complex"] = {"links": 2 * n_f, "ff1": 2 * n_f, "ff3": ff_reads}
    if b.bary is not None:
        out["barycentric"] = {
            "links": (c.d + 1) * n_f,
            "feedforward": (c.d + 1) * n_f,
            "relative": 0,
        }
    if b.stress is not None:
        S = b.stress
        deg = S.degrees()
        links = int(deg[c.n_leaders :].sum())
        ll = int(np.sum((S.edges[:, 0] < c.n_leaders) & (S.edges[:, 1] < c.n_leaders)))
        out["stress"] = {
            "links": links,
            "feedforward": links,
            "relative": 0,
            "edges": int(S.edges.shape[0]),
            "leader_edges": ll,
            "stress_dim": S.stress_dimension,
        }
    return out


# ============================================================================ shapes
def shape_study() -> dict:
    """Reachable shapes on the paper's nominal formation (all three methods accept it)."""
    r2 = np.column_stack([PAPER_R.real, PAPER_R.imag])
    F = Formation(PAPER_R, PAPER_GRAPH, 3)
    B = BarycentricFormation(r2, barycentric_graph(r2, 3), 3)
    S = StressFormation(r2, stress_graph(r2, 3), 3)
    out: dict = {}
    # (a) leaders moved onto a line (the x axis): distance of followers from that line
    s_L = np.array([[0.0, 0.0], [3.0, 0.0], [6.0, 0.0]])
    zc = F.follower_targets(s_L[:, 0] + 0j)
    out["collinear"] = {
        "complex": float(np.max(np.abs(zc.imag))),
        "barycentric": float(np.max(np.abs(B.follower_targets(s_L)[:, 1]))),
        "stress": float(np.max(np.abs(S.follower_targets(s_L)[:, 1]))),
        "complex_followers": np.column_stack([zc.real, zc.imag]),
        "barycentric_followers": B.follower_targets(s_L),
        "stress_followers": S.follower_targets(s_L),
        "leaders": s_L,
    }
    # (b) a shear / non-uniform scaling x -> A x: followers vs the sheared nominal
    A = np.array([[1.0, 0.8], [0.0, 0.5]])
    target = r2 @ A.T
    zs = F.follower_targets(target[:3, 0] + 1j * target[:3, 1])
    R = config_scale(r2)
    out["shear"] = {
        "complex": float(np.max(np.abs(zs - (target[3:, 0] + 1j * target[3:, 1])))) / R,
        "barycentric": float(
            np.max(np.linalg.norm(B.follower_targets(target[:3]) - target[3:], axis=1))
        )
        / R,
        "stress": float(np.max(np.linalg.norm(S.follower_targets(target[:3]) - target[3:], axis=1)))
        / R,
    }
    # (c) dimension of the follower configurations reachable by moving the leaders
    rank_c = int(np.linalg.matrix_rank(F.follower_map))
    out["dims"] = {
        "complex": 2 * rank_c,
        "barycentric": 2 * int(np.linalg.matrix_rank(B.follower_map)),
        "stress": 2 * int(np.linalg.matrix_rank(S.follower_map)),
        "xi_complex": F.xi,
        "xi_barycentric": B.xi,
        "xi_stress": S.xi,
    }
    return out


# ============================================================================ noise
def noise_study(
    b: Built, man: AffineManeuver, sigmas: list[float], dt: float, T: float
) -> dict[str, list[float]]:
    """RMS follower error / R over the second half, static leaders, per noise std / R."""
    R = config_scale(b.case.nominal)
    out: dict[str, list[float]] = {}
    for meth in methods(b, man):
        vals = []
        for k, sig in enumerate(sigmas):
            traj = simulate(
                meth, man, b.case.nominal.copy(), dt, T, sigma=sig * R, seed=k, static=True
            )
            tgt = meth.follower_targets(b.case.nominal[: meth.m])
            half = traj[traj.shape[0] // 2 :, meth.m :] - tgt
            vals.append(float(np.sqrt(np.mean(np.sum(half**2, axis=-1)))) / R)
        out[meth.name] = vals
    return out

"""Control laws and steppers: closed-loop facts of Theorems 3ll and 2df (docs/paper-notes.md)."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st
from scipy.integrate import solve_ivp

from cplx_marl import FollowerController, Formation, FormationError
from cplx_marl import dynamics as dyn
from cplx_marl.simulate import step_channel


def rotating_targets(r_L: np.ndarray, w: float = 0.5, v: complex = 2.0):
    """Leaders' targets rotating, growing and translating: p*(t) and its derivative."""

    def targets(t: float):
        g = np.exp(1j * w * t) * (1 + 0.1 * t)
        dg = np.exp(1j * w * t) * (1j * w * (1 + 0.1 * t) + 0.1)
        return g * r_L + v * t, dg * r_L + v

    return targets


def run(F, law, gain, integrator, p0, targets, dt, steps):
    ctrl = FollowerController(F, law, gain, integrator)
    p, t, errs = p0.copy(), 0.0, []
    for _ in range(steps):
        p = step_channel(ctrl, p, t, dt, targets)
        t += dt
        errs.append(np.abs(F.follower_error(p)).max())
    return p, np.array(errs)


@pytest.fixture
def start(paper_2d: Formation, paper_r: np.ndarray) -> np.ndarray:
    rng = np.random.default_rng(0)
    return paper_r + rng.normal(size=6) + 1j * rng.normal(size=6)


def test_ff1_error_is_exponential(paper_2d: Formation, paper_r, start) -> None:
    """Theorem 3ll: e_F(t) = exp(-alpha_1 t) e_F(0) exactly, whatever the leaders do."""
    F, alpha_1, dt = paper_2d, 1.5, 0.01
    e0 = F.follower_error(start)
    targets = rotating_targets(paper_r[:3])
    ctrl = FollowerController(F, "ff1", alpha_1, "exact")
    p, t = start.copy(), 0.0
    for _ in range(200):
        p = step_channel(ctrl, p, t, dt, targets)
        t += dt
        np.testing.assert_allclose(
            F.follower_error(p), np.exp(-alpha_1 * t) * e0, rtol=1e-9, atol=1e-12
        )


def test_ff1_rk4_is_fourth_order(paper_2d: Formation, paper_r, start) -> None:
    targets = rotating_targets(paper_r[:3])
    exact, _ = run(paper_2d, "ff1", 2.0, "exact", start, targets, 0.001, 1000)
    errs = [
        np.abs(run(paper_2d, "ff1", 2.0, "rk4", start, targets, dt, int(1 / dt))[0] - exact).max()
        for dt in (0.1, 0.05)
    ]
    assert 12 < errs[0] / errs[1] < 20  # 2^4 = 16


def tanh_flow(e0: float, T: float) -> float:
    """Reference solution of de/dt = -tanh(e) (Lemma 2l) by DOP853 at rtol 1e-13."""
    sol = solve_ivp(
        lambda _t, e: -np.tanh(e), (0.0, T), [e0], method="DOP853", rtol=1e-13, atol=1e-15
    )
    return float(sol.y[0, -1])


# (e(0), dt): ordinary, |e| > 20 with dt > |e| - 18 (the result drops below 18), negative,
# tiny, and |e| > 20 staying large.
FLOW_CASES = [
    (3.0, 0.01),
    (25.0, 24.0),
    (30.0, 35.0),
    (21.0, 5.0),
    (-22.0, 4.0),
    (-40.0, 38.0),
    (100.0, 90.0),
    (20.5, 2.0),
    (1e-3, 1.0),
    (-1e-9, 0.3),
    (0.0, 1.0),
]


@pytest.mark.parametrize(("e0", "dt"), FLOW_CASES)
def test_asinh_step_is_the_flow(e0: float, dt: float) -> None:
    """sinh(e(t)) = sinh(e(0)) exp(-t) per component vs DOP853 (docs/paper-notes.md#exact-flows)."""
    got = dyn._asinh_step(np.array([e0]), dt)[0]
    assert got == pytest.approx(tanh_flow(e0, dt), rel=1e-11, abs=1e-14)


def test_leader_exact_step_is_the_flow() -> None:
    """One exact step per complex leader equals the flow of each real component of its error."""
    e0 = np.array([3.0 - 0.5j, 25.0 - 30.0j, -22.0 + 1e-3j, 1e-3 + 40j])
    target = np.zeros(e0.size, dtype=complex)
    for dt in (0.01, 4.0, 24.0, 35.0):
        p = dyn.leader_exact_step(e0, target, target, dt)
        want = [tanh_flow(x.real, dt) + 1j * tanh_flow(x.imag, dt) for x in e0]
        np.testing.assert_allclose(p.real, np.real(want), rtol=1e-11, atol=1e-14)
        np.testing.assert_allclose(p.imag, np.imag(want), rtol=1e-11, atol=1e-14)
    # real channel (heights): the same flow
    h = dyn.leader_exact_step(np.array([25.0, -3.0]), np.zeros(2), np.zeros(2), 24.0)
    want_h = [tanh_flow(25.0, 24.0), tanh_flow(-3.0, 24.0)]
    np.testing.assert_allclose(h, want_h, rtol=1e-11, atol=1e-14)


def test_leader_tracks_a_moving_target() -> None:
    """With the feed-forward term of eq. (vi2) the error p_L - p*(t) obeys de/dt = -tanh(e)
    while the target moves (Lemma 2l): the stepped error equals the flow of e(0)."""
    r_L = np.array([1 + 1j, -2 + 3j, -2 - 1j])
    targets = rotating_targets(r_L)
    e0 = np.array([25.0 - 2.0j, -0.5 + 21.0j, 1e-3 - 3.0j])
    dt, steps = 0.05, 200
    p = targets(0.0)[0] + e0
    for s in range(steps):
        p = dyn.leader_exact_step(p, targets(s * dt)[0], targets((s + 1) * dt)[0], dt)
        if (s + 1) % 40 == 0:
            t = (s + 1) * dt
            e = p - targets(t)[0]
            want = [tanh_flow(x.real, t) + 1j * tanh_flow(x.imag, t) for x in e0]
            np.testing.assert_allclose(e, want, rtol=1e-9, atol=1e-12)
    assert np.abs(p - targets(steps * dt)[0]).max() < 16.0  # 25 - 10 (linear phase), shrinking
    # one long step (a slow env tick): the error leaves the |e| > 20 regime within the step
    big = dyn.leader_exact_step(targets(0.0)[0] + e0, targets(0.0)[0], targets(24.0)[0], 24.0)
    want = [tanh_flow(x.real, 24.0) + 1j * tanh_flow(x.imag, 24.0) for x in e0]
    np.testing.assert_allclose(big - targets(24.0)[0], want, rtol=1e-9, atol=1e-12)


def test_ff3_implicit_slides_at_dt_1e_2(paper_2d: Formation, paper_r, start) -> None:
    """The backward-Euler step reaches e_F = 0 in finite time and stays there, no chattering."""
    _, errs = run(paper_2d, "ff3", 140.0, "exact", start, rotating_targets(paper_r[:3]), 0.01, 400)
    reached = int(np.argmax(errs < 1e-12))
    assert 0 < reached < 100
    assert errs[reached:].max() < 1e-12
    assert dyn.last_prox_stats.sliding


def test_ff3_explicit_euler_chatters(paper_2d: Formation, paper_r, start) -> None:
    """Explicit Euler never settles: a band ~ alpha_2 dt (docs/paper-notes.md#explicit-schemes)."""
    _, errs = run(paper_2d, "ff3", 140.0, "euler", start, rotating_targets(paper_r[:3]), 0.01, 400)
    assert errs[200:].min() > 0.05


def graphs_with_follower_cycles(seed: int, m: int, n_f: int):
    """Random graphs where followers may read any agent, including later followers."""
    rng = np.random.default_rng(seed)
    n = m + n_f
    r = rng.uniform(-5, 5, n) + 1j * rng.uniform(-5, 5, n)
    nbrs = {
        i: tuple(int(x) for x in rng.choice([a for a in range(n) if a != i], 2, replace=False))
        for i in range(m, n)
    }
    return r, nbrs, m


@settings(max_examples=80, deadline=None)
@given(
    st.builds(
        graphs_with_follower_cycles, st.integers(0, 100_000), st.integers(2, 4), st.integers(1, 7)
    ),
    st.floats(0, 50),
)
def test_ff3_per_agent_equals_matrix_form(g, alpha_2: float) -> None:
    r, nbrs, m = g
    try:
        F = Formation(r, nbrs, m)
    except FormationError:
        assume(False)
    p = np.random.default_rng(7).normal(size=(3, F.n)) * (1 + 2j)
    a = dyn.ff3_velocity_per_agent(F, p, alpha_2)
    b = dyn.ff3_velocity(F, p, alpha_2)
    np.testing.assert_allclose(a, b, rtol=1e-10, atol=1e-10 * np.abs(b).max())


def test_ff1_per_agent_equals_matrix_form_on_acyclic_graph(paper_2d: Formation, start) -> None:
    v_L = np.array([1 + 1j, -0.5j, 2.0])
    np.testing.assert_allclose(
        dyn.ff1_velocity_per_agent(paper_2d, start, v_L, 2.0),
        dyn.ff1_velocity(paper_2d, start, v_L, 2.0),
        atol=1e-13,
    )


def test_ff1_per_agent_refuses_cycles() -> None:
    F = Formation(np.array([0, 2, 1 + 1j, 1 - 1j]), {2: (0, 3), 3: (1, 2)}, 2)
    with pytest.raises(FormationError, match="acyclic"):
        dyn.ff1_velocity_per_agent(F, F.r, np.zeros(2), 1.0)


def test_real_channel_uses_the_same_laws(paper_3d) -> None:
    z = paper_3d.z
    tau = paper_3d.q[:, 2] + np.array([0.5, -0.2, 0.1, 1.0, -1.0, 0.3])
    eF0 = z.follower_error(tau)
    nxt = dyn.ff1_exact_step(z, tau, tau[:3], 2.0, 0.1)
    np.testing.assert_allclose(
        z.follower_error(np.r_[tau[:3], nxt]), np.exp(-0.2) * eF0, rtol=1e-10
    )
    v = dyn.ff3_velocity(z, tau, 1.0)
    assert v.dtype == np.float64
    np.testing.assert_allclose(v, dyn.ff3_velocity_per_agent(z, tau, 1.0), atol=1e-12)


def test_batched_steps_equal_single(paper_2d: Formation, paper_r, start) -> None:
    targets = rotating_targets(paper_r[:3])
    batch = np.stack([start, start + 0.3, start - 0.2j])
    for law, gain in (("ff1", 2.0), ("ff3", 140.0)):
        ctrl = FollowerController(paper_2d, law, gain, "exact")
        pb, ps = batch.copy(), batch.copy()
        for s in range(30):
            pb = step_channel(ctrl, pb, s * 0.01, 0.01, targets)
            ps = np.stack([step_channel(ctrl, x, s * 0.01, 0.01, targets) for x in ps])
        np.testing.assert_allclose(pb, ps, atol=1e-10)


@pytest.mark.parametrize(
    ("law", "gain", "integrator", "match"),
    [
        ("ff2", 1.0, "exact", "unknown follower law"),
        ("ff1", 1.0, "rk45", "unknown integrator"),
        ("ff1", 0.0, "exact", "alpha_1 > 0"),
        ("ff3", -1.0, "exact", "alpha_2 >= 0"),
        ("ff3", float("nan"), "exact", "finite"),
    ],
)
def test_bad_controller_config(paper_2d: Formation, law, gain, integrator, match) -> None:
    with pytest.raises(FormationError, match=match):
        FollowerController(paper_2d, law, gain, integrator)

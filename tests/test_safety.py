"""The CBF safety filter on eq. (ff1) (baselines.safety): head-on swap and a wall."""

from __future__ import annotations

import numpy as np
import pytest

pytest.importorskip("daqp")

from baselines.safety import CBFSafetyFilter  # noqa: E402
from cplx_marl import dynamics as dyn  # noqa: E402
from cplx_marl import load_scenario  # noqa: E402


def _run(F, p0, safety=None, walls=None, steps=800, dt=0.01, alpha_1=2.0):
    """Leaders held; followers by (ff1) (matrix form), optionally filtered; explicit Euler."""
    p = p0.copy()
    dmin, wmin = np.inf, np.inf
    agents = np.arange(F.m, F.n)
    for _ in range(steps):
        u = dyn.ff1_velocity(F, p, np.zeros(F.m, complex), alpha_1)
        if safety is not None:
            u = safety.filter(p, u, agents, walls=walls)
        p = p.copy()
        p[F.m :] += dt * u
        d = np.abs(p[:, None] - p[None, :]) + 1e9 * np.eye(F.n)
        dmin = min(dmin, d.min())
        if walls is not None:
            for x0, x1, y0, y1 in walls:
                qx = np.clip(p.real, x0, x1)
                qy = np.clip(p.imag, y0, y1)
                wmin = min(wmin, np.abs(p - (qx + 1j * qy)).min())
    return p, dmin, wmin


def test_cbf_filter_keeps_the_safety_distance_where_ff1_collides() -> None:
    F = load_scenario("paper_2d").formation
    p0 = F.r.copy()
    p0[3], p0[5] = F.r[5] + 0.01j, F.r[3]  # followers 3 and 5 swap: head-on along one line
    _, d_plain, _ = _run(F, p0)
    assert d_plain < 0.05  # plain ff1 drives them through each other
    cbf = CBFSafetyFilter(0.5, gamma=5.0)
    p, d_cbf, _ = _run(F, p0, cbf, steps=3000)
    assert d_cbf >= 0.5 * (1 - 1e-3)
    assert np.abs(F.follower_error(p)).max() < 0.05  # and they still get around each other


def test_cbf_filter_keeps_off_a_wall() -> None:
    F = load_scenario("paper_2d").formation
    p0 = F.r.copy()
    p0[5] = F.r[5] - 4.0  # follower 5 starts left of a wall between it and its target
    wall = np.array([[-10.5, -10.0, -1.0, 3.0]])
    _, _, w_plain = _run(F, p0, walls=wall)
    assert w_plain == 0.0
    cbf = CBFSafetyFilter(0.5, gamma=5.0)
    _, _, w_cbf = _run(F, p0, cbf, walls=wall)
    assert w_cbf >= 0.25 * (1 - 1e-3)


def test_cbf_filter_keeps_a_safe_nominal_input() -> None:
    F = load_scenario("paper_2d").formation
    cbf = CBFSafetyFilter(0.5)
    u = np.array([1 + 1j, -1j, 0.5])
    out = cbf.filter(F.r, u, np.arange(3, 6))
    assert np.array_equal(out, u) and cbf.stats.kept == 3


@pytest.mark.parametrize(
    "kwargs, name",
    [
        ({"safety_distance": 0.0}, "safety_distance"),
        ({"safety_distance": 1.0, "gamma": -1.0}, "gamma"),
    ],
)
def test_cbf_filter_bad_arguments(kwargs, name) -> None:
    with pytest.raises(ValueError, match=f"argument '{name}'"):
        CBFSafetyFilter(**kwargs)


def test_cbf_filter_two_active_constraints_go_to_the_qp() -> None:
    cbf = CBFSafetyFilter(0.5, gamma=5.0)
    p = np.array([0.0, 0.6, 0.6j])
    out = cbf.filter(p, np.array([1 + 1j]), np.array([0]))
    assert cbf.stats.qp == 1
    rows, b = cbf.constraints(
        0, p, np.array([True, False, False]), np.zeros(3, complex), np.zeros((0, 4))
    )
    x = np.array([out[0].real, out[0].imag])
    assert np.all(rows @ x >= b - 1e-9)
    # optimal: no feasible point of a fine grid is closer to the nominal input
    g = np.linspace(-2, 2, 401)
    X, Y = np.meshgrid(g, g)
    pts = np.stack([X.ravel(), Y.ravel()], axis=1)
    ok = np.all(pts @ rows.T >= b, axis=1)
    best = np.min(np.linalg.norm(pts[ok] - [1, 1], axis=1))
    assert np.linalg.norm(x - [1, 1]) <= best + 1e-9


def test_cbf_filter_with_dt_sees_agents_that_close_in_within_one_step() -> None:
    cbf = CBFSafetyFilter(0.5, gamma=5.0)  # fixed sensing radius 2.0
    p = np.array([0.0, 2.5])
    u = np.array([150.0 + 0j, -150.0 + 0j])  # 3 units per step of 0.01 s, head-on
    assert np.array_equal(cbf.filter(p, u, np.arange(2)), u)  # out of the fixed radius
    safe = cbf.filter(p, u, np.arange(2), dt=0.01)
    nxt = p + 0.01 * safe
    assert abs(nxt[1] - nxt[0]) >= 0.5

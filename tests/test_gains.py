"""Gain bounds of eq. (fgh3) and the sharp sliding condition (docs/paper-notes.md#gain-bounds)."""

from __future__ import annotations

import numpy as np
import pytest

from cplx_marl import Formation, FormationError
from cplx_marl.formation3d import Formation3D
from cplx_marl.gains import (
    gain_report,
    leader_speed_bound,
    paper_gain_bound,
    sharp_gain_bound,
    sharp_gain_bound_for,
)
from cplx_marl.paper import PAPER_EPS as EPS_PAPER
from cplx_marl.paper import PAPER_GRAPH as GRAPH
from cplx_marl.paper import PAPER_R as R_PAPER  # eq. (sj1)
from cplx_marl.simulate import FollowerController, step_channel

OMEGA = 1.0  # rad/s


@pytest.fixture(scope="module")
def paper_2d():
    return Formation(R_PAPER, GRAPH, 3)


def rotation_targets(t):
    """The nominal formation spinning about the origin at OMEGA: p_L*(t) = r_L e^{i w t}."""
    ph = np.exp(1j * OMEGA * np.asarray(t, float))[..., None]
    return R_PAPER[:3] * ph, 1j * OMEGA * R_PAPER[:3] * ph


def test_xi_and_paper_bound(paper_2d):
    xi = np.sqrt(1189) / 16
    assert paper_2d.xi == pytest.approx(xi, rel=1e-14)
    assert paper_gain_bound(paper_2d, 0.0) == pytest.approx(xi * np.sqrt(2) * 3, rel=1e-14)
    assert paper_gain_bound(paper_2d, 2.0) == pytest.approx(xi * (np.sqrt(2) + 2) * 3)
    with pytest.raises(FormationError, match="delta"):
        paper_gain_bound(paper_2d, -1.0)


def test_3d_bound_uses_xi_u():
    q = np.stack([R_PAPER.real, R_PAPER.imag, EPS_PAPER], axis=1)
    F3 = Formation3D(q, GRAPH, 3)
    assert F3.xi_u >= F3.xy.xi
    assert paper_gain_bound(F3, 1.0) == pytest.approx(F3.xi_u * (np.sqrt(2) + 1) * 3)
    v = (np.ones((4, 3), complex), np.ones((4, 3)))
    # X 1 = -1 in both channels (rows of W_f sum to zero): a common velocity maps to itself
    assert sharp_gain_bound(F3, v) == pytest.approx(1.0)
    with pytest.raises(FormationError, match="Formation3D"):
        sharp_gain_bound(F3, np.ones((4, 3)))


def test_rotation_bounds_closed_form(paper_2d):
    t = np.linspace(0.0, 2.0, 401)
    # leaders on target: v_L = i w p_L*, and X p_L* = -p_F*, so the bound is w max |r_F|
    assert sharp_gain_bound_for(paper_2d, rotation_targets, t) == pytest.approx(
        OMEGA * np.abs(R_PAPER[3:]).max(), rel=1e-12
    )
    assert leader_speed_bound(rotation_targets, t) == pytest.approx(
        OMEGA * np.abs(R_PAPER[:3]).max()
    )
    rep = gain_report(paper_2d, rotation_targets, t)
    assert rep.lambda_min_D_ff == pytest.approx(0.01549, abs=1e-5)
    assert rep.paper_bound > 3 * rep.sharp_bound and rep.ratio > 3
    # leaders starting off target move faster (tanh term), so the bound grows
    off = sharp_gain_bound_for(paper_2d, rotation_targets, t, R_PAPER[:3] + 1.0)
    assert off > rep.sharp_bound


def test_bisection_ff3_slides_above_sharp_bound_only(paper_2d):
    F = paper_2d
    dt, steps = 2e-3, 1000  # 2 s
    t = np.arange(steps + 1) * dt
    sharp = sharp_gain_bound_for(F, rotation_targets, t)

    def worst_error(alpha_2, e_F0):
        ctrl = FollowerController(F, "ff3", alpha_2, "exact")
        p = R_PAPER.astype(complex) + np.concatenate([np.zeros(3), e_F0])
        err = np.empty(steps)
        for s in range(steps):
            p = step_channel(ctrl, p, t[s], dt, rotation_targets)
            err[s] = np.abs(F.follower_error(p)).max()
        return err

    on_target = np.zeros(3)
    assert worst_error(1.05 * sharp, on_target).max() < 1e-9
    assert worst_error(0.9 * sharp, on_target).max() > 0.1
    # from an initial error, ff3 reaches the manifold and then slides exactly
    err = worst_error(1.2 * sharp, np.array([0.3, -0.2j, 0.1 + 0.1j]))
    assert err[0] > 0.1 and err[500:].max() < 1e-9


def test_bad_targets(paper_2d):
    with pytest.raises(FormationError, match="t_grid"):
        leader_speed_bound(rotation_targets, np.array([0.0]))
    with pytest.raises(FormationError, match="leader"):
        sharp_gain_bound_for(
            paper_2d, lambda t: (np.zeros((np.size(t), 2)),) * 2, np.linspace(0, 1, 5)
        )
    with pytest.raises(FormationError, match="not finite"):
        sharp_gain_bound(paper_2d, np.full((2, 3), np.nan))
    # the 3-D pair form on a 2-D formation is not a batch of two histories
    v = np.ones((4, 3), complex)
    with pytest.raises(FormationError, match="tuple"):
        sharp_gain_bound(paper_2d, (v, v.real))
    assert sharp_gain_bound(paper_2d, v) > 0

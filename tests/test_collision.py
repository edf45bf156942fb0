"""Collision certificates: the paper's eq. (kh) fails on its own formation; the fix holds."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from cplx_marl import Formation, FormationError
from cplx_marl.collision import (
    certificate,
    corrected_radii,
    corrected_radii_3d,
    paper_radii,
    paper_radii_3d,
)
from cplx_marl.formation3d import Formation3D
from cplx_marl.paper import PAPER_EPS as EPS_PAPER
from cplx_marl.paper import PAPER_GRAPH as GRAPH
from cplx_marl.paper import PAPER_R as R_PAPER  # eq. (sj1)
from cplx_marl.simulate import FollowerController, step_channel

# Leader offsets p_L(0) - r_L of the counterexample (docs/paper-notes.md#collision-radius).
# Found numerically (SLSQP from 300 random starts): minimise sum_j (|e_j| - 1.2)^2 subject
# to followers 4 and 5 meeting at t* = 0.1985 s. With e_F = 0 the followers sit at
# r_F - X e_L(t), and each real component of e_L follows sinh e(t) = sinh e(0) exp(-t), so
# the condition is the complex equation (X_4 - X_5) e_L(t*) = r_4 - r_5. The offsets are
# printed to 8 decimals, which leaves a closest approach of ~1e-8.
OFFSETS = np.array([0.63519237 + 1.03773247j, 0.19859978 - 1.21955291j, -0.73194426 + 0.98226991j])
T_STAR = 0.1985
COLLISION_DISTANCE = 1e-3  # point agents closer than this count as colliding


def static_targets(t):
    """p*(t) = r: the targets of the counterexample (no maneuver)."""
    shape = np.shape(t) + (3,)
    return np.broadcast_to(R_PAPER[:3], shape), np.zeros(shape, complex)


def simulate(F, p0, law, gain, dt, steps, targets=static_targets):
    ctrl = FollowerController(F, law, gain, "exact")
    out = np.empty((steps + 1, F.n), complex)
    out[0] = p = p0
    for s in range(steps):
        p = step_channel(ctrl, p, s * dt, dt, targets)
        out[s + 1] = p
    return out


@pytest.fixture(scope="module")
def paper_2d():
    return Formation(R_PAPER, GRAPH, 3)


@pytest.fixture(scope="module")
def counterexample_start(paper_2d):
    p0 = R_PAPER.copy()
    p0[:3] += OFFSETS
    p0[3:] = paper_2d.follower_targets(p0[:3])  # e_F(0) = 0
    return p0


def test_paper_certificate_positive_but_followers_collide(paper_2d, counterexample_start):
    F, p0 = paper_2d, counterexample_start
    assert np.allclose(np.abs(OFFSETS), 1.2, atol=0.04)
    assert np.abs(F.follower_error(p0)).max() < 1e-12
    cert = certificate(F, p0, R_PAPER[None], paper_radii(F, p0, R_PAPER))
    assert cert.certified and cert.margin > 1.0  # eq. (kh) claims a clearance of 1.15
    dt, steps = 1e-4, 4000
    t = np.arange(steps + 1) * dt
    for law, gain in (("ff1", 2.0), ("ff3", 20.0)):
        traj = simulate(F, p0, law, gain, dt, steps)
        d45 = np.abs(traj[:, 4] - traj[:, 5])
        k = int(np.argmin(d45))
        assert d45[k] < COLLISION_DISTANCE, (law, d45[k])
        assert abs(t[k] - T_STAR) < 2e-3, (law, t[k])
        # with e_F = 0, p_4 = p_5 forces p_3 = p_5 (follower 5's row of W_f p = 0)
        assert abs(traj[k, 3] - traj[k, 5]) < 10 * COLLISION_DISTANCE
        # the separations at t = 0 and at the end are large: this is a crossing, not a start
        assert d45[0] > 0.5 and d45[-1] > 0.5


def test_corrected_certificate_rejects_counterexample(paper_2d, counterexample_start):
    F, p0 = paper_2d, counterexample_start
    for law in ("ff1", "ff3"):
        psi = corrected_radii(F, p0, R_PAPER, law)
        cert = certificate(F, p0, R_PAPER[None], psi, t=np.array([0.0]))
        assert not cert.certified and cert.margin <= 0
        assert "NOT certified" in cert.describe()


def test_corrected_radii_bound_the_errors_in_the_counterexample(paper_2d, counterexample_start):
    F, p0 = paper_2d, counterexample_start
    psi = corrected_radii(F, p0, R_PAPER, "ff1")
    traj = simulate(F, p0, "ff1", 2.0, 1e-3, 400)
    err = np.abs(traj - R_PAPER).max(axis=0)
    assert np.all(err <= psi + 1e-9)
    assert np.any(err[3:] > 1.0)  # followers move although e_F(0) = 0 (paper radius 0)


def test_radii_validation(paper_2d):
    with pytest.raises(FormationError, match="p0"):
        paper_radii(paper_2d, R_PAPER[:5], R_PAPER)
    with pytest.raises(FormationError, match="follower law"):
        corrected_radii(paper_2d, R_PAPER, R_PAPER, law="ff2")
    with pytest.raises(FormationError, match="radii"):
        certificate(paper_2d, R_PAPER, R_PAPER[None], -np.ones(6))
    with pytest.raises(FormationError, match="target_history"):
        certificate(paper_2d, R_PAPER, R_PAPER, np.zeros(6))
    bad = R_PAPER.copy()
    bad[2] = np.nan
    with pytest.raises(FormationError, match="p0 is not finite"):
        certificate(paper_2d, bad, R_PAPER[None], np.zeros(6))
    hist = np.stack([R_PAPER] * 4)
    with pytest.raises(FormationError, match="t must hold 4 finite sample times"):
        certificate(paper_2d, R_PAPER, hist, np.zeros(6), t=np.arange(3.0))
    with pytest.raises(FormationError, match="t must hold"):
        certificate(paper_2d, R_PAPER, hist, np.zeros(6), t=np.array([0, 1, np.nan, 3]))
    assert certificate(paper_2d, R_PAPER, hist, np.zeros(6), t=np.arange(4.0)).certified


def test_certificate_reports_coinciding_start(paper_2d):
    p0 = R_PAPER.copy()
    p0[1] = p0[0]
    cert = certificate(paper_2d, p0, R_PAPER[None], np.zeros(6))
    assert cert.margin > 0 and not cert.initially_separated and not cert.certified


def rotating_targets(t, omega=0.3):
    """p*(t) = r e^{i omega t}: a slow rotation (leaders' part; all agents' via R_PAPER)."""
    ph = np.exp(1j * omega * np.asarray(t, float))[..., None]
    return R_PAPER[:3] * ph, 1j * omega * R_PAPER[:3] * ph


@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(
    leader=st.lists(st.floats(-0.4, 0.4), min_size=6, max_size=6),
    follower=st.lists(st.floats(-0.1, 0.1), min_size=6, max_size=6),
    law=st.sampled_from(["ff1", "ff3"]),
)
def test_corrected_certificate_is_never_violated(paper_2d, leader, follower, law):
    F = paper_2d
    p0 = R_PAPER.copy()
    p0[:3] += np.array(leader[:3]) + 1j * np.array(leader[3:])
    p0[3:] = F.follower_targets(p0[:3]) + np.array(follower[:3]) + 1j * np.array(follower[3:])
    dt, steps = 1e-2, 300
    t = np.arange(steps + 1) * dt
    history = R_PAPER * np.exp(0.3j * t)[:, None]  # targets of all agents, (T, n)
    psi = corrected_radii(F, p0, R_PAPER, law)
    cert = certificate(F, p0, history, psi, t=t)
    # alpha_2 = 20 exceeds the sharp bound here: |[X v_L]_i| <= 0.3 max|r_F| + xi m sqrt 2 < 12
    traj = simulate(F, p0, law, 1.0 if law == "ff1" else 20.0, dt, steps, rotating_targets)
    err = np.abs(traj - history)
    assert np.all(err <= psi + 1e-9)  # the radii are valid, certified or not
    if cert.certified:
        d = np.abs(traj[:, :, None] - traj[:, None, :])
        d[:, np.arange(6), np.arange(6)] = np.inf
        assert d.min() >= cert.margin - 1e-9


def test_3d_radii_bound_the_errors():
    q = np.stack([R_PAPER.real, R_PAPER.imag, EPS_PAPER], axis=1)
    F3 = Formation3D(q, GRAPH, 3)
    rng = np.random.default_rng(3)
    x0 = q + rng.uniform(-0.4, 0.4, size=q.shape)
    psi = corrected_radii_3d(F3, x0, q, "ff1")
    psi_paper = paper_radii_3d(F3, x0, q)
    assert np.allclose(psi[:3], np.linalg.norm(x0[:3] - q[:3], axis=1))
    assert np.allclose(psi_paper[:3], psi[:3])
    p, tau = F3.split(x0)
    r, eps = F3.split(q)

    def split_targets(channel_r):
        return lambda t: (
            np.broadcast_to(channel_r[:3], np.shape(t) + (3,)),
            np.zeros(np.shape(t) + (3,), channel_r.dtype),
        )

    cp = FollowerController(F3.xy, "ff1", 1.0, "exact")
    cz = FollowerController(F3.z, "ff1", 1.0, "exact")
    err = np.zeros(6)
    for s in range(300):
        p = step_channel(cp, p, s * 1e-2, 1e-2, split_targets(r))
        tau = step_channel(cz, tau, s * 1e-2, 1e-2, split_targets(eps))
        err = np.maximum(err, np.linalg.norm(F3.join(p, tau) - q, axis=1))
    assert np.all(err <= psi + 1e-9)
    cert = certificate(F3, x0, q[None], psi)
    assert cert.pair[0] < cert.pair[1] and np.isnan(cert.time)

"""Closed-loop runs of the shipped scenarios, the time grid, sizes, and explicit-step limits."""

from __future__ import annotations

import numpy as np
import pytest

from cplx_marl import FollowerController, FormationError, load_scenario, simulate
from cplx_marl import dynamics as dyn
from cplx_marl.simulate import EXPLICIT_STABILITY, step_channel, time_grid
from cplx_marl.studies import plotting

SUMMARY_KEYS = {
    "final_leader_error",
    "final_follower_error",
    "max_follower_error_last_30pct",
    "max_leader_error_last_30pct",
    "final_follower_objective_error",
    "min_pairwise_distance",
    "initial_max_error",
    "duration",
    "steps",
}


@pytest.fixture(scope="module")
def sc2():
    return load_scenario("paper_2d")


@pytest.fixture(scope="module")
def sc3():
    return load_scenario("paper_3d")


# ----------------------------------------------------------------------------- closed loop
@pytest.mark.parametrize(
    ("name", "law"),
    [("paper_2d", "ff1"), ("paper_2d", "ff3"), ("paper_3d", "ff1"), ("paper_3d", "ff3")],
)
def test_paper_scenarios_reach_the_formation(name, law) -> None:
    sc = load_scenario(name)
    tr = simulate(sc, follower_law=law)
    s = tr.summary()
    assert set(s) == SUMMARY_KEYS
    assert s["final_follower_error"] < 1e-3
    assert s["min_pairwise_distance"] > 0.3
    assert s["duration"] == sc.duration and tr.t[-1] == sc.duration
    assert s["steps"] == round(sc.duration / sc.dt)
    assert tr.meta["follower_law"] == law


@pytest.mark.parametrize("law", ["ff1", "ff3"])
def test_batched_initial_equals_per_sample_runs_2d(sc2, law) -> None:
    rng = np.random.default_rng(0)
    p0 = sc2.initial_positions()
    batch = p0 + 0.3 * (rng.normal(size=(3, 6)) + 1j * rng.normal(size=(3, 6)))
    tr = simulate(sc2, follower_law=law, initial=batch, duration=1.0)
    assert tr.positions.shape == (tr.t.size, 3, 6)
    assert tr.follower_error.shape == (tr.t.size, 3, 3)
    for b in range(3):
        one = simulate(sc2, follower_law=law, initial=batch[b], duration=1.0)
        np.testing.assert_allclose(tr.positions[:, b], one.positions, atol=1e-12)
        np.testing.assert_allclose(tr.targets[:, b], one.targets, atol=0)


@pytest.mark.parametrize("law", ["ff1", "ff3"])
def test_batched_initial_equals_per_sample_runs_3d(sc3, law) -> None:
    rng = np.random.default_rng(1)
    batch = sc3.initial_positions() + 0.3 * rng.normal(size=(2, 6, 3))
    tr = simulate(sc3, follower_law=law, initial=batch, duration=1.0)
    assert tr.positions.shape == (tr.t.size, 2, 6, 3)
    for b in range(2):
        one = simulate(sc3, follower_law=law, initial=batch[b], duration=1.0)
        np.testing.assert_allclose(tr.positions[:, b], one.positions, atol=1e-12)


def test_complex_3d_initial_is_refused(sc3) -> None:
    with pytest.raises(FormationError, match="imaginary part"):
        simulate(sc3, initial=sc3.initial_positions() + 1j, duration=0.1)
    tr = simulate(sc3, initial=sc3.initial_positions() + 0j, duration=0.1)  # real after all
    assert tr.positions.dtype == np.float64


# ----------------------------------------------------------------------------- time grid
def test_duration_is_kept_when_not_a_multiple_of_dt(sc2) -> None:
    tr = simulate(sc2, dt=3.0, duration=10.0)
    np.testing.assert_array_equal(tr.t, [0.0, 3.0, 6.0, 9.0, 10.0])
    assert tr.meta["last_dt"] == pytest.approx(1.0) and tr.summary()["duration"] == 10.0
    for dt in (0.03, 0.07):
        assert simulate(sc2, dt=dt, duration=1.0).t[-1] == 1.0


def test_whole_steps_within_rounding_keep_dt() -> None:
    t, last = time_grid(0.3, 0.1)  # 0.3 / 0.1 = 2.9999999999999996
    assert t.size == 4 and last == 0.1 and t[-1] == 0.3
    t, last = time_grid(10.0, 0.01)
    assert t.size == 1001 and last == 0.01


def test_shortened_last_step_is_the_flow(sc2) -> None:
    """The shortened last step is exact: ff1's e_F decays as exp(-alpha_1 T) at T = 10."""
    tr = simulate(sc2, follower_law="ff1", dt=3.0, duration=10.0)
    e0 = tr.follower_error[0]
    np.testing.assert_allclose(tr.follower_error[-1], np.exp(-sc2.alpha_1 * 10.0) * e0, atol=1e-12)


@pytest.mark.parametrize("duration", [0.0, -1.0, float("nan"), float("inf"), float("-inf")])
def test_bad_duration_is_a_formation_error(sc2, duration) -> None:
    with pytest.raises(FormationError, match="duration must be a finite number > 0"):
        simulate(sc2, duration=duration)


def test_duration_shorter_than_a_step(sc2) -> None:
    with pytest.raises(FormationError, match="shorter than one step"):
        simulate(sc2, duration=0.004)


@pytest.mark.parametrize("dt", [1e-9, 1e-300])
def test_huge_runs_are_refused_before_allocating(sc2, dt) -> None:
    with pytest.raises(FormationError, match="GiB|too many"):
        simulate(sc2, dt=dt)


# ----------------------------------------------------------------------------- explicit limits
def test_explicit_euler_beyond_the_z_channel_limit_raises(sc3) -> None:
    """Euler is linearly stable for dt < 2/lambda_max(D_ff) = 0.079 s on the paper's z channel
    (docs/paper-notes.md#explicit-schemes); beyond it the run would diverge, so stepping raises."""
    z = sc3.formation.z
    ctrl = FollowerController(z, "ff3", sc3.alpha_2, "euler")
    assert ctrl.stability_limit() == pytest.approx(0.0793, abs=1e-4)
    tau = sc3.initial_positions()[:, 2]
    with pytest.raises(FormationError, match=r"stability limit .*dt <= 0\.0793"):
        ctrl.step(tau, tau[:3], 0.08)
    ctrl.step(tau, tau[:3], 0.078)  # inside the limit
    with pytest.raises(FormationError, match="stability limit"):
        simulate(sc3, integrator="euler", dt=0.08, duration=1.0)
    rk4 = FollowerController(z, "ff3", sc3.alpha_2, "rk4")
    assert rk4.stability_limit() == pytest.approx(EXPLICIT_STABILITY["rk4"] / 25.22, rel=1e-3)


def test_the_limit_is_where_euler_diverges(sc3) -> None:
    """Why it raises: on the linear part (alpha_2 = 0) Euler's error grows past the limit."""
    z = sc3.formation.z
    limit = FollowerController(z, "ff3", 0.0, "euler").stability_limit()
    tau0 = z.r + np.r_[0, 0, 0, 0.1, -0.2, 0.3]
    for dt, grows in ((0.98 * limit, False), (1.02 * limit, True)):
        tau = tau0.copy()
        for _ in range(2000):
            tau[3:] = tau[3:] + dt * dyn.ff3_velocity(z, tau, 0.0)
        assert bool(np.abs(z.follower_error(tau)).max() > 1.0) is grows


def test_ff1_limit_and_step_channel(sc2) -> None:
    F = sc2.formation
    ctrl = FollowerController(F, "ff1", 2.0, "euler")
    assert ctrl.stability_limit() == pytest.approx(1.0)  # 2 / alpha_1
    p = sc2.initial_positions()
    with pytest.raises(FormationError, match="stability limit"):
        ctrl.step(p, p[:3], 1.1)
    # step_channel also steps the leaders' tanh law (rate 1) with the same scheme
    slow = FollowerController(F, "ff1", 0.5, "euler")

    def targets(t):
        return F.r[:3], np.zeros(3, complex)

    step_channel(slow, p, 0.0, 1.9, targets)
    with pytest.raises(FormationError, match="leaders' tanh law"):
        step_channel(slow, p, 0.0, 2.1, targets)
    # the exact integrator has no limit
    assert FollowerController(F, "ff3", 1.0, "exact").stability_limit() == np.inf


def test_sparse_limit_matches_dense(sc2) -> None:
    from cplx_marl import Formation

    F = sc2.formation
    S = Formation(F.r, {i: tuple(F.neighbors[i - 3]) for i in range(3, 6)}, 3, sparse=True)
    dense = FollowerController(F, "ff3", 1.0, "rk4").stability_limit()
    assert FollowerController(S, "ff3", 1.0, "rk4").stability_limit() == pytest.approx(dense)


# ----------------------------------------------------------------------------- plotting
def test_plots_refuse_batched_trajectories(sc2, sc3, tmp_path) -> None:
    tr = simulate(sc2, initial=np.stack([sc2.initial_positions()] * 2), duration=0.1)
    nb = sc2.formation.neighbors
    with pytest.raises(FormationError, match=r"plot_errors draws one run.*batch axes \(2,\)"):
        plotting.plot_errors(tr, tmp_path / "e.png")
    with pytest.raises(FormationError, match="plot_trajectory_2d draws one run"):
        plotting.plot_trajectory_2d(tr, nb, tmp_path / "t.png")
    tr3 = simulate(sc3, initial=np.stack([sc3.initial_positions()] * 2), duration=0.1)
    for fn in (plotting.plot_trajectory_3d, plotting.plot_trajectory_3d_projection):
        with pytest.raises(FormationError, match="draws one run"):
            fn(tr3, sc3.formation.xy.neighbors, tmp_path / "x.png")

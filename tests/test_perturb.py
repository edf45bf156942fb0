"""Per-agent follower laws under perturbations (cplx_marl.perturb) and the boundary-layer ff3."""

from __future__ import annotations

import math

import numpy as np
import pytest

from cplx_marl import load_scenario
from cplx_marl.errors import FormationError
from cplx_marl.perturb import (
    Perturbations,
    boundary_layer_bound,
    boundary_layer_width,
    simulate_perturbed,
)
from cplx_marl.sampler import RandomSpec, sample_scenario


@pytest.fixture(scope="module")
def paper():
    return load_scenario("paper_2d")


@pytest.fixture(scope="module")
def base(paper):
    return {law: simulate_perturbed(paper, law, seed=3) for law in ("ff1", "ff3_bl")}


LEVEL_ZERO = [
    {"delay_steps": 0},
    {"message_dropout": 0.0},
    {"max_accel": math.inf},
    {"failures": 0},
    {"failures": 0, "repair": True},
    {"velocity_gain": 5.0},
]


@pytest.mark.parametrize("law", ["ff1", "ff3_bl"])
@pytest.mark.parametrize("kwargs", LEVEL_ZERO)
def test_level_zero_gives_the_identical_trajectory(paper, base, law, kwargs) -> None:
    tr = simulate_perturbed(paper, law, Perturbations(**kwargs), seed=3)
    assert np.array_equal(tr.positions, base[law].positions)


FOLLOWER_ONLY = [
    {"delay_steps": 3},
    {"message_dropout": 0.3},
    {"max_accel": 3.0},
    {"dynamics": "double_integrator"},
]


@pytest.mark.parametrize("law", ["ff1", "ff3_bl"])
@pytest.mark.parametrize("kwargs", FOLLOWER_ONLY)
def test_follower_perturbations_change_only_the_followers(paper, base, law, kwargs) -> None:
    tr = simulate_perturbed(paper, law, Perturbations(**kwargs), seed=3)
    m = paper.m
    ref = base[law].positions
    assert np.array_equal(tr.positions[:, :m], ref[:, :m])  # leaders untouched
    assert np.array_equal(tr.positions[0], ref[0])
    assert not np.array_equal(tr.positions[:, m:], ref[:, m:])


def test_delay_changes_nothing_before_old_data_is_used(paper, base) -> None:
    tr = simulate_perturbed(paper, "ff1", Perturbations(delay_steps=4), seed=3)
    # step 0 reads the initial state either way; from step 1 on the delayed data differ
    assert np.array_equal(tr.positions[:2], base["ff1"].positions[:2])
    assert not np.array_equal(tr.positions[2], base["ff1"].positions[2])


def test_dropout_loses_packets_at_about_its_rate(paper) -> None:
    tr = simulate_perturbed(paper, "ff3_bl", Perturbations(message_dropout=0.25), seed=0)
    links = 3 * 2 + 2  # two neighbours per follower, and the two reader messages of paper_2d
    rate = tr.meta["lost_packets"] / (links * (tr.t.size - 2))
    assert 0.2 < rate < 0.3


@pytest.mark.parametrize("dynamics", ["single_integrator", "double_integrator"])
def test_max_accel_bounds_the_followers_acceleration(paper, base, dynamics) -> None:
    amax = 3.0
    tr = simulate_perturbed(paper, "ff1", Perturbations(max_accel=amax, dynamics=dynamics))
    v = np.diff(tr.positions[:, paper.m :], axis=0) / paper.dt
    acc = np.abs(np.diff(v, axis=0)) / paper.dt
    assert acc[1:].max() <= amax * (1 + 1e-6)
    # a limit that never binds leaves the run unchanged
    loose = simulate_perturbed(paper, "ff1", Perturbations(max_accel=1e12), seed=3)
    assert np.allclose(loose.positions, base["ff1"].positions, rtol=0, atol=1e-12)


@pytest.mark.parametrize("repair", [False, True])
def test_failure_freezes_the_agent_and_nothing_before(paper, base, repair) -> None:
    tr = simulate_perturbed(paper, "ff1", Perturbations(failures=1, repair=repair), seed=3)
    ((agent, t_fail),) = tr.meta["failed"].items()
    before = tr.t < t_fail
    assert np.array_equal(tr.positions[before], base["ff1"].positions[before])
    after = tr.positions[tr.t >= t_fail, agent]
    assert np.all(after == after[0])
    if repair:
        (rep,) = tr.meta["repairs"]
        live = [f for f in range(paper.m, paper.n) if f != agent]
        eF = np.abs(tr.follower_error[-1, np.array(live) - paper.m])
        assert eF.max() < 1e-3  # the live followers reach the repaired targets
        assert agent not in rep.live


def test_boundary_layer_ff3_stays_in_its_band(paper) -> None:
    F = paper.formation
    tr = simulate_perturbed(paper, "ff3_bl")
    eps = tr.meta["boundary_layer"]
    assert eps == pytest.approx(boundary_layer_width(F, paper.alpha_2, paper.dt))
    reached = tr.t >= 0.5
    zeta = np.abs(F.zeta(tr.positions))
    assert zeta[reached].max() <= eps
    eF = np.linalg.norm(tr.follower_error, axis=-1)
    assert eF[reached].max() <= boundary_layer_bound(F, eps)
    tail = tr.t >= 7.0
    sign = simulate_perturbed(paper, "ff3")
    assert np.abs(tr.follower_error[tail]).max() < 0.01
    assert np.abs(sign.follower_error[tail]).max() > 0.5 * paper.alpha_2 * paper.dt  # chatters


def test_boundary_layer_band_on_a_random_formation() -> None:
    sc = sample_scenario(RandomSpec(n_range=(12, 12)), 4).scenario
    F = sc.formation
    tr = simulate_perturbed(sc, "ff3_bl")
    eps = tr.meta["boundary_layer"]
    reached = tr.t >= 1.0
    assert np.abs(F.zeta(tr.positions))[reached].max() <= eps
    assert np.linalg.norm(tr.follower_error, axis=-1)[reached].max() <= boundary_layer_bound(F, eps)


@pytest.mark.parametrize(
    "kwargs, name",
    [
        ({"delay_steps": -1}, "delay_steps"),
        ({"delay_steps": 1.5}, "delay_steps"),
        ({"message_dropout": 1.0}, "message_dropout"),
        ({"message_dropout": -0.1}, "message_dropout"),
        ({"max_accel": 0.0}, "max_accel"),
        ({"dynamics": "rocket"}, "dynamics"),
        ({"failures": -1}, "failures"),
        ({"failure_window": (0.5, 0.2)}, "failure_window"),
        ({"velocity_gain": 0.0}, "velocity_gain"),
        ({"repair": "yes"}, "repair"),
        ({"failure_agents": "leaders"}, "failure_agents"),
    ],
)
def test_bad_perturbation_names_the_argument(kwargs, name) -> None:
    with pytest.raises(FormationError, match=f"argument '{name}'"):
        Perturbations(**kwargs)


def test_too_many_failures_is_an_error(paper) -> None:
    with pytest.raises(FormationError, match="argument 'failures'"):
        simulate_perturbed(paper, "ff1", Perturbations(failures=4))
    with pytest.raises(FormationError, match="no repair exists"):
        simulate_perturbed(
            paper, "ff1", Perturbations(failures=5, failure_agents="any", repair=True)
        )


def test_perturb_study_rows_and_cli_errors() -> None:
    from cplx_marl.studies.perturbation_study import parse_perturbation, sweep

    rows = sweep(["paper_2d"], ["ff1", "ff3_bl"], ["none", "delay:2"], 1)
    assert [(r["law"], r["perturbation"]) for r in rows] == [
        ("ff1", "none"),
        ("ff3_bl", "none"),
        ("ff1", "delay:2"),
        ("ff3_bl", "delay:2"),
    ]
    assert all(r["collision_episodes"] == 0.0 for r in rows if r["perturbation"] == "none")
    with pytest.raises(FormationError, match="argument '--perturbations'"):
        parse_perturbation("jitter:3")
    with pytest.raises(FormationError, match="argument 'delay_steps'"):
        parse_perturbation("delay:-1")

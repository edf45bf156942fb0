"""The random scenario sampler (cplx_marl.sampler): deterministic per seed, validated, counted."""

from __future__ import annotations

import numpy as np
import pytest

from cplx_marl.errors import ScenarioError
from cplx_marl.graph import not_two_reachable
from cplx_marl.sampler import RandomSpec, sample_scenario


def _fingerprint(draw):
    sc = draw.scenario
    F = sc.formation
    p, dp = sc.maneuver.targets(np.linspace(0, sc.duration, 7))
    return (
        F.r.tobytes(),
        F.neighbors.tobytes(),
        F.m,
        sc.alpha_2,
        sc.initial_offsets.tobytes(),
        p.tobytes(),
        dp.tobytes(),
        draw.redraws,
    )


def test_sampler_is_deterministic_for_a_seed() -> None:
    spec = RandomSpec(n_range=(6, 50), leaders_range=(2, 4))
    for seed in (0, 1, 17):
        assert _fingerprint(sample_scenario(spec, seed)) == _fingerprint(
            sample_scenario(spec, seed)
        )
    assert _fingerprint(sample_scenario(spec, 0)) != _fingerprint(sample_scenario(spec, 1))


def test_sampler_respects_ranges_and_spacing() -> None:
    spec = RandomSpec(n_range=(6, 12), leaders_range=(2, 4), min_spacing=0.8)
    for seed in range(10):
        sc = sample_scenario(spec, seed).scenario
        F = sc.formation
        assert 6 <= F.n <= 12 and 2 <= F.m <= 4
        d = np.abs(F.r[:, None] - F.r[None, :]) + np.eye(F.n) * 1e9
        assert d.min() >= 0.8 - 1e-12
        assert not not_two_reachable(F.neighbors, F.m)
        assert F.condition_number <= spec.max_condition


def test_rejected_draws_are_redrawn_and_counted() -> None:
    spec = RandomSpec(n_range=(12, 12), max_condition=12.0)
    draws = [sample_scenario(spec, s) for s in range(12)]
    assert any(d.redraws > 0 for d in draws)
    assert all(d.scenario.formation.condition_number <= 12.0 for d in draws)
    with pytest.raises(ScenarioError, match="no localizable formation in 3 draws"):
        sample_scenario(RandomSpec(n_range=(12, 12), max_condition=1.0001, max_redraws=2), 0)


@pytest.mark.parametrize(
    "kwargs, name",
    [
        ({"n_range": (3, 9)}, "n_range"),
        ({"leaders_range": (1, 3)}, "leaders_range"),
        ({"min_spacing": 0.0}, "min_spacing"),
        ({"scale_range": (0.0, 1.0)}, "scale_range"),
        ({"n_range": (9, 6)}, "n_range"),
        ({"duration": 3.0}, "duration"),
        ({"max_redraws": -1}, "max_redraws"),
        ({"packing": 0.9}, "packing"),
    ],
)
def test_bad_random_spec_names_the_argument(kwargs, name) -> None:
    with pytest.raises(ScenarioError, match=f"argument '{name}'"):
        RandomSpec(**kwargs)


def test_from_mapping_rejects_unknown_keys() -> None:
    assert RandomSpec.from_mapping({"n_range": [6, 8]}).n_range == (6, 8)
    with pytest.raises(ScenarioError, match="unknown argument 'n_rnage'"):
        RandomSpec.from_mapping({"n_rnage": [6, 8]})

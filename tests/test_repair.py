"""Graph repair after failures (cplx_marl.repair): localizable, converges to its targets."""

from __future__ import annotations

import numpy as np
import pytest

from cplx_marl import dynamics as dyn
from cplx_marl import load_scenario
from cplx_marl.errors import FormationError
from cplx_marl.generators import ring_formation
from cplx_marl.graph import not_two_reachable
from cplx_marl.repair import repair


@pytest.fixture(scope="module")
def paper():
    return load_scenario("paper_2d").formation


@pytest.mark.parametrize("failed", [(3,), (0,), (4,), (0, 3)])
def test_repair_keeps_localizable_and_nominal_targets(paper, failed) -> None:
    rep = repair(paper, failed)
    F = rep.formation
    assert not set(failed) & set(rep.live.tolist())
    assert F.n == paper.n - len(failed)
    assert not not_two_reachable(F.neighbors, F.m)
    assert np.isfinite(F.condition_number) and F.condition_number < 1e6
    # weights from the nominal configuration: W_f r_live = 0, so a similarity of the nominal
    # leaders gives the similarity of the nominal followers (eq. weight)
    np.testing.assert_allclose(F.residual(rep.restrict(paper.r)), 0, atol=1e-12)
    a, b = 0.7 * np.exp(0.4j), 3 - 2j
    p_L = a * F.r[: F.m] + b
    np.testing.assert_allclose(F.follower_targets(p_L), a * F.r[F.m :] + b, atol=1e-10)
    for i, (j, k) in rep.rewired.items():
        assert j not in failed and k not in failed and i not in (j, k)


@pytest.mark.parametrize("law", ["ff1", "ff3"])
def test_repaired_formation_converges_to_repaired_targets(paper, law) -> None:
    rep = repair(paper, (3,))
    F = rep.formation
    rng = np.random.default_rng(0)
    p = rep.restrict(paper.r) * np.exp(0.3j) + 1.0
    p = p + 0.5 * (rng.normal(size=F.n) + 1j * rng.normal(size=F.n))
    dt = 0.01
    for _ in range(2000):  # 20 s, leaders held at their (perturbed) positions
        p_L = p[: F.m]
        p_F = (
            dyn.ff1_exact_step(F, p, p_L, 2.0, dt)
            if law == "ff1"
            else dyn.ff3_implicit_step(F, p, p_L, 5.0, dt)
        )
        p = np.concatenate([p_L, p_F])
    np.testing.assert_allclose(p[F.m :], F.follower_targets(p[: F.m]), atol=1e-6)


def test_repair_of_large_ring_formation() -> None:
    F = ring_formation(60)
    rep = repair(F, (F.m + 3, F.m + 10, 1))
    assert rep.formation.n == 57 and rep.rewired
    assert not not_two_reachable(rep.formation.neighbors, rep.formation.m)


def test_no_repair_with_one_leader_left(paper) -> None:
    with pytest.raises(FormationError, match="only 1 leader"):
        repair(paper, (0, 1))


@pytest.mark.parametrize(
    "bad, match", [((9,), "not an agent"), ((3, 3), "twice"), ((1.0,), "agent indices")]
)
def test_repair_bad_failed_argument(paper, bad, match) -> None:
    with pytest.raises(FormationError, match=f"argument 'failed'.*{match}|{match}"):
        repair(paper, bad)

"""Simulator throughput: steps per second for each follower law and integrator.

Run: ``python benchmarks/bench_core.py`` (or ``make bench``). Prints a Markdown table.

Cases: the paper's 6-agent formation at batch sizes 1 and 4096 (the batch axis is stepped in
one vectorised call) and ring formations (cplx_marl.generators.ring_formation, sparse W and
one sparse LU) of n = 100, 1,000 and 10,000 agents at batch size 1. Leaders are scripted on
a rotating, growing, translating target (eq. vi2); every run starts off target, so the ff3
figures include the reaching phase, where the backward-Euler step iterates, and the sliding
phase, where it does not. One step = leaders and followers advanced by dt = 0.01.
"""

from __future__ import annotations

import os

# One BLAS thread: on 2 shared cores OpenBLAS's threads spin against each other and a
# (4096 x 6) complex product can take 8 ms instead of 0.04 ms (measured here).
for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import argparse  # noqa: E402
import time  # noqa: E402

import numpy as np  # noqa: E402

from cplx_marl import FollowerController, Formation  # noqa: E402
from cplx_marl import dynamics as dyn  # noqa: E402
from cplx_marl.generators import ring_formation  # noqa: E402
from cplx_marl.paper import PAPER_GRAPH, PAPER_R  # noqa: E402  eq. (sj1)
from cplx_marl.simulate import step_channel  # noqa: E402

GAINS = {"ff1": 2.0, "ff3": 140.0}


def moving_targets(r_L: np.ndarray):
    def targets(t: float):
        g = np.exp(0.5j * t) * (1 + 0.1 * t)
        dg = np.exp(0.5j * t) * (0.5j * (1 + 0.1 * t) + 0.1)
        return g * r_L + 2.0 * t, dg * r_L + 2.0

    return targets


def measure(
    F: Formation, batch: int, law: str, integrator: str, seconds: float, max_steps: int
) -> tuple[float, float]:
    """Steps per second and mean backward-Euler iterations per step over a timed run."""
    rng = np.random.default_rng(0)
    shape = (batch, F.n) if batch > 1 else (F.n,)
    p = F.r + 0.3 * (rng.normal(size=shape) + 1j * rng.normal(size=shape))
    ctrl = FollowerController(F, law, GAINS[law], integrator)
    targets = moving_targets(F.r[: F.m])
    step_channel(ctrl, p, 0.0, 0.01, targets)  # warm-up: factorisations, caches
    steps, iters = 0, 0
    t0 = time.perf_counter()
    while steps < max_steps and (time.perf_counter() - t0) < seconds:
        p = step_channel(ctrl, p, steps * 0.01, 0.01, targets)
        steps += 1
        if law == "ff3" and integrator == "exact":
            iters += dyn.last_prox_stats.iterations
    elapsed = time.perf_counter() - t0
    if not np.all(np.isfinite(p)):
        raise RuntimeError(f"non-finite state in {law}/{integrator}, n={F.n}, B={batch}")
    return steps / elapsed, iters / max(steps, 1)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--seconds", type=float, default=1.5, help="time budget per cell")
    ap.add_argument("--quick", action="store_true", help="small sizes only (smoke run)")
    args = ap.parse_args()
    cases: list[tuple[str, Formation, int]] = [
        ("paper n=6", Formation(PAPER_R, PAPER_GRAPH, 3), 1),
        ("paper n=6", Formation(PAPER_R, PAPER_GRAPH, 3), 4096),
    ]
    sizes = (100,) if args.quick else (100, 1000, 10_000)
    for n in sizes:
        cases.append((f"ring n={n}", ring_formation(n), 1))
    print("| case | batch | law | integrator | steps/s | agent-steps/s | ms/step | BE iters/step |")
    print("|---|---:|---|---|---:|---:|---:|---:|")
    for name, F, batch in cases:
        for law in ("ff1", "ff3"):
            for integ in dyn.INTEGRATORS:
                sps, it = measure(F, batch, law, integ, args.seconds, 100_000)
                iters = f"{it:.1f}" if (law == "ff3" and integ == "exact") else "-"
                print(
                    f"| {name} | {batch} | {law} | {integ} | {sps:,.0f} | "
                    f"{sps * batch * F.n:,.0f} | {1e3 / sps:.3f} | {iters} |",
                    flush=True,
                )


if __name__ == "__main__":
    main()

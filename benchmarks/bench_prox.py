"""Backward-Euler ff3 step (docs/paper-notes.md#ff3-step): former FISTA vs semismooth Newton.

Run: ``python benchmarks/bench_prox.py`` (``--quick`` for n <= 1000). Prints a Markdown table.

Each case runs the closed loop of benchmarks/bench_core.py (followers and leaders off target,
leaders on a rotating, growing, translating target, dt = 0.01, alpha_2 = 140; every agent
starts ``--spread`` (3.0) times a complex normal away from its nominal place) with the new
step until it has slid for a few steps. Every step is timed and classed as *reaching* (some
|b_j| > tau: the problem is solved) or *sliding* (all |b_j| <= tau: zeta = 0, no solve).
The former solver (FISTA from zero, dense A or two triangular solves per iteration) is timed
on the same states, on every step or, where it is slow, on the first ``--old-steps`` reaching
steps, and its answer is compared with the new one (column "max rel diff", relative to
max |p_F|).
"""

from __future__ import annotations

import os

for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import argparse  # noqa: E402
import time  # noqa: E402

import numpy as np  # noqa: E402

from cplx_marl import FollowerController, Formation  # noqa: E402
from cplx_marl import dynamics as dyn  # noqa: E402
from cplx_marl.generators import ring_formation  # noqa: E402
from cplx_marl.paper import PAPER_GRAPH, PAPER_R  # noqa: E402  eq. (sj1)
from cplx_marl.prox import fista  # noqa: E402
from cplx_marl.simulate import step_channel  # noqa: E402

ALPHA_2, DT = 140.0, 0.01


def moving_targets(r_L: np.ndarray):
    def targets(t: float):
        g = np.exp(0.5j * t) * (1 + 0.1 * t)
        dg = np.exp(0.5j * t) * (0.5j * (1 + 0.1 * t) + 0.1)
        return g * r_L + 2.0 * t, dg * r_L + 2.0

    return targets


def old_step(F, p, p_L_next, alpha_2, dt, tol=1e-13, max_iter=20_000):
    """The former ff3_implicit_step: FISTA from zeta = 0 (returns p_F and iterations)."""
    op = dyn._prox_operator(F, dt)
    b = F.solve_ff(F.residual(np.concatenate([p_L_next, p[..., F.m :]], axis=-1)))
    tau = dt * alpha_2
    if np.all(np.abs(b) <= tau):
        return -F.solve_ff(F.leader_term(p_L_next)), 0
    z, it = fista(op, b, tau, tol=tol, max_iter=max_iter)
    return F.solve_ff(F.solve_ff_H(z) - F.leader_term(p_L_next)), it


def run_case(
    F, batch: int, old_steps: int, max_steps: int, slide_steps: int, spread: float
) -> dict:
    rng = np.random.default_rng(0)
    shape = (batch, F.n) if batch > 1 else (F.n,)
    p = F.r + spread * (rng.normal(size=shape) + 1j * rng.normal(size=shape))
    ctrl = FollowerController(F, "ff3", ALPHA_2, "exact")
    targets = moving_targets(F.r[: F.m])
    dyn._prox_operator(F, DT).bounds  # noqa: B018 (build caches outside the timings)
    rec = {k: [] for k in ("new_r", "new_s", "old_r", "old_s", "it_r", "oit_r", "fb", "diff")}
    captured: dict = {}
    inner = dyn.ff3_implicit_step

    def timed(F_, p_, p_L_next, alpha_2, dt_, **kw):
        t0 = time.perf_counter()
        out = inner(F_, p_, p_L_next, alpha_2, dt_, **kw)
        captured.update(t=time.perf_counter() - t0, p=p_, pl=p_L_next, out=out)
        return out

    dyn.ff3_implicit_step = timed
    try:
        slid, t = 0, 0.0
        for _ in range(max_steps):
            p = step_channel(ctrl, p, t, DT, targets)
            t += DT
            st = dyn.last_prox_stats
            phase = "s" if (st.sliding and st.iterations == 0) else "r"
            rec["new_" + phase].append(captured["t"])
            if phase == "r":
                rec["it_r"].append(st.iterations)
                rec["fb"].append(st.fallbacks)
            n_old = len(rec["old_" + phase])
            if n_old < (old_steps if phase == "r" else 20):
                t0 = time.perf_counter()
                ref, oit = old_step(F, captured["p"], captured["pl"], ALPHA_2, DT)
                rec["old_" + phase].append(time.perf_counter() - t0)
                if phase == "r":
                    rec["oit_r"].append(oit)
                scale = max(float(np.max(np.abs(ref))), 1e-300)
                rec["diff"].append(float(np.max(np.abs(ref - captured["out"]))) / scale)
            slid = slid + 1 if phase == "s" else 0
            if slid >= slide_steps:
                break
    finally:
        dyn.ff3_implicit_step = inner
    return rec


def _ms(xs) -> str:
    return f"{1e3 * float(np.mean(xs)):.3f}" if xs else "-"


def _ratio(old, new) -> str:
    return f"{np.mean(old) / np.mean(new):.1f}x" if old and new else "-"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--quick", action="store_true", help="n <= 1000 only")
    ap.add_argument("--spread", type=float, default=3.0, help="initial offset of every agent")
    ap.add_argument("--old-steps", type=int, default=3, help="reaching steps timed with FISTA")
    args = ap.parse_args()
    cases = [("paper n=6", Formation(PAPER_R, PAPER_GRAPH, 3), 4096)]
    cases.append(("paper n=6", Formation(PAPER_R, PAPER_GRAPH, 3), 1))
    for n in (100, 1000) if args.quick else (100, 1000, 10_000):
        cases.append((f"ring n={n}", ring_formation(n), 1))
    print(
        "| case | batch | phase | steps | FISTA ms/step | Newton ms/step | speed-up "
        "| FISTA iters | Newton iters | fallbacks | max rel diff |"
    )
    print("|---|---:|---|---:|---:|---:|---:|---:|---:|---:|---:|")
    for name, F, batch in cases:
        old = args.old_steps if F.n > 1000 else 10**9
        rec = run_case(F, batch, old, 400, 10, args.spread)
        diff = f"{max(rec['diff']):.1e}" if rec["diff"] else "-"
        for phase, label in (("r", "reaching"), ("s", "sliding")):
            new, prev = rec["new_" + phase], rec["old_" + phase]
            its = (
                (f"{np.mean(rec['oit_r']):.0f}", f"{np.mean(rec['it_r']):.1f}", sum(rec["fb"]))
                if phase == "r" and new
                else ("0", "0", 0)
            )
            print(
                f"| {name} | {batch} | {label} | {len(new)} ({len(prev)} FISTA) | {_ms(prev)} "
                f"| {_ms(new)} | {_ratio(prev, new)} | {its[0]} | {its[1]} | {its[2]} "
                f"| {diff if phase == 'r' else '-'} |",
                flush=True,
            )


if __name__ == "__main__":
    main()

"""Long run under saturated actions: the batched engine stays finite and its memory flat.

Run: ``OPENBLAS_NUM_THREADS=1 python benchmarks/bench_longrun.py [--agent-steps 10000000]
[--formations 256]``. For each task (track, passage), follower law (ff1, ff3; analytical
followers) and scenario (paper_2d, paper_3d), B formations of
:class:`~cplx_marl.envs.batched.FormationBatch` are stepped with leader agents whose actions
are saturated: ``sign`` mode draws +-1 per entry and step at random, ``+1`` mode holds every
entry at +1 (the leaders drive straight off at full speed). Formations reset when their
episode ends (truncation at ``max_cycles``, passage success), as the vector envs do.

Checked every step: positions, observations and rewards finite (the engine itself raises
FloatingPointError before a non-finite state). Memory: resident set size (``/proc``) sampled
every 500 steps; the growth after the first 10 % of the run is reported and must stay below
``--max-growth-mb``. Agent-steps count the PettingZoo agents (the 3 leaders) per formation
step, as ``cplx-marl bench`` does.
"""

from __future__ import annotations

import argparse
import itertools
import os
import sys
import time

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
os.environ.setdefault("OMP_NUM_THREADS", "1")

import numpy as np  # noqa: E402

from cplx_marl.envs.batched import FormationBatch  # noqa: E402
from cplx_marl.envs.config import FormationManeuverConfig  # noqa: E402


def rss_mb() -> float:
    """Resident set size of this process in MB (Linux ``/proc/self/statm``)."""
    with open("/proc/self/statm") as f:
        pages = int(f.read().split()[1])
    return pages * os.sysconf("SC_PAGE_SIZE") / 2**20


def run(
    task: str, law: str, scenario: str, mode: str, agent_steps: int, B: int, seed: int = 0
) -> dict:
    cfg = FormationManeuverConfig.from_kwargs(
        task=task, follower_law=law, scenario=scenario, leaders="agents", followers="analytical"
    )
    eng = FormationBatch(cfg, B)
    eng.reset(None, [seed + b for b in range(B)])
    agents = sum(eng.counts.values())
    steps = max(1, -(-agent_steps // (B * agents)))
    rng = np.random.default_rng(seed)
    shape = (B, eng.counts["leader"], eng.action_sizes["leader"])
    ones = np.ones(shape)
    resets, max_abs = 0, 0.0
    rss, rss_ref = [rss_mb()], None
    t0, c0 = time.perf_counter(), time.process_time()
    for k in range(steps):
        a = ones if mode == "+1" else rng.choice((-1.0, 1.0), size=shape)
        res = eng.step({"leader": a})
        obs = eng.observe()
        if not (
            np.isfinite(eng.x).all()
            and np.isfinite(res.rewards["leader"]).all()
            and np.isfinite(obs["leader"]).all()
        ):
            raise AssertionError(f"{task}/{law}/{scenario}/{mode}: non-finite at step {k}")
        max_abs = max(max_abs, float(np.abs(eng.x).max()))
        ended = res.terminated | res.truncated
        if ended.any():
            idx = np.flatnonzero(ended)
            eng.reset(idx)
            resets += idx.size
        if k % 500 == 0:
            rss.append(rss_mb())
            if rss_ref is None and k >= steps // 10:
                rss_ref = rss[-1]
    wall, cpu = time.perf_counter() - t0, time.process_time() - c0
    rss.append(rss_mb())
    state = eng.state()
    assert np.isfinite(state).all(), "non-finite global state"
    done = steps * B * agents
    return {
        "task": task,
        "law": law,
        "scenario": scenario,
        "mode": mode,
        "agent_steps": done,
        "steps": steps,
        "wall_s": wall,
        "cpu_s": cpu,
        "aps": done / cpu,
        "resets": resets,
        "max_abs_x": max_abs,
        "rss_start": rss[0],
        "rss_end": rss[-1],
        "growth": rss[-1] - (rss_ref if rss_ref is not None else rss[0]),
    }


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument(
        "--agent-steps",
        type=float,
        default=1e7,
        help="agent-steps per (task, law, scenario, mode) cell (default 1e7)",
    )
    ap.add_argument("--formations", type=int, default=256)
    ap.add_argument("--tasks", default="track,passage")
    ap.add_argument("--laws", default="ff1,ff3")
    ap.add_argument("--scenarios", default="paper_2d,paper_3d")
    ap.add_argument("--modes", default="sign,+1")
    ap.add_argument("--max-growth-mb", type=float, default=20.0)
    args = ap.parse_args(argv)
    print(
        f"B = {args.formations}, {args.agent_steps:.3g} agent-steps per cell, "
        "leader agents under saturated actions, analytical followers"
    )
    print(
        "| task | law | scenario | actions | agent-steps | CPU s | agent-steps/s | resets | "
        "max abs x | RSS MB start -> end | growth after 10 % (MB) |"
    )
    print("|---|---|---|---|---|---|---|---|---|---|---|")
    failed = []
    for task, law, sc, mode in itertools.product(
        args.tasks.split(","),
        args.laws.split(","),
        args.scenarios.split(","),
        args.modes.split(","),
    ):
        r = run(task, law, sc, mode, int(args.agent_steps), args.formations)
        print(
            f"| {task} | {law} | {sc} | {mode} | {r['agent_steps']:,} | {r['cpu_s']:.1f} | "
            f"{r['aps']:,.0f} | {r['resets']} | {r['max_abs_x']:.3g} | "
            f"{r['rss_start']:.0f} -> {r['rss_end']:.0f} | {r['growth']:+.1f} |",
            flush=True,
        )
        if r["growth"] > args.max_growth_mb:
            failed.append(f"{task}/{law}/{sc}/{mode}: RSS grew {r['growth']:.1f} MB")
    for f in failed:
        print("FAIL", f)
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())

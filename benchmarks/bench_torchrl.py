"""Frames per second of a TorchRL rollout: the native batched env vs the serial wrapper.

Run (in a venv with torchrl, e.g. ``.venv-rllib``)::

    OPENBLAS_NUM_THREADS=1 OMP_NUM_THREADS=1 python benchmarks/bench_torchrl.py \
        [--steps 300] [--num-envs 64] [--repeats 3] [--json FILE]

Both rows run ``env.rollout(steps, break_when_any_done=False)`` (random actions from the
action spec, TorchRL's own auto-reset of done formations) on ``track`` with 3 leader and 3
follower agents, in this process with one torch thread:

* serial: ``make_torchrl_env(...)``, TorchRL's ``PettingZooWrapper`` over one formation;
* batched: ``make_torchrl_env(..., num_envs=B)``, :class:`FormationTorchRLEnv` over B
  formations of the batched engine.

A frame is one formation advanced by one step (``rollout.numel()``). Times are wall clock
and CPU time of this process (best of ``--repeats`` rollouts, after one warm-up rollout).
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import time

os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

ENV = {"task": "track", "followers": "agents"}


def rollout_rate(env, steps: int, repeats: int) -> dict[str, float]:
    """Frames/s (wall and CPU) of ``env.rollout(steps, break_when_any_done=False)``."""
    import torch

    torch.manual_seed(0)
    env.rollout(min(steps, 20), break_when_any_done=False)  # warm-up
    best_wall = best_cpu = float("inf")
    frames = 0
    for _ in range(repeats):
        t0, c0 = time.perf_counter(), time.process_time()
        td = env.rollout(steps, break_when_any_done=False)
        best_wall = min(best_wall, time.perf_counter() - t0)
        best_cpu = min(best_cpu, time.process_time() - c0)
        frames = td.numel()
    return {
        "frames": frames,
        "frames_per_s_wall": frames / best_wall,
        "frames_per_s_cpu": frames / best_cpu,
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--steps", type=int, default=300)
    ap.add_argument("--num-envs", type=int, default=64)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--json", default=None)
    args = ap.parse_args()

    import tensordict
    import torch
    import torchrl

    from cplx_marl.envs.torchrl import make_torchrl_env

    torch.set_num_threads(1)
    serial = rollout_rate(make_torchrl_env(seed=0, **ENV), args.steps, args.repeats)
    batched = rollout_rate(
        make_torchrl_env(num_envs=args.num_envs, seed=0, **ENV), args.steps, args.repeats
    )
    res = {
        "steps": args.steps,
        "num_envs": args.num_envs,
        "serial": serial,
        "batched": batched,
        "ratio_wall": batched["frames_per_s_wall"] / serial["frames_per_s_wall"],
        "ratio_cpu": batched["frames_per_s_cpu"] / serial["frames_per_s_cpu"],
        "torchrl": torchrl.__version__,
        "tensordict": tensordict.__version__,
        "torch": torch.__version__,
        "python": platform.python_version(),
    }
    print(
        f"TorchRL rollout of {args.steps} steps, break_when_any_done=False, track, "
        f"6 agents (torchrl {torchrl.__version__}, one torch thread)\n"
    )
    print("| env | formations | frames | frames/s (wall) | frames/s (CPU) |")
    print("|---|---:|---:|---:|---:|")
    for name, r, B in (
        ("serial PettingZooWrapper", serial, 1),
        (f"batched FormationTorchRLEnv num_envs={args.num_envs}", batched, args.num_envs),
    ):
        print(
            f"| {name} | {B} | {r['frames']} | {r['frames_per_s_wall']:,.0f} | "
            f"{r['frames_per_s_cpu']:,.0f} |"
        )
    print(
        f"\nratio batched / serial: {res['ratio_wall']:.1f}x (wall), {res['ratio_cpu']:.1f}x (CPU)"
    )
    if args.json:
        with open(args.json, "w") as f:
            json.dump(res, f, indent=2)


if __name__ == "__main__":
    main()

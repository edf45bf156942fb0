"""Env steps per second of formation_maneuver_v0 beside MPE2 simple_spread (N = 6).

Run: ``python benchmarks/bench_env.py [--steps 3000] [--episodes 100]``. Every env is
measured in this process, the same way: ``parallel_env()``, reset with a seed, then
``step(actions)`` with a fresh action dict each step (random: ``action_space(a).sample()``;
baseline: ``policy.predict(obs)``), resetting when all agents are done. The time of action
sampling / policy evaluation is included, as in training. Then the scripted passage baseline
runs 100 seeded episodes at the default dt and its success rate is printed.
"""

from __future__ import annotations

import argparse
import os
import time

os.environ.setdefault("OMP_NUM_THREADS", "1")

import numpy as np  # noqa: E402

from cplx_marl.baselines import evaluate, make_baseline_policies  # noqa: E402
from cplx_marl.envs import formation_maneuver_v0 as fm  # noqa: E402


def steps_per_second(env, steps: int, policies=None, seed: int = 0) -> float:
    obs, _ = env.reset(seed=seed)
    for a in env.possible_agents:
        env.action_space(a).seed(seed)
    t0 = time.perf_counter()
    for k in range(steps):
        if policies is None:
            actions = {a: env.action_space(a).sample() for a in env.agents}
        else:
            actions = {a: policies[a].predict(obs[a])[0] for a in env.agents}
        obs, *_ = env.step(actions)
        if not env.agents:
            obs, _ = env.reset(seed=seed + k + 1)
    return steps / (time.perf_counter() - t0)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--steps", type=int, default=3000)
    ap.add_argument("--episodes", type=int, default=100)
    args = ap.parse_args()

    rows = []
    for task in ("track", "passage"):
        env = fm.parallel_env(task=task)
        rows.append(
            (
                f"formation_maneuver_v0 {task} (3 leader agents)",
                "random",
                steps_per_second(env, args.steps),
            )
        )
        rows.append(
            (
                f"formation_maneuver_v0 {task} (3 leader agents)",
                "baseline",
                steps_per_second(env, args.steps, make_baseline_policies(env)),
            )
        )
    env = fm.parallel_env(task="track", followers="agents", follower_law="ff1")
    rows.append(
        (
            "formation_maneuver_v0 track (3 leaders + 3 followers)",
            "baseline",
            steps_per_second(env, args.steps, make_baseline_policies(env)),
        )
    )
    # The installed MPE2's simple_spread, whatever its version (v3 in mpe2 1.1, v4 in 1.2); a
    # missing anchor is an error, not a NaN row.
    import importlib

    from cplx_marl.training.bench import mpe2_simple_spread

    name = mpe2_simple_spread()
    mpe = importlib.import_module(f"mpe2.{name}").parallel_env(
        N=6, max_cycles=25, continuous_actions=True
    )
    rows.append((f"mpe2 {name} (N=6, continuous)", "random", steps_per_second(mpe, args.steps)))

    print(f"\n{'environment':58s} {'actions':9s} {'env steps/s':>12s}")
    print("-" * 81)
    for name, kind, sps in rows:
        print(f"{name:58s} {kind:9s} {sps:12.0f}")

    env = fm.parallel_env(task="passage")
    t0 = time.perf_counter()
    res = evaluate(env, make_baseline_policies(env), episodes=args.episodes, seed=0)
    ok = np.array([r.success and not r.collision for r in res])
    print(
        f"\npassage scripted baseline: {ok.sum()}/{len(res)} episodes succeeded without "
        f"collision ({100 * ok.mean():.0f} %), dt = {env.dt:g} s, min pairwise distance "
        f"{min(r.min_pairwise_distance for r in res):.3f} (safety radius "
        f"{env.safety_radius:.3f}), {time.perf_counter() - t0:.0f} s"
    )


if __name__ == "__main__":
    main()

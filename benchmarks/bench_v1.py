"""Throughput of ``formation_maneuver_v1`` beside v0: the leader VecEnv on ``passage``.

Run: ``OPENBLAS_NUM_THREADS=1 python benchmarks/bench_v1.py [--formations 32] [--seconds 2]
[--rounds 3]``. Measures, for the leader group (one sub-env per leader, B formations, the
analytical ff3 followers), on a pool of pre-drawn random leader actions (policy time
excluded), agent-steps/s (B x 3 leader sub-envs stepped per call):

* ``v0`` -- ``make_sb3_vec_env("leader", B)`` (v0 observations and rewards);
* ``v1`` -- ``make_v1_vec_env("leader", B)`` with ``reward_sharing="team"`` (the v1 blocks);
* ``v1 mappo`` -- ``make_mappo_vec_env`` (the v1 VecEnv under ``CriticStateVecEnv``: the
  one-hot and the global critic state appended), with ``reward_sharing="team"``, as the
  shipped 2-D MAPPO leaders train it (study 1c round 11);
* ``v1 + clearance`` and ``v1 mappo + clearance`` -- the same two with the clearance term
  on, as study 1c's earlier rounds trained them.

The three are measured in turns (``--rounds`` rounds, best of each), so a load change on a
shared machine touches them alike; rates are per CPU-second of this process
(``time.process_time``, the best of a few windows, as ``cplx-marl bench`` measures them).
The ratio v1 / v0 is the number the v1 overhead is judged by.
"""

from __future__ import annotations

import argparse
import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
os.environ.setdefault("OMP_NUM_THREADS", "1")


from cplx_marl.baselines.vector import make_sb3_vec_env  # noqa: E402
from cplx_marl.training.bench import cpu_rate as rate  # noqa: E402
from cplx_marl.training.bench import vec_env_stepper as stepper  # noqa: E402
from cplx_marl.training.mappo import make_mappo_vec_env, make_v1_vec_env  # noqa: E402

ENV = {"task": "passage", "dt": 0.1, "max_leader_speed": 4.0, "terminate_on_collision": True}
V1 = {"reward_sharing": "team"}
MAPPO = {**V1, "clearance_weight": 1.0, "clearance_distance": 0.25}


#: Each measured env after v0: its VecEnv builder and its reward arguments.
V1_KINDS = {
    "v1": (make_v1_vec_env, V1),
    "v1 mappo": (make_mappo_vec_env, V1),
    "v1 + clearance": (make_v1_vec_env, MAPPO),
    "v1 mappo + clearance": (make_mappo_vec_env, MAPPO),
}


def make(kind: str, B: int):
    if kind == "v0":
        return make_sb3_vec_env("leader", B, seed=0, infos="episode", **ENV)
    make_v, reward = V1_KINDS[kind]
    return make_v("leader", B, seed=0, infos="episode", **ENV, **reward)


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--formations", type=int, default=32)
    ap.add_argument("--seconds", type=float, default=2.0, help="per measurement")
    ap.add_argument("--rounds", type=int, default=3)
    args = ap.parse_args(argv)
    B = args.formations
    kinds = ("v0", *V1_KINDS)
    envs = {k: make(k, B) for k in kinds}
    steps = {k: stepper(v) for k, v in envs.items()}
    best = dict.fromkeys(kinds, 0.0)
    for _ in range(args.rounds):
        for k in kinds:
            best[k] = max(best[k], rate(steps[k], args.seconds) * envs[k].num_envs)
    print(f"passage, leader group, B = {B} formations ({envs['v0'].num_envs} sub-envs)")
    print("| env | leader agent-steps/s | / v0 |")
    print("|---|---:|---:|")
    for k in kinds:
        print(f"| {k} | {best[k]:,.0f} | {best[k] / best['v0']:.2f} |")


if __name__ == "__main__":
    main()

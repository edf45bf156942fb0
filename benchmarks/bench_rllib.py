"""Env steps per second sampled by RLlib with our env, beside the SB3 path (same run).

Run (in ``.venv-rllib``, which has ray[rllib] and stable-baselines3)::

    OPENBLAS_NUM_THREADS=1 python benchmarks/bench_rllib.py [--steps 4000] [--json FILE]

Every row samples the ``track`` task with the three leader agents learning (followers
analytical) and a freshly initialised 64x64 MLP policy, on one core (one torch thread),
counting env steps (formation steps; agent steps are 3x that):

* RLlib: PPO's local ``MultiAgentEnvRunner.sample`` (``num_env_runners=0``) over
  :class:`~cplx_marl.envs.rllib.FormationManeuverRLlibEnv`, 1 and 8 envs per runner;
  one shared policy, connectors and episode bookkeeping included.
* SB3: ``model.predict`` + ``venv.step`` over the SB3 training env,
  :func:`cplx_marl.envs.vector.make_sb3_vec_env` (sub-envs = (formation, leader) pairs) if
  that module exists, and over a ``DummyVecEnv`` of
  :class:`~cplx_marl.envs.wrappers.LeaderGroupEnv` (joint leader policy).
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import time

os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

ENV = {"task": "track"}


def rllib_rate(envs: int, steps: int) -> float:
    """Env steps/s of RLlib's local EnvRunner with ``envs`` vectorised formations."""
    from cplx_marl.training.rllib import RLlibConfig, build_algorithm_config

    cfg = RLlibConfig(
        task="track",
        group="leader",
        num_envs_per_env_runner=envs,
        n_steps=50,
        eval_freq=0,
        checkpoint_freq=0,
    )
    algo = build_algorithm_config(cfg).build_algo()
    try:
        runner = algo.env_runner
        runner.sample(num_timesteps=200 * envs)  # warm-up: first resets, torch kernels
        t0 = time.perf_counter()
        episodes = runner.sample(num_timesteps=steps)
        wall = time.perf_counter() - t0
        return sum(e.env_steps() for e in episodes) / wall
    finally:
        algo.stop()


def _sb3_rate(venv, formations: int, steps: int) -> float:
    from stable_baselines3 import PPO

    model = PPO("MlpPolicy", venv, policy_kwargs={"net_arch": [64, 64]}, device="cpu", seed=0)
    obs = venv.reset()
    for _ in range(50):
        obs, *_ = venv.step(model.predict(obs)[0])
    n = max(steps // formations, 1)
    t0 = time.perf_counter()
    for _ in range(n):
        obs, *_ = venv.step(model.predict(obs)[0])
    wall = time.perf_counter() - t0
    venv.close()
    return n * formations / wall


def sb3_vector_rate(formations: int, steps: int) -> float | None:
    """Env steps/s of SB3 on ``make_sb3_vec_env`` (None if that module does not exist)."""
    try:
        from cplx_marl.envs.vector import make_sb3_vec_env
    except ImportError:
        return None
    return _sb3_rate(make_sb3_vec_env("leader", formations, seed=0, **ENV), formations, steps)


def sb3_joint_rate(formations: int, steps: int) -> float:
    """Env steps/s of SB3 on a ``DummyVecEnv`` of ``LeaderGroupEnv``."""
    from stable_baselines3.common.vec_env import DummyVecEnv

    from cplx_marl.envs.wrappers import LeaderGroupEnv

    venv = DummyVecEnv([lambda: LeaderGroupEnv(**ENV) for _ in range(formations)])
    venv.seed(0)
    return _sb3_rate(venv, formations, steps)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--steps", type=int, default=4000, help="env steps timed per row")
    ap.add_argument("--json", help="also write the rows to this JSON file")
    args = ap.parse_args()

    import ray
    import torch

    torch.set_num_threads(1)
    ray.init(address="local", num_cpus=2, include_dashboard=False, log_to_driver=False)
    rows = []
    try:
        for envs in (1, 8):
            rows.append(
                ("RLlib MultiAgentEnvRunner (shared policy)", envs, rllib_rate(envs, args.steps))
            )
    finally:
        ray.shutdown()
    for envs in (1, 8):
        rows.append(
            ("SB3 make_sb3_vec_env (shared policy)", envs, sb3_vector_rate(envs, args.steps))
        )
        rows.append(
            ("SB3 DummyVecEnv(LeaderGroupEnv) (joint)", envs, sb3_joint_rate(envs, args.steps))
        )

    import ray.rllib
    import stable_baselines3

    print(
        f"# {platform.processor() or platform.machine()}, {os.cpu_count()} cores, torch "
        f"{torch.__version__} (1 thread), ray {ray.__version__}, SB3 "
        f"{stable_baselines3.__version__}; track, 3 leader agents, {args.steps} steps/row\n"
    )
    print("| sampler | formations | env steps/s | agent steps/s |")
    print("|---|---:|---:|---:|")
    for name, envs, rate in rows:
        if rate is None:
            print(f"| {name} | {envs} | - (no cplx_marl.envs.vector) | - |")
        else:
            print(f"| {name} | {envs} | {rate:.0f} | {3 * rate:.0f} |")
    if args.json:
        with open(args.json, "w") as fh:
            json.dump(
                [{"sampler": n, "formations": e, "env_steps_per_s": r} for n, e, r in rows],
                fh,
                indent=2,
            )


if __name__ == "__main__":
    main()

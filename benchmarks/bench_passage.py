"""Throughput of task ``passage`` beside ``track`` at B formations: vector env and state().

Run: ``OPENBLAS_NUM_THREADS=1 python benchmarks/bench_passage.py [--formations 256]
[--seconds 2]``. Measures, per task:

* the SB3 ``VecEnv`` of the follower group (``make_sb3_vec_env("follower", B)``) with
  scripted leaders and with leader agents driven by the analytical leader baselines, on a
  pool of pre-drawn random follower actions (policy time excluded): agent-steps/s counts
  the follower sub-envs stepped (B x followers per step);
* ``FormationBatch.step`` + ``observe`` alone, and ``FormationBatch.state()``, in ms per call.

Rates are per CPU-second of this process (``time.process_time``), the best of a few
windows, as ``cplx-marl bench`` measures them.
"""

from __future__ import annotations

import argparse
import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
os.environ.setdefault("OMP_NUM_THREADS", "1")


from cplx_marl.baselines.vector import make_sb3_vec_env  # noqa: E402
from cplx_marl.envs.batched import FormationBatch  # noqa: E402
from cplx_marl.envs.config import FormationManeuverConfig  # noqa: E402
from cplx_marl.training.bench import cpu_rate as rate  # noqa: E402
from cplx_marl.training.bench import engine_stepper, vec_env_stepper  # noqa: E402


def vec_env_rate(task: str, leaders: str, B: int, seconds: float) -> float:
    venv = make_sb3_vec_env("follower", B, seed=0, task=task, leaders=leaders, infos="episode")
    return rate(vec_env_stepper(venv), seconds) * venv.num_envs


def engine_times(task: str, B: int, seconds: float) -> tuple[float, float]:
    eng = FormationBatch(
        FormationManeuverConfig.from_kwargs(task=task, leaders="scripted", followers="agents"),
        num_formations=B,
    )
    step = engine_stepper(eng)
    step_ms = 1e3 / rate(step, seconds)
    state_ms = 1e3 / rate(eng.state, seconds)
    return step_ms, state_ms


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--formations", type=int, default=256)
    ap.add_argument("--seconds", type=float, default=2.0, help="per measurement")
    args = ap.parse_args(argv)
    B, sec = args.formations, args.seconds
    print(f"B = {B}, follower group (agent-steps/s = follower sub-env steps/s)")
    print("| task | leaders | follower agent-steps/s | engine step+observe ms | state() ms |")
    print("|---|---|---|---|---|")
    for task in ("track", "passage"):
        step_ms, state_ms = engine_times(task, B, sec)
        for leaders in ("scripted", "agents"):
            aps = vec_env_rate(task, leaders, B, sec)
            extra = f"{step_ms:.3f} | {state_ms:.3f}" if leaders == "scripted" else " | "
            print(f"| {task} | {leaders} | {aps:,.0f} | {extra} |", flush=True)


if __name__ == "__main__":
    main()

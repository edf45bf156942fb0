r"""``cplx-marl bench --benchmarl``: BenchMARL MAPPO collection frames/s, ours beside VMAS.

Every row is one BenchMARL ``Experiment`` with the same config (MAPPO, BenchMARL's default
MLP actor and critic, shared parameters within a group, CPU, one torch thread, the same
``num_envs``, default 1024, and 50 steps per batch, episodes of 100 steps), whose
``SyncDataCollector`` is iterated: one warm-up batch, then the timed batches (policy forward
passes, env steps, resets and the ``RewardSum`` transform included; no training). A frame
is one env (formation, VMAS world) advanced by one step, as BenchMARL counts them.

* ``ours batched``: :class:`~cplx_marl.envs.benchmarl.FormationManeuverTask` ``TRACK``
  (3 leaders + 3 followers learn, two groups) on the native batched env, batch size
  ``(num_envs,)``;
* ``ours serial``: the same task with ``batched=False``: ``PettingZooWrapper`` over
  ``parallel_env``, stacked by BenchMARL in a ``SerialEnv`` of ``num_envs`` copies (5 steps
  per batch: about 300 frames/s, and the cost of a frame does not depend on the batch);
* ``VMAS navigation`` and ``VMAS simple_spread``: BenchMARL's ``VmasTask`` with
  ``n_agents=6``, ``max_steps=100`` (the rest BenchMARL's task YAML), on the CPU.

The anchors (``benchmarl``, ``vmas``) are required: :mod:`cplx_marl.training.bench` imports
them before the section and passes its ``_measure``, so a missing or failing one is an
``AnchorError`` (exit code 2), not "n/a". (This module does not import ``bench``: no cycle.)
"""

from __future__ import annotations

import time
from collections.abc import Callable
from typing import Any

#: Rows of the table: (label, kind, agents per env).
ROWS = (
    ("ours batched (FormationTorchRLEnv), track", "ours", 6),
    ("ours serial (PettingZooWrapper in SerialEnv), track", "serial", 6),
    ("VMAS navigation (CPU)", "navigation", 6),
    ("VMAS simple_spread (CPU)", "simple_spread", 6),
)


def _task(kind: str, max_steps: int):
    if kind in ("ours", "serial"):
        from cplx_marl.envs.benchmarl import FormationManeuverTask

        return FormationManeuverTask.TRACK.get_task(
            {"max_steps": max_steps, "batched": kind == "ours"}
        )
    from benchmarl.environments import VmasTask

    task = getattr(VmasTask, kind.upper()).get_from_yaml()
    task.config.update({"n_agents": 6, "max_steps": max_steps})
    return task


def collection_rate(
    kind: str, num_envs: int, steps: int, batches: int, max_steps: int = 100
) -> dict[str, float]:
    """Frames/s (wall and CPU) of BenchMARL MAPPO collection on one row's env."""
    import torch

    from cplx_marl.envs.benchmarl import _make_experiment, experiment_config

    torch.set_num_threads(1)
    frames_per_batch = num_envs * steps
    cfg = experiment_config(
        frames=frames_per_batch * (batches + 1),
        num_envs=num_envs,
        frames_per_batch=frames_per_batch,
    )
    cfg.loggers = []
    experiment = _make_experiment(_task(kind, max_steps), "mappo", cfg, seed=0)
    env = experiment.collector.env
    env_cpu = [0.0]
    inner = env.step_and_maybe_reset

    def timed(*args, **kwargs):  # the env's share: step, partial reset, transforms
        t0 = time.process_time()
        try:
            return inner(*args, **kwargs)
        finally:
            env_cpu[0] += time.process_time() - t0

    env.step_and_maybe_reset = timed
    collector = iter(experiment.collector)
    next(collector)  # warm-up
    env_cpu[0] = 0.0
    frames, wall0, cpu0 = 0, time.perf_counter(), time.process_time()
    for _ in range(batches):
        frames += next(collector).numel()
    wall, cpu = time.perf_counter() - wall0, time.process_time() - cpu0
    batch_size = list(env.batch_size)
    experiment.collector.shutdown()
    return {
        "frames": frames,
        "wall_fps": frames / wall,
        "cpu_fps": frames / cpu,
        "env_share": env_cpu[0] / cpu,
        "env_cpu_fps": frames / max(env_cpu[0], 1e-9),
        "batch_size": batch_size,
    }


#: Packages whose versions the section prints (benchmarl and vmas are the anchors).
PACKAGES = ("benchmarl", "torchrl", "tensordict", "vmas", "torch")


def _fmt(x: float) -> str:
    return format(x, ",.0f")


def _ratio(a: float, b: float) -> str:
    return f"{a / b:.1f}x"


def run(
    versions: dict[str, str],
    measure: Callable[[str, Callable[[], Any]], Any],
    quick: bool = False,
    num_envs: int | None = None,
) -> dict[str, Any]:
    """Measure every row of :data:`ROWS`; prints the table, returns the numbers.

    ``measure(anchor, fn)`` runs an anchor's row (``bench._measure``: a failure becomes an
    ``AnchorError`` naming the anchor); ``versions`` are printed.
    """
    num_envs = num_envs or (64 if quick else 1024)
    steps, batches = (10, 1) if quick else (50, 2)
    serial_steps = max(2, steps // 10)  # ~300 frames/s: a shorter batch, same per-frame cost
    print("BenchMARL section: " + "; ".join(f"{k} {v}" for k, v in versions.items()))
    print(
        f"MAPPO collection, num_envs={num_envs}, {steps} steps per batch ({serial_steps} "
        f"for the serial path), {batches} timed batch(es) after a warm-up, one torch thread"
    )
    rows = []
    for label, kind, agents in ROWS:
        n = serial_steps if kind == "serial" else steps
        if kind in ("ours", "serial"):
            r = collection_rate(kind, num_envs, n, batches)
        else:
            r = measure(
                f"'vmas' ({kind} through BenchMARL)",
                lambda kind=kind, n=n: collection_rate(kind, num_envs, n, batches),
            )
        rows.append(
            {
                "env": label,
                "kind": kind,
                "agents": agents,
                "num_envs": num_envs,
                "steps_per_batch": n,
                **r,
            }
        )
    by = {r["kind"]: r for r in rows}
    print("\n## BenchMARL MAPPO collection (frames/s; a frame = one env advanced one step)\n")
    print(
        "| env | agents | envs | frames/s (wall) | frames/s (CPU) | vs VMAS navigation | "
        "vs VMAS simple_spread | vs ours serial | env share of CPU | env-only frames/s "
        "(CPU) | env-only vs VMAS navigation |"
    )
    print("|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|")
    nav = by["navigation"]
    for r in rows:
        c = r["cpu_fps"]
        print(
            f"| {r['env']} | {r['agents']} | {r['num_envs']} | {_fmt(r['wall_fps'])} | "
            f"{_fmt(c)} | {_ratio(c, nav['cpu_fps'])} | "
            f"{_ratio(c, by['simple_spread']['cpu_fps'])} | "
            f"{_ratio(c, by['serial']['cpu_fps'])} | {r['env_share']:.0%} | "
            f"{_fmt(r['env_cpu_fps'])} | {_ratio(r['env_cpu_fps'], nav['env_cpu_fps'])} |"
        )
    print(
        "\nRatios are of CPU frames/s (this process's CPU time: robust to other load on a "
        "shared machine). 'env share' is the CPU in the env's step_and_maybe_reset (step, "
        "partial resets, RewardSum); the rest is the policy (the same MAPPO actor for all "
        "rows) and the collector. 'env-only' divides the frames by the env's CPU alone."
    )
    return {"versions": versions, "num_envs": num_envs, "batches": batches, "rows": rows}

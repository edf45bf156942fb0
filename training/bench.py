r"""``cplx-marl bench``: throughput of our envs beside MPE2 and VMAS, measured in one run.

Sections (all on this machine, in this process unless stated):

1. Env throughput. Our PettingZoo env (``parallel_env``, 3 leader + 3 follower agents), our
   batched engine (:class:`~cplx_marl.envs.batched.FormationBatch`, same 6 agents) at
   B = 1, 64, 1024, 4096 with auto-reset, our SB3 ``VecEnv``, MPE2 ``simple_spread_vN``
   (the highest version the installed ``mpe2`` has; N = 6, continuous) and VMAS
   ``navigation`` and ``simple_spread`` (CPU, 6 agents, num_envs 1 and 1024); every env gets
   pre-drawn random actions, so policy time is excluded. Printed: the version of every
   anchor (package and env), env-steps/s (one formation / one MPE world advanced by one
   step), agent-steps/s (times the agents per env) and the ratios to the anchors.
2. A bare numpy bound at B = 1024: the arithmetic of one batched step of the same config
   (velocity update, pairwise distances, e_F, tracking errors, rewards, both observation
   blocks) written as straight-line numpy on preallocated arrays, with the engine's own
   precomputed tables (pair incidence, e_F map, follower-observation map, reference table),
   and none of the engine's bookkeeping (dicts, validation, auto-reset, infos).
3. One step at n = 100, 1,000, 10,000 agents (random layered formations,
   :func:`cplx_marl.large.random_layered_formation`): the core step (leaders by the exact
   flow of eq. vi2, followers by the exact ff1 step, sparse beyond 400 followers), the ff3
   backward-Euler step (whatever :mod:`cplx_marl.prox` costs today) and the whole env step.
4. Resident memory of the batched engine at B = 4096 (a fresh subprocess: VmRSS before and
   after building and stepping it, and the tracemalloc peak).
5. PPO training throughput (timesteps/s, one torch thread) through our VecEnv and through
   SuperSuit's ``pettingzoo_env_to_vec_env_v1`` + ``concat_vec_envs_v1`` (with the seed and
   truncation fixes of :func:`cplx_marl.envs.vector.supersuit_vec_env`).

6. ``--benchmarl`` (this section alone): BenchMARL MAPPO collection frames/s on our batched
   TorchRL env, on VMAS ``navigation`` and ``simple_spread`` and on our env through
   ``PettingZooWrapper`` in a ``SerialEnv``, same BenchMARL config and ``num_envs``
   (:mod:`cplx_marl.training.bench_benchmarl`; needs the ``[benchmarl]`` extra, and its
   anchors benchmarl and vmas are required as the others are).

Run ``cplx-marl bench`` (or ``python -m cplx_marl.training.bench``); ``--quick`` for a smoke
run. The anchors are the ``[bench]`` extra (mpe2, vmas, supersuit): if one cannot be imported
or measured the command stops with a message naming it and exit code 2 (before the run when
it is missing); "VMAS 1024" in the ratios is ``navigation``. Rates are per CPU-second of this
process, best of a few windows (robust to other load on a shared machine). BLAS and torch use
one thread (on two shared cores OpenBLAS threads can make a small product 200x slower); the
command re-executes itself with ``OPENBLAS_NUM_THREADS=1`` if needed.
"""

# ruff: noqa: N803, N806  (batch size B and the paper's symbols F, E, L, p_L, e_F as in the core)

from __future__ import annotations

import argparse
import importlib
import json
import os
import pkgutil
import re
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

from .arguments import output_file

THREAD_VARS = ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS")

#: The anchor packages of the ``[bench]`` extra; a missing one is an error, not "n/a".
ANCHOR_PACKAGES = ("mpe2", "vmas", "supersuit")
#: The bound's row: :class:`~cplx_marl.training.bench_bound.MinimalTrackEnv`.
BOUND_ROW = "minimal ParallelEnv bound (same arithmetic, 3 leaders + 3 followers)"
#: The VMAS scenarios measured (6 agents each, same settings).
VMAS_SCENARIOS = ("navigation", "simple_spread")
EXIT_ANCHOR = 2


class AnchorError(RuntimeError):
    """An anchor of the ``[bench]`` extra cannot be imported or measured."""


def _import_anchor(name: str):
    try:
        return importlib.import_module(name)
    except Exception as exc:  # ImportError, or a broken install failing at import
        raise AnchorError(
            f"anchor {name!r} cannot be imported ({type(exc).__name__}: {exc}); "
            "install the [bench] extra: pip install -e '.[bench]'"
        ) from exc


def mpe2_simple_spread() -> str:
    """Name of the highest ``simple_spread_vN`` module of the installed ``mpe2``."""
    mpe2 = _import_anchor("mpe2")
    found = {}
    for mod in pkgutil.iter_modules(getattr(mpe2, "__path__", [])):
        hit = re.fullmatch(r"simple_spread_v(\d+)", mod.name)
        if hit:
            found[int(hit.group(1))] = mod.name
    if not found:
        raise AnchorError(
            f"anchor 'mpe2' {_version('mpe2')} has no simple_spread_vN module "
            f"(looked in {list(getattr(mpe2, '__path__', []))})"
        )
    return found[max(found)]


def _version(package: str) -> str:
    from importlib import metadata

    try:
        return metadata.version(package)
    except metadata.PackageNotFoundError:
        return str(getattr(sys.modules.get(package), "__version__", "unknown"))


def anchor_versions() -> dict[str, str]:
    """``{package: "version (envs)"}`` of every anchor; AnchorError if one is missing."""
    out = {}
    for name in ANCHOR_PACKAGES:
        _import_anchor(name)
        out[name] = _version(name)
    out["mpe2"] += f" ({mpe2_simple_spread()})"
    out["vmas"] += f" ({', '.join(VMAS_SCENARIOS)})"
    out["supersuit"] += " (pettingzoo_env_to_vec_env_v1, concat_vec_envs_v1)"
    return out


def _measure(anchor: str, fn: Callable[[], Any]) -> Any:
    """``fn()``; any failure of an anchor's own code becomes an AnchorError naming it."""
    try:
        return fn()
    except AnchorError:
        raise
    except Exception as exc:
        raise AnchorError(
            f"anchor {anchor} cannot be measured ({type(exc).__name__}: {exc})"
        ) from exc


def cpu_rate(
    fn: Callable[[], object], seconds: float, min_calls: int = 3, windows: int = 4
) -> float:
    """Calls per second of ``fn``: the best of ``windows`` windows of ``seconds / windows``.

    Time is this process's CPU time (``time.process_time``; every library runs on one
    thread), so other processes on a shared machine do not count against a cell, and the
    best window estimates the uncontended speed. One warm-up call is not timed.
    """
    fn()
    best = 0.0
    for _ in range(windows):
        calls, t0 = 0, time.process_time()
        while calls < min_calls or time.process_time() - t0 < seconds / windows:
            fn()
            calls += 1
        best = max(best, calls / max(time.process_time() - t0, 1e-9))
    return best


# ---------------------------------------------------------------------- section 1
def _ours_pettingzoo(seconds: float, **kw) -> float:
    from cplx_marl.envs import formation_maneuver_v0 as fm

    return _parallel_env_rate(fm.parallel_env(**kw), -1.0, seconds)


def _parallel_env_rate(env, low: float, seconds: float) -> float:
    """Env steps/s of any PettingZoo ParallelEnv on a pool of 64 random joint actions in
    ``[low, 1]``, resetting when the episode ends: the same loop for ours and for MPE2."""
    return cpu_rate(parallel_env_stepper(env, low), seconds)


def interleaved_rates(
    steppers: dict[str, Callable[[], object]], seconds: float, windows: int = 8
) -> dict[str, float]:
    """Calls per second of each stepper, best of ``windows`` windows taken in turn (one
    window of each, then the next round), so that load on a shared machine hits all alike."""
    best = dict.fromkeys(steppers, 0.0)
    for fn in steppers.values():
        fn()  # warm-up, not timed
    for _ in range(windows):
        for name, fn in steppers.items():
            best[name] = max(best[name], cpu_rate(fn, seconds / windows, windows=1))
    return best


def parallel_env_stepper(env, low: float) -> Callable[[], None]:
    """One step of ``env`` on a pool of 64 pre-drawn random joint actions in ``[low, 1]``,
    resetting when the episode ends (the loop of :func:`_parallel_env_rate`)."""
    import numpy as np

    env.reset(seed=0)
    rng = np.random.default_rng(0)
    pool = [
        {
            a: rng.uniform(low, 1, env.action_space(a).shape).astype(np.float32)
            for a in env.possible_agents
        }
        for _ in range(64)
    ]
    k = [0]

    def step():
        env.step(pool[k[0] % 64])
        k[0] += 1
        if not env.agents:
            env.reset()

    return step


def _engine(B: int, seconds: float) -> float:

    from cplx_marl.envs.batched import FormationBatch
    from cplx_marl.envs.config import FormationManeuverConfig

    eng = FormationBatch(FormationManeuverConfig.from_kwargs(followers="agents"), B)
    return cpu_rate(engine_stepper(eng), seconds)


def engine_stepper(eng) -> Callable[[], None]:
    """One engine step + observe on a pool of pre-drawn random actions (policy time left
    out), resetting the formations that ended: the engine's own loop, for timing."""
    import numpy as np

    B = eng.B
    eng.reset(None, list(range(B)))
    rng = np.random.default_rng(0)
    pool = [
        {k: rng.uniform(-1, 1, (B, eng.counts[k], eng.action_sizes[k])) for k in eng.kinds}
        for _ in range(8)
    ]
    k = [0]

    def step() -> None:
        res = eng.step(pool[k[0] % 8])
        k[0] += 1
        eng.observe()
        ended = res.terminated | res.truncated
        if ended.any():
            eng.reset(np.flatnonzero(ended))

    return step


def vec_env_stepper(venv) -> Callable[[], None]:
    """One SB3 ``VecEnv`` step on a pool of pre-drawn random actions (policy time left out;
    the VecEnv auto-resets): the loop the VecEnv benchmarks time."""
    import numpy as np

    venv.reset()
    rng = np.random.default_rng(0)
    pool = [rng.uniform(-1, 1, (venv.num_envs, venv.action_space.shape[0])) for _ in range(8)]
    k = [0]

    def step() -> None:
        venv.step(pool[k[0] % 8])
        k[0] += 1

    return step


class _RandomPolicy:
    """A vectorised stand-in policy: ``predict(obs)`` returns uniform actions for the batch."""

    def __init__(self, size: int) -> None:
        import numpy as np

        self.size, self.rng = size, np.random.default_rng(0)

    def predict(self, obs, deterministic: bool = True):
        return self.rng.uniform(-1, 1, (len(obs), self.size)), None


def _ours_vec_env(B: int, seconds: float, infos: str) -> float:
    import numpy as np

    from cplx_marl.envs.vector import make_sb3_vec_env

    pol = _RandomPolicy(2)
    venv = make_sb3_vec_env(
        "leader",
        B,
        seed=0,
        followers="agents",
        infos=infos,
        other_policies={f"follower_{g}": pol for g in range(3)},
    )
    venv.reset()
    acts = np.random.default_rng(0).uniform(-1, 1, (venv.num_envs, 2))
    return cpu_rate(lambda: venv.step(acts), seconds)


def _mpe_env(name: str):
    _import_anchor("mpe2")
    mod = importlib.import_module(f"mpe2.{name}")
    return mod.parallel_env(N=6, max_cycles=25, continuous_actions=True)


def _mpe(seconds: float, name: str) -> float:
    # MPE2's continuous actions live in [0, 1]
    return _parallel_env_rate(_mpe_env(name), 0.0, seconds)


def _ours_bound_mpe(seconds: float, spread: str) -> dict[str, float]:
    """Env steps/s of our PettingZoo env (3 leader + 3 follower agents), of the minimal
    ParallelEnv bound doing its arithmetic (:mod:`.bench_bound`) and of MPE2, measured in
    turn (:func:`interleaved_rates`) with the loop of :func:`_parallel_env_rate`."""
    from cplx_marl.envs import formation_maneuver_v0 as fm

    from .bench_bound import MinimalTrackEnv

    steppers = {
        "ours": parallel_env_stepper(fm.parallel_env(followers="agents"), -1.0),
        "bound": parallel_env_stepper(MinimalTrackEnv(), -1.0),
        "mpe2": _measure(f"'mpe2' ({spread})", lambda: parallel_env_stepper(_mpe_env(spread), 0.0)),
    }
    return _measure(f"'mpe2' ({spread})", lambda: interleaved_rates(steppers, 3 * seconds))


def _vmas(num_envs: int, seconds: float, scenario: str = "navigation") -> float:
    import torch

    vmas = _import_anchor("vmas")
    torch.set_num_threads(1)
    env = vmas.make_env(
        scenario, num_envs=num_envs, device="cpu", continuous_actions=True, n_agents=6, seed=0
    )
    env.reset()
    gen = torch.Generator().manual_seed(0)
    acts = [torch.rand((num_envs, 2), generator=gen) * 2 - 1 for _ in env.agents]
    return cpu_rate(lambda: env.step(acts), seconds)


# ---------------------------------------------------------------------- section 2
def _bare_numpy(B: int, seconds: float) -> float:
    """The arithmetic of one batched step (module docstring, section 2) on (B, 6, 2) arrays."""
    import numpy as np

    from cplx_marl.envs.batched import FormationBatch
    from cplx_marl.envs.config import FormationManeuverConfig

    eng = FormationBatch(FormationManeuverConfig.from_kwargs(followers="agents"), 1)
    n, m, d, dt = eng.n, eng.m, eng.dim, eng.dt
    eng.observe()  # builds the follower-observation map
    L, c = eng.obs_model._linear
    E = eng.follower_errors.map
    inc, pi, pj = eng.proximity.incidence, eng.proximity.i, eng.proximity.j
    table_p, table_v = eng.reference._world[:, 0], eng.reference._world[:, 1]
    speed = np.array([eng.max_leader_speed] * m + [eng.max_follower_speed] * (n - m))[:, None]
    r2 = eng.safety_radius**2
    w = eng.config.reward_weights
    rng = np.random.default_rng(0)
    x = np.repeat(eng.x[:1], B, axis=0) + rng.normal(size=(B, n, d))
    v = np.zeros_like(x)
    steps = np.zeros(B, dtype=np.int64)
    acts = rng.uniform(-1, 1, (B, n, d))
    obs_l = np.empty((B, m, eng.obs_model.size("leader")), dtype=np.float32)
    xv = np.empty((B, 2 * n * d))
    nominal = eng.nominal[:m]
    state = {"x": x}

    def step():
        x = state["x"]
        a = np.clip(acts, -1.0, 1.0)
        x_new = x + (dt * speed) * a
        np.subtract(x_new, x, out=v)
        np.divide(v, dt, out=v)
        x = state["x"] = x_new
        steps[:] += 1
        diff = x[:, pi] - x[:, pj]
        d2 = np.einsum("bpk,bpk->bp", diff, diff)
        collide = ((d2 < r2).astype(float) @ inc) > 0
        np.sqrt(d2.min(axis=1))
        comp = (x.reshape(B, -1) @ E).reshape(B, n - m, -1)
        eF = np.sqrt(np.einsum("bic,bic->bi", comp, comp))
        k = np.minimum(steps, len(table_p) - 1)
        tgt, dtgt = table_p[k], table_v[k]
        dL = x[:, :m] - tgt
        errL = np.sqrt(np.einsum("bik,bik->bi", dL, dL))
        eff = np.einsum("bik,bik->bi", a, a)
        -w.tracking * errL + np.where(collide[:, :m], -w.collision, 0.0) - w.effort * eff[:, :m]
        -w.tracking * eF + np.where(collide[:, m:], -w.collision, 0.0) - w.effort * eff[:, m:]
        obs_l[..., :d] = x[:, :m]
        obs_l[..., d : 2 * d] = nominal
        obs_l[..., 2 * d] = (steps * dt)[:, None]
        obs_l[..., 2 * d + 1 : 3 * d + 1] = tgt - x[:, :m]
        obs_l[..., 3 * d + 1 :] = dtgt
        xv[:, : n * d] = x.reshape(B, -1)
        xv[:, n * d :] = v.reshape(B, -1)
        (xv @ L + c).astype(np.float32)
        steps >= eng.max_cycles  # noqa: B015 - the truncation test of a real step

    return cpu_rate(step, seconds)


# ---------------------------------------------------------------------- section 3
def _scaling(n: int, seconds: float) -> dict[str, float]:
    """Milliseconds per step at n agents: core ff1 step, core ff3 step, whole env step."""
    import numpy as np

    from cplx_marl import dynamics as dyn
    from cplx_marl.envs.batched import FormationBatch
    from cplx_marl.envs.config import FormationManeuverConfig
    from cplx_marl.large import large_scenario, random_layered_formation
    from cplx_marl.simulate import FollowerController

    F = random_layered_formation(n, seed=0)
    rng = np.random.default_rng(0)
    p = F.r + 0.1 * (rng.normal(size=F.n) + 1j * rng.normal(size=F.n))
    tgt = F.r[: F.m]
    out: dict[str, float] = {"n": n, "sparse": bool(F.sparse)}
    for law, gain in (("ff1", 2.0), ("ff3", 5.0)):
        ctrl = FollowerController(F, law, gain, "exact")
        state = {"p": p, "k": 0}

        def step(ctrl=ctrl, state=state):
            q, k = state["p"], state["k"]
            p_L = dyn.leader_exact_step(
                q[: F.m], tgt * (1 + 1e-3 * k), tgt * (1 + 1e-3 * (k + 1)), 0.01
            )
            state["p"] = np.concatenate([p_L, ctrl.step(q, p_L, 0.01)])
            state["k"] = k + 1

        out[f"core_{law}_ms"] = 1e3 / cpu_rate(
            step,
            seconds if law == "ff1" else 0.2 * seconds,
            min_calls=3 if law == "ff1" else 1,
            windows=4 if law == "ff1" else 2,
        )
        if law == "ff3":
            out["ff3_newton_iterations"] = dyn.last_prox_stats.newton_iterations
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / f"large_{n}.toml"
        path.write_text(large_scenario(F).to_toml())
        eng = FormationBatch(
            FormationManeuverConfig.from_kwargs(
                scenario=str(path), follower_law="ff1", safety_radius=0.05
            ),
            1,
        )
    eng.reset(None, [0])
    acts = {"leader": np.full((1, eng.m, 2), 0.1)}

    def env_step():
        eng.step(acts)
        eng.observe()

    out["env_ff1_ms"] = 1e3 / cpu_rate(env_step, seconds)
    return out


# ---------------------------------------------------------------------- section 4
MEMORY_PROBE = r"""
import json, sys, tracemalloc
def rss():
    for line in open("/proc/self/status"):
        if line.startswith("VmRSS:"):
            return int(line.split()[1]) / 1024.0
import numpy as np
from cplx_marl.envs.batched import FormationBatch
from cplx_marl.envs.config import FormationManeuverConfig
cfg = FormationManeuverConfig.from_kwargs(followers="agents")
FormationBatch(cfg, 1)  # imports, scenario and table caches warm
before = rss()
tracemalloc.start()
B = int(sys.argv[1])
eng = FormationBatch(cfg, B)
eng.reset(None, list(range(B)))
acts = {k: np.zeros((B, eng.counts[k], eng.action_sizes[k])) for k in eng.kinds}
for _ in range(10):
    eng.step(acts)
    eng.observe()
peak = tracemalloc.get_traced_memory()[1] / 2**20
print(json.dumps({"rss_delta_mb": rss() - before, "rss_mb": rss(), "tracemalloc_peak_mb": peak}))
"""


def _memory(B: int) -> dict[str, float]:
    res = subprocess.run(
        [sys.executable, "-c", MEMORY_PROBE, str(B)],
        capture_output=True,
        text=True,
        check=True,
        env=os.environ.copy(),
    )
    return json.loads(res.stdout.strip().splitlines()[-1])


# ---------------------------------------------------------------------- section 5
def _ppo(formations: int, n_steps: int, iterations: int) -> dict[str, float | None]:
    import torch
    from stable_baselines3 import PPO

    from cplx_marl.envs.vector import make_sb3_vec_env, supersuit_vec_env

    torch.set_num_threads(1)
    kw = dict(follower_law="ff1")
    out: dict[str, float | None] = {}
    _import_anchor("supersuit")
    venvs = {
        "ours": lambda: make_sb3_vec_env("leader", formations, infos="episode", **kw),
        "supersuit": lambda: supersuit_vec_env(formations, **kw),
    }

    def learn(make) -> tuple[float, int]:
        venv = make()
        model = PPO(
            "MlpPolicy",
            venv,
            n_steps=n_steps,
            batch_size=n_steps * venv.num_envs // 4,
            n_epochs=2,
            seed=0,
            verbose=0,
        )
        total = iterations * n_steps * venv.num_envs
        t0 = time.process_time()
        model.learn(total)
        return total / (time.process_time() - t0), venv.num_envs

    out["ours"], out["ours_num_envs"] = learn(venvs["ours"])
    out["supersuit"], out["supersuit_num_envs"] = _measure(
        "'supersuit' (PPO through supersuit_vec_env)", lambda: learn(venvs["supersuit"])
    )
    return out


# ---------------------------------------------------------------------- report
def _fmt(x: float | None, spec: str = ",.0f") -> str:
    return "n/a" if x is None else format(x, spec)


def _ratio(a: float | None, b: float | None) -> str:
    return "n/a" if a is None or b is None else f"{a / b:.1f}x"


def run(quick: bool = False, seconds: float | None = None) -> dict:
    """Run every section; returns the measurements (and prints the tables)."""
    sec = seconds if seconds is not None else (0.3 if quick else 2.0)
    batches = (1, 64, 1024) if quick else (1, 64, 1024, 4096)
    anchors = anchor_versions()  # fails before the run if an anchor is missing
    spread = mpe2_simple_spread()
    print("Anchors: " + "; ".join(f"{k} {v}" for k, v in anchors.items()))
    rows: list[tuple[str, int, int, float | None]] = []  # name, agents per env, envs, env-steps/s
    pz = _ours_bound_mpe(sec, spread)  # in turn: the ratios hold under shared load
    mpe = pz["mpe2"]
    rows.append(("ours PettingZoo parallel_env (3 leaders + 3 followers)", 6, 1, pz["ours"]))
    rows.append((BOUND_ROW, 6, 1, pz["bound"]))
    rows.append(
        ("ours PettingZoo parallel_env (3 leaders, ff3 followers)", 3, 1, _ours_pettingzoo(sec))
    )
    for B in batches:
        rows.append((f"ours batched engine B={B} (6 agents)", 6, B, B * _engine(B, sec)))
    for infos in ("full", "episode"):
        rows.append(
            (
                f"ours SB3 VecEnv B=1024 leader group, infos={infos}",
                6,
                1024,
                1024 * _ours_vec_env(1024, sec, infos),
            )
        )
    rows.append((f"MPE2 {spread} (N=6)", 6, 1, mpe))
    vmas_rows = {}
    for scenario in VMAS_SCENARIOS:
        for ne in (1, 1024):
            r = ne * _measure(
                f"'vmas' ({scenario}, num_envs={ne})",
                lambda ne=ne, scenario=scenario: _vmas(ne, sec, scenario),
            )
            vmas_rows[scenario, ne] = r
            rows.append((f"VMAS {scenario} CPU num_envs={ne} (6 agents)", 6, ne, r))
    bare = 1024 * _bare_numpy(1024, sec)
    rows.append(("bare numpy loop B=1024 (same arithmetic)", 6, 1024, bare))

    vmas_agent = 6 * vmas_rows["navigation", 1024]
    print("\n## Env throughput (random actions, one BLAS/torch thread)\n")
    print(
        "| env | agents | envs | env-steps/s | agent-steps/s | vs MPE2 (env-steps) | "
        "vs VMAS 1024 (agent-steps) | vs bare numpy (agent-steps) |"
    )
    print("|---|---:|---:|---:|---:|---:|---:|---:|")
    table = []
    for name, agents, envs, eps in rows:
        aps = None if eps is None else eps * agents
        table.append(
            {
                "env": name,
                "agents": agents,
                "envs": envs,
                "env_steps_per_s": eps,
                "agent_steps_per_s": aps,
            }
        )
        batched = envs > 1 or name.startswith("VMAS")
        print(
            f"| {name} | {agents} | {envs} | {_fmt(eps)} | {_fmt(aps)} | {_ratio(eps, mpe)} | "
            f"{_ratio(aps, vmas_agent) if batched else '-'} | "
            f"{_ratio(aps, 6 * bare) if envs == 1024 else '-'} |"
        )

    ratio = pz["ours"] / pz["bound"]
    print(
        f"\nours PettingZoo env (3 leaders + 3 followers) / {BOUND_ROW}: {ratio:.2f} "
        "(measured in turn in this run)"
    )

    print("\n## One step at n agents (random layered formations, m = sqrt(n) leaders)\n")
    print(
        "| n | sparse | core vi2 + ff1 (ms) | core vi2 + ff3 (ms) | ff3 Newton its | "
        "env step, ff1 followers (ms) |"
    )
    print("|---:|---|---:|---:|---:|---:|")
    scaling = []
    for n in (100, 1000) if quick else (100, 1000, 10_000):
        s = _scaling(n, sec)
        scaling.append(s)
        print(
            f"| {n:,} | {s['sparse']} | {s['core_ff1_ms']:.3f} | {s['core_ff3_ms']:.2f} | "
            f"{s['ff3_newton_iterations']} | {s['env_ff1_ms']:.2f} |"
        )

    B_mem = 1024 if quick else 4096
    mem = _memory(B_mem)
    print(f"\n## Memory of the batched engine at B = {B_mem} (6 agents, subprocess)\n")
    print(
        f"VmRSS increase {mem['rss_delta_mb']:.1f} MB (total {mem['rss_mb']:.0f} MB), "
        f"tracemalloc peak {mem['tracemalloc_peak_mb']:.1f} MB"
    )

    ppo = _ppo(4 if quick else 16, 32 if quick else 128, 1 if quick else 3)
    print("\n## PPO training throughput (MlpPolicy, one torch thread, track, 3 leader agents)\n")
    print(
        f"ours VecEnv: {_fmt(ppo['ours'])} timesteps/s ({ppo['ours_num_envs']} sub-envs); "
        f"SuperSuit path: {_fmt(ppo.get('supersuit'))} timesteps/s "
        f"({ppo.get('supersuit_num_envs', 'n/a')} sub-envs); ratio "
        f"{_ratio(ppo['ours'], ppo.get('supersuit'))}"
    )
    return {
        "anchors": anchors,
        "throughput": table,
        "ours_over_bound": ratio,
        "scaling": scaling,
        "memory": mem,
        "ppo": ppo,
    }


def run_benchmarl(quick: bool = False, num_envs: int | None = None) -> dict:
    """The ``--benchmarl`` section (:mod:`.bench_benchmarl`); AnchorError if an anchor is
    missing (before the run) or fails."""
    versions = {}
    for name in ("benchmarl", "vmas"):
        try:
            importlib.import_module(name)
        except Exception as exc:  # ImportError, or a broken install failing at import
            raise AnchorError(
                f"anchor {name!r} cannot be imported ({type(exc).__name__}: "
                f"{exc}); the --benchmarl section needs the [bench] and "
                "[benchmarl] extras: pip install -c constraints/torch-cpu.txt "
                "-e '.[bench,benchmarl]'"
            ) from exc
    from . import bench_benchmarl

    for name in bench_benchmarl.PACKAGES:
        versions[name] = _version(name)
    return bench_benchmarl.run(versions, _measure, quick=quick, num_envs=num_envs)


def build_parser(parser: argparse.ArgumentParser | None = None) -> argparse.ArgumentParser:
    """The ``cplx-marl bench`` arguments (on ``parser`` if given, for a sub-command)."""
    ap = parser or argparse.ArgumentParser(
        prog="cplx-marl bench", description=__doc__.splitlines()[0]
    )
    ap.add_argument("--quick", action="store_true", help="smoke run: short cells, small sizes")
    ap.add_argument(
        "--seconds", type=float, default=None, help="time budget per cell (default 2, --quick 0.3)"
    )
    ap.add_argument("--json", type=Path, default=None, help="also write the results here")
    ap.add_argument(
        "--benchmarl",
        action="store_true",
        help="only the BenchMARL section: MAPPO collection frames/s of our batched "
        "env beside VMAS navigation / simple_spread and our serial wrapper "
        "(needs the [benchmarl] extra)",
    )
    ap.add_argument(
        "--num-envs",
        type=int,
        default=None,
        help="--benchmarl: envs per collector (default 1024, --quick 64)",
    )
    return ap


def register(sub) -> argparse.ArgumentParser:
    """Add the ``bench`` sub-command to ``sub`` (an argparse sub-parser action)."""
    p = sub.add_parser(
        "bench",
        help="env throughput beside MPE2 and VMAS, large formations, PPO throughput",
        description=__doc__.splitlines()[0],
    )
    build_parser(p)
    p.set_defaults(func=command)
    return p


def _argv(args: argparse.Namespace) -> list[str]:
    """The options of parsed ``bench`` arguments, to run the bench again in a child process."""
    out = ["--quick"] if args.quick else []
    if args.seconds is not None:
        out += ["--seconds", repr(args.seconds)]
    if args.json is not None:
        out += ["--json", str(args.json)]
    if getattr(args, "benchmarl", False):
        out += ["--benchmarl"]
    if getattr(args, "num_envs", None) is not None:
        out += ["--num-envs", str(args.num_envs)]
    return out


def command(args: argparse.Namespace) -> int:
    """Run the bench for parsed arguments; returns the exit code."""
    if args.json is not None:
        output_file(args.json, "--json")  # before the bench, not after it
    if any(os.environ.get(v) != "1" for v in THREAD_VARS):
        # One thread each, set before numpy and torch start their pools: a child process.
        env = {**os.environ, **dict.fromkeys(THREAD_VARS, "1")}
        cmd = [sys.executable, "-m", "cplx_marl.training.bench", *_argv(args)]
        return subprocess.call(cmd, env=env)
    import warnings

    warnings.filterwarnings("ignore")
    try:
        if getattr(args, "benchmarl", False):
            res = run_benchmarl(quick=args.quick, num_envs=args.num_envs)
        else:
            res = run(quick=args.quick, seconds=args.seconds)
    except AnchorError as exc:
        print(f"cplx-marl bench: {exc}", file=sys.stderr)
        return EXIT_ANCHOR
    if args.json is not None:
        args.json.write_text(json.dumps(res, indent=2, default=str))
    return 0


def main(argv: list[str] | None = None) -> int:
    """``python -m cplx_marl.training.bench``; returns the exit code."""
    return command(build_parser().parse_args(argv))


if __name__ == "__main__":
    sys.exit(main())

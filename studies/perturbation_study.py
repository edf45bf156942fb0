r"""``cplx-marl perturb``: analytical follower laws under perturbations, on many formations.

A sweep over the core's per-agent simulator (:func:`cplx_marl.perturb.simulate_perturbed`):
for every formation case, follower law and perturbation level, ``episodes`` runs with
scripted leaders (eq. vi2) report

==========================  =================================================================
column                      definition
==========================  =================================================================
``steady_state_error``      mean over episodes of the mean over the last 30 % of the steps of
                            mean_i |e_F,i| (eq. eff1) over the live followers (the
                            ``cplx-marl evaluate`` metric of the same name)
``collision_episodes``      fraction of episodes where two live agents came closer than the
                            safety radius (the env's default rule: 1/4 of the nominal
                            minimum distance, at most half the closest targets' distance)
``min_distance``            smallest pairwise distance over all episodes
==========================  =================================================================

Formation cases: ``paper_2d`` (random initial offsets of 0.3 x its nominal minimum distance
per episode) and ``random:N`` (a new formation with N agents per episode, from
:func:`cplx_marl.sampler.sample_scenario` with seeds from ``10**9``, which training never
uses). Laws: ``ff1``, ``ff3`` (sign, explicit), ``ff3_bl`` (boundary layer) and ``ff1_cbf``
(ff1 through :class:`cplx_marl.baselines.safety.CBFSafetyFilter`, which needs
``pip install cplx-marl[safety]``). Perturbations: ``none``, ``delay:K``, ``dropout:Q``,
``accel:A``, ``double``, ``failure`` and ``failure_repair`` (one follower fails).
"""

from __future__ import annotations

import argparse
import json
import time
from collections.abc import Sequence
from dataclasses import replace

import numpy as np

from cplx_marl.errors import FormationError
from cplx_marl.perturb import Perturbations, simulate_perturbed
from cplx_marl.sampler import RandomSpec, sample_scenario
from cplx_marl.scenario import load_scenario

LAWS = ("ff1", "ff3", "ff3_bl", "ff1_cbf")
#: Seeds of unseen random formations start here (training draws below it).
EVAL_SEED0 = 10**9


def parse_perturbation(text: str) -> Perturbations:
    """``none``, ``delay:K``, ``dropout:Q``, ``accel:A``, ``double``, ``failure``,
    ``failure_repair`` -> :class:`Perturbations` (FormationError naming the text)."""
    name, _, val = text.partition(":")
    try:
        if name == "none":
            return Perturbations()
        if name == "delay":
            return Perturbations(delay_steps=int(val))
        if name == "dropout":
            return Perturbations(message_dropout=float(val))
        if name == "accel":
            return Perturbations(max_accel=float(val))
        if name == "double":
            return Perturbations(dynamics="double_integrator")
        if name == "failure":
            return Perturbations(failures=1)
        if name == "failure_repair":
            return Perturbations(failures=1, repair=True)
    except ValueError as exc:
        raise FormationError(f"perturb: argument '--perturbations': {text!r}: {exc}") from None
    raise FormationError(
        f"perturb: argument '--perturbations': unknown {text!r}; use none, delay:K, "
        "dropout:Q, accel:A, double, failure, failure_repair"
    )


def _scenario(case: str, episode: int):
    if case == "paper_2d":
        sc = load_scenario("paper_2d")
        F = sc.formation
        rng = np.random.default_rng(episode)
        dmin = _nominal_min_distance(F.r)
        off = (
            0.3 * dmin * np.sqrt(rng.uniform(size=F.n)) * np.exp(2j * np.pi * rng.uniform(size=F.n))
        )
        return replace(sc, initial_offsets=off)
    name, _, n = case.partition(":")
    if name != "random" or not n.isdigit():
        raise FormationError(
            f"perturb: argument '--formations': unknown case {case!r}; use paper_2d or random:N"
        )
    spec = RandomSpec(n_range=(int(n), int(n)))
    return sample_scenario(spec, EVAL_SEED0 + episode).scenario


def _nominal_min_distance(r: np.ndarray) -> float:
    d = np.abs(r[:, None] - r[None, :])
    d[np.arange(r.size), np.arange(r.size)] = np.inf
    return float(d.min())


def safety_radius(sc) -> float:
    """The env's default rule (``formation_maneuver_v0``, task ``track``)."""
    r = 0.25 * _nominal_min_distance(sc.formation.r)
    t = np.arange(0.0, sc.duration + 1e-12, sc.dt)
    p, _ = sc.maneuver.targets(t)
    d = np.abs(p[:, :, None] - p[:, None, :])
    d[:, np.arange(sc.n), np.arange(sc.n)] = np.inf
    return min(r, 0.5 * float(d.min()))


def episode(sc, law: str, P: Perturbations, seed: int) -> dict:
    """One run: steady-state e_F, collision flag and minimum distance."""
    rs = safety_radius(sc)
    flt = None
    base = law
    if law == "ff1_cbf":
        from cplx_marl.baselines.safety import CBFSafetyFilter

        cbf = CBFSafetyFilter(1.2 * rs, gamma=5.0)
        base = "ff1"

        def flt(p, cmd, agents, v):
            return cbf.filter(p, cmd, agents, velocities=v, dt=sc.dt)

    tr = simulate_perturbed(sc, base, P, seed=seed, command_filter=flt)
    eF = np.abs(tr.follower_error)
    tail = eF[int(0.7 * eF.shape[0]) :]
    sse = float(np.nanmean(np.nanmean(tail, axis=1)))
    x = tr.positions
    alive = np.ones(x.shape, dtype=bool)
    for a, tf in tr.meta["failed"].items():
        alive[tr.t >= tf, a] = False
    d = np.abs(x[:, :, None] - x[:, None, :])
    d[~(alive[:, :, None] & alive[:, None, :])] = np.inf
    d[:, np.arange(sc.n), np.arange(sc.n)] = np.inf
    dmin = float(d.min())
    return {"sse": sse, "collision": dmin < rs, "min_distance": dmin}


def sweep(
    formations: Sequence[str],
    laws: Sequence[str],
    perturbations: Sequence[str],
    episodes: int,
    *,
    log=None,
) -> list[dict]:
    rows = []
    for case in formations:
        scen = [_scenario(case, e) for e in range(episodes)]
        for pert in perturbations:
            P = parse_perturbation(pert)
            for law in laws:
                if law not in LAWS:
                    raise FormationError(
                        f"perturb: argument '--laws': unknown {law!r}; use {', '.join(LAWS)}"
                    )
                t0 = time.perf_counter()
                res = [episode(sc, law, P, seed=e) for e, sc in enumerate(scen)]
                sse = np.array([r["sse"] for r in res])
                row = {
                    "formation": case,
                    "perturbation": pert,
                    "law": law,
                    "episodes": episodes,
                    "steady_state_error": float(np.mean(sse)),
                    "steady_state_error_std": float(np.std(sse)),
                    "collision_episodes": float(np.mean([r["collision"] for r in res])),
                    "min_distance": float(min(r["min_distance"] for r in res)),
                    "seconds": time.perf_counter() - t0,
                }
                rows.append(row)
                if log is not None:
                    log(row)
    return rows


def markdown(rows: Sequence[dict]) -> str:
    head = (
        "| formation | perturbation | law | episodes | steady-state e_F (mean ± std) | "
        "collision episodes | min distance |\n|---|---|---|---|---|---|---|\n"
    )
    body = "".join(
        f"| {r['formation']} | {r['perturbation']} | {r['law']} | {r['episodes']} | "
        f"{r['steady_state_error']:.4g} ± {r['steady_state_error_std']:.2g} | "
        f"{r['collision_episodes']:.2f} | {r['min_distance']:.3g} |\n"
        for r in rows
    )
    return head + body


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "perturb",
        help="analytical follower laws under delays, dropout, actuator limits and failures",
        description=__doc__.split("\n\n")[0],
    )
    p.add_argument("--formations", nargs="+", default=["paper_2d", "random:6", "random:12"])
    p.add_argument("--laws", nargs="+", default=list(LAWS))
    p.add_argument(
        "--perturbations",
        nargs="+",
        default=[
            "none",
            "delay:2",
            "delay:5",
            "dropout:0.5",
            "accel:5",
            "double",
            "failure",
            "failure_repair",
        ],
    )
    p.add_argument("--episodes", type=int, default=20)
    p.add_argument("--json", help="write the rows to this JSON file")
    p.set_defaults(func=_main)


def _main(args: argparse.Namespace) -> int:
    if args.episodes < 1:
        raise FormationError(f"perturb: argument '--episodes' must be >= 1, got {args.episodes}")
    rows = sweep(
        args.formations,
        args.laws,
        args.perturbations,
        args.episodes,
        log=lambda r: print(json.dumps(r), flush=True),
    )
    print(markdown(rows))
    if args.json:
        with open(args.json, "w") as fh:
            json.dump(rows, fh, indent=1)
    return 0


__all__ = ["LAWS", "episode", "markdown", "parse_perturbation", "register", "sweep"]

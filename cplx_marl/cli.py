"""The ``cplx-marl`` command line.

``cplx-marl simulate SCENARIO`` runs a scenario (a shipped name such as ``paper_2d`` or a
TOML path) with scripted leaders and analytical followers and writes the paper-style figures,
the trajectory as ``.npz`` and, with ``--json``, a summary on stdout.
``cplx-marl orientation`` measures plane-switching drift (docs/paper-notes.md#plane-switching).
``compare-laws`` (real-Laplacian baselines), ``bench`` (env throughput) and ``train``,
``evaluate``, ``compare`` (SB3 / RLlib training and the studies) dispatch to the modules that
implement them, imported only when the command runs.
"""

from __future__ import annotations

import argparse
import json
import sys
from collections.abc import Sequence
from pathlib import Path

from .dynamics import FOLLOWER_LAWS, INTEGRATORS
from .errors import FormationError


def _simulate(args: argparse.Namespace) -> int:
    from . import plotting
    from .gains import gain_report
    from .scenario import load_scenario
    from .simulate import simulate

    scenario = load_scenario(args.scenario)
    traj = simulate(
        scenario, follower_law=args.follower_law, integrator=args.integrator, dt=args.dt
    )
    law = traj.meta["follower_law"]
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    # A scenario name comes from a file the user may not control: keep outputs inside --out.
    safe = "".join(c if c.isalnum() or c in "-_." else "_" for c in Path(scenario.name).name)
    stem = f"{safe.strip('.') or 'scenario'}_{law}"
    files = []
    nbrs = scenario.formation.neighbors if scenario.dim == 2 else scenario.formation.xy.neighbors
    title = f"{scenario.name}: {law}, {traj.meta['integrator']} integrator, dt={traj.meta['dt']}"
    keys = sorted(
        {0.0, float(traj.t[-1])}
        | {float(x) for seg in scenario.maneuver.segments for x in (seg.start, seg.end)}
    )
    if scenario.dim == 2:
        files.append(
            plotting.plot_trajectory_2d(traj, nbrs, out / f"{stem}_trajectory.png", title, keys)
        )
    else:
        files.append(
            plotting.plot_trajectory_3d(traj, nbrs, out / f"{stem}_trajectory3d.png", title, keys)
        )
        files.append(
            plotting.plot_trajectory_3d_projection(
                traj, nbrs, out / f"{stem}_projections.png", keys
            )
        )
    files.append(plotting.plot_errors(traj, out / f"{stem}_errors.png", title))
    npz = out / f"{stem}.npz"
    traj.save(str(npz))
    files.append(npz)
    summary = {"scenario": scenario.name, "follower_law": law, **traj.meta, **traj.summary()}
    import numpy as np

    p_L0 = scenario.initial_positions()[: scenario.formation.m]
    report = gain_report(
        scenario.formation,
        scenario.maneuver,
        np.arange(0.0, scenario.duration + 1e-12, 1e-3),
        p_L0=p_L0,
    )
    summary.update(
        {
            "alpha_1": scenario.alpha_1,
            "alpha_2": scenario.alpha_2,
            "paper_gain_bound_fgh3": report.paper_bound,
            "sharp_gain_bound": report.sharp_bound,
        }
    )
    summary["files"] = [str(f) for f in files]
    if args.json:
        print(json.dumps(summary, indent=2))
    else:
        for key, value in summary.items():
            if key != "files":
                print(f"{key:32s} {value}")
        print("wrote", ", ".join(str(f) for f in files))
    return 0


def _orientation(args: argparse.Namespace) -> int:
    from .orientation import main as orientation_main

    return int(orientation_main(args.passthrough) or 0)


def _compare_laws(args: argparse.Namespace) -> int:
    from .compare_laws import main as compare_laws_main

    return int(compare_laws_main(args.passthrough) or 0)


def _bench(args: argparse.Namespace) -> int:
    from cplx_marl.training.bench import main as bench_main

    return int(bench_main(args.passthrough) or 0)


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="cplx-marl", description=__doc__.split("\n\n")[0])
    sub = parser.add_subparsers(dest="command", required=True)
    sim = sub.add_parser(
        "simulate",
        help="run a scenario with scripted leaders and analytical "
        "followers; write figures and the trajectory",
    )
    sim.add_argument("scenario", help="shipped scenario name (paper_2d, paper_3d) or TOML path")
    sim.add_argument(
        "--follower-law",
        choices=FOLLOWER_LAWS,
        default=None,
        help="ff1 (velocities) or ff3 (relative positions only); default: scenario's",
    )
    sim.add_argument(
        "--integrator",
        choices=INTEGRATORS,
        default=None,
        help="default: the scenario's (exact: chattering-free for ff3)",
    )
    sim.add_argument("--dt", type=float, default=None, help="time step; default: the scenario's")
    sim.add_argument("--out", default="out", help="output folder (default: out)")
    sim.add_argument("--json", action="store_true", help="print a JSON summary on stdout")
    sim.set_defaults(func=_simulate)
    ori = sub.add_parser(
        "orientation",
        help="measure 3-D plane-switching drift (docs/paper-notes.md#plane-switching); "
        "options: --seed, --law, --gain, --dt",
        add_help=False,
    )
    ori.set_defaults(func=_orientation)
    cmp_ = sub.add_parser("compare-laws", add_help=False,
                          help="complex vs real-Laplacian (barycentric, stress) followers: "
                          "report with tables and plots; options: --out DIR, --quick")
    cmp_.set_defaults(func=_compare_laws)
    bench = sub.add_parser("bench", add_help=False,
                           help="env throughput beside MPE2 and VMAS, large formations, PPO "
                           "throughput; options: --quick, --seconds S, --json FILE")
    bench.set_defaults(func=_bench)
    # Training commands live in the top layer (cplx_marl.training); its parsers import only
    # the standard library, so building the parser stays cheap and pulls no RL stack.
    from cplx_marl.training.cli import add_compare_parser, add_evaluate_parser, add_train_parser

    add_train_parser(sub)
    add_evaluate_parser(sub)
    add_compare_parser(sub)
    return parser


#: Subcommands whose options are parsed by the module that implements them.
PASSTHROUGH = {"orientation", "compare-laws", "bench"}


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    args, extra = parser.parse_known_args(argv)
    if extra and args.command not in PASSTHROUGH:
        parser.error(f"unrecognized arguments: {' '.join(extra)}")
    args.passthrough = extra
    try:
        return int(args.func(args))
    except FormationError as exc:
        print(f"cplx-marl: error: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    raise SystemExit(main())

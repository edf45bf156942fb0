"""``cplx-marl simulate SCENARIO``: scripted leaders and analytical followers on a scenario.

Runs a scenario (a shipped name such as ``paper_2d`` or a TOML path) with the core simulator
(:func:`cplx_marl.simulate`) and writes the paper-style figures, the trajectory as ``.npz``
and, with ``--json``, a summary on stdout (with the gain bounds of
docs/paper-notes.md#gain-bounds).
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from cplx_marl.dynamics import FOLLOWER_LAWS, INTEGRATORS
from cplx_marl.training.arguments import output_dir


def register(sub) -> argparse.ArgumentParser:
    """Add the ``simulate`` sub-command to ``sub`` (an argparse sub-parser action)."""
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
    sim.set_defaults(func=run)
    return sim


def run(args: argparse.Namespace) -> int:
    """``cplx-marl simulate``: returns the exit code."""
    from cplx_marl.gains import gain_report
    from cplx_marl.scenario import load_scenario
    from cplx_marl.simulate import simulate

    from . import plotting

    out = output_dir(args.out, "--out")  # before the simulation, not after it
    scenario = load_scenario(args.scenario)
    traj = simulate(
        scenario, follower_law=args.follower_law, integrator=args.integrator, dt=args.dt
    )
    law = traj.meta["follower_law"]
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

r"""The plane-switching drift table of ``cplx-marl orientation``.

A study over the core's switching control (:mod:`cplx_marl.orientation`, eqs. oliu, oliu1):
for each mode (``nominal``, the paper's weights; ``rebuild``, weights rebuilt from the
rotated nominal) and each stage, how far the followers drift from the rotated shape. Why
the nominal mode drifts is explained in docs/paper-notes.md#plane-switching.
"""

from __future__ import annotations

import argparse
import math
from collections.abc import Sequence

import numpy as np

from cplx_marl.errors import FormationError
from cplx_marl.graph import NeighborMap
from cplx_marl.orientation import (
    MODES,
    PAPER_GRAPH,
    PAPER_Q,
    OrientationStage,
    _check_stages,
    _run,
    plane_usability,
)


def switching_drift_table(
    q: np.ndarray,
    neighbors: NeighborMap,
    n_leaders: int,
    stages: Sequence[OrientationStage],
    *,
    modes: Sequence[str] = MODES,
    **run_kwargs,
) -> list[dict]:
    """One row per (mode, stage): how far the switching control drifts from the rotated shape.

    Keys: ``mode, stage, plane, angle, usable, switch_deviation, equilibrium_deviation,
    final_deviation, leader_error, reason``. A stage whose plane is unusable has
    ``usable=False`` and the reason; later stages of that mode are not run
    (``usable=None``, deviations None).
    """
    rows: list[dict] = []
    stages = _check_stages(stages)
    for mode in modes:
        args = {
            "law": "ff1",
            "gain": 5.0,
            "dt": 1e-2,
            "hold": 2.0,
            "center": None,
            "x0": None,
            "integrator": "exact",
        } | run_kwargs
        run = _run(
            q,
            neighbors,
            n_leaders,
            stages,
            mode,
            args["law"],
            args["gain"],
            float(args["dt"]),
            float(args["hold"]),
            args["center"],
            args["x0"],
            args["integrator"],
            False,
        )
        done = {r.index: r for r in run.results}
        for k, s in enumerate(stages):
            row = {
                "mode": mode,
                "stage": k,
                "plane": s.plane,
                "angle": s.angle,
                "usable": None,
                "switch_deviation": None,
                "equilibrium_deviation": None,
                "final_deviation": None,
                "leader_error": None,
                "reason": "",
            }
            if k in done:
                r = done[k]
                row.update(
                    usable=True,
                    switch_deviation=r.switch_deviation,
                    equilibrium_deviation=r.equilibrium_deviation,
                    final_deviation=r.final_deviation,
                    leader_error=r.leader_error,
                )
            elif run.failure is not None and run.failure[0] == k:
                row.update(usable=False, reason=run.failure[1])
            else:
                row["reason"] = f"not run: stage {run.failure[0]} is unusable"
            rows.append(row)
    return rows


def format_table(rows: list[dict]) -> str:
    """Plain-text rendering of :func:`switching_drift_table` rows."""

    def num(v):
        return "-" if v is None else f"{v:.3g}"

    head = (
        f"{'mode':8} {'#':>2} {'plane':5} {'angle':>7} {'switch dev':>11} "
        f"{'equil. dev':>11} {'final dev':>10} {'leader err':>10}  note"
    )
    lines = [head, "-" * len(head)]
    for r in rows:
        note = "" if r["usable"] else r["reason"]
        lines.append(
            f"{r['mode']:8} {r['stage']:>2} {r['plane']:5} {r['angle']:>7.4f} "
            f"{num(r['switch_deviation']):>11} {num(r['equilibrium_deviation']):>11} "
            f"{num(r['final_deviation']):>10} {num(r['leader_error']):>10}  {note}"
        )
    return "\n".join(lines)


def default_stages() -> list[OrientationStage]:
    """Yaw pi/6, then pitch pi/4, then roll pi/5, 2 s each with 1 s pauses."""
    return [
        OrientationStage("a", 0.0, 2.0, math.pi / 6),
        OrientationStage("b", 3.0, 5.0, math.pi / 4),
        OrientationStage("c", 6.0, 8.0, math.pi / 5),
    ]


def random_configuration(
    seed: int = 0,
    n: int = 6,
    n_leaders: int = 3,
    neighbors: NeighborMap | None = None,
    scale: float = 5.0,
) -> tuple[np.ndarray, int]:
    """A seeded random q in ``[-scale, scale]^3`` whose three projections are all usable.

    Returns ``(q, draws)``: draws counts the configurations drawn from ``default_rng(seed)``
    until one was usable in every plane.
    """
    nb = PAPER_GRAPH if neighbors is None else neighbors
    rng = np.random.default_rng(seed)
    for draw in range(1, 101):
        q = rng.uniform(-scale, scale, size=(n, 3))
        if all(v is None for v in plane_usability(q, nb, n_leaders).values()):
            return q, draw
    raise FormationError(f"no usable random configuration in 100 draws (seed {seed})")


def register(sub) -> argparse.ArgumentParser:
    """Add the ``orientation`` sub-command to ``sub`` (an argparse sub-parser action)."""
    ap = sub.add_parser(
        "orientation",
        help="measure 3-D plane-switching drift (docs/paper-notes.md#plane-switching)",
        description=__doc__.splitlines()[0],
    )
    ap.add_argument("--seed", type=int, default=0, help="seed of the random configuration")
    ap.add_argument("--law", choices=("ff1", "ff3"), default="ff1")
    ap.add_argument(
        "--gain",
        type=float,
        default=None,
        help="alpha_1 (ff1, default 5) or alpha_2 (ff3, default 20)",
    )
    ap.add_argument("--dt", type=float, default=1e-2)
    ap.set_defaults(func=run)
    return ap


def run(args: argparse.Namespace) -> int:
    """Print the drift table for a seeded random configuration and for the paper's."""
    gain = args.gain if args.gain is not None else (5.0 if args.law == "ff1" else 20.0)
    stages = default_stages()
    print("stages: " + "; ".join(f"{s.name} over [{s.start:g}, {s.end:g}] s" for s in stages))
    q, draws = random_configuration(args.seed)
    print(
        f"\nrandom configuration (seed {args.seed}, draw {draws}, paper graph "
        f"{PAPER_GRAPH}), law {args.law}, gain {gain:g}, dt {args.dt:g}:"
    )
    print(np.array2string(q, precision=3))
    print(
        format_table(
            switching_drift_table(q, PAPER_GRAPH, 3, stages, law=args.law, gain=gain, dt=args.dt)
        )
    )
    print("\npaper configuration [r, eps] (eq. sj1): plane usability")
    for plane, reason in plane_usability(PAPER_Q, PAPER_GRAPH, 3).items():
        print(f"  {plane}: {'usable' if reason is None else reason}")
    print(
        format_table(
            switching_drift_table(
                PAPER_Q, PAPER_GRAPH, 3, stages, law=args.law, gain=gain, dt=args.dt
            )
        )
    )
    return 0

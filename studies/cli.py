"""The ``cplx-marl`` command line: one parser tree, each command registers its own sub-parser.

================  ===========================================  ==============================
command           what it does                                 registered by
================  ===========================================  ==============================
``simulate``      a scenario, scripted leaders, analytical     :mod:`.simulate_cmd`
                  followers: figures, .npz, JSON summary
``orientation``   the 3-D plane-switching drift table          :mod:`.orientation_drift`
``compare-laws``  complex vs real-Laplacian followers          :mod:`.compare_laws_report`
``perturb``       analytical followers under delays, dropout,  :mod:`.perturbation_study`
                  actuator limits and failures
``bench``         env throughput beside MPE2 and VMAS          :mod:`cplx_marl.training.bench`
``train``         SB3 / RLlib training                         :mod:`cplx_marl.training.cli`
``evaluate``      runs, models, baselines on fixed seeds       :mod:`cplx_marl.training.cli`
``compare``       the training studies' report                 :mod:`cplx_marl.training.cli`
``render``        an episode of any policy as a GIF or MP4     :mod:`.render`
``benchmarl``     BenchMARL training on the batched TorchRL    :mod:`.benchmarl_cmd`
                  env (the ``[benchmarl]`` extra)
================  ===========================================  ==============================

Building the parser imports only the standard library (and numpy for ``simulate``'s
choices); each command imports what it needs when it runs. An error in what the user gave
(a :class:`~cplx_marl.errors.FormationError`: bad scenario, env argument, path, model) is
printed as one line, ``cplx-marl: error: ...``, with exit code 2, as argparse does for its own.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence

from cplx_marl.errors import FormationError
from cplx_marl.training import bench
from cplx_marl.training import cli as training_cli

from . import (
    benchmarl_cmd,
    compare_laws_report,
    orientation_drift,
    perturbation_study,
    render,
    simulate_cmd,
)

#: The modules whose ``register(sub)`` adds their commands, in the order of ``--help``.
COMMANDS = (
    simulate_cmd,
    orientation_drift,
    compare_laws_report,
    perturbation_study,
    bench,
    training_cli,
    render,
    benchmarl_cmd,
)


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="cplx-marl",
        description="Distributed formation maneuver control via the complex Laplacian: "
        "simulation, studies, multi-agent RL training and evaluation.",
    )
    sub = parser.add_subparsers(dest="command", required=True)
    for module in COMMANDS:
        module.register(sub)
    return parser


def _one_line(exc: BaseException) -> str:
    return " ".join(str(exc).split()) or type(exc).__name__


def main(argv: Sequence[str] | None = None) -> int:
    """Run ``cplx-marl ARGS``; returns the exit code (2 for a usage or input error)."""
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return int(args.func(args) or 0)
    except FormationError as exc:
        print(f"cplx-marl: error: {_one_line(exc)}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("cplx-marl: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    raise SystemExit(main())

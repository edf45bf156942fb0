"""``cplx-marl benchmarl``: train a BenchMARL algorithm on a ``formation_maneuver_v0`` task.

The same run as ``python -m cplx_marl.envs.benchmarl`` (:func:`cplx_marl.envs.benchmarl.
run_experiment`: the native batched TorchRL env, CPU, one torch thread, CSV logs), e.g.::

    cplx-marl benchmarl --algorithm mappo --task track_followers --frames 6000

Building the parser imports nothing from BenchMARL (the ``[benchmarl]`` extra): the task and
algorithm names are listed here (``tests/test_benchmarl.py`` checks them against the module)
and the command imports BenchMARL when it runs; without it, it exits with code 2 and a
message naming the extra.
"""

from __future__ import annotations

import argparse
import sys

#: :class:`cplx_marl.envs.benchmarl.FormationManeuverTask` members, lower case.
TASKS = (
    "track",
    "track_leaders",
    "track_followers",
    "passage",
    "passage_leaders",
    "passage_followers",
    "passage_commander",
)
#: Keys of :data:`cplx_marl.envs.benchmarl.ALGORITHMS`.
ALGORITHMS = ("mappo", "ippo", "masac", "maddpg", "isac", "iddpg")


def register(sub) -> argparse.ArgumentParser:
    """Add the ``benchmarl`` sub-command to ``sub`` (an argparse sub-parser action)."""
    p = sub.add_parser(
        "benchmarl",
        help="BenchMARL training (MAPPO, IPPO, MASAC, MADDPG) on the batched TorchRL env",
        description=__doc__.splitlines()[0],
    )
    p.add_argument("--algorithm", default="mappo", choices=ALGORITHMS)
    p.add_argument("--task", default="track_followers", choices=TASKS)
    p.add_argument("--frames", type=int, default=6000, help="frames (formation steps) in all")
    p.add_argument("--num-envs", type=int, default=10, help="formations per batch")
    p.add_argument(
        "--frames-per-batch", type=int, default=1000, help="frames collected per iteration"
    )
    p.add_argument("--max-steps", type=int, default=100, help="episode length")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--out", default=None, help="BenchMARL's output folder (default: a temp folder)")
    p.set_defaults(func=command)
    return p


def command(args: argparse.Namespace) -> int:
    """Run the experiment; prints a JSON summary. Exit code 2 without BenchMARL."""
    try:
        from cplx_marl.envs.benchmarl import run_from_args
    except ImportError as exc:
        print(
            f"cplx-marl benchmarl: BenchMARL cannot be imported ({exc}); install the "
            "[benchmarl] extra: pip install -c constraints/torch-cpu.txt -e '.[benchmarl]'",
            file=sys.stderr,
        )
        return 2
    return run_from_args(args)

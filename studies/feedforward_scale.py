r"""How much of eq. (ff1)'s velocity term a delayed follower should use: a sweep of its scale.

Per-agent ff1 is ``v_i = [w_ij (c v_j + a d_j) + w_ik (c v_k + a d_k)] / (w_ij + w_ik)`` with
``c = 1``. Under a packet delay of k steps, predicting each neighbour over the delay at its
packet's velocity gives ``c = 1 + a k dt`` (the ``ff1-dc`` baseline,
:class:`~cplx_marl.baselines.followers.FollowerFF1Policy`). This study runs ff1 with several
``c`` under several env perturbations on one formation and prints the mean e_F and the
episodes with a collision, to show where the optimum of ``c`` lies (docs/learned-followers.md,
"A known delay").

Run ``python -m cplx_marl.studies.feedforward_scale`` (about 1 minute with the defaults).
"""

from __future__ import annotations

import argparse
import json
from collections.abc import Sequence

import numpy as np

from cplx_marl.baselines import make_baseline_policies
from cplx_marl.envs import formation_maneuver_v0

#: The env of study 2's sweeps: the unseen n = 12 formation, the action scale of training.
ENV = {
    "task": "track",
    "leaders": "scripted",
    "followers": "agents",
    "scenario": "models/unseen_random_n12.toml",
    "dt": 0.05,
    "max_follower_speed": 19.7048,
    "observation_layout": "general",
    "max_readers": 8,
}
SCALES = (1.0, 1.1, 1.2, 1.5)
PERTURBATIONS = ({}, {"delay_steps": 2}, {"delay_steps": 5}, {"message_dropout": 0.6})


def run(scale: float, perturbation: dict, episodes: int, env_kwargs: dict) -> tuple[float, float]:
    """``(mean e_F, fraction of episodes with a collision)`` of ff1 with velocity scale
    ``scale`` on seeds ``0 .. episodes - 1``."""
    env = formation_maneuver_v0.parallel_env(**{**env_kwargs, **perturbation})
    policy = make_baseline_policies(env, follower_law="ff1")[env.possible_agents[0]]
    policy.c = float(scale)  # the one shared ff1 object of every follower agent
    errors, collided = [], []
    for seed in range(episodes):
        obs, _ = env.reset(seed=seed)
        err, hit = [], False
        while env.agents:
            batch = np.stack([obs[a] for a in env.agents])
            acts = dict(zip(env.agents, policy.predict(batch)[0], strict=True))
            obs, _, _, _, infos = env.step(acts)
            hit |= any(i.get("collision", False) for i in infos.values())
            err.append(env.resolved.follower_errors(env.x[None])[0].mean())
        errors.append(np.mean(err))
        collided.append(hit)
    env.close()
    return float(np.mean(errors)), float(np.mean(collided))


def main(argv: Sequence[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m cplx_marl.studies.feedforward_scale")
    p.add_argument("--episodes", type=int, default=10, help="episodes per cell (default 10)")
    p.add_argument("--scales", type=float, nargs="+", default=list(SCALES))
    p.add_argument("--scenario", default=ENV["scenario"], help="scenario name or TOML file")
    args = p.parse_args(argv)
    if args.episodes < 1:
        p.error(f"--episodes must be >= 1, got {args.episodes}")
    env_kwargs = {**ENV, "scenario": args.scenario}
    names = [json.dumps(q) if q else "none" for q in PERTURBATIONS]
    print("| c | " + " | ".join(names) + " |")
    print("|---:|" + "---:|" * len(names))
    for c in args.scales:
        cells = []
        for q in PERTURBATIONS:
            e, col = run(c, q, args.episodes, env_kwargs)
            cells.append(f"{e:.3f} ({100 * col:.0f} % coll.)")
        print(f"| {c:g} | " + " | ".join(cells) + " |")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

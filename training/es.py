r"""Evolution strategies for the follower law: CMA-ES on the constant gains of eq. (ff1)'s
family, scored on the whole formation's error (``cplx-marl train --algo es``).

Why not only PPO
----------------
A follower's velocity feed-forward pays off in its *neighbours'* errors a step later (a
follower that keeps up moves the point its readers steer to), and along the graph that
effect is amplified by the complex weights. PPO with a policy shared by the followers
credits each action with the acting follower's own advantage, and the learned velocity gain
stayed near 0 from zero and did not move from ff1's under a delay
(docs/learned-followers.md, "A known delay"). Evolution strategies score a whole law by the
whole formation's return: the credit assignment problem is gone, and so is the gradient
estimate through the per-agent value function. For a law with a handful of parameters that
is the standard tool (black-box policy search); CMA-ES (the ``cma`` package, Hansen's
reference implementation) adapts the search distribution's covariance.

What is searched
----------------
The four real numbers of :class:`~cplx_marl.training.gain_policy.FF1GainPolicy`'s constants
``g0 = (g_v, g_p)`` (complex): the action mean ``g_v z_v + g_p z_p`` on the general
follower observation, where per-agent eq. (ff1) is ``g_v = R / v_max``, ``g_p = a R /
v_max``; six with the env's ``link_age`` (the packet-age gain ``g_a`` as well, which
starts at 0). The policy's MLP correction stays 0 (a law, not a network). ``gain_init``
sets the start: ``"zero"`` (the search must find the law) or ``"ff1"``.

Holding the feed-forward
------------------------
With ``es_search="position"`` the velocity gain ``g_v`` stays at its start and only ``g_p``
(and ``g_a``) are searched; ``gain_init="feedforward"`` starts ``g_v`` at eq. (ff1)'s
``1 / sigma`` and ``g_p`` at 0. Why: ``g_v sigma = 1`` makes a follower's velocity the
weighted combination of its neighbours' that eq. (ff1) prescribes, so a formation that moves
rigidly is followed with no position error. At ``g_v sigma = c != 1`` the position term must
make up ``(1 - c)`` of the maneuver velocity, which takes a position error of the order of
``|1 - c|`` times the speed over the position gain at every follower, amplified along the
graph by ``-W_ff^-1 W_fl`` (absolute row sums up to 6.6 on a 50-agent draw). On the largest
formations a few per cent off ``1 / sigma`` cost collisions (docs/learned-followers.md,
"The largest formations only"); the position gain is what the formation's size and the
step leave to be found. With ``gain_saturation`` the policy's ``log z_s`` (its saturated
position term) is searched too, whatever ``es_search`` holds.

The score of a candidate
------------------------
Each generation draws ``es_episodes`` episode seeds (the same for every candidate of the
generation: common random numbers) and runs the env of the config with the candidate's
deterministic actions for every follower; the score is the episodes' mean return per
follower (the env's rewards, summed over followers and steps, divided by their number).
With ``reward_weights.tracking = 1`` it is minus the paper's error e_F summed over the
episode, minus the collision penalty. That penalty is per agent and step, so divided by
the followers a brief brush of two agents costs a 50-agent formation about 0.4, while
candidates differ by tens in tracking: the score barely sees collisions.
``es_collision_penalty = P`` subtracts ``P`` once for each episode with a collision (any
two agents within ``safety_radius``), whatever the formation's size. A penalty on
collisions alone lets the search settle where its few training draws just miss and unseen
ones do not (docs/learned-followers.md, "Saturating the position term"); ``es_clearance = c
> 1`` charges an episode whose smallest distance ``d`` stayed below ``c r`` (``r`` that
draw's safety radius) the share ``(c r - d) / ((c - 1) r)`` of ``P``, all of it at ``d <=
r``: the score sees a near miss before it is a collision. Training seeds are
``10**7 + 10**6 seed + ...``, disjoint from the evaluation seeds (``eval_seed``, 100000 by
default) and from the study's episodes (0, 1, ...).

The run folder is the one :func:`cplx_marl.training.train.main` writes for PPO (an SB3
``model.zip`` holding the policy with the CMA mean, ``best_model.zip`` from the seeded
evaluations, ``eval.csv``, ``result.json``), so ``cplx-marl evaluate`` loads it as any run;
``es.csv`` adds one row per generation (scores, the mean gains and the share of episodes
with a collision).
"""

from __future__ import annotations

import csv
import math
import time
from pathlib import Path

import numpy as np

from .config import TrainConfig

#: Columns of ``es.csv``.
ES_FIELDS = (
    "generation",
    "timesteps",
    "wall_time",
    "score_best",
    "score_mean",
    "g_v_re",
    "g_v_im",
    "g_p_re",
    "g_p_im",
    "sigma",
)
#: Extra columns of ``es.csv`` when the policy has the packet-age term (``link_age``).
ES_AGE_FIELDS = ("g_a_re", "g_a_im")
#: Extra column of ``es.csv`` with ``gain_saturation``: the CMA mean's saturation ``z_s``.
#: The last column, ``collision_episodes``, is the share of the generation's episodes (all
#: candidates') that had a collision.
ES_SAT_FIELDS = ("z_sat",)


def _cma():
    try:
        import cma
    except ImportError:  # pragma: no cover - exercised only without the extra
        raise ImportError(
            "--algo es needs the CMA-ES package: pip install 'cplx-marl[train]' "
            "(or pip install cma)"
        ) from None
    return cma


def train_seed(seed: int, generation: int, episodes: int) -> list[int]:
    """Episode seeds of a generation (module docstring)."""
    base = 10**7 + 10**6 * int(seed) + int(generation) * int(episodes)
    return list(range(base, base + int(episodes)))


class GainScorer:
    """Scores gain vectors on episodes of the config's env (module docstring)."""

    def __init__(self, cfg: TrainConfig, model) -> None:
        from .evaluate import make_env

        self.env = make_env(cfg.train_env_kwargs()).unwrapped
        self.policy = model.policy
        self.g0 = model.policy.mlp_extractor.g0
        self.log_zsat = model.policy.mlp_extractor.log_zsat  # None: a linear position term
        self.penalty = float(cfg.es_collision_penalty)
        self.clearance = float(cfg.es_clearance)
        self.collided = 0  # episodes with a collision since the last generation's row
        self.steps = int(model.num_timesteps)  # a resumed run continues its count
        # the searched vector is g0's (then log z_s, last, if the policy has it)
        held = self.g0.detach().numpy().astype(float)
        if self.log_zsat is not None:
            held = np.append(held, float(self.log_zsat.detach()))
        self.held = held
        # the searched entries (module docstring, "Holding the feed-forward")
        self.searched = np.arange(len(self.held))
        if cfg.es_search == "position":
            self.searched = self.searched[2:]

    def start(self) -> np.ndarray:
        """The searched entries of the model's gains."""
        return self.held[self.searched].copy()

    def full(self, theta: np.ndarray) -> np.ndarray:
        """All of g0 (then ``log z_s``) for the searched entries ``theta`` (the held ones at
        their start)."""
        out = self.held.copy()
        out[self.searched] = np.asarray(theta, dtype=float)
        return out

    def set_gains(self, theta: np.ndarray) -> None:
        import torch as th

        full = self.full(theta).astype(np.float32)
        with th.no_grad():
            self.g0.copy_(th.as_tensor(full[: len(self.g0)]))
            if self.log_zsat is not None:
                self.log_zsat.copy_(th.as_tensor(full[-1]))

    def episode(self, seed: int) -> float:
        """Return per follower of one episode with the current gains, minus the share of
        ``es_collision_penalty`` its collisions and near misses cost (module docstring)."""
        env = self.env
        obs, _ = env.reset(seed=seed)
        followers = len(env.agents)
        total, collided, dmin = 0.0, False, math.inf
        while env.agents:
            names = list(obs)
            acts, _ = self.policy.predict(np.stack([obs[a] for a in names]), deterministic=True)
            obs, rewards, _, _, infos = env.step(dict(zip(names, acts, strict=True)))
            total += float(sum(rewards.values()))
            info = infos[names[0]]  # the formation's diagnostics are in every agent's info
            collided = collided or bool(info["collision"])
            dmin = min(dmin, float(info["min_pairwise_distance"]))
            self.steps += len(names)
        self.collided += collided
        return total / followers - self.penalty * self.charge(collided, dmin)

    def charge(self, collided: bool, dmin: float) -> float:
        """Share of the penalty for an episode with smallest distance ``dmin``: 1 with a
        collision, ``(c r - dmin) / ((c - 1) r)`` clipped to [0, 1] with ``es_clearance = c
        > 1`` (``r`` the draw's safety radius), else 0."""
        if collided:
            return 1.0
        if self.clearance <= 1.0:
            return 0.0
        r = float(self.env.resolved.safety_radius)
        return min(1.0, max(0.0, (self.clearance * r - dmin) / ((self.clearance - 1.0) * r)))

    def score(self, theta: np.ndarray, seeds: list[int]) -> float:
        self.set_gains(theta)
        return float(np.mean([self.episode(s) for s in seeds]))


def train_es(cfg: TrainConfig, run_dir: Path, model, evaluator, t0: float) -> int:
    """Run CMA-ES until ``cfg.total_timesteps`` agent-steps (counted from the model's, so a
    resumed run starts a new search at its gains and continues the count); the model's gains
    end at the CMA mean. Returns the agent-steps reached. ``evaluator`` is the run's
    :class:`~cplx_marl.training.callbacks.SeededEvalCallback` (or None)."""
    cma = _cma()
    scorer = GainScorer(cfg, model)
    x0 = scorer.start()
    es = cma.CMAEvolutionStrategy(
        x0.tolist(),
        cfg.es_sigma,
        {"popsize": cfg.es_popsize, "seed": cfg.seed + 1, "verbose": -9},  # seed 0: random
    )
    path = run_dir / "es.csv"
    next_eval = scorer.steps + cfg.eval_freq
    with open(path, "w", newline="") as fh:
        out = csv.writer(fh)
        age = ES_AGE_FIELDS if model.policy.mlp_extractor.age else ()
        sat = ES_SAT_FIELDS if scorer.log_zsat is not None else ()
        fields = ES_FIELDS[:-1] + age + sat + ES_FIELDS[-1:] + ("collision_episodes",)
        out.writerow(fields)
        generation = 0
        while scorer.steps < cfg.total_timesteps:
            seeds = train_seed(cfg.seed, generation, cfg.es_episodes)
            xs = es.ask()
            scores = [scorer.score(np.asarray(x), seeds) for x in xs]
            es.tell(xs, [-s for s in scores])  # CMA minimises
            mean = np.asarray(es.result.xfavorite)
            full = scorer.full(mean)
            if sat:  # z_s itself, not its log
                full[-1] = math.exp(full[-1])
            out.writerow(
                [generation, scorer.steps, time.time() - t0, max(scores), float(np.mean(scores))]
                + [float(v) for v in full]
                + [float(es.sigma), scorer.collided / (len(xs) * len(seeds))]
            )
            scorer.collided = 0
            fh.flush()
            generation += 1
            scorer.set_gains(mean)
            if evaluator is not None and cfg.eval_freq and scorer.steps >= next_eval:
                model.num_timesteps = evaluator.num_timesteps = scorer.steps
                evaluator.evaluate_now()
                next_eval = scorer.steps + cfg.eval_freq
    model.num_timesteps = scorer.steps
    if evaluator is not None:
        evaluator.num_timesteps = scorer.steps
    if not all(math.isfinite(v) for v in es.result.xfavorite):  # pragma: no cover
        raise RuntimeError("CMA-ES diverged: the mean gains are not finite")
    scorer.set_gains(np.asarray(es.result.xfavorite))
    return scorer.steps
